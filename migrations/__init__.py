"""Alembic migrations (run by `cellgauge db upgrade` and on every start)."""
