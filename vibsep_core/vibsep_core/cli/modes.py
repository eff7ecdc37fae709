"""``vibsep modes``: natural frequencies and mode shapes of the frame."""

from __future__ import annotations

import argparse
import json

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``modes`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser("modes", help="natural frequencies and mode shapes of the frame")
    add_parameter_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep modes``."""
    from .. import analysis

    result = analysis.modes(params_from_args(args), variant=args.model)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print("mode  frequency/Hz  damping ratio  shape (largest component = 1)")
    for index, (frequency, ratio, shape) in enumerate(zip(
            result["natural_frequencies_hz"], result["damping_ratios"], result["mode_shapes"], strict=True), 1):
        main = ", ".join(f"{k} {v:+.3f}" for k, v in shape.items() if abs(v) >= 0.01)
        print(f"{index:>4}  {frequency:12.3f}  {ratio:13.4f}  {main}")
    return 0
