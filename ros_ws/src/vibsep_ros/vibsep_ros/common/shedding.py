"""Overload as a state: optional output shed one step at a time, in a stated order, and restored.

When a node cannot keep up (too many twins on the machine, a busy core), it sheds optional
output before anything is lost, in the order of :data:`SHED_ORDER`: the 3-D view rate, the RViz
markers, the Rerun plots' rate, then the IMU rate to the readers. Each node sheds the steps it
owns (:data:`VISUALIZER_SHEDS`, :data:`SIMULATOR_SHEDS`), in that order, from its own load
signal: the simulator its lag behind the wall-clock schedule (:attr:`Pacer.lag_s
<vibsep_ros.common.pacing.Pacer.lag_s>`), the visualizer its backlog (the age of the oldest
message it takes). The physics is never shed; a node with everything shed whose load stays high
says so (``ERROR``, with the real-time factor it achieves).

:class:`Shedding` is the logic alone, fed ``(now, load)`` by the node at each tick, with no
timer or clock of its own (tests drive it with a fake clock). The load is smoothed
exponentially; it is *high* once the smoothed load exceeds ``high`` and stays so until it falls
below ``low`` (hysteresis in level). One step is shed after the load has been high for
``shed_after`` s (since it became high or since the last shed), and one step restored after it
has been low for ``restore_after`` s (longer: a restore that brings the load back would
otherwise flap). Its :meth:`Shedding.status` is the node's ``/diagnostics`` status of it:
``WARN`` naming what is shed and why, with the measured load; ``OK`` "all output restored".
"""

import dataclasses
import math
from collections.abc import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticStatus  # type: ignore[import-untyped]  # rosidl-generated

from vibsep_ros.common.status import ERROR, OK, WARN, status

THREE_D_VIEW = '3-D view rate'
MARKERS = 'markers'
PLOTS = 'plots rate'
IMU_RATE = 'IMU rate'
#: What is shed first to last (issue 19's order); restored last to first.
SHED_ORDER = (THREE_D_VIEW, MARKERS, PLOTS, IMU_RATE)
#: The steps each node owns, in :data:`SHED_ORDER`.
VISUALIZER_SHEDS = (THREE_D_VIEW, PLOTS)
SIMULATOR_SHEDS = (MARKERS, IMU_RATE)
#: A shed rate is the full rate divided by this (the 3-D view 50 -> 10 Hz, the plots 200 -> 50
#: Hz, the IMUs 500 -> 100 Hz).
RATE_DIVISORS = {THREE_D_VIEW: 5, PLOTS: 4, IMU_RATE: 5}
#: Prefix of the ``/diagnostics`` keys by which a publisher announces a topic it publishes at a
#: shed rate (:func:`shed_key`): a recorder then records fewer messages and counts none lost.
SHED_KEY_PREFIX = 'shed/'


def shed_key(topic: str) -> str:
    """Diagnostics key announcing that topic ``topic`` is published at a shed rate.

    Spelt like :func:`vibsep_ros.interface.published_count_key` (relative or absolute name,
    leading ``/`` dropped), so a recorder maps it to the topic the same way.
    """
    return SHED_KEY_PREFIX + topic.lstrip('/')


def shed_rate_note(step: str, full_rate_hz: float) -> str:
    """How a topic is published while ``step`` is shed: ``'IMU rate 100 Hz of 500 Hz'``."""
    return f'{step} {full_rate_hz / RATE_DIVISORS[step]:g} Hz of {full_rate_hz:g} Hz'


class Decimator:
    """Keeps one message in ``divisor`` of each stream (a shed rate), counted per key.

    Parameters
    ----------
    divisor : int
        Messages per message kept (>= 1).
    """

    def __init__(self, divisor: int) -> None:
        if divisor < 1:
            raise ValueError(f'divisor: must be >= 1 (got {divisor!r})')
        self.divisor = divisor
        self._counts: dict[str, int] = {}

    def keep(self, key: str) -> bool:
        """Whether the next message of stream ``key`` is kept (the first, then every divisor-th)."""
        count = self._counts.get(key, 0)
        self._counts[key] = count + 1
        return count % self.divisor == 0


