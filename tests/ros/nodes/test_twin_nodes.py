"""Simulator and motor nodes over real DDS in a private context and executor."""

import functools
import itertools
import math
import os
import subprocess
import time

import node_waits
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from numpy.testing import assert_allclose
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from vibsep_core.model import VARIANTS, static_equilibrium
from vibsep_core.params import load_params
from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.motor import MotorNode, ramp_toward, speed_command_error
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/nodetest'
STEP_NS = 5_000_000  # one state period at the default 200 Hz
CATCH_UP_QUEUE_DEPTH = 1000


TIMEOUT_S = 15.0  # s: the bound of a wait for a message or an answer, unless told
spin_until = functools.partial(node_waits.spin_until, timeout=TIMEOUT_S)


class Probe:
    """A test node recording what it receives on the twin's topics."""

    def __init__(self, context, add):
        self.node = add(Node('probe', namespace=NAMESPACE, context=context))
        self.received = {}
        for name in (interface.FRAME_POSE, interface.JOINT_STATES, interface.CLOCK,
                     interface.SETPOINT, interface.DIAGNOSTICS):
            message_type, qos = profiles.TOPICS[name]
            if name in (interface.FRAME_POSE, interface.JOINT_STATES):
                # Room for a whole catch-up burst (max_catch_up_steps, 1 s = 200 states) that
                # one tick publishes after the process was starved, before the probe runs.
                qos = QoSProfile(history=qos.history, depth=CATCH_UP_QUEUE_DEPTH,
                                 reliability=qos.reliability, durability=qos.durability)
            self.received[name] = []
            self.node.create_subscription(message_type, name, self.received[name].append, qos)
        self.logs = []
        self.node.create_subscription(Log, '/rosout', self.logs.append, QoSProfile(depth=100))

    def call(self, executor, service_type, name, request):
        return node_waits.call_service(self.node, executor, service_type, name, request, TIMEOUT_S)

    def stamps_ns(self, name=interface.FRAME_POSE):
        stamps = [m.clock if name == interface.CLOCK else m.header.stamp
                  for m in self.received[name]]
        return np.array([s.sec * 1_000_000_000 + s.nanosec for s in stamps])

    def status_values(self, node_name):
        for array in reversed(self.received[interface.DIAGNOSTICS]):
            for status in array.status:
                if status.name == interface.resolve(NAMESPACE, node_name):
                    return status, {kv.key: kv.value for kv in status.values}
        return None, None


