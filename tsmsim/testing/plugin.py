"""The pytest plugin of tsmsim.testing (being built)."""
