"""A subscriber on the other host: one line per pose and per simulator report, to a file.

    python remote_listener.py NAMESPACE OUTPUT

Lines: ``pose <monotonic s> <stamp ns> <source ns> <received ns>`` and ``sim <monotonic s>
<sim_time_s> <real_time_factor_achieved> <overruns>``. CLOCK_MONOTONIC is one clock for every
network namespace of the machine, so the test compares these times with its own; so is the
system clock of the DDS timestamps: ``source`` when the simulator published the pose,
``received`` when DDS here took it off the network (not when this process got to it). Runs
until SIGINT.
"""

import signal
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles


def main(namespace, output):
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    node = Node('remote_listener', namespace=namespace)
    simulator = interface.resolve(namespace, interface.SIMULATOR_NODE)
    with open(output, 'w', buffering=1, encoding='utf-8') as stream:
        def on_pose(message, info):
            stream.write(f'pose {time.monotonic():.6f} {conversions.ns_from_stamp(message.header.stamp)} '
                         f"{info['source_timestamp']} {info['received_timestamp']}\n")

        def on_diagnostics(array):
            for status in array.status:
                if status.name == simulator:
                    values = {kv.key: kv.value for kv in status.values}
                    stream.write(f'sim {time.monotonic():.6f} {values["sim_time_s"]} '
                                 f'{values["real_time_factor_achieved"]} {values["overruns"]}\n')

        node.create_subscription(PoseStamped, interface.FRAME_POSE, on_pose, profiles.STATE_QOS)
        node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, on_diagnostics,
                                 profiles.DIAGNOSTICS_QOS)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        executor.remove_node(node)
        node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(*sys.argv[1:]))
