"""tsmsim.sensor."""
