"""The ``vibsep`` command line: simulate the separator and ask the model questions.

Every subcommand takes ``--config FILE`` and ``--set KEY=VALUE`` (SI units, vectors as
``a,b,c``). A bad file or value ends the program with one line naming the field and the rule
and exit code 2.

One module per subcommand formats what the computations return; only the subcommands that
draw import matplotlib (:mod:`vibsep_core.plots`), and only when they run.
"""

from __future__ import annotations

import argparse

from . import frf, modes, plot, ros, runup, simulate, sweep
from .arguments import run_handler

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``vibsep`` parser with every subcommand; each sets ``handler`` in its namespace."""
    parser = argparse.ArgumentParser(prog="vibsep", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (simulate, modes, frf, runup, sweep, plot):
        module.add_parser(subparsers)
    ros.add_parsers(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``vibsep`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    return run_handler(build_parser().parse_args(argv))

