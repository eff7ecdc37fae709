"""How soon a running subscriber takes a new publisher's first message: why a standby prepares.

A subscriber runs beside five idle participants (a twin has about that many processes). Each
trial starts a publisher process and measures, at the subscriber, the wall time from the
publisher's creation to its first message received:

- ``fresh``: the process creates its participant and then its publisher at once, as a node
  started afresh does (a respawned node without a standby);
- ``prepared``: the process creates its participant first (``vibsep_ros.common.runtime.prepare``, as
  the simulator's standby does while it waits), waits ``--settle`` s, and creates the publisher
  then, as the standby does when it takes over.

The two kinds alternate, so that a change in the other load of the machine falls on both
alike. The publishers stay alive until the end (a killed one leaves nothing that changes the
figures: tried by hand). Prints each trial and the median and maximum of each kind.

Usage: ``python launch_scripts/bench/bench_discovery.py [--trials 15] [--settle 4]`` (in the
environment of ``launch_scripts/env.sh``; its own ``ROS_DOMAIN_ID`` unless one is set).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

BACKGROUND_PARTICIPANTS = 5
TRIAL_TIMEOUT_S = 10.0
TOPIC = '/bench_discovery'

#: The publisher process: argv trial number, kind, settle s; publishes its creation time.
PUBLISHER = '''
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64
from vibsep_ros.common.runtime import prepare
trial, kind, settle = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
if kind == 'prepared':
    prepare(f'bench_{trial}')
    time.sleep(settle)  # the standby waiting: its participant is discovered meanwhile
else:
    rclpy.init()
node = Node(f'publisher_{trial}')
created = time.time()
publisher = node.create_publisher(Float64, sys.argv[4], 10)
while True:
    publisher.publish(Float64(data=created))
    time.sleep(0.005)
'''
IDLE = 'import time, rclpy; rclpy.init(); n = rclpy.create_node("idle_{}"); time.sleep(3600)'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--trials', type=int, default=15, help='trials of each kind')
    parser.add_argument('--settle', type=float, default=4.0,
                        help='s a prepared participant waits before its publisher')
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(203 + os.getpid() % 30))  # 200-232: the benchmarks'

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node('bench_discovery_subscriber')
    received = []
    node.create_subscription(Float64, TOPIC, lambda m: received.append((time.time(), m.data)),
                             10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    processes = [subprocess.Popen([sys.executable, '-c', IDLE.format(i)])
                 for i in range(BACKGROUND_PARTICIPANTS)]
    lags = {'fresh': [], 'prepared': []}
    print(f'CPU: {cpu_model()}; domain {os.environ["ROS_DOMAIN_ID"]}; '
          f'{BACKGROUND_PARTICIPANTS} idle participants beside the subscriber')
    try:
        for trial in range(2 * args.trials):
            kind = ('fresh', 'prepared')[trial % 2]
            started = time.time()
            processes.append(subprocess.Popen([sys.executable, '-c', PUBLISHER, str(trial), kind,
                                               str(args.settle), TOPIC]))
            deadline = time.monotonic() + TRIAL_TIMEOUT_S + args.settle
            first = None
            while first is None and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
                # Only this trial's publisher: the earlier ones keep publishing.
                mine = [(at, created) for at, created in received if created > started]
                received.clear()
                first = mine[0] if mine else None
            lag = first[0] - first[1] if first else float('inf')
            lags[kind].append(lag)
            print(f'trial {trial // 2:2d} {kind:8s} first message {lag:6.3f} s after the '
                  'publisher was created', flush=True)
    finally:
        for process in processes:
            process.kill()
            process.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    for kind, values in lags.items():
        print(f'{kind:8s}: median {statistics.median(values):.3f} s, max {max(values):.3f} s, '
              f'over 1 s in {sum(v > 1.0 for v in values)} of {len(values)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
