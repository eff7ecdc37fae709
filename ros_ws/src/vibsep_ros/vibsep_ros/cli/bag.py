"""``vibsep bag COMMAND``: tools for recorded bags (no rclpy needed)."""

import argparse
import sys

from vibsep_ros.bag import importer, repair


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vibsep bag``; the exit code of the command run."""
    parser = argparse.ArgumentParser(prog='vibsep bag', description='Tools for recorded bags.')
    commands = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    repair_command = commands.add_parser(
        'repair', help='make a bag cut by a hard stop (SIGKILL, power loss) readable again',
        description=repair.__doc__)
    repair.add_arguments(repair_command)
    repair_command.set_defaults(handler=repair.run)
    import_command = commands.add_parser(
        'import', help="a plant's CSV or WAV recording as a bag of the twin's topics (through its channel map)",
        description=importer.__doc__.splitlines()[0])
    importer.add_arguments(import_command)
    import_command.set_defaults(handler=importer.run)
    args = parser.parse_args(argv)
    status: int = args.handler(args)
    return status


if __name__ == '__main__':
    sys.exit(main())
