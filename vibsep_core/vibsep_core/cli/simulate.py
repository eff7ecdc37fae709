"""``vibsep simulate``: run the separator from rest and report the steady state."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import TYPE_CHECKING, Any

from .arguments import add_parameter_arguments, params_from_args

if TYPE_CHECKING:
    from ..integrate import Trajectory
    from ..params import Params


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``simulate`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser("simulate", help="run the separator from rest and report the steady state")
    add_parameter_arguments(parser)
    parser.add_argument("--duration", type=float, required=True, metavar="S", help="simulated time, s")
    parser.add_argument("--method", choices=("fixed", "adaptive"), default="fixed",
                        help="RK4 at --dt (default) or adaptive Dormand-Prince 5(4)")
    parser.add_argument("--dt", type=float, default=None, metavar="S",
                        help="RK4 step, s (default: vibsep_core.integrate.DEFAULT_DT)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", metavar="RUN.npz", help="save the sampled trajectory")
    parser.add_argument("--plot", metavar="DIR", help="write the run's PNG pictures to DIR")
    parser.add_argument("--sifting-x", type=float, default=None, metavar="M",
                        help="frame x of the sifting-surface plane, m (default: x_1)")
    parser.add_argument("--trip-motor-2", type=float, default=None, metavar="S",
                        help="self-synchronised drive: motor 2 trips at S s (its torque 0 from then on)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal)")
    parser.set_defaults(handler=run)


def simulation_report(traj: Trajectory, wall_time: float, sifting_x: float | None = None, *,
                      complete: bool = True) -> dict[str, Any]:
    """The ``simulate --json`` object for a finished run (sifting plane ``x = sifting_x``, m).

    ``complete=False`` leaves out the harmonics and the sifting-surface fields, which the text
    output does not print (their whole-revolution resampling is what imports scipy.interpolate).
    """
    from .. import analysis, steady

    duration = float(traj.t[-1] - traj.t[0])
    drive: dict[str, Any] = {}
    if traj.self_synchronised:
        from ..synchronisation import run_synchronisation

        drive = {"drive": traj.params.drive, **run_synchronisation(traj)}
    report = {
        "model": traj.variant,
        **drive,
        "duration_s": duration,
        "mean_speed_rad_s": steady.mean_speed(traj),
        "dominant_frequency_hz": analysis.dominant_frequency_hz(traj),
        "steady_state": analysis.steady_state(traj),
    }
    if complete:
        from .. import sifting, spectrum

        report |= {"harmonic_amplitudes": spectrum.frame_harmonics(traj),
                   **sifting.json_fields(sifting.analyse(traj, x_s=sifting_x))}
    return report | {"wall_time_s": wall_time,
                     "real_time_factor": duration / wall_time if wall_time > 0 else float("inf")}


def _run_with_trip(params: Params, args: argparse.Namespace, dt: float, progress: bool) -> Trajectory:
    """The run with motor 2 tripped at ``args.trip_motor_2`` s (switched off: no torque from then on)."""
    from ..integrate import continue_run, simulate
    from ..params import ParameterError

    trip = args.trip_motor_2
    if params.drive != "self_synchronised":
        raise ParameterError("trip-motor-2", "needs --set drive=self_synchronised (the geared drive has one motor)")
    steps = round(trip / 1e-3)
    if not (math.isfinite(trip) and 0 < trip < args.duration and abs(steps * 1e-3 - trip) < 1e-9):
        raise ParameterError("trip-motor-2", f"must be a whole number of ms in (0, duration) s (got {trip!r})")
    before = simulate(params, trip, variant=args.model, method=args.method, dt=dt, progress=progress)
    after = simulate(params, args.duration - trip, variant=args.model, method=args.method, dt=dt,
                     initial_state=before.states[-1], progress=progress, motor_enabled=(True, False))
    return continue_run(before, after)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep simulate``."""
    from .. import lazy_numba, native, steady
    from ..integrate import DEFAULT_DT, simulate
    from ..params import ParameterError

    # The kernels compiled ahead of time when they are built and current; numba otherwise, and for
    # any kernel they do not hold (the same results to rounding).
    lazy_numba.use_native(native.load())
    params = params_from_args(args)
    if not (math.isfinite(args.duration) and args.duration >= steady.MIN_STEADY_S):
        raise ParameterError("duration", f"must be >= {steady.MIN_STEADY_S} s (got {args.duration!r})")
    dt = DEFAULT_DT if args.dt is None else args.dt
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    # One step first, so that loading the compiled kernels is not counted as simulation time.
    simulate(params, dt, variant=args.model, method=args.method, dt=dt, sample_dt=dt)
    start = time.perf_counter()
    trip = args.trip_motor_2
    if trip is None:
        traj = simulate(params, args.duration, variant=args.model, method=args.method, dt=dt,
                        progress=progress)
    else:
        traj = _run_with_trip(params, args, dt, progress)
    wall_time = time.perf_counter() - start
    report = simulation_report(traj, wall_time, args.sifting_x, complete=args.json)
    if trip is not None:
        report["motor_2_trip_s"] = trip
    steady_state: dict[str, dict[str, float]] = report["steady_state"]
    if args.out:
        traj.save(args.out)
    if args.plot:
        from .. import plots  # matplotlib only for the subcommands that draw

        plots.plot_run(traj, args.plot, args.sifting_x)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"model {report['model']}, {report['duration_s']:.3f} s simulated in {wall_time:.3f} s "
          f"({report['real_time_factor']:.0f}x real time)")
    print(f"mean shaft speed {report['mean_speed_rad_s']:.3f} rad/s, "
          f"dominant frequency {report['dominant_frequency_hz']:.3f} Hz")
    if "phase_difference_rad" in report:
        speeds = report["shaft_speeds_rad_s"]
        phase = report["phase_difference_rad"]
        print(f"self-synchronised: {'locked' if report['synchronised'] else 'NOT locked'}, phase difference "
              f"phi_1 - phi_2 {phase:+.4f} rad ({math.degrees(phase):+.1f} deg, spread "
              f"{report['phase_spread_rad']:.3g} rad), shaft speeds {speeds[0]:.3f} and {speeds[1]:.3f} rad/s")
    print("steady state at the shaft frequency (last quarter of the run):")
    for name, value in steady_state.items():
        unit = "m" if name in ("x", "y", "z") else "rad"
        print(f"  {name:>6}  amplitude {value['amplitude']:.4e} {unit:<3}  phase {value['phase_rad']:+.4f} rad")
    return 0
