"""Sub-commands of the ``rhnc`` command line, one module each (``register(subparsers)``)."""

from __future__ import annotations

import argparse

from rhnc.errors import InputError


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with each option's default said once: argparse's ``(default: X)``, except where the help
    already says it (``default: ...``) or the default is ``None`` (the value then comes from the config, and
    the help says so)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default is None:
            return text
        return super()._get_help_string(action)


def _number(kind: type, lowest: float, strict: bool):
    """An argparse type: a finite ``kind`` (int or float) above ``lowest`` (``strict``) or at least it."""
    what = "a whole number" if kind is int else "a number"
    bound = f"> {lowest:g}" if strict else f">= {lowest:g}"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not (value > lowest if strict else value >= lowest) or value == float("inf"):
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


positive_int = _number(int, 0, strict=True)
nonneg_int = _number(int, 0, strict=False)
positive_float = _number(float, 0.0, strict=True)
nonneg_float = _number(float, 0.0, strict=False)


def new_bar(total: int, desc: str, unit: str):
    """A tqdm progress bar on stderr."""
    try:
        from tqdm import tqdm
    except ImportError as exc:  # the cli extra is missing
        raise InputError("the progress bar needs tqdm: pip install 'rhnc[cli]'") from exc
    return tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True)


def progress_bar(total: int, desc: str):
    """A tqdm bar on stderr and the training callback that advances it."""
    bar = new_bar(total, desc, "step")

    def update(step: int, total_: int, train_cost: float, val_cost: float) -> None:
        bar.n, bar.total = step, total_  # a run with a fine-tune phase counts its steps too
        bar.set_postfix(cost=f"{train_cost:.5g}", val=f"{val_cost:.5g}")
        bar.refresh()

    return bar, update