def simulator(context, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return SimulatorNode(context=context, namespace=NAMESPACE, parameter_overrides=overrides)


@pytest.fixture
def fast_twin(ros):
    """A simulator running as fast as possible, a probe, and the executor."""
    context, executor, add = ros
    probe = Probe(context, add)
    node = add(simulator(context, real_time_factor=0.0, diagnostics_period=0.2))
    return node, probe, executor


@pytest.fixture
def paced_twin(ros):
    """A simulator at real time: slow enough that the probe, in the same thread, misses nothing."""
    context, executor, add = ros
    probe = Probe(context, add)
    node = add(simulator(context, real_time_factor=1.0))
    return node, probe, executor


def test_stamps_and_clock_are_simulation_time_at_the_state_period(paced_twin):
    _node, probe, executor = paced_twin
    # Messages published before discovery matched the probe are lost (volatile QoS): skip them.
    spin_until(executor, lambda: len(probe.received[interface.CLOCK]) >= 5
               and len(probe.received[interface.FRAME_POSE]) >= 5, what='first poses')
    for name in (interface.CLOCK, interface.FRAME_POSE):
        probe.received[name].clear()
    spin_until(executor, lambda: len(probe.received[interface.CLOCK]) >= 60
               and len(probe.received[interface.FRAME_POSE]) >= 60, what='60 poses')
    poses = probe.stamps_ns()
    assert np.all(np.diff(poses) == STEP_NS), np.diff(poses)[np.diff(poses) != STEP_NS]
    # /clock is best effort (as ROS clocks are): it may skip, but only whole state periods.
    clock = probe.stamps_ns(interface.CLOCK)
    assert np.all(np.diff(clock) > 0) and np.all(clock % STEP_NS == 0)
    assert set(clock.tolist()) & set(poses.tolist())
    assert probe.received[interface.FRAME_POSE][0].header.frame_id == interface.WORLD_FRAME


def test_rest_pose_is_the_static_equilibrium_in_world_frame(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    add(simulator(context, real_time_factor=1.0))
    spin_until(executor, lambda: probe.received[interface.FRAME_POSE], what='first pose')
    pose = probe.received[interface.FRAME_POSE][0].pose.position
    rest = static_equilibrium('exact', load_params())
    # (X, Y, Z) = (y, -z, -x), written out independently of conversions.PAPER_TO_ROS.
    assert_allclose([pose.x, pose.y, pose.z], [rest[1], -rest[2], -rest[0]], atol=1e-15)


@pytest.mark.parametrize('name, value, reason', [
    ('model.k_x', -1.0, 'k_x: must be >= 0 N/m (got -1.0)'),
    ('model.M', 0.0, 'M: must be > 0 kg (got 0.0)'),
    ('model.r_O21', [0.1, 0.2], 'r_O21: must be a vector of 3 lengths in m, got 2 values'),
    ('model.spring_stiffness_factors', [1.0, 1.0, 0.6],
     'spring_stiffness_factors: must be a vector of 4 values, got 3 values'),
    ('model.unbalance_factors', [1.0, -0.2], 'unbalance_factors: component 1 must be >= 0 (got -0.2)'),
    ('variant', 'paper', 'variant: needs a restart'),
    ('physics_dt', 2e-3, 'physics_dt: needs a restart'),
    ('real_time_factor', -1.0, 'out of range'),
    ('state_rate', 'fast', 'Wrong parameter type'),
])
def test_bad_parameter_is_refused_with_its_reason(fast_twin, name, value, reason):
    node, _, _ = fast_twin
    before = node._sim.params
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert node._sim.params is before


def test_model_parameter_change_is_applied_at_next_step(fast_twin):
    node, _probe, _executor = fast_twin
    result = node.set_parameters([Parameter('model.k_y', value=5000.0),
                                  Parameter('model.r_O21', value=[-0.06, 0.0, 0.0]),
                                  Parameter('model.spring_stiffness_factors', value=[1.0, 1.0, 0.6, 1.0]),
                                  Parameter('model.unbalance_factors', value=[1.0, 0.8])])[0]
    assert result.successful, result.reason
    assert node._sim.params.k_y == 5000.0 and node._sim.params.r_O21 == (-0.06, 0.0, 0.0)
    assert node._sim.params.spring_stiffness_factors == (1.0, 1.0, 0.6, 1.0)
    assert node._sim.params.unbalance_factors == (1.0, 0.8)
    assert node.get_parameter('model.k_y').value == 5000.0


def test_rate_change_changes_stamp_spacing(paced_twin):
    node, probe, executor = paced_twin
    assert node.set_parameters([Parameter('state_rate', value=100.0)])[0].successful
    probe.received[interface.FRAME_POSE].clear()
    spin_until(executor, lambda: len(probe.received[interface.FRAME_POSE]) >= 20, what='poses')
    assert np.all(np.diff(probe.stamps_ns()) == 2 * STEP_NS)


def test_pause_step_resume_and_reset(fast_twin):
    node, probe, executor = fast_twin
    spin_until(executor, lambda: len(probe.received[interface.FRAME_POSE]) > 20, what='poses')
    assert probe.call(executor, Trigger, interface.STEP_SERVICE, Trigger.Request()).success is False

    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    paused_at = node._sim.step_count
    steps_per_state = STEP_NS // 1_000_000  # 1 ms physics steps
    # Running as fast as possible, the simulator published several times as many states as
    # the probe (in the same thread) took; those still queued reach the probe first. Wait for
    # the last of them, the newest state instant passed, however long this CPU takes to hand
    # them over (reliable and in order: once it is in, none is left), rather than for a fixed
    # time. Every spin meanwhile also runs the tick timer (period 0 at RTF 0).
    last_state_ns = paused_at // steps_per_state * STEP_NS

    def newest_ns(name):
        messages = probe.received[name]
        return conversions.ns_from_stamp(messages[-1].header.stamp) if messages else None
    spin_until(executor, lambda: newest_ns(interface.FRAME_POSE) == last_state_ns
               and newest_ns(interface.JOINT_STATES) == last_state_ns,
               what='the states published before the pause')
    assert node._sim.step_count == paused_at, 'simulation time moved while paused'

    probe.received[interface.FRAME_POSE].clear()
    answer = probe.call(executor, Trigger, interface.STEP_SERVICE, Trigger.Request())
    assert answer.success
    spin_until(executor, lambda: probe.received[interface.FRAME_POSE], what='stepped pose')
    stepped = probe.stamps_ns()
    next_instant = (paused_at // steps_per_state + 1) * STEP_NS
    assert stepped.tolist() == [next_instant]

    probe.received[interface.JOINT_STATES].clear()
    assert probe.call(executor, Trigger, interface.RESET_SERVICE, Trigger.Request()).success
    spin_until(executor, lambda: probe.received[interface.JOINT_STATES], what='joint states')
    reset = probe.received[interface.JOINT_STATES]
    assert len(reset) == 1  # still paused: only the reset state itself
    assert (reset[0].header.stamp.sec, reset[0].header.stamp.nanosec) == (0, 0)
    assert list(reset[0].position) == [0.0, 0.0] and list(reset[0].velocity) == [0.0, 0.0]

    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE,
                      SetBool.Request(data=False)).success
    spin_until(executor, lambda: node._sim.step_count > 50, what='time running after resume')


def test_diagnostics_report_counts_and_small_angle_check(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    node = add(simulator(context, real_time_factor=0.0, diagnostics_period=0.2,
                         variant='paper'))
    spin_until(executor, lambda: probe.status_values('simulator')[0] is not None,
               what='simulator diagnostics')
    status, values = probe.status_values('simulator')
    assert status.level == DiagnosticStatus.OK and values['small_angle_ok'] == 'True'
    published = int(values[interface.published_count_key(interface.FRAME_POSE)])
    assert published >= len(probe.received[interface.FRAME_POSE]) > 0

    # Paused, so the springs do not pull the tilt back before the next report.
    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    node._sim.state[4] = math.radians(6.0)  # beyond the paper model's +-5 deg
    probe.received[interface.DIAGNOSTICS].clear()
    spin_until(executor, lambda: probe.status_values('simulator')[0] is not None,
               what='diagnostics after the tilt')
    status, values = probe.status_values('simulator')
    assert status.level == DiagnosticStatus.WARN and values['small_angle_ok'] == 'False'


def test_setpoint_drives_the_shafts(fast_twin):
    _node, probe, executor = fast_twin
    commander = probe.node.create_publisher(Float64, interface.SETPOINT, profiles.SETPOINT_QOS)
    commander.publish(Float64(data=60.0))
    spin_until(executor, lambda: probe.received[interface.JOINT_STATES]
               and probe.received[interface.JOINT_STATES][-1].velocity[0] > 55.0,
               timeout=30.0, what='shafts at speed')
    joint = probe.received[interface.JOINT_STATES][-1]
    assert joint.name == list(interface.SHAFT_JOINTS)
    assert joint.velocity[1] == -joint.velocity[0]


@pytest.mark.parametrize('overrides, message', [
    (['-p', 'model.k_x:=-1.0'], 'k_x: must be >= 0 N/m (got -1.0)'),
    (['-p', 'variant:=fancy'], f"variant: must be one of {', '.join(VARIANTS)} (got 'fancy')"),
])
def test_bad_start_configuration_stops_with_one_line(domain_id, overrides, message):
    from ament_index_python.packages import get_package_prefix
    executable = os.path.join(get_package_prefix('vibsep_ros'), 'lib', 'vibsep_ros', 'simulator')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    done = subprocess.run([executable, '--ros-args', *overrides], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], done.stderr


def test_bad_params_file_stops_with_one_line(domain_id, tmp_path):
    from ament_index_python.packages import get_package_prefix
    bad = tmp_path / 'machine.yaml'
    bad.write_text(load_params().as_dict().__repr__().replace("'k_y'", "'k_yy'")
                   .replace('{', '').replace('}', '').replace(', ', '\n').replace("'", ''))
    executable = os.path.join(get_package_prefix('vibsep_ros'), 'lib', 'vibsep_ros', 'simulator')
    done = subprocess.run([executable, '--ros-args', '-p', f'params_file:={bad}'],
                          env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and 'k_yy' in lines[0], done.stderr


# -- motor ---------------------------------------------------------------------------------

@pytest.mark.parametrize('value, ok', [
    (0.0, True), (80.0, True), (160.0, True),
    (-1.0, False), (160.001, False), (math.nan, False), (math.inf, False), (-math.inf, False),
])
def test_speed_command_validation(value, ok):
    error = speed_command_error(value, 160.0)
    assert (error is None) == ok
    if not ok:
        assert repr(value) in error and '[0, 160] rad/s' in error


@pytest.mark.parametrize('current, target, step, expected', [
    (0.0, 10.0, 1.0, 1.0), (9.5, 10.0, 1.0, 10.0), (10.0, 0.0, 3.0, 7.0), (5.0, 5.0, 1.0, 5.0),
])
def test_ramp_toward(current, target, step, expected):
    assert ramp_toward(current, target, step) == expected


def motor(context, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return MotorNode(context=context, namespace=NAMESPACE, parameter_overrides=overrides)


class Shafts:
    """Stands in for the simulator: joint states stamped in simulation time, 5 ms apart."""

    def __init__(self, probe, executor, drive):
        self.publisher = probe.node.create_publisher(JointState, interface.JOINT_STATES,
                                                     profiles.STATE_QOS)
        self.executor = executor
        self.drive = drive
        self.setpoints = probe.received[interface.SETPOINT]
        self.stamp_ns = 0
        spin_until(executor, lambda: self.publisher.get_subscription_count() > 0,
                   what='the motor subscription')
        # The setpoint the motor latched at start must not pass for an answer.
        spin_until(executor, lambda: self.setpoints, what='the latched initial setpoint')

    def run(self, count, speed=0.0):
        """Publish ``count`` joint states; return the setpoint in force after each.

        The drive publishes only changed setpoints (the topic is latched), so each step waits
        until the drive has taken the joint state and the newest received setpoint is the
        drive's.
        """
        answers = []
        for _ in range(count):
            self.stamp_ns += STEP_NS
            message = JointState(name=list(interface.SHAFT_JOINTS), velocity=[speed, -speed])
            message.header.stamp = conversions.stamp_from_ns(self.stamp_ns)
            self.publisher.publish(message)
            spin_until(self.executor, lambda: self.drive._last_stamp_ns == self.stamp_ns
                       and self.setpoints[-1].data == self.drive._setpoint,
                       what='the drive taking the joint state')
            answers.append(self.setpoints[-1].data)
        return answers


def test_motor_ramps_in_simulation_time_and_rejects_bad_commands(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    drive = add(motor(context, acceleration=100.0, diagnostics_period=0.2))
    commands = probe.node.create_publisher(Float64, interface.SPEED_CMD, profiles.COMMAND_QOS)
    spin_until(executor, lambda: commands.get_subscription_count() > 0, what='motor subscription')
    shafts = Shafts(probe, executor, drive)
    commands.publish(Float64(data=20.0))
    spin_until(executor, lambda: (probe.status_values('motor')[1] or {}).get(
        'speed_command_rad_s') == '20', what='the command accepted')
    # The first joint state starts the clock; then 100 rad/s^2 over 5 ms steps is 0.5 rad/s
    # per joint state, and 20 rad/s after 40 of them.
    assert_allclose(shafts.run(46), np.minimum(0.5 * np.arange(46), 20.0), atol=1e-12)

    bad = [math.nan, math.inf, -1.0, 1000.0]
    for value in bad:
        commands.publish(Float64(data=value))
    spin_until(executor, lambda: sum('rejected' in log.msg for log in probe.logs) >= len(bad),
               what='four warnings')
    warnings = [log for log in probe.logs if 'rejected' in log.msg]
    for value, log in zip(bad, warnings[:len(bad)], strict=True):
        assert log.level == Log.WARN
        assert f'speed command {value!r} rad/s rejected' in log.msg
        assert '[0, 160] rad/s' in log.msg and 'keeping 20 rad/s' in log.msg
    probe.received[interface.DIAGNOSTICS].clear()
    spin_until(executor, lambda: probe.status_values('motor')[0] is not None, what='diagnostics')
    _, values = probe.status_values('motor')
    assert values['commands_rejected'] == '4' and values['speed_command_rad_s'] == '20'
    assert shafts.run(3) == [20.0, 20.0, 20.0]


def test_motor_pi_loop_raises_setpoint_against_slip(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    drive = add(motor(context, initial_speed=20.0, acceleration=1e5, pi_enabled=True, kp=0.5,
                      ki=5.0))
    shafts = Shafts(probe, executor, drive)
    setpoints = shafts.run(201, speed=18.0)
    # From the second joint state on the reference is 20 and the measured speed 18: error
    # 2 rad/s, proportional part 1 rad/s, integral 5 * 2 * t after t s of simulation time.
    t = STEP_NS * 1e-9 * np.arange(1, 201)
    assert_allclose(setpoints[1:], 20.0 + 0.5 * 2.0 + 5.0 * 2.0 * t, rtol=1e-12)


def test_motor_refuses_bad_initial_speed(ros):
    context, _, _ = ros
    with pytest.raises(ValueError, match=r'initial_speed: speed command 170.0 rad/s rejected'):
        motor(context, initial_speed=170.0)


def test_motor_restarts_its_ramp_when_simulation_time_goes_back(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    drive = add(motor(context, initial_speed=50.0, acceleration=100.0))
    shafts = Shafts(probe, executor, drive)
    assert shafts.run(120)[-1] == 50.0
    shafts.stamp_ns = 0  # the simulator was reset
    assert_allclose(shafts.run(4), [0.0, 0.5, 1.0, 1.5], atol=1e-12)


@pytest.mark.parametrize('rtf', [0.5, 2.0])
def test_real_time_factor_paces_simulation_time(ros, rtf):
    context, executor, add = ros
    # No catch-up bound within reach: a starved process catches up instead of re-anchoring.
    node = add(simulator(context, real_time_factor=rtf, max_catch_up_steps=1_000_000))
    spin_until(executor, lambda: node._sim.step_count > 20, what='the first ticks')
    anchor_wall, anchor_step = node._pacer.anchor_wall, node._pacer.anchor_step
    dt = node._sim.dt
    ticks = []  # (target step, wall at entry, step reached, wall at exit) of each tick
    advance = node._advance_to

    def recorded(target_step):
        entered = time.monotonic()
        advance(target_step)
        ticks.append((target_step, entered, node._sim.step_count, time.monotonic()))

    node._advance_to = recorded
    lags = []
    start_wall = time.monotonic()
    while time.monotonic() - start_wall < 1.5:
        executor.spin_once(timeout_sec=0.01)
        sim_s = (node._sim.step_count - anchor_step) * dt
        lags.append((time.monotonic() - anchor_wall) * rtf - sim_s)  # wall read last: lag >= 0
    # Paced, never re-anchored: simulation time is rtf x wall time since the anchor, never
    # ahead of it. Each tick reads the wall clock between the end of the tick before and its
    # own start, and integrates to that instant: its end state lies between rtf x those two
    # walls, however long the ticks take on this CPU (less one step of flooring; 1 ns is the
    # resolution of the clock readings).
    assert (node._pacer.anchor_wall, node._pacer.anchor_step) == (anchor_wall, anchor_step)
    assert node._pacer.overruns == 0
    assert min(lags) >= 0.0
    assert len(ticks) >= 2
    for (_, _, _, previous_exit), (target, entered, reached, _) in itertools.pairwise(ticks):
        assert reached == target
        assert (reached - anchor_step) * dt <= (entered - anchor_wall) * rtf + 1e-9
        assert (reached - anchor_step + 1) * dt > (previous_exit - anchor_wall) * rtf - 1e-9


def test_late_wake_up_is_caught_up_within_the_bound_and_counted(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    # A 1 s bound against a 50 ms stimulus: a loaded machine cannot add the other 950 ms.
    bound_steps = 1000
    node = add(simulator(context, real_time_factor=1.0, max_catch_up_steps=bound_steps,
                         diagnostics_period=0.2))
    spin_until(executor, lambda: node._sim.step_count > 20, what='the first ticks')
    executor.spin_once(timeout_sec=0.01)
    before, wall = node._sim.step_count, time.monotonic()
    time.sleep(0.05)  # the stimulus: a 50 ms late wake-up, within the bound
    spin_until(executor, lambda: node._sim.step_count >= before + 50, what='catch-up')
    assert node._pacer.overruns == 0
    time.sleep(1.3)  # 1.3 s late: more than the bound, so bound steps, then the lag is dropped
    behind = round((time.monotonic() - wall) / node._sim.dt) - (node._sim.step_count - before)
    assert behind > bound_steps
    executor.spin_once(timeout_sec=0.01)
    spin_until(executor, lambda: node._pacer.overruns == 1, what='the overrun')
    probe.received[interface.DIAGNOSTICS].clear()
    spin_until(executor, lambda: probe.status_values('simulator')[0] is not None,
               what='diagnostics')
    assert probe.status_values('simulator')[1]['overruns'] == '1'
    # After dropping the lag the simulator paces from a new anchor instead of racing to catch
    # up: from then on it is never ahead of the wall clock.
    assert node._pacer.anchor_wall > wall
    started = time.monotonic()
    while time.monotonic() - started < 0.5:
        executor.spin_once(timeout_sec=0.01)
        sim_s = (node._sim.step_count - node._pacer.anchor_step) * node._sim.dt
        assert sim_s <= time.monotonic() - node._pacer.anchor_wall
