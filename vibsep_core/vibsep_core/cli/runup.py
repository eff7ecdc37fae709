"""``vibsep runup``: the start from rest, run-up time, resonance passage, Sommerfeld capture,
and with ``--coast-down S`` the coast through the resonances after the motor is switched off."""

from __future__ import annotations

import argparse
import json
import math
import sys

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``runup`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "runup", help="start from rest: run-up time, resonance passage, Sommerfeld capture; coast-down",
        description="Simulate the start from rest with the motor and summarise it; with --coast-down, "
                    "then switch the motor off and summarise the coast through the resonances.")
    add_parameter_arguments(parser)
    parser.add_argument("--duration", type=float, default=8.0, metavar="S",
                        help="simulated time of the run-up, s (8; a weak motor needs longer)")
    parser.add_argument("--coast-down", type=float, default=None, metavar="S",
                        help="then switch the motor off and simulate S s of coasting (the default "
                             "bearings stop the machine in about 55 s)")
    parser.add_argument("--plot", metavar="DIR",
                        help="write the run's pictures to DIR (with --coast-down: coast_down.png)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def _positive(field: str, value: float) -> None:
    from ..params import ParameterError

    if not (math.isfinite(value) and value > 0):
        raise ParameterError(field, f"must be > 0 s (got {value!r})")


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep runup``."""
    from .. import model
    from ..runup import simulate_coastdown, simulate_runup

    params = params_from_args(args)
    _positive("duration", args.duration)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    coast = None
    if args.coast_down is None:
        trajectory, result = simulate_runup(params, args.duration, args.model, progress)
    else:
        _positive("coast-down", args.coast_down)
        trajectory, result, coast = simulate_coastdown(params, args.duration, args.coast_down, args.model,
                                                       progress)
    if args.plot:
        from .. import analysis, plots  # matplotlib only for the subcommands that draw

        if coast is not None:
            natural = analysis.modes(params, args.model)["natural_frequencies_hz"]
            plots.plot_coastdown(trajectory, coast.switch_off_s, natural, f"{args.plot}/coast_down.png")
        else:
            plots.plot_run(trajectory, args.plot)
    summary = result.as_dict()
    if args.json:
        print(json.dumps(summary if coast is None else summary | {"coast_down": coast.as_dict()}, indent=2))
        return 0
    time_99 = summary["time_to_99_percent_s"]
    print(f"final speed {result.final_speed_rad_s:.3f} rad/s, 99 % reached after "
          + (f"{time_99:.3f} s" if time_99 is not None else "never"))
    print(f"held at a resonance (Sommerfeld): {'yes' if result.captured else 'no'} "
          f"(nearest natural frequency {result.nearest_natural_frequency_hz:.3f} Hz)")
    for name in model.FRAME_COORDINATES:
        print(f"  {name:>6}  run-up peak {result.peak_displacement[name]:.4e} at "
              f"{result.peak_time_s[name]:.3f} s, steady amplitude {result.steady_amplitude[name]:.4e}")
    if coast is None:
        return 0
    stop = coast.coast_time_s
    print(f"motor off at {coast.switch_off_s:.3f} s at {coast.switch_off_speed_rad_s:.3f} rad/s; below 1 % "
          "of that after " + (f"{stop:.1f} s" if math.isfinite(stop) else "more than the coast"))
    for frequency, passed in coast.passages_s.items():
        print(f"  passes {frequency} Hz " + (f"{passed:.2f} s after the switch-off" if math.isfinite(passed)
                                             else "not within the coast"))
    for name in model.FRAME_COORDINATES:
        print(f"  {name:>6}  coast peak {coast.peak_displacement[name]:.4e} at {coast.peak_time_s[name]:.2f} s "
              f"after the switch-off, shaft at {coast.peak_shaft_frequency_hz[name]:.3f} Hz")
    return 0
