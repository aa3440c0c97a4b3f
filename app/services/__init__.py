"""Service functions: the logic behind the routes, on an open session, never committing."""
