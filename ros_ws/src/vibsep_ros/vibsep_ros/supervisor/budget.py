"""Will N twins fit on this machine? The CPU budget ``twin.sh --fleet N`` estimates before starting.

The model: each process of a twin costs what it was measured to cost on the project's machine
(:data:`PROCESS_COST`, % of one core, from ``launch_scripts/bench/RESULTS.md``: the cost-floor
runs and the fleet run of 2026-12-17 on an Intel Xeon, 2 cores), the processes started being
those of the command line (a host of ``--shared`` costs :data:`HOST_FACTOR` of the nodes it
holds, one of ``--one-process``, which holds the simulator too, :data:`ONE_PROCESS_FACTOR`; a
simulator without IMUs :data:`NO_IMU_FACTOR` of one with them). A fleet costs N times
one twin (the fleet runs measured N twins at 0.97-1.05 times N = 1 per twin). That cost is
scaled by this machine's speed against the measuring one: a calibration of about 0.1 s
(:func:`calibrate`) times what a twin's work is made of — Python bytecode and thread wake-ups
through the kernel (each DDS delivery is one) — and compares the best of a few runs with
:data:`REFERENCE_CALIBRATION_S`, its time on the measuring machine. A fleet fits when it needs
at most :data:`USABLE_FRACTION` of the cores: a shared fleet of five at 171 % of two cores held
real time only on the mean, four at 141 % strictly (RESULTS.md, fleet, 2026-12-13); the model
puts four at 154 %.

This is an estimate to warn with, not a guarantee: the cost of moving messages through DDS
varied 2.3-fold between two machines whose Python speed was alike, and other work on the
machine is not counted (only the calibration's best run feels it).
"""

import dataclasses
import os
import threading
import time
from collections.abc import Iterable, Sequence

#: CPU of one process, % of one core, on the machine :data:`REFERENCE_CPU` (RESULTS.md: the
#: cost floor, 2026-12-17, 18:50 run, for the six processes; the fleet run of the same day for
#: the simulator and motor of ``--shared``, whose host costs :data:`HOST_FACTOR` of its nodes).
PROCESS_COST = {'simulator': 13.4, 'logger': 8.0, 'visualizer': 8.9, 'monitor': 5.1,
                'diagnosis': 5.5, 'motor': 3.0}
#: A host of ``--shared`` against its nodes run apart: 22.0 % for the four, against 27.5 %.
HOST_FACTOR = 22.0 / (8.0 + 8.9 + 5.1 + 5.5)
#: A host of ``--one-process`` (the simulator and drive with the readers) against its nodes run
#: apart: one twin measured at 0.81 of a ``--shared`` twin in turns with it (37.0 against 45.9 %,
#: RESULTS.md, fleet, 2026-12-17 23:45), applied to the ``--shared`` twin of this model.
ONE_PROCESS_FACTOR = 0.81 * (HOST_FACTOR * (8.0 + 8.9 + 5.1 + 5.5) + 13.4 + 3.0) / (
    13.4 + 8.0 + 8.9 + 5.1 + 5.5 + 3.0)
#: A simulator without IMUs against one with four (RESULTS.md, the live twin: 9.4 / 14.2 %).
NO_IMU_FACTOR = 9.4 / 14.2
#: The supervisor itself, % of one core.
SUPERVISOR_COST = 0.1
#: Where :data:`PROCESS_COST` was measured, and :func:`calibrate`'s best time there, s.
REFERENCE_CPU = 'Intel(R) Xeon(R) Processor'
REFERENCE_CALIBRATION_S = 0.0175
#: Share of the cores a fleet may need and still keep real time.
USABLE_FRACTION = 0.8
#: Python loop iterations and thread round trips of one calibration run.
CALIBRATION_LOOPS = 100_000
CALIBRATION_ROUND_TRIPS = 1_000


def calibration_run(loops: int = CALIBRATION_LOOPS, round_trips: int = CALIBRATION_ROUND_TRIPS) -> float:
    """Wall-clock s of one calibration run: ``loops`` of Python arithmetic and dict work, then
    ``round_trips`` wake-ups of a second thread and back (two futex wake-ups each)."""
    started = time.perf_counter()
    table: dict[int, int] = {}
    total = 0
    for index in range(loops):
        total += index * index % 7
        table[index & 255] = total
    ping, pong = threading.Semaphore(0), threading.Semaphore(0)

    def echo() -> None:
        for _ in range(round_trips):
            ping.acquire()
            pong.release()

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    for _ in range(round_trips):
        ping.release()
        pong.acquire()
    thread.join()
    return time.perf_counter() - started


