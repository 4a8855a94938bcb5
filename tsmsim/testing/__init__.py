"""tsmsim.testing: property-based validation of event-based optical-flow estimators (being built)."""
