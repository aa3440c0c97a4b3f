"""Routers, one per domain; thin: validate, call a service, shape the answer."""
