"""tsmsim.render."""
