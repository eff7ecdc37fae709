"""``vibsep sweep``: the cartesian product of varied parameters, each case run to steady state."""

from __future__ import annotations

import argparse
import sys
import time

from ..exit_codes import EXIT_INTERRUPTED as EXIT_INTERRUPTED  # re-exported: the tests import it from here
from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sweep`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "sweep", help="simulate the cartesian product of varied parameters to steady state",
        description="Simulate every combination of the varied parameters from rest to steady "
                    "state; one table row per case, written as it finishes.")
    add_parameter_arguments(parser)
    parser.add_argument("--vary", action="append", required=True, metavar="KEY=START:STOP:N",
                        help="varied parameter, SI units, N evenly spaced values (repeatable)")
    parser.add_argument("--out", required=True, help="result table, .csv or .parquet")
    parser.add_argument("--duration", type=float, default=8.0, help="simulated s per case (8)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (all cores)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run the cases on this Dask distributed scheduler")
    parser.add_argument("--resume", action="store_true",
                        help="continue an existing table, skipping its finished cases")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep sweep``; the cases start from --config/--set."""
    from ..sweep import parse_vary, run_sweep

    base = params_from_args(args)
    axes = [parse_vary(text) for text in args.vary]
    started = time.perf_counter()
    try:
        computed = run_sweep(axes, args.out, base=base, variant=args.model,
                             duration=args.duration, jobs=args.jobs, scheduler=args.scheduler,
                             resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"vibsep: sweep interrupted; the finished cases are in {args.out}, "
              "--resume continues it", file=sys.stderr)
        return EXIT_INTERRUPTED
    elapsed = time.perf_counter() - started
    rate = len(computed) / elapsed if elapsed > 0 else float("inf")
    print(f"{len(computed)} cases computed in {elapsed:.1f} s ({rate:.1f} cases/s); "
          f"table {args.out}")
    return 0
