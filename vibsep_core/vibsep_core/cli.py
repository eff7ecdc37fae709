"""The ``vibsep`` command line: simulate the separator and ask the model questions.

Every subcommand takes ``--config FILE`` and ``--set KEY=VALUE`` (SI units, vectors as
``a,b,c``). A bad file or value ends the program with one line naming the field and the rule
and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from . import analysis, frf, plots, runup, sifting, spectrum, steady, sweep
from .derivation import VARIANTS
from .integrate import DEFAULT_DT, simulate
from .params import ParameterError, load_params, parse_assignment

EXIT_USAGE = 2


def add_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--config``, ``--set`` and ``--model`` to a subcommand's parser."""
    parser.add_argument("--config", metavar="FILE", help="parameter YAML (default: the paper's case)")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="override one parameter, SI units, vectors as a,b,c (repeatable)")
    parser.add_argument("--model", choices=VARIANTS, default="exact",
                        help="kinematics: small-angle 'paper' (Eqs. 9, 14) or 'exact' (default)")


def params_from_args(args: argparse.Namespace):
    """Load the parameters named by ``--config`` and ``--set``; raises ParameterError."""
    overrides = dict(parse_assignment(text) for text in args.set)
    return load_params(args.config, overrides)


def _simulate_parser(subparsers) -> None:
    parser = subparsers.add_parser("simulate", help="run the separator from rest and report the steady state")
    add_parameter_arguments(parser)
    parser.add_argument("--duration", type=float, required=True, metavar="S", help="simulated time, s")
    parser.add_argument("--method", choices=("fixed", "adaptive"), default="fixed",
                        help="RK4 at --dt (default) or adaptive Dormand-Prince 5(4)")
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, metavar="S", help="RK4 step, s")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", metavar="RUN.npz", help="save the sampled trajectory")
    parser.add_argument("--plot", metavar="DIR", help="write the run's PNG pictures to DIR")
    parser.add_argument("--sifting-x", type=float, default=None, metavar="M",
                        help="frame x of the sifting-surface plane, m (default: x_1)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal)")
    parser.set_defaults(handler=run_simulate)


def simulation_report(traj, wall_time: float, sifting_x: float | None = None) -> dict[str, object]:
    """The ``simulate --json`` object for a finished run (sifting plane ``x = sifting_x``, m)."""
    duration = float(traj.t[-1] - traj.t[0])
    return {
        "model": traj.variant,
        "duration_s": duration,
        "mean_speed_rad_s": steady.mean_speed(traj),
        "dominant_frequency_hz": analysis.dominant_frequency_hz(traj),
        "steady_state": analysis.steady_state(traj),
        "harmonic_amplitudes": spectrum.frame_harmonics(traj),
        **sifting.json_fields(sifting.analyse(traj, x_s=sifting_x)),
        "wall_time_s": wall_time,
        "real_time_factor": duration / wall_time if wall_time > 0 else float("inf"),
    }


def run_simulate(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    if not (np.isfinite(args.duration) and args.duration >= steady.MIN_STEADY_S):
        raise ParameterError("duration", f"must be >= {steady.MIN_STEADY_S} s (got {args.duration!r})")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    # One step first, so that loading the compiled kernels is not counted as simulation time.
    simulate(params, args.dt, variant=args.model, method=args.method, dt=args.dt, sample_dt=args.dt)
    start = time.perf_counter()
    traj = simulate(params, args.duration, variant=args.model, method=args.method, dt=args.dt,
                    progress=progress)
    wall_time = time.perf_counter() - start
    report = simulation_report(traj, wall_time, args.sifting_x)
    if args.out:
        traj.save(args.out)
    if args.plot:
        plots.plot_run(traj, args.plot, args.sifting_x)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"model {report['model']}, {report['duration_s']:.3f} s simulated in {wall_time:.3f} s "
          f"({report['real_time_factor']:.0f}x real time)")
    print(f"mean shaft speed {report['mean_speed_rad_s']:.3f} rad/s, "
          f"dominant frequency {report['dominant_frequency_hz']:.3f} Hz")
    print("steady state at the shaft frequency (last quarter of the run):")
    for name, value in report["steady_state"].items():
        unit = "m" if name in ("x", "y", "z") else "rad"
        print(f"  {name:>6}  amplitude {value['amplitude']:.4e} {unit:<3}  phase {value['phase_rad']:+.4f} rad")
    return 0


def _modes_parser(subparsers) -> None:
    parser = subparsers.add_parser("modes", help="natural frequencies and mode shapes of the frame")
    add_parameter_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run_modes)


def run_modes(args: argparse.Namespace) -> int:
    result = analysis.modes(params_from_args(args), variant=args.model)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print("mode  frequency/Hz  damping ratio  shape (largest component = 1)")
    for index, (frequency, ratio, shape) in enumerate(zip(
            result["natural_frequencies_hz"], result["damping_ratios"], result["mode_shapes"]), 1):
        main = ", ".join(f"{k} {v:+.3f}" for k, v in shape.items() if abs(v) >= 0.01)
        print(f"{index:>4}  {frequency:12.3f}  {ratio:13.4f}  {main}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibsep", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _simulate_parser(subparsers)
    _modes_parser(subparsers)
    for module in (frf, runup, sweep, plots):
        module.add_parser(subparsers)
    _ros_parsers(subparsers)
    return parser


# Subcommands implemented in the ROS package, imported only when run, so that the core never
# imports rclpy: name -> (module with main(argv), help).
ROS_SUBCOMMANDS = {
    "bag": ("vibsep_ros.bag.cli", "bag tools: 'vibsep bag repair BAG' recovers a cut recording"),
    "replay": ("vibsep_ros.replay", "publish a recorded bag back on its topics (ROS 2)"),
    "rerun": ("vibsep_ros.rerun.convert", "convert a recorded bag to a Rerun .rrd recording"),
}


def _ros_parsers(subparsers) -> None:
    for name, (module, text) in ROS_SUBCOMMANDS.items():
        # The ROS module parses its own arguments (and --help): pass everything through.
        parser = subparsers.add_parser(name, help=text, add_help=False, prefix_chars="\0")
        parser.add_argument("arguments", nargs=argparse.REMAINDER)
        parser.set_defaults(handler=lambda args, module=module: _run_ros(module, args.arguments))


def _run_ros(module: str, arguments: list[str]) -> int:
    import importlib

    try:
        entry = importlib.import_module(module)
    except ImportError as error:
        raise ValueError(f"this command needs the vibsep_ros package ({error}); "
                         "source launch_scripts/env.sh first") from error
    return entry.main(arguments)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (ParameterError, ValueError) as error:
        print(f"vibsep: error: {error}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
