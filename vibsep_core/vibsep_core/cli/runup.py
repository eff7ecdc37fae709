"""``vibsep runup``: the start from rest, run-up time, resonance passage, Sommerfeld capture."""

from __future__ import annotations

import argparse
import json

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``runup`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "runup", help="start from rest: run-up time, resonance passage, Sommerfeld capture",
        description="Simulate the start from rest with the motor and summarise it.")
    add_parameter_arguments(parser)
    parser.add_argument("--duration", type=float, default=8.0, metavar="S",
                        help="simulated time, s (8; a weak motor needs longer)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep runup``."""
    from .. import model
    from ..runup import simulate_runup

    _, result = simulate_runup(params_from_args(args), args.duration, args.model)
    summary = result.as_dict()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    time_99 = summary["time_to_99_percent_s"]
    print(f"final speed {result.final_speed_rad_s:.3f} rad/s, 99 % reached after "
          + (f"{time_99:.3f} s" if time_99 is not None else "never"))
    print(f"held at a resonance (Sommerfeld): {'yes' if result.captured else 'no'} "
          f"(nearest natural frequency {result.nearest_natural_frequency_hz:.3f} Hz)")
    for name in model.FRAME_COORDINATES:
        print(f"  {name:>6}  run-up peak {result.peak_displacement[name]:.4e} at "
              f"{result.peak_time_s[name]:.3f} s, steady amplitude {result.steady_amplitude[name]:.4e}")
    return 0
