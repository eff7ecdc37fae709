"""Parameter sweeps: the cartesian product of varied parameters, each case run to steady state.

One row per case, written to the table as soon as the case finishes (append, flush), so an
interrupted sweep keeps every finished case and ``resume`` computes only the others. Cases run
on every local core by default (a process pool) or, with a scheduler address, on a Dask
distributed cluster; both execute the same case function on chunks of cases.

Tables
------
``.csv``: written in place, one line per finished case (finish order; ``case_id`` gives the
position in the cartesian product, last ``--vary`` fastest).
``.parquet``: a file that cannot be appended to, so rows go to the journal
``<out>.partial.csv`` as they finish and the parquet file (sorted by ``case_id``) is written
when the sweep completes; the journal is then removed. Resume reads either.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from . import analysis, integrate, sifting, steady
from .params import VECTOR_KEYS, ParameterError, Params, load_params, parse_assignment
from .processes import stop_with_parent

#: Chunks handed to each worker on average: enough for an even load and a smooth progress bar,
#: few enough that per-task overhead stays small against the cases' run time.
CHUNKS_PER_WORKER = 8
#: Upper bound on cases per chunk (a chunk's rows are written together when it finishes).
MAX_CHUNK = 16
TABLE_SUFFIXES = (".csv", ".parquet")
#: How long to wait for a Dask scheduler to answer, s.
SCHEDULER_TIMEOUT_S = 30
#: Longest a Ctrl-C waits before the local pool stops handing out chunks, s.
INTERRUPT_POLL_S = 0.1

CaseFunction = Callable[[Params, str, float], dict[str, float]]
#: ``(case_id, overrides)`` of the cases one worker task runs.
Chunk = list[tuple[int, dict[str, float]]]


@dataclass(frozen=True)
class SweepAxis:
    """One varied parameter.

    Attributes
    ----------
    key : str
        Scalar parameter key (:data:`vibsep_core.params.PARAM_KEYS`).
    values : tuple of float
        Values in SI units, ``numpy.linspace(start, stop, n)``.
    """

    key: str
    values: tuple[float, ...]


def parse_vary(text: str) -> SweepAxis:
    """Parse ``KEY=START:STOP:N`` (SI units, N >= 1 evenly spaced values, ends included).

    Raises
    ------
    ParameterError
        Naming the key (or ``vary`` when there is none) and the expected form.
    """
    key, sep, spec = text.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not sep or len(parts) != 3:
        raise ParameterError(key or "vary", f"expected KEY=START:STOP:N, got {text!r}")
    parse_assignment(f"{key}=0")  # unknown keys are refused with the closest known key
    if key in VECTOR_KEYS:
        raise ParameterError(key, "vector parameters cannot be varied; vary a scalar key")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise ParameterError(key, f"expected START:STOP:N with numbers and an integer N, "
                                  f"got {spec!r}") from None
    if count < 1:
        raise ParameterError(key, f"N must be >= 1 (got {count})")
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ParameterError(key, f"START and STOP must be finite (got {spec!r})")
    return SweepAxis(key, tuple(float(v) for v in np.linspace(start, stop, count)))


def sweep_cases(axes: Sequence[SweepAxis]) -> list[dict[str, float]]:
    """Cartesian product of the axes, one ``{key: value}`` per case, last axis fastest."""
    keys = [axis.key for axis in axes]
    if len(set(keys)) != len(keys):
        duplicate = next(key for key in keys if keys.count(key) > 1)
        raise ParameterError(duplicate, "varied twice; give each key one --vary")
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(a.values for a in axes))]


def steady_case(params: Params, variant: str, duration: float) -> dict[str, float]:
    """Simulate one case from rest and summarise its steady state as one table row.

    Parameters
    ----------
    params : Params
        The case's parameters.
    variant : str
        ``"paper"`` or ``"exact"``.
    duration : float
        Simulated time, s; the steady window is the last quarter (at least 1 s).

    Returns
    -------
    dict
        ``mean_speed_rad_s``, ``dominant_frequency_hz``, ``<coordinate>_amplitude`` (m or rad)
        and ``<coordinate>_phase_rad`` for the six frame coordinates, and the sifting-surface
        columns of :func:`vibsep_core.sifting.summary_row`; for the self-synchronised drive
        also ``phase_difference_rad``, ``shaft_1_speed_rad_s``, ``shaft_2_speed_rad_s`` and
        ``synchronised`` (1 or 0) of :func:`vibsep_core.synchronisation.run_synchronisation`.
    """
    trajectory = integrate.simulate(params, duration, variant=variant)
    row = {
        "mean_speed_rad_s": float(steady.mean_speed(trajectory)),
        "dominant_frequency_hz": float(analysis.dominant_frequency_hz(trajectory)),
    }
    for coordinate, harmonic in analysis.steady_state(trajectory).items():
        row[f"{coordinate}_amplitude"] = float(harmonic["amplitude"])
        row[f"{coordinate}_phase_rad"] = float(harmonic["phase_rad"])
    row.update(sifting.summary_row(sifting.analyse(trajectory)))
    if trajectory.self_synchronised:
        from .synchronisation import run_synchronisation

        lock = run_synchronisation(trajectory)
        row["phase_difference_rad"] = float(lock["phase_difference_rad"])
        row["shaft_1_speed_rad_s"], row["shaft_2_speed_rad_s"] = lock["shaft_speeds_rad_s"]
        row["synchronised"] = 1.0 if lock["synchronised"] else 0.0
    return row


def _run_chunk(case_function: CaseFunction, base: Params, variant: str, duration: float,
               chunk: Chunk) -> list[dict[str, float]]:
    """Worker task: run a chunk of ``(case_id, overrides)`` and return their rows.

    A case the model refuses (``ValueError``, e.g. shafts too slow for a steady window) stops
    the sweep with the case named; the rows finished before it stay in the table.
    """
    rows = []
    for case_id, overrides in chunk:
        row = {"case_id": case_id, **overrides}
        try:
            row.update(case_function(base.replace(**overrides), variant, duration))
        except ValueError as error:
            values = ", ".join(f"{key}={value!r}" for key, value in overrides.items())
            raise ValueError(f"case {case_id} ({values}): {error}") from None
        rows.append(row)
    return rows


class SweepTable:
    """Rows of a sweep on disk: finished rows on open, appended rows flushed one by one.

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` table.
    resume : bool
        Continue an existing table; without it an existing table is an error (never
        overwritten).
    """

    def __init__(self, path: str | Path, resume: bool) -> None:
        self.path = Path(path)
        if self.path.suffix not in TABLE_SUFFIXES:
            raise ValueError(f"out: must end in .csv or .parquet (got {str(self.path)!r})")
        self.journal = (self.path.with_name(self.path.name + ".partial.csv")
                        if self.path.suffix == ".parquet" else self.path)
        existing = self.path.exists() or self.journal.exists()
        if existing and not resume:
            raise ValueError(f"out: {self.path} exists; pass --resume to continue that sweep "
                             "or choose another file")
        if self.path.suffix == ".parquet" and self.path.exists() and not self.journal.exists():
            self._journal_from_parquet()
        self.rows = self._read_journal()
        self._fieldnames = list(self.rows[0]) if self.rows else None
        self._stream: TextIO | None = None

    def _journal_from_parquet(self) -> None:
        import pyarrow.csv
        import pyarrow.parquet

        pyarrow.csv.write_csv(pyarrow.parquet.read_table(self.path), self.journal)

    def _read_journal(self) -> list[dict[str, float]]:
        if not self.journal.exists():
            return []
        text = self.journal.read_text(encoding="utf-8")
        if text and not text.endswith("\n"):
            # A sweep killed in the middle of a line: drop the partial row, keep the rest.
            text = text[: text.rfind("\n") + 1]
            self.journal.write_text(text, encoding="utf-8")
        reader = csv.DictReader(text.splitlines())
        return [{key: (int(value) if key == "case_id" else float(value))
                 for key, value in row.items()} for row in reader]

    def append(self, rows: Iterable[dict[str, float]]) -> None:
        """Append finished rows to the journal and flush them to disk."""
        for row in rows:
            if self._stream is None:
                new_file = not self.journal.exists() or self.journal.stat().st_size == 0
                self._fieldnames = self._fieldnames or list(row)
                self._stream = self.journal.open("a", encoding="utf-8", newline="")
                self._writer: csv.DictWriter[str] = csv.DictWriter(self._stream, fieldnames=self._fieldnames,
                                              lineterminator="\n")
                if new_file:
                    self._writer.writeheader()
            if list(row) != self._fieldnames:
                raise ValueError(f"out: {self.journal} has columns {self._fieldnames}, "
                                 f"a new row has {list(row)}")
            self._writer.writerow({key: repr(value) for key, value in row.items()})
            self.rows.append(row)
        if self._stream is not None:
            self._stream.flush()
            os.fsync(self._stream.fileno())

    def close(self, complete: bool) -> None:
        """Close the journal; for a complete parquet sweep write the parquet file."""
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if complete and self.path.suffix == ".parquet" and self.rows:
            import pyarrow
            import pyarrow.parquet

            ordered = sorted(self.rows, key=lambda row: row["case_id"])
            table = pyarrow.table({key: [row[key] for row in ordered] for key in ordered[0]})
            pyarrow.parquet.write_table(table, self.path)
            self.journal.unlink()


def _check_resumed(rows: list[dict[str, float]], cases: list[dict[str, float]], path: Path) -> None:
    for row in rows:
        case_id = int(row["case_id"])
        case = cases[case_id] if 0 <= case_id < len(cases) else None
        if case is None or any(key not in row or not math.isclose(row[key], value, rel_tol=1e-12,
                                                                    abs_tol=1e-300)
                               for key, value in case.items()):
            raise ValueError(f"out: {path} was written by a different sweep (its case {case_id} "
                             f"does not match this sweep's {case}); use another --out")


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, which a container may restrict)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # platforms without affinity masks
        return os.cpu_count() or 1


def _chunks(pending: Chunk, workers: int) -> list[Chunk]:
    size = max(1, min(MAX_CHUNK, math.ceil(len(pending) / (workers * CHUNKS_PER_WORKER))))
    return [pending[i:i + size] for i in range(0, len(pending), size)]


def run_sweep(axes: Sequence[SweepAxis], out: str | Path, *, base: Params | None = None,
              variant: str = "exact", duration: float = 8.0, jobs: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = True,
              case_function: CaseFunction = steady_case) -> list[int]:
    """Run every case of the sweep that the table does not hold yet.

    Parameters
    ----------
    axes : sequence of SweepAxis
        Varied parameters; the cases are their cartesian product.
    out : str or Path
        ``.csv`` or ``.parquet`` table (see the module docstring).
    base : Params, optional
        Parameters the cases start from (the shipped default if omitted).
    variant : str
        Model variant, ``"paper"`` or ``"exact"``.
    duration : float
        Simulated time per case, s (>= 4 s so that the steady window holds 1 s).
    jobs : int, optional
        Local worker processes; default every core this process may use
        (:func:`available_cores`); 1 runs in this process.
    scheduler : str, optional
        Dask distributed scheduler address (``tcp://HOST:PORT``); the cases run there instead.
    resume : bool
        Continue an existing table, skipping the cases it holds.
    progress : bool
        Show a progress bar with ETA on stderr.
    case_function : callable
        ``(params, variant, duration) -> row`` run for each case; must be picklable.

    Returns
    -------
    list of int
        The ``case_id`` of every case computed by this call, in finish order.
    """
    from tqdm import tqdm

    if not duration >= 4.0:
        raise ValueError(f"duration: must be >= 4 s, so that the steady window (the last quarter, "
                         f"at least 1 s) follows the run-up (got {duration!r})")
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs: must be >= 1 (got {jobs!r})")
    base = base if base is not None else load_params()
    for axis in axes:  # every value checked before any case runs
        for value in axis.values:
            base.replace(**{axis.key: value})
    cases = sweep_cases(axes)
    table = SweepTable(out, resume)
    _check_resumed(table.rows, cases, table.path)
    done = {row["case_id"] for row in table.rows}
    pending: Chunk = [(case_id, case) for case_id, case in enumerate(cases) if case_id not in done]
    computed: list[int] = []
    bar = tqdm(total=len(cases), initial=len(done), unit="case", disable=not progress,
               desc="sweep", dynamic_ncols=True)
    complete = False
    try:
        with _CtrlC() as interrupted:
            for rows in _execute(pending, case_function, base, variant, duration, jobs, scheduler,
                                 interrupted):
                table.append(rows)
                computed.extend(int(row["case_id"]) for row in rows)
                bar.update(len(rows))
        if interrupted.is_set() and len(computed) < len(pending):
            raise KeyboardInterrupt
        complete = True
    finally:
        bar.close()
        table.close(complete)
    return computed


class _CtrlC:
    """SIGINT as a flag (a :class:`threading.Event`) while the sweep runs in the main thread.

    A ``KeyboardInterrupt`` raised wherever the main thread happens to be can land inside
    ``concurrent.futures``' own locking (``as_completed``, the pool's shutdown); a Ctrl-C'd
    sweep once did not exit within 120 s on a loaded machine. The flag is checked between
    chunks instead, where stopping is safe: chunks not started are dropped, running ones are
    finished and kept, then ``KeyboardInterrupt`` is raised. The handler is installed even
    where SIGINT was ignored (a shell's background job), as the twin's nodes handle their stop
    signals: ``kill -INT`` stops a sweep. Off the main thread (a library caller's worker
    thread) no handler can be installed and the flag stays clear.
    """

    def __enter__(self) -> threading.Event:
        self.event = threading.Event()
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, lambda *_: self.event.set())
        return self.event

    def __exit__(self, *_: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def _ignore_interrupts() -> None:
    """Worker initialiser: Ctrl-C is the parent's to handle (it stops handing out chunks and
    waits for the running ones), so a worker finishes its chunk instead of dying mid-case; a
    killed parent takes its workers with it (they were left waiting on the task queue)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stop_with_parent(signal.SIGTERM)


def _execute(pending: Chunk, case_function: CaseFunction, base: Params, variant: str, duration: float,
             jobs: int | None, scheduler: str | None,
             interrupted: threading.Event) -> Iterator[list[dict[str, float]]]:
    """Yield the rows of each finished chunk, wherever the chunks run, until ``interrupted``."""
    if not pending:
        return
    if scheduler is not None:
        from distributed import Client, as_completed

        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except OSError as error:  # refused or timed out: one readable line, not a traceback
            raise ValueError(f"scheduler: cannot reach {scheduler} within "
                             f"{SCHEDULER_TIMEOUT_S} s ({error})") from None
        with client:
            workers = max(1, sum(client.nthreads().values()))
            futures = [client.submit(_run_chunk, case_function, base, variant, duration, chunk,
                                     pure=False) for chunk in _chunks(pending, workers)]
            for future in as_completed(futures):
                yield future.result()
                if interrupted.is_set():
                    client.cancel(futures)
                    return
        return
    workers = jobs or available_cores()
    if workers == 1:
        for chunk in _chunks(pending, 1):
            yield _run_chunk(case_function, base, variant, duration, chunk)
            if interrupted.is_set():
                return
        return
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(max_workers=workers, initializer=_ignore_interrupts) as pool:
        running = {pool.submit(_run_chunk, case_function, base, variant, duration, chunk)
                   for chunk in _chunks(pending, workers)}
        try:
            while running:
                if interrupted.is_set():  # the chunks not started are dropped, the others kept
                    running = {future for future in running if not future.cancel()}
                finished, running = wait(running, timeout=INTERRUPT_POLL_S,
                                         return_when=FIRST_COMPLETED)
                for future in finished:
                    if not future.cancelled():
                        yield future.result()
        finally:
            for future in running:
                future.cancel()
