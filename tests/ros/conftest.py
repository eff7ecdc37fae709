"""Fixtures of the node tests: a private ROS context per test."""

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor


@pytest.fixture
def ros(domain_id):
    """A private context and executor on the test module's DDS domain.

    Yields ``(context, executor, add)``; ``add(node)`` spins ``node`` in the executor, and
    every added node is destroyed afterwards.
    """
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    yield context, executor, add
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=context)