def calibrate(runs: int = 5) -> float:
    """This machine's speed against the reference: the best of ``runs`` calibration runs over
    :data:`REFERENCE_CALIBRATION_S` (> 1: slower, a twin costs more here)."""
    if runs < 1:
        raise ValueError(f'runs: must be >= 1 (got {runs!r})')
    return min(calibration_run() for _ in range(runs)) / REFERENCE_CALIBRATION_S


def process_cost(kind: str, hosted: Sequence[str] = (), *, sensors: bool = True) -> float:
    """% of one core of one process of kind ``kind`` on the reference machine.

    Parameters
    ----------
    kind : str
        A node kind of :data:`PROCESS_COST`, or ``host``.
    hosted : sequence of str
        The node kinds a host holds (with ``simulator``: a host of ``--one-process``).
    sensors : bool
        Whether the simulator publishes its IMUs.
    """
    if kind == 'host':
        factor = ONE_PROCESS_FACTOR if 'simulator' in hosted else HOST_FACTOR
        return factor * sum(process_cost(name, sensors=sensors) for name in hosted)
    if kind not in PROCESS_COST:
        raise ValueError(f'kind: must be one of {", ".join((*PROCESS_COST, "host"))} (got {kind!r})')
    if kind == 'simulator' and not sensors:
        return NO_IMU_FACTOR * PROCESS_COST[kind]
    return PROCESS_COST[kind]


@dataclasses.dataclass(frozen=True)
class Budget:
    """What a fleet needs against what the machine has, % of one core."""

    twins: int
    per_twin: float
    scale: float
    cores: int

    @property
    def needed(self) -> float:
        """% of one core the fleet needs here."""
        return self.scale * (self.twins * self.per_twin + SUPERVISOR_COST)

    @property
    def usable(self) -> float:
        """% of one core a fleet may need and keep real time."""
        return USABLE_FRACTION * 100.0 * self.cores

    @property
    def fits(self) -> bool:
        """Whether the fleet fits."""
        return self.needed <= self.usable

    @property
    def most_twins(self) -> int:
        """The largest fleet of such twins that fits (0: not even one)."""
        return max(0, int((self.usable / self.scale - SUPERVISOR_COST) // self.per_twin))

    def text(self) -> str:
        """One line for people."""
        line = (f'{self.twins} twin{"s" if self.twins > 1 else ""} x {self.per_twin * self.scale:.1f} % '
                f'of a core = {self.needed:.0f} % of {self.cores} cores '
                f'({self.per_twin:.1f} % measured on {REFERENCE_CPU}, x {self.scale:.2f} by this '
                f"machine's calibration); ")
        if self.fits:
            return line + f'fits within {self.usable:.0f} %'
        return line + (f'more than the {self.usable:.0f} % that keep real time: at most '
                       f'{self.most_twins} fit; the twins will shed output and may lose real time')


def estimate(twins: int, processes: Iterable[tuple[str, Sequence[str]]], *, sensors: bool,
             scale: float, cores: int | None = None) -> Budget:
    """The budget of ``twins`` twins each made of ``processes``.

    Parameters
    ----------
    twins : int
        Twins of the fleet (>= 1).
    processes : iterable of (str, sequence of str)
        One twin's processes: ``(kind, kinds hosted)`` (the second empty but for a host).
    sensors : bool
        Whether the simulators publish their IMUs.
    scale : float
        This machine's speed against the reference (:func:`calibrate`; > 0).
    cores : int, optional
        Cores available (default: those this process may run on).
    """
    if twins < 1:
        raise ValueError(f'twins: must be >= 1 (got {twins!r})')
    if not scale > 0.0:
        raise ValueError(f'scale: must be > 0 (got {scale!r})')
    per_twin = sum(process_cost(kind, hosted, sensors=sensors) for kind, hosted in processes)
    return Budget(twins, per_twin, scale, cores or len(os.sched_getaffinity(0)))
