"""rhnc."""