@dataclasses.dataclass(frozen=True)
class SheddingSettings:
    """When a node sheds and restores.

    Attributes
    ----------
    high : float
        Smoothed load above which the load is high (unit of the signal, e.g. s of lag; > low).
    low : float
        Smoothed load below which it is low again (>= 0).
    shed_after : float
        Wall-clock s the load must stay high before one more step is shed (> 0).
    restore_after : float
        Wall-clock s the load must stay low before one step is restored (>= shed_after).
    smoothing : float
        Time constant of the exponential smoothing of the load, wall-clock s (>= 0; 0: none).
    """

    high: float
    low: float
    shed_after: float = 2.0
    restore_after: float = 5.0
    smoothing: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and self.low >= 0.0):
            raise ValueError(f'low: must be a finite load >= 0 (got {self.low!r})')
        if not (math.isfinite(self.high) and self.high > self.low):
            raise ValueError(f'high: must be finite and > low = {self.low!r} (got {self.high!r})')
        if not (math.isfinite(self.shed_after) and self.shed_after > 0.0):
            raise ValueError(f'shed_after: must be > 0 s (got {self.shed_after!r})')
        if not (math.isfinite(self.restore_after) and self.restore_after >= self.shed_after):
            raise ValueError(f'restore_after: must be >= shed_after = {self.shed_after!r} s '
                             f'(got {self.restore_after!r})')
        if not (math.isfinite(self.smoothing) and self.smoothing >= 0.0):
            raise ValueError(f'smoothing: must be >= 0 s (got {self.smoothing!r})')


#: The simulator's: its ticks late by 50 ms (2.5 tick periods) on average shed, under 10 ms restore.
SIMULATOR_SETTINGS = SheddingSettings(high=0.05, low=0.01)
#: The visualizer's: messages waiting 0.5 s (5 drain periods) shed, under 0.2 s restore.
VISUALIZER_SETTINGS = SheddingSettings(high=0.5, low=0.2)


@dataclasses.dataclass(frozen=True)
class ShedEvent:
    """One step shed or restored."""

    #: Wall-clock s of the node's clock.
    time: float
    #: The step (one of :data:`SHED_ORDER`).
    step: str
    #: True: shed; False: restored.
    shed: bool
    #: The smoothed load then.
    load: float

    def text(self, signal: str, unit: str) -> str:
        """One line for the node's log."""
        if self.shed:
            return f'shedding the {self.step}: {signal} {self.load:.3g} {unit}'
        return f'restoring the {self.step}: {signal} {self.load:.3g} {unit}'


