"""``vibsep frf``: steady amplitudes against shaft speed from the linearised model."""

from __future__ import annotations

import argparse
import json
import math

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``frf`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "frf", help="steady amplitudes against shaft speed from the linearised model",
        description="Frequency response of the linearised frame and the sifting points, with "
                    "the natural frequencies.")
    add_parameter_arguments(parser)
    parser.add_argument("--min-hz", type=float, default=None, help="lowest shaft frequency, Hz")
    parser.add_argument("--max-hz", type=float, default=None, help="highest shaft frequency, Hz")
    parser.add_argument("--points", type=int, default=400, help="number of speeds (400)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", default=None, help="write the response table to this .csv")
    parser.add_argument("--plot", default=None, metavar="FILE.png", help="write the FRF plot")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep frf``."""
    import numpy as np

    from .. import analysis, model
    from ..frf import default_speeds, frequency_response, write_csv

    params = params_from_args(args)
    if args.points < 2:
        raise ValueError(f"points: must be >= 2 (got {args.points})")
    natural = analysis.modes(params, args.model)["natural_frequencies_hz"]
    default = default_speeds(params, natural, args.points)
    low = 2 * math.pi * args.min_hz if args.min_hz is not None else default[0]
    high = 2 * math.pi * args.max_hz if args.max_hz is not None else default[-1]
    if not 0 < low < high:
        raise ValueError(f"min-hz, max-hz: need 0 < min-hz < max-hz (got {low / (2 * math.pi):.6g}"
                         f", {high / (2 * math.pi):.6g} Hz)")
    marks = [s for s in [2 * math.pi * f for f in natural] + [params.omega] if low <= s <= high]
    speeds = np.unique(np.concatenate([np.linspace(low, high, args.points), marks]))
    response = frequency_response(params, speeds, variant=args.model)
    if args.out:
        write_csv(response, args.out)
    if args.plot:
        from .. import plots  # matplotlib only for the subcommands that draw

        plots.plot_frf(response, args.plot, operating_speed_rad_s=params.omega)
    at_omega = int(np.argmin(np.abs(response.speed_rad_s - params.omega)))
    if args.json:
        print(json.dumps({
            "model": args.model,
            "natural_frequencies_hz": response.natural_frequencies_hz.tolist(),
            "speed_rad_s": response.speed_rad_s.tolist(),
            "amplitudes": {name: np.abs(response.amplitudes[:, i]).tolist()
                           for i, name in enumerate(model.FRAME_COORDINATES)},
            "sifting_amplitude_max_m": response.sifting_amplitude_m.max(axis=1).tolist(),
            "at_omega": {"speed_rad_s": float(response.speed_rad_s[at_omega]),
                         **{name: float(abs(response.amplitudes[at_omega, i]))
                            for i, name in enumerate(model.FRAME_COORDINATES)}},
        }))
    else:
        print("natural frequencies (Hz): "
              + ", ".join(f"{f:.3f}" for f in response.natural_frequencies_hz))
        print(f"at omega = {params.omega:.4g} rad/s: "
              + ", ".join(f"{name} {abs(response.amplitudes[at_omega, i]):.4g}"
                          for i, name in enumerate(model.FRAME_COORDINATES)))
    return 0
