"""``vibsep plot``: PNG pictures of a run (simulated or loaded) or of a sweep table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plot`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "plot", help="write PNG pictures of a run (or of a sweep table)",
        description="Simulate (or load --run) and write time_history.png, spectra.png, "
                    "sifting.png and frf.png; with --sweep, write sweep_map.png of a table.")
    add_parameter_arguments(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    parser.add_argument("--duration", type=float, default=8.0, metavar="S",
                        help="simulated time, s (8)")
    parser.add_argument("--run", metavar="RUN.npz", help="plot a run saved by simulate --out")
    parser.add_argument("--sweep", metavar="TABLE", help="plot a sweep table (.csv or .parquet)")
    parser.add_argument("--sifting-x", type=float, default=None, metavar="M",
                        help="frame x of the sifting-surface plane, m (default: x_1)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep plot``."""
    from .. import plots  # matplotlib only for the subcommands that draw
    from ..integrate import Trajectory, simulate

    if args.sweep:
        written = [plots.plot_sweep_map(args.sweep, plots.varied_keys(args.sweep),
                                        Path(args.out) / "sweep_map.png")]
    else:
        trajectory = (Trajectory.load(args.run) if args.run else
                      simulate(params_from_args(args), args.duration, variant=args.model))
        written = plots.plot_run(trajectory, args.out, args.sifting_x)
    print(json.dumps({"written": [str(path) for path in written]}))
    return 0
