"""The ``vibsep`` command line: simulate the separator and ask the model questions.

Every subcommand takes ``--config FILE`` and ``--set KEY=VALUE`` (SI units, vectors as
``a,b,c``). A bad file or value ends the program with one line naming the field and the rule
and exit code 2.

One module per subcommand formats what the computations return. The subcommand modules import
the computations (numpy, numba, scipy) inside their ``run``, so that ``vibsep --help`` and a
usage error load none of them; only the subcommands that draw import matplotlib
(:mod:`vibsep_core.plots`), and only when they run.
"""

from __future__ import annotations

import argparse
import os
import sys

from ..exit_codes import EXIT_BROKEN_PIPE
from . import calibrate, frf, identify, modes, plot, ros, runup, simulate, sweep, sync
from .arguments import run_handler

__all__ = ["EXIT_BROKEN_PIPE", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``vibsep`` parser with every subcommand; each sets ``handler`` in its namespace."""
    parser = argparse.ArgumentParser(prog="vibsep", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (simulate, modes, frf, runup, sync, sweep, plot, identify, calibrate):
        module.add_parser(subparsers)
    ros.add_parsers(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``vibsep`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    A closed standard output ends the command quietly with :data:`EXIT_BROKEN_PIPE` (the
    recipe of the Python documentation on SIGPIPE) instead of a BrokenPipeError traceback.
    """
    try:
        try:
            return run_handler(build_parser().parse_args(argv))
        finally:
            # Flush inside the try: at interpreter exit a closed pipe can only be reported.
            sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes stdout again at exit: point it at devnull so that this flush succeeds.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE

