"""The physical setups of the five papers, rendered with exact truth (one module each)."""
