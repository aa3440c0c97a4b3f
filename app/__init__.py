"""CellGauge service: web API, database, job dispatch and the static UI."""
