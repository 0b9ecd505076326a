"""A run's bus.log read back (DBC, secured FD, CiA 402) and a law re-run on it."""
