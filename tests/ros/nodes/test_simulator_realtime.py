"""The simulator's realtime_priority: the thread that ticks goes under SCHED_FIFO, back on 0, and
the guard gives the priority up when that thread takes a whole core (a private context and
executor, spun in a thread of the test's own so that pytest's thread never changes)."""

import functools
import os
import resource

import node_waits
import pytest
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from vibsep_ros import interface
from vibsep_ros.common import realtime
from vibsep_ros.interface import profiles
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/realtime'
PRIORITY = 20
TIMEOUT_S = 15.0

needs_fifo = pytest.mark.skipif(
    not (os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= PRIORITY),
    reason=f'needs root, CAP_SYS_NICE or ulimit -r >= {PRIORITY}')


class Reports:
    """The simulator's ``scheduling`` value and its log lines, as a probe node receives them."""

    def __init__(self, context, add):
        self.node = add(Node('probe', namespace=NAMESPACE, context=context))
        self.scheduling = []
        self.logs = []
        message_type, qos = profiles.TOPICS[interface.DIAGNOSTICS]
        self.node.create_subscription(message_type, interface.DIAGNOSTICS, self._on_diagnostics, qos)
        self.node.create_subscription(Log, '/rosout', self.logs.append, QoSProfile(depth=100))

    def _on_diagnostics(self, array):
        name = interface.resolve(NAMESPACE, interface.SIMULATOR_NODE)
        self.scheduling += [value.value for status in array.status if status.name == name
                            for value in status.values if value.key == 'scheduling']

    def says(self, prefix):
        return bool(self.scheduling) and self.scheduling[-1].startswith(prefix)


def policy():
    """The calling thread's (scheduling policy, priority)."""
    return os.sched_getscheduler(0), realtime.thread_priority()


@pytest.fixture
def twin(ros):
    context, executor, add = ros

    def start(**parameters):
        node = add(SimulatorNode(context=context, namespace=NAMESPACE, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()]))
        return node, Reports(context, add), functools.partial(node_waits.spin_until, executor,
                                                             timeout=TIMEOUT_S)
    return start


@needs_fifo
def test_the_ticking_thread_runs_under_fifo_and_returns_to_normal_on_zero(twin):
    node, reports, spin_until = twin(realtime_priority=PRIORITY, diagnostics_period=0.2)

    def scenario():
        spin_until(lambda: reports.says(f'SCHED_FIFO {PRIORITY}'), what='SCHED_FIFO reported')
        under = policy()
        assert node.set_parameters([Parameter('realtime_priority', value=0)])[0].successful
        spin_until(lambda: reports.says('normal'), what='normal scheduling reported')
        return under, policy()

    under, after = node_waits.in_new_thread(scenario, 4 * TIMEOUT_S)
    assert under == (os.SCHED_FIFO, PRIORITY)
    assert after == (os.SCHED_OTHER, 0)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # pytest's thread never changed
    assert reports.scheduling[-1] == 'normal'


@needs_fifo
def test_a_thread_taking_a_whole_core_gives_its_priority_up_and_runs_on(twin):
    # As fast as possible: the ticking thread never rests.
    node, reports, spin_until = twin(realtime_priority=PRIORITY, real_time_factor=0.0,
                                     diagnostics_period=0.2)

    def scenario():
        spin_until(lambda: reports.says(f'normal: SCHED_FIFO {PRIORITY} given up'),
                   what='the priority given up')
        steps = node._sim.step_count
        spin_until(lambda: node._sim.step_count > steps + 1000, what='the physics going on')
        return policy()

    assert node_waits.in_new_thread(scenario, 4 * TIMEOUT_S) == (os.SCHED_OTHER, 0)
    message = reports.scheduling[-1]
    share = float(message.split('the thread used ')[1].split(' of a core')[0])
    assert share > realtime.MAX_CORE_SHARE, message
    assert message.endswith(f'over {realtime.GUARD_WINDOW_S:g} s, more than {realtime.MAX_CORE_SHARE:g})')
    assert any(log.level == Log.WARN and 'given up' in log.msg for log in reports.logs)


def test_a_refused_priority_is_reported_and_the_twin_runs_on(twin, monkeypatch):
    # What an unprivileged process gets from the kernel (test_realtime.py gets it for real).
    def refuse(pid, policy, parameters):
        if policy == os.SCHED_FIFO:
            raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(realtime.os, 'sched_setscheduler', refuse)
    node, reports, spin_until = twin(realtime_priority=PRIORITY, diagnostics_period=0.2)

    def scenario():
        spin_until(lambda: reports.says('normal: SCHED_FIFO'), what='the refusal reported')
        steps = node._sim.step_count
        spin_until(lambda: node._sim.step_count > steps + 200, what='the physics going on')
        return policy()

    assert node_waits.in_new_thread(scenario, 4 * TIMEOUT_S) == (os.SCHED_OTHER, 0)
    assert reports.scheduling[-1] == 'normal: ' + realtime.refusal(
        PRIORITY, PermissionError(1, 'Operation not permitted'))
    assert any(log.level == Log.WARN and 'refused' in log.msg for log in reports.logs)
