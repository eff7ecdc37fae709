"""A node process started in advance, so a respawned node is up in a fraction of its start time.

    python -m vibsep_ros.supervisor.standby NAME

imports the node ``NAME`` (the package's console script of that name, its module and what the
module imports: numpy, the model, rclpy) and waits for one line on standard input: the JSON
list of the node's command line. Then it runs the node's ``main`` with it, as the executable
would. An empty standard input (the supervisor closed it: not needed) or SIGINT/SIGTERM while
waiting ends it with exit code 0.

Starting a Python node here costs 1 to 4 s of the 2-core machine's time, most of it imports;
a standby has paid them before the node died. It has also started its DDS participant
(:func:`vibsep_ros.common.runtime.prepare`), so the other processes have discovered it already and
take the new node's messages at once instead of up to about 5 s later. ``twin.sh --respawn``
keeps one for the simulator, the node whose absence stops the twin's output, and one for the
logger, whose absence is a hole in the bag (:data:`vibsep_ros.supervisor.group.STANDBY_NODES`).
"""

import json
import os
import signal
import sys
from importlib.metadata import distribution

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_ros.common.runtime import prepare, release_prepared

PACKAGE = 'vibsep_ros'


def _quit(*_: object) -> None:
    sys.exit(0)


def main(argv: list[str] | None = None) -> int:
    """Wait as node ``argv[0]``; return its exit code once it ran (0 if never needed)."""
    argv = sys.argv[1:] if argv is None else argv
    previous = {number: signal.signal(number, _quit) for number in (signal.SIGINT, signal.SIGTERM)}
    if len(argv) != 1:
        print('usage: python -m vibsep_ros.supervisor.standby NODE_EXECUTABLE_NAME', file=sys.stderr)
        return EXIT_USAGE
    entries = [e for e in distribution(PACKAGE).entry_points
               if e.group == 'console_scripts' and e.name == argv[0]]
    if len(entries) != 1:
        print(f'standby: no console script {argv[0]!r} in {PACKAGE}', file=sys.stderr)
        return EXIT_USAGE
    node_main = entries[0].load()
    prepare(argv[0])
    line = ''
    try:
        print(f'standby: {argv[0]} ready (pid {os.getpid()})', file=sys.stderr, flush=True)
        line = sys.stdin.readline()
    finally:
        if not line.strip():
            release_prepared()
    if not line.strip():
        return 0
    command = json.loads(line)
    for number, handler in previous.items():
        signal.signal(number, handler)
    sys.argv = command
    return node_main()


if __name__ == '__main__':
    sys.exit(main())
