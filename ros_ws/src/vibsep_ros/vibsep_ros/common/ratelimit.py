"""A budget of log lines per second, so a flood of bad input is not a flood of log lines."""

import time
from collections.abc import Callable


class LineBudget:
    """Allow up to ``burst`` lines at once, refilled at ``per_second``; count what is dropped.

    A node that logs each rejected command keeps doing so for a user's typing or a test's
    handful, but at 10 000 commands a second it logs ``per_second`` lines and says how many it
    left out (the counts themselves stay in the node's ``/diagnostics``).

    Parameters
    ----------
    per_second : float
        Lines refilled per second (> 0).
    burst : int
        Most lines allowed in a row (>= 1).
    clock : callable, optional
        Monotonic seconds (default :func:`time.monotonic`).
    """

    def __init__(self, per_second: float = 10.0, burst: int = 20,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not per_second > 0 or burst < 1:
            raise ValueError(f'per_second, burst: must be > 0 and >= 1 (got {per_second}, {burst})')
        self._rate, self._burst, self._clock = per_second, burst, clock
        self._tokens = float(burst)
        self._last = clock()
        self.dropped = 0  # lines left out since the last line allowed

    def allow(self) -> bool:
        """True if a line may be logged now; then :attr:`dropped` is what was left out before."""
        now = self._clock()
        self._tokens = min(self._burst, self._tokens + (now - self._last) * self._rate)
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.dropped += 1
        return False

    def suffix(self) -> str:
        """``' (N similar lines left out)'`` once after lines were dropped, else ``''``; resets."""
        dropped, self.dropped = self.dropped, 0
        return f' ({dropped} similar lines left out)' if dropped else ''
