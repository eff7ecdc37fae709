"""What every ``vibsep`` subcommand shares: the parameter options and one-line errors."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from ..exit_codes import EXIT_USAGE
from ..names import VARIANTS

if TYPE_CHECKING:
    from ..params import Params


def add_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--config``, ``--set`` and ``--model`` to a subcommand's parser."""
    parser.add_argument("--config", metavar="FILE", help="parameter YAML (default: the paper's case)")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="override one parameter, SI units, vectors as a,b,c (repeatable)")
    parser.add_argument("--model", choices=VARIANTS, default="exact",
                        help="kinematics: small-angle 'paper' (Eqs. 9, 14) or 'exact' (default)")


def params_from_args(args: argparse.Namespace) -> Params:
    """Load the parameters named by ``--config`` and ``--set``; raises ParameterError."""
    from ..params import load_params, parse_assignment  # numpy and yaml only once a command runs

    overrides = dict(parse_assignment(text) for text in args.set)
    return load_params(args.config, overrides)


def run_handler(args: argparse.Namespace) -> int:
    """Run the subcommand chosen in ``args``; a bad input ends with one line and :data:`EXIT_USAGE`."""
    try:
        status: int = args.handler(args)
        return status
    except ValueError as error:  # ParameterError is one
        print(f"vibsep: error: {error}", file=sys.stderr)
        return EXIT_USAGE
