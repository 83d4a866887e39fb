"""What every online solver keeps between steps: its warm start and its solve counters."""

from __future__ import annotations

__all__ = ["IPOPT_WARM", "WarmStarts"]

# IPOPT warm-started near the shifted solution, with a small barrier, instead of its default pushes off the bounds.
IPOPT_WARM = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-4,
}


class WarmStarts:
    """Warm-start memory (``_guess``, ``_last``) and the counters ``failures`` and ``solves`` of an online solver."""

    def reset(self) -> None:
        """Forget the warm start and the counters (call between independent runs)."""
        self._guess: dict = {}
        self._last: tuple | None = None
        self.failures = 0
        self.solves = 0
