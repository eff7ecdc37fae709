"""Several of a twin's nodes in one process: the readers of its topics (``twin.sh --shared``),
or the whole twin (``twin.sh --one-process``).

Fast DDS sends a message once per receiving participant (a process, in rclpy), not once per
reader: on this project's 2-core machine one ``Imu`` publish to three readers cost the
simulator about 55 us of CPU with the readers in three processes and about 34 us with them in
one (a pre-serialized message: 45 against 22 us), and the receiving side wakes one transport
thread instead of three. So the twin's logger, visualizer, monitor and diagnosis, which all read
the simulator's streams, can run as nodes of one process and one executor, each with its own
name, namespace and parameters exactly as it has in a process of its own; topics, rates,
recordings and ``/diagnostics`` are unchanged.

With the simulator and the drive in the same process too (``--one-process``), no message of the
twin crosses a process: one rclpy context is one DDS participant, and Fast DDS hands a message
to the readers of its own process without its shared-memory transport and without waking a
receive thread in another process; it still sends every topic to the participants outside
(``ros2 topic echo``, a remote peer). The simulator's state streams (IMUs, joint states, pose,
twist, sifting points) reach the visualizer, monitor, diagnosis and drive in memory, not
through DDS at all (``common/local_bus.py``); the logger still records what DDS delivers.
The simulator and the drive spin in a thread of their own (:data:`OWN_THREAD`), the readers
in the main thread. A node whose callback raises ends the
process (exit 1, the other nodes destroyed first, so the recorders close their files), which
stops or, with ``--respawn``, restarts the whole twin.

    host --node logger --ros-args -r __ns:=/vibsep --params-file twin.yaml -p output:=... \\
         --node visualizer --ros-args ...

The nodes are created in the order given and destroyed in the reverse one (so list the
recorders first: they see the end of the run). A stop signal stops them all; a bad
configuration of any exits 2, as its own process would.
"""

import importlib
import sys
from collections.abc import Mapping, Sequence

import rclpy.logging

#: Node name -> (module, class) of the nodes a host may hold.
NODES = {
    'logger': ('vibsep_ros.nodes.logger', 'BagLogger'),
    'visualizer': ('vibsep_ros.nodes.visualizer', 'Visualizer'),
    'monitor': ('vibsep_ros.nodes.monitor', 'MonitorNode'),
    'diagnosis': ('vibsep_ros.nodes.diagnosis', 'DiagnosisNode'),
    'simulator': ('vibsep_ros.nodes.simulator', 'SimulatorNode'),
    'motor': ('vibsep_ros.nodes.motor', 'MotorNode'),
}
#: Nodes spun in a thread of their own when a host holds them: the simulator's pacing timer
#: and the drive's control tick then wait for no reader's long callback, only for the GIL
#: (passed between threads every :data:`OWN_THREAD_SWITCH_INTERVAL_S` there). Measured with
#: ``--one-process``, one twin, 30 s each in turns: lowest reported RTF 0.995-0.999 in its own
#: thread, 0.87-0.998 in the one thread, the CPU alike (RESULTS.md, fleet).
OWN_THREAD = ('simulator', 'motor')
#: Python's GIL switch interval in a host with a node of :data:`OWN_THREAD`, s (Python's default
#: 5 ms): the simulator's thread waits for the readers' and the diagnosis worker's turns at the
#: GIL, up to a switch interval each. Five one-process twins on 2 cores, 60 s runs: the most
#: delayed state at most 16-50 ms late in three of six runs with 1 ms, in none of five with 5 ms
#: (both move with the machine's speed of the moment); one twin's CPU alike (RESULTS.md, fleet).
OWN_THREAD_SWITCH_INTERVAL_S = 0.001
#: The nodes ``--shared`` puts in a host: the readers of the simulator's streams.
READERS = ('logger', 'visualizer', 'monitor', 'diagnosis')
NODE_FLAG = '--node'


def parse(argv: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``[(node name, its ROS arguments)]`` from ``--node NAME ARGS... --node NAME ARGS...``.

    Raises
    ------
    ValueError
        For arguments before the first ``--node``, no node, or an unknown node name.
    """
    if not argv or argv[0] != NODE_FLAG:
        raise ValueError(f'arguments: must start with {NODE_FLAG} NAME (got {argv[:1]})')
    specs: list[list[str]] = []
    for token in argv:
        if token == NODE_FLAG:
            specs.append([])
        else:
            specs[-1].append(token)
    nodes = []
    for spec in specs:
        if not spec or spec[0] not in NODES:
            raise ValueError(f'{NODE_FLAG}: must be one of {sorted(NODES)} '
                             f'(got {spec[0] if spec else "nothing"!r})')
        nodes.append((spec[0], spec[1:]))
    return nodes


def with_node_arguments(argv: Sequence[str], extra: Mapping[str, Sequence[str]]) -> list[str]:
    """A host's command ``argv`` (its executable first) with ``extra[name]`` added to node
    ``name``'s ROS arguments (a restarted host's ``-p`` for each node it holds)."""
    executable, *rest = argv
    command = [executable]
    for name, node_args in parse(rest):
        command += [NODE_FLAG, name, *node_args, *extra.get(name, ())]
    return command


def main(args: list[str] | None = None) -> int:
    """Run the nodes of ``args`` (default the command line) in this process; the exit code."""
    # Imported here: the supervisor imports NODES, and its start-up is on the first pose's path.
    from rclpy.experimental import EventsExecutor

    from vibsep_core.params import ParameterError
    from vibsep_ros.common.runtime import EXIT_BAD_CONFIGURATION, run_nodes

    argv = sys.argv[1:] if args is None else args
    try:
        specs = parse(argv)
    except ValueError as error:
        rclpy.logging.get_logger('host').fatal(f'cannot start: {error}')
        return EXIT_BAD_CONFIGURATION
    if any(name in OWN_THREAD for name, _ in specs):
        sys.setswitchinterval(OWN_THREAD_SWITCH_INTERVAL_S)
    nodes = []
    for name, node_args in specs:
        module, class_name = NODES[name]
        node_class = getattr(importlib.import_module(module), class_name)
        # Each node gets only its own arguments: the global ones would apply to all of them.
        nodes.append((node_class, {'cli_args': node_args, 'use_global_arguments': False}, name))
    return run_nodes(nodes, (ParameterError, ValueError, OSError), args=[],
                     executor_class=EventsExecutor, own_thread=OWN_THREAD)


if __name__ == '__main__':
    sys.exit(main())
