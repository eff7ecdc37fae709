"""The wall-clock schedule of a fixed-step simulation run at a real-time factor, without ROS.

The simulator (:mod:`vibsep_ros.nodes.simulator`) asks a :class:`Pacer` at every timer tick
which physics step simulation time should have reached by now: the steps since the anchor (a
wall time and the step the simulation was at then) times the real-time factor. A late tick is
caught up, up to ``max_catch_up`` steps; beyond that the lag is dropped (an overrun) and the
schedule restarts from where the simulation then is, so that it never races ahead of the
wall clock to make up lost time.
"""

import time
from collections.abc import Callable
from typing import NamedTuple


class Tick(NamedTuple):
    """What one tick is to do."""

    #: The physics step to integrate to.
    target_step: int
    #: The lag beyond the catch-up bound was dropped: anchor again once at the target.
    overrun: bool


class Pacer:
    """Which physics step a simulation paced by the wall clock is due at.

    Parameters
    ----------
    dt : float
        Physics step, simulated s (> 0).
    real_time_factor : float
        Simulated s per wall-clock s (>= 0); 0 runs as fast as possible, ``steps_per_tick``
        steps a tick.
    steps_per_tick : int
        Physics steps of one timer period (>= 1): a tick further behind than this is late.
    max_catch_up : int
        Most steps one tick integrates (>= 1); beyond, the lag is dropped.
    clock : callable, optional
        Monotonic wall-clock seconds (default :func:`time.monotonic`).

    Attributes
    ----------
    anchor_wall : float or None
        Wall time of the anchor, s of ``clock``; None until the first tick anchors.
    anchor_step : int
        The step the simulation was at when anchored.
    late_ticks : int
        Ticks more than ``steps_per_tick`` steps behind the schedule.
    overruns : int
        Ticks more than ``max_catch_up`` steps behind: their lag was dropped.
    lag_s : float
        How late the last tick was beyond one tick period, wall-clock s (0 on time, and as
        fast as possible): the simulator's load signal (:mod:`vibsep_ros.common.shedding`).
    worst_lag_s : float
        The largest ``lag_s`` since :meth:`take_worst_lag` was last called, wall-clock s: how
        late the most delayed state of that span was published.
    """

    def __init__(self, dt: float, *, real_time_factor: float = 1.0, steps_per_tick: int = 1,
                 max_catch_up: int = 1000, clock: Callable[[], float] = time.monotonic) -> None:
        if not dt > 0.0:
            raise ValueError(f'dt: must be > 0 s (got {dt!r})')
        self.dt = dt
        self._clock = clock
        self.set_pace(real_time_factor, steps_per_tick, max_catch_up)
        self.anchor_wall: float | None = None
        self.anchor_step = 0
        self.late_ticks = 0
        self.overruns = 0
        self.lag_s = 0.0
        self.worst_lag_s = 0.0

    def set_pace(self, real_time_factor: float, steps_per_tick: int, max_catch_up: int) -> None:
        """Change the real-time factor, the steps per tick and the catch-up bound (see above).

        The anchor stays: the caller anchors again when the new pace starts (its new timer).
        """
        if not real_time_factor >= 0.0:
            raise ValueError(f'real_time_factor: must be >= 0 (got {real_time_factor!r})')
        if steps_per_tick < 1:
            raise ValueError(f'steps_per_tick: must be >= 1 (got {steps_per_tick!r})')
        if max_catch_up < 1:
            raise ValueError(f'max_catch_up: must be >= 1 step (got {max_catch_up!r})')
        self.real_time_factor = real_time_factor
        self.steps_per_tick = steps_per_tick
        self.max_catch_up = max_catch_up

    @property
    def tick_period(self) -> float:
        """Wall-clock s between ticks at this pace (0 as fast as possible)."""
        if self.real_time_factor == 0.0:
            return 0.0
        return self.steps_per_tick * self.dt / self.real_time_factor

    def anchor(self, step: int) -> None:
        """Restart the schedule now, from ``step``."""
        self.anchor_wall = self._clock()
        self.anchor_step = step

    def unanchor(self) -> None:
        """Anchor at the next tick instead: the time until then is not lag to catch up."""
        self.anchor_wall = None

    def tick(self, step: int) -> Tick:
        """The step to integrate to from ``step`` at this tick, the late and overrun ticks counted.

        After an overrun the caller anchors again (:meth:`anchor`) at the step it reached.
        """
        now = self._clock()
        if self.anchor_wall is None:
            self.anchor_wall, self.anchor_step = now, step
        if self.real_time_factor == 0.0:
            target = step + self.steps_per_tick
        else:
            elapsed = now - self.anchor_wall
            target = self.anchor_step + int(elapsed * self.real_time_factor / self.dt)
        behind = target - step
        self.lag_s = 0.0 if self.real_time_factor == 0.0 else \
            max(0, behind - self.steps_per_tick) * self.dt / self.real_time_factor
        self.worst_lag_s = max(self.worst_lag_s, self.lag_s)
        if behind > self.steps_per_tick:
            self.late_ticks += 1
        overrun = behind > self.max_catch_up
        if overrun:
            self.overruns += 1
            target = step + self.max_catch_up
        return Tick(target, overrun)

    def take_worst_lag(self) -> float:
        """:attr:`worst_lag_s`, then starts the next span from 0 (the simulator's report
        period)."""
        worst, self.worst_lag_s = self.worst_lag_s, 0.0
        return worst
