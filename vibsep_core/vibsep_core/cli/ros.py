"""``vibsep bag``, ``vibsep replay``, ``vibsep rerun``, ``vibsep monitor``: subcommands of the ROS package.

They are imported only when run, so that the core never imports rclpy; each ROS module parses
its own arguments (and ``--help``).
"""

from __future__ import annotations

import argparse
import importlib

#: Subcommand -> (module with ``main(argv)``, help).
ROS_SUBCOMMANDS = {
    "bag": ("vibsep_ros.cli.bag", "bag tools: 'vibsep bag repair BAG' recovers a cut recording"),
    "replay": ("vibsep_ros.nodes.replay", "publish a recorded bag back on its topics (ROS 2)"),
    "rerun": ("vibsep_ros.viz.convert", "convert a recorded bag to a Rerun .rrd recording"),
    "monitor": ("vibsep_ros.cli.monitor", "operating figures (stroke, g, working angle, ...) of the "
                "sensors/<name>/imu in a recorded bag"),
    "diagnose": ("vibsep_ros.cli.diagnose", "which spring is weakening, which exciter is off: fault "
                 "factors of the model from the sensors/<name>/imu in a recorded bag"),
}


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    """Add the pass-through ROS subcommands to the ``vibsep`` command line."""
    for name, (module, text) in ROS_SUBCOMMANDS.items():
        # The ROS module parses its own arguments (and --help): pass everything through.
        parser = subparsers.add_parser(name, help=text, add_help=False, prefix_chars="\0")
        parser.add_argument("arguments", nargs=argparse.REMAINDER)
        parser.set_defaults(handler=lambda args, module=module: run(module, args.arguments))


def run(module: str, arguments: list[str]) -> int:
    """Run ``module.main(arguments)``; a missing ROS package is a usage error (ValueError).

    The core's kernels are the ahead-of-time compiled ones when current (as for ``vibsep
    simulate``): the offline tools then import numba only for a kernel the extension does not hold.
    """
    from .. import lazy_numba, native

    lazy_numba.use_native(native.load())
    try:
        entry = importlib.import_module(module)
    except ImportError as error:
        raise ValueError(f"this command needs the vibsep_ros package ({error}); "
                         "source launch_scripts/env.sh first") from error
    return entry.main(arguments)
