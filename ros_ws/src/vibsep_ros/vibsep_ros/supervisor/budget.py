"""Will N twins fit on this machine? The CPU budget ``twin.sh --fleet N`` estimates before starting.

The model: each process of a twin costs what it was measured to cost on the project's machine
(:data:`PROCESS_COST`, % of one core, from ``launch_scripts/bench/RESULTS.md``: one twin in each
process layout in turns, ``bench_ros.py --compare``, on an AMD EPYC, 2 cores), the processes
started being those of the command line (a host of ``--shared`` costs :data:`HOST_FACTOR` of
the nodes it holds, one of ``--one-process``, which holds the simulator too,
:data:`ONE_PROCESS_FACTOR`; a simulator without IMUs :data:`NO_IMU_FACTOR` of one with them).
A fleet costs N times one twin (the fleet runs measured N twins at 0.75-1.05 times N = 1 per
twin: an estimate on the safe side). That cost is scaled by this machine's speed against the
measuring one: a calibration of Python bytecode, about 0.07 s (:func:`calibrate`), whose best
of a few runs is compared with :data:`REFERENCE_CALIBRATION_S`, its time on the measuring
machine. A fleet fits when it needs at most :data:`USABLE_FRACTION` of the cores: a shared
fleet of five at 171 % of two cores held real time only on the mean, four at 141 % strictly
(RESULTS.md, fleet, 2026-12-13).

The calibration once timed thread wake-ups too (a ping-pong of two threads), as the part of a
twin's work that goes through the kernel: on the AMD EPYC that made the machine 4.4 times slower
than the Intel Xeon it was referred to, where the twin measured 0.8-1.15 times its Xeon cost
(a wake-up of a virtual CPU is slow there in wall time, and the twin's wake-ups are mostly its
own timers). This is an estimate to warn with, not a guarantee: the cost of moving messages
through DDS varied 2.3-fold between two machines whose Python speed was alike, and other work on
the machine is not counted (only the calibration's best run feels it).
"""

import dataclasses
import os
import time
from collections.abc import Iterable, Sequence

#: CPU of one process, % of one core, on the machine :data:`REFERENCE_CPU`: one six-process twin,
#: the mean of two rounds of ``bench_ros.py --compare`` (RESULTS.md, the budget, 2026-12-24).
PROCESS_COST = {'simulator': 16.2, 'logger': 10.05, 'visualizer': 6.85, 'monitor': 6.0,
                'diagnosis': 7.9, 'motor': 3.6}
#: A host of ``--shared`` against its nodes run apart, so that the ``--shared`` twin of the same
#: rounds comes out at its measured 39.7 % with the simulator and motor at their six-process cost.
HOST_FACTOR = (39.7 - PROCESS_COST['simulator'] - PROCESS_COST['motor']) / sum(
    PROCESS_COST[kind] for kind in ('logger', 'visualizer', 'monitor', 'diagnosis'))
#: A host of ``--one-process`` (the simulator and drive with the readers, which take the
#: simulator's streams in memory) against its nodes run apart: 30.0 % in the same rounds.
ONE_PROCESS_FACTOR = 30.0 / sum(PROCESS_COST.values())
#: A simulator without IMUs against one with four (RESULTS.md, the live twin: 9.4 / 14.2 %).
NO_IMU_FACTOR = 9.4 / 14.2
#: The supervisor itself, % of one core.
SUPERVISOR_COST = 0.1
#: Where :data:`PROCESS_COST` was measured, and :func:`calibrate`'s best time there, s (the
#: median of eight fresh processes, as ``twin.sh`` calls it: 13.7-15.5 ms).
REFERENCE_CPU = 'AMD EPYC'
REFERENCE_CALIBRATION_S = 0.0138
#: Share of the cores a fleet may need and still keep real time.
USABLE_FRACTION = 0.8
#: Python loop iterations of one calibration run.
CALIBRATION_LOOPS = 100_000


def calibration_run(loops: int = CALIBRATION_LOOPS) -> float:
    """Wall-clock s of one calibration run: ``loops`` of Python arithmetic and dict work."""
    started = time.perf_counter()
    table: dict[int, int] = {}
    total = 0
    for index in range(loops):
        total += index * index % 7
        table[index & 255] = total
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
