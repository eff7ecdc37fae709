"""Real-time scheduling for the thread that runs the physics (Linux ``SCHED_FIFO``), with a guard.

Several twins on a small machine share its cores with their readers (logger, visualizer,
monitor, diagnosis) and with whatever else runs. Under the default scheduler the simulator's
thread waits its turn behind all of them, so when the machine is busy every twin falls behind
at once. A ``SCHED_FIFO`` thread runs whenever it is ready, before any normal thread. The physics
then keeps its schedule, and the readers, which queue what they receive, take up the wait.
ros2_control's controller manager does the same for its update loop (its ``thread_priority``).

A real-time thread that never blocks would take its core from every normal thread, and a kernel
may have real-time throttling off (``sched_rt_runtime_us`` equal to its period). So
:class:`RealtimeGuard` gives the priority up when the thread uses more than a stated share of a
core.

Only the calling thread is changed (Linux schedules threads, and ``pid`` 0 is the caller).
"""

import dataclasses
import os

#: Highest SCHED_FIFO priority Linux gives (``sched_get_priority_max``).
MAX_PRIORITY = 99
#: What ros2_control's controller manager gives its update loop, and what a fleet is advised.
RECOMMENDED_PRIORITY = 50
#: Share of one core above which the guard gives the priority up. The simulator's thread uses
#: about a tenth of a core; catching up after a stall takes at most a few tenths of a second.
MAX_CORE_SHARE = 0.8
#: Wall-clock s over which the guard measures the thread's share.
GUARD_WINDOW_S = 1.0


def set_priority(priority: int) -> None:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority``, or normally at 0.

    Parameters
    ----------
    priority : int
        0 (``SCHED_OTHER``, the default scheduling) .. :data:`MAX_PRIORITY`.

    Raises
    ------
    ValueError
        For a priority outside that range.
    PermissionError
        When the process may not (it needs root, ``CAP_SYS_NICE`` or an ``rtprio`` limit,
        ``ulimit -r``, at least ``priority``).
    """
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f'realtime_priority: must be an integer in [0, {MAX_PRIORITY}] (got {priority!r})')
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    os.sched_setscheduler(0, policy, os.sched_param(priority))


def thread_priority() -> int:
    """The calling thread's ``SCHED_FIFO`` priority, 0 when it is not under ``SCHED_FIFO``."""
    return os.sched_getparam(0).sched_priority if os.sched_getscheduler(0) == os.SCHED_FIFO else 0


def refusal(priority: int, error: OSError) -> str:
    """Why ``set_priority(priority)`` failed, for people: what the process needs."""
    return (f'SCHED_FIFO {priority} refused ({error.strerror}): it needs root, CAP_SYS_NICE or an '
            f'rtprio limit of at least {priority} (ulimit -r)')


@dataclasses.dataclass
class RealtimeGuard:
    """Measures the share of a core a real-time thread uses, window by window.

    Attributes
    ----------
    max_share : float
        Share of one core above which :meth:`update` says to give the priority up.
    window_s : float
        Wall-clock s per measurement.
    """

    max_share: float = MAX_CORE_SHARE
    window_s: float = GUARD_WINDOW_S

    def __post_init__(self) -> None:
        if not 0.0 < self.max_share <= 1.0:
            raise ValueError(f'max_share: must be in (0, 1] of a core (got {self.max_share!r})')
        if not self.window_s > 0.0:
            raise ValueError(f'window_s: must be > 0 s (got {self.window_s!r})')
        self._start: tuple[float, float] | None = None

    def restart(self) -> None:
        """Start a new window at the next :meth:`update` (after the priority changed)."""
        self._start = None

    def update(self, wall_s: float, thread_cpu_s: float) -> float | None:
        """Take the wall clock and the thread's CPU time (s, monotonic); the share of a core the
        thread used over the window just ended if it is above ``max_share``, else None."""
        if self._start is None:
            self._start = (wall_s, thread_cpu_s)
            return None
        elapsed = wall_s - self._start[0]
        if elapsed < self.window_s:
            return None
        share = (thread_cpu_s - self._start[1]) / elapsed
        self._start = (wall_s, thread_cpu_s)
        return share if share > self.max_share else None
