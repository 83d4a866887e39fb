"""The ``rhnc`` command line: :func:`main`, one module per sub-command (``register(subparsers)``)."""

from rhnc.cli.main import COMMANDS, main

__all__ = ["COMMANDS", "main"]
