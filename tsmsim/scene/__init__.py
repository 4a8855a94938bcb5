"""tsmsim.scene."""
