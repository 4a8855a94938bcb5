"""tsmsim.experiments."""
