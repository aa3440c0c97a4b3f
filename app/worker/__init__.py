"""Running jobs: the one entry point every dispatch backend calls, and the local pool."""
