"""``vibsep bag COMMAND``: tools for recorded bags (no rclpy needed)."""

import argparse
import sys

from vibsep_ros import bag_repair


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='vibsep bag', description='Tools for recorded bags.')
    commands = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    repair = commands.add_parser(
        'repair', help='make a bag cut by a hard stop (SIGKILL, power loss) readable again',
        description=bag_repair.__doc__)
    bag_repair.add_arguments(repair)
    repair.set_defaults(handler=bag_repair.run)
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == '__main__':
    sys.exit(main())
