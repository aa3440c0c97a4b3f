"""Benchmarks that print tables: `python -m bench render`, `python -m bench circle`."""