class Shedding:
    """Which of a node's optional outputs are shed, from its load signal (module docstring).

    Parameters
    ----------
    steps : sequence of str
        The node's steps, a subsequence of :data:`SHED_ORDER` in its order.
    settings : SheddingSettings
    signal : str
        What the load is, for people ("lag", "backlog").
    unit : str
        Its unit ("s").

    Attributes
    ----------
    load : float
        The smoothed load.
    peak : float
        The highest smoothed load since it rose above ``settings.high`` with nothing shed, for as
        long as it stays high or anything is shed: what made the twin shed.
    events : list of ShedEvent
        Every step shed or restored, in order.
    """

    def __init__(self, steps: Sequence[str], settings: SheddingSettings, *, signal: str = 'lag',
                 unit: str = 's') -> None:
        steps = tuple(steps)
        order = [SHED_ORDER.index(step) for step in steps if step in SHED_ORDER]
        if not steps or len(order) != len(steps) or order != sorted(set(order)):
            raise ValueError(f'steps: must be distinct steps of {SHED_ORDER} in that order '
                             f'(got {steps})')
        self.steps = steps
        self.settings = settings
        self.signal, self.unit = signal, unit
        self.load = 0.0
        self.peak = 0.0
        self.events: list[ShedEvent] = []
        self._level = 0
        self._high = False
        self._last_time: float | None = None
        # Since when the load has been in its state (high or low), or since the last step.
        self._since: float | None = None
        self._exhausted_since: float | None = None

    @property
    def level(self) -> int:
        """Steps shed (0: everything on)."""
        return self._level

    @property
    def shed(self) -> tuple[str, ...]:
        """The steps in force, first shed first."""
        return self.steps[:self._level]

    def is_shed(self, step: str) -> bool:
        """Whether ``step`` is shed now."""
        return step in self.shed

    @property
    def exhausted(self) -> bool:
        """Everything is shed and the load has stayed high for ``shed_after`` s since."""
        return self._exhausted_since is not None

    def update(self, now: float, load: float) -> ShedEvent | None:
        """Take one load sample at wall-clock ``now`` s; the step shed or restored, if any.

        Parameters
        ----------
        now : float
            Monotonic wall-clock s (non-decreasing between calls).
        load : float
            The load signal (>= 0; NaN is refused).
        """
        if not load >= 0.0:
            raise ValueError(f'load: must be >= 0 (got {load!r})')
        settings = self.settings
        if self._last_time is None:
            self.load, self._since = load, now
        else:
            elapsed = max(0.0, now - self._last_time)
            weight = 1.0 if settings.smoothing == 0.0 else 1.0 - math.exp(-elapsed / settings.smoothing)
            self.load += weight * (load - self.load)
        self._last_time = now
        high = self.load > settings.high if not self._high else self.load >= settings.low
        if high != self._high:
            self._high, self._since = high, now
            self._exhausted_since = None
            if high and not self._level:
                self.peak = 0.0  # the load that sheds the first step is this rise's
        if self._high or self._level:
            self.peak = max(self.peak, self.load)
        assert self._since is not None
        held = now - self._since
        if high and held >= settings.shed_after:
            self._since = now
            if self._level < len(self.steps):
                return self._step(now, shed=True)
            if self._exhausted_since is None:
                self._exhausted_since = now
        elif not high and held >= settings.restore_after and self._level:
            self._since = now
            return self._step(now, shed=False)
        return None

    def _step(self, now: float, *, shed: bool) -> ShedEvent:
        step = self.steps[self._level] if shed else self.steps[self._level - 1]
        self._level += 1 if shed else -1
        event = ShedEvent(now, step, shed, self.load)
        self.events.append(event)
        return event

    def report(self, real_time_factor: float | None = None) -> tuple[bytes, str, dict[str, str]]:
        """``(level, message, values)`` of the status (see :meth:`status`)."""
        unit = self.unit
        values = {'shed': ', '.join(self.shed) or 'none',
                  'shed_order': ', '.join(self.steps),
                  f'{self.signal}_{unit}': f'{self.load:.4f}',
                  f'{self.signal}_high_{unit}': f'{self.settings.high:g}',
                  f'{self.signal}_low_{unit}': f'{self.settings.low:g}',
                  'sheds': str(sum(event.shed for event in self.events)),
                  'restores': str(sum(not event.shed for event in self.events))}
        rtf = '' if real_time_factor is None else f', real-time factor {real_time_factor:.3f}'
        if real_time_factor is not None:
            values['real_time_factor_achieved'] = f'{real_time_factor:.4f}'
        if self.exhausted:
            return ERROR, (f'cannot keep up with everything optional shed ({", ".join(self.shed)}): '
                           f'{self.signal} {self.load:.3g} {unit}{rtf}; the physics is never '
                           'shed'), values
        if self._level:
            why = (f'{self.signal} {self.peak:.3g} {unit} above {self.settings.high:g} {unit} for '
                   f'{self.settings.shed_after:g} s')
            return WARN, (f'shed {", ".join(self.shed)}: {why}; now {self.load:.3g} {unit}{rtf}'), values
        return OK, 'all output restored' if self.events else 'nothing shed', values

    def status(self, name: str, real_time_factor: float | None = None,
               values: Mapping[str, str] | None = None) -> DiagnosticStatus:
        """The ``/diagnostics`` status of the shedding, named ``name``.

        Parameters
        ----------
        name : str
            Status name (the node's fully qualified name plus ``/shedding``).
        real_time_factor : float, optional
            The real-time factor achieved, quoted when the load is high.
        values : mapping of str to str, optional
            The node's own key-values added (topics announced shed, :func:`shed_key`).
        """
        level, message, own = self.report(real_time_factor)
        return status(name, level, message, {**own, **(values or {})})
