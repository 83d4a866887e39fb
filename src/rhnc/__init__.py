"""rhnc."""

# The factory adds the config rules that need the arm (rhnc.config cannot import the arms); importing it here
# makes every config loaded through rhnc.config checked by them.
from rhnc import factory as _factory  # noqa: F401
