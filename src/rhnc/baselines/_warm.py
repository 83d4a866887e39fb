"""What every online solver keeps between steps: its warm start and its solve counters."""

from __future__ import annotations

__all__ = ["WarmStarts"]


class WarmStarts:
    """Warm-start memory (``_guess``, ``_last``) and the counters ``failures`` and ``solves`` of an online solver."""

    def reset(self) -> None:
        """Forget the warm start and the counters (call between independent runs)."""
        self._guess: dict = {}
        self._last: tuple | None = None
        self.failures = 0
        self.solves = 0
