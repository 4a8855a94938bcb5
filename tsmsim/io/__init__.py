"""tsmsim.io."""
