"""Command line: ``rhnc train | track | demo | ...``.

Every user mistake (a bad config, a corrupt controller file, a wrong
argument, an unwritable output directory) ends the command with one line on
stderr, ``rhnc: error: ...`` (``rhnc <command>: error: ...`` for a malformed
argument), and exit status 2; no traceback. A warning of rhnc's own (a home
posture near a singularity, a URDF joint without a velocity limit or range) is
one line, ``rhnc: warning: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from pathlib import Path

from rhnc.errors import RhncError

__all__ = ["main", "COMMANDS"]

_PACKAGE = Path(__file__).resolve().parents[1]

# Each module in rhnc.cli.args defines register(subparsers); the order is the one --help shows.
COMMANDS = ("train", "track", "demo", "export", "bench", "minjerk", "serve", "sweep", "robots")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error: ``rhnc <command>: error: ...`` (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rhnc",
        description="Receding-horizon neural control: train a chain of small networks off line "
        "(Extended Ritz Method), then track a moving target with the first one.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"rhnc.cli.{name}").register(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None, *, _default=warnings.showwarning):
    """rhnc's own warnings as ``rhnc: warning: ...`` on stderr; the others (from libraries) as Python shows them."""
    if _PACKAGE in Path(filename).resolve().parents:
        print(f"rhnc: warning: {message}", file=sys.stderr)
    else:
        _default(message, category, filename, lineno, file, line)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _run(args)


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except RhncError as exc:
        print(f"rhnc: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an unwritable output directory, a full disk
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"rhnc: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rhnc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
