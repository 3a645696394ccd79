"""touchloc."""
