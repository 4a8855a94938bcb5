"""tsmsim.testing."""
