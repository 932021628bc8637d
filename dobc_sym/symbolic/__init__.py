"""Symbolic machinery: shared expression graphs, Lie derivatives and zero tests, interval
certificates.  Knows nothing of observers."""
