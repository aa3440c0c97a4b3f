"""Benchmarks that print tables: `python -m bench render|circle|calibration`."""
