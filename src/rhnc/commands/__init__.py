"""Sub-commands of the ``rhnc`` command line, one module each (``register(subparsers)``)."""

from __future__ import annotations

import argparse

from ..errors import InputError


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def nonneg_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def progress_bar(total: int, desc: str):
    """A tqdm bar on stderr and the training callback that advances it."""
    try:
        from tqdm import tqdm
    except ImportError as exc:  # the cli extra is missing
        raise InputError("the progress bar needs tqdm: pip install 'rhnc[cli]'") from exc
    bar = tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True)

    def update(step: int, total_: int, train_cost: float, val_cost: float) -> None:
        bar.n = step
        bar.set_postfix(cost=f"{train_cost:.5g}", val=f"{val_cost:.5g}")
        bar.refresh()

    return bar, update
