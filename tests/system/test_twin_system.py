"""The whole twin (twin.sh: supervisor, simulator, motor) over DDS, as a user runs it."""

import json
import math
import os
import subprocess

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger
from twin_harness import Probe, Twin, stamp_ns

from vibsep_core.model import static_equilibrium
from vibsep_core.params import load_params
from vibsep_ros import interface
from vibsep_ros.interface import profiles

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/systest'
STATE_RATE_HZ = 200.0
STEP_NS = 5_000_000


@pytest.fixture(scope='module')
def twin(domain_id, tmp_path_factory):
    process = Twin(tmp_path_factory.mktemp('twin') / 'twin.log', '--namespace', NAMESPACE,
                   '--speed', '0', domain_id=domain_id)
    probe = Probe(domain_id, NAMESPACE)
    try:
        probe.wait_for_twin()
        yield process, probe
    finally:
        probe.close()
        process.kill()


def test_every_topic_exists_with_its_type(twin):
    _, probe = twin

    def graph():
        return dict(probe.node.get_topic_names_and_types())

    def type_name(message_type):
        module = message_type.__module__.split('.')[0]
        return f'{module}/msg/{message_type.__name__}'

    expected = {interface.resolve(NAMESPACE, name): type_name(message_type)
                for name, (message_type, _) in profiles.TOPICS.items()}
    probe.spin_until(lambda: all(name in graph() for name in expected), 20.0, 'all topics')
    topics = graph()
    for name, type_ in expected.items():
        assert topics[name] == [type_], name


def test_state_arrives_at_the_configured_rate(twin):
    _, probe = twin
    # DDS arrival times (system clock), not the moment the Python probe got to the callback.
    arrivals = []
    subscription = probe.node.create_subscription(
        profiles.TOPICS[interface.FRAME_POSE][0], interface.FRAME_POSE,
        lambda m, info: arrivals.append((stamp_ns(m.header.stamp), info['received_timestamp'])),
        profiles.STATE_QOS)
    probe.spin_until(lambda: subscription.get_publisher_count() > 0, 20.0, 'pose publisher')
    # Samples sent before this reader knew the writer come as late repairs: not arrival times.
    first = probe.fresh_status(interface.SIMULATOR_NODE)
    arrivals.clear()
    probe.clear()
    window = int(4 * STATE_RATE_HZ)
    probe.spin_until(lambda: len(arrivals) >= window, 60.0, '4 s of poses')
    last = probe.fresh_status(interface.SIMULATOR_NODE)
    probe.node.destroy_subscription(subscription)
    # The configured rate in simulation time: stamps are whole state periods apart, and the
    # simulator published one pose per period it passed (its own counter, not what the probe
    # happened to take off its queue on a loaded machine).
    stamps = np.array([s for s, _ in arrivals])
    gaps = np.diff(stamps)
    assert np.all(gaps > 0) and np.all(gaps % STEP_NS == 0)
    periods = [round(float(s['sim_time_s']) * 1e9) // STEP_NS for s in (first, last)]
    published = [int(s[interface.published_count_key(interface.FRAME_POSE)]) for s in (first, last)]
    assert published[1] - published[0] == periods[1] - periods[0]
    # Real time: a state goes out at the first tick after its instant, so its lag behind the
    # wall clock is a fixed tick phase plus the delivery latency; the smallest lag of a second
    # of states is a prompt delivery's (a few ms apart between seconds on a loaded machine,
    # where single deliveries take 100 ms). Real time to 1 %: over the window that smallest
    # lag moves by less than 1 % of the window.
    lag = np.array([received - stamp for stamp, received in arrivals])
    per_second = int(STATE_RATE_HZ)
    drift = lag[-per_second:].min() - lag[:per_second].min()
    window_ns = stamps[-1] - stamps[0]
    assert abs(drift) < 0.01 * window_ns, f'sim time drifted {drift * 1e-6:.2f} ms from wall ' \
        f'time over {window_ns * 1e-9:.1f} s'
    for name in (interface.FRAME_TWIST, interface.JOINT_STATES, interface.SIFTING_POINTS):
        assert all(stamp_ns(m.header.stamp) % STEP_NS == 0 for m in probe.received[name]), name
        assert (int(last[interface.published_count_key(name)])
                - int(first[interface.published_count_key(name)])) == periods[1] - periods[0]
    # /clock is best effort, as ROS clocks are: some may not arrive; those that do are states.
    assert all(stamp_ns(m.clock) % STEP_NS == 0 for m in probe.received[interface.CLOCK])
    assert len(probe.received[interface.SIFTING_POINTS][-1].poses) == 9


def test_speed_command_of_80_reaches_steady_speed(twin):
    _, probe = twin
    probe.command_speed(80.0)
    # Run-up at the 50 rad/s^2 ramp through the frame resonances, then steady running.
    probe.spin_until(lambda: probe.received[interface.JOINT_STATES]
                     and abs(probe.shaft_speed() - 80.0) < 0.8, 30.0, 'shaft speed near 80')
    probe.clear()
    probe.spin_until(lambda: len(probe.received[interface.JOINT_STATES]) >= 2 * STATE_RATE_HZ
                     and len(probe.received[interface.FRAME_POSE]) >= 2 * STATE_RATE_HZ, 30.0,
                     '2 s of states')
    speeds = np.array([m.velocity[0] for m in probe.received[interface.JOINT_STATES]])
    steady = speeds[len(speeds) // 2:].mean()
    # The DC motor law slips below its no-load setpoint; 1 % covers the slip and the ripple.
    assert abs(steady - 80.0) < 0.01 * 80.0
    assert np.all(np.abs(speeds[len(speeds) // 2:] - steady) < 0.01 * steady)
    # beta = 0: the excitation is along the paper's y, i.e. world X; the others barely move.
    positions = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                          for m in probe.received[interface.FRAME_POSE]])
    span = positions.max(axis=0) - positions.min(axis=0)
    assert span[0] > 1e-4 and span[1] < 1e-3 * span[0] and span[2] < 1e-3 * span[0]


@pytest.mark.parametrize('bad', [math.nan, math.inf, -5.0, 1000.0])
def test_bad_speed_command_is_rejected_while_the_twin_keeps_publishing(twin, bad):
    _, probe = twin
    before = probe.fresh_status(interface.MOTOR_NODE)
    probe.clear()
    probe.command_speed(bad)
    probe.spin_until(lambda: any('rejected' in log.msg for log in probe.logs), 10.0,
                     'the motor warning')
    warning = next(log for log in probe.logs if 'rejected' in log.msg)
    assert f'speed command {bad!r} rad/s rejected' in warning.msg
    assert '[0, 160] rad/s' in warning.msg
    after = probe.fresh_status(interface.MOTOR_NODE)
    assert int(after['commands_rejected']) == int(before['commands_rejected']) + 1
    assert after['speed_command_rad_s'] == before['speed_command_rad_s']
    count = len(probe.received[interface.FRAME_POSE])
    probe.spin_until(lambda: len(probe.received[interface.FRAME_POSE]) > count + 50, 10.0,
                     'poses after the rejected command')


def set_parameter(probe, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return probe.call(SetParameters, f'{interface.SIMULATOR_NODE}/set_parameters',
                      request).results[0]


def get_parameter(probe, name):
    response = probe.call(GetParameters, f'{interface.SIMULATOR_NODE}/get_parameters',
                          GetParameters.Request(names=[name]))
    return response.values[0]


def test_parameter_change_is_applied_and_a_bad_one_refused(twin):
    _, probe = twin
    result = set_parameter(probe, 'model.b_y', 30.0)
    assert result.successful, result.reason
    assert get_parameter(probe, 'model.b_y').double_value == 30.0

    result = set_parameter(probe, 'model.k_x', -1.0)
    assert not result.successful
    assert result.reason == 'k_x: must be >= 0 N/m (got -1.0)'
    assert get_parameter(probe, 'model.k_x').double_value == load_params().k_x

    result = set_parameter(probe, 'variant', 'paper')
    assert not result.successful and 'needs a restart' in result.reason


def paused_sim_time_ns(probe):
    """Simulation time of a paused simulator, from its first report that says it is paused."""
    probe.received[interface.DIAGNOSTICS].clear()
    probe.spin_until(lambda: (probe.status(interface.SIMULATOR_NODE) or {}).get('paused')
                     == 'True', 10.0, 'a paused simulator report')
    return round(float(probe.status(interface.SIMULATOR_NODE)['sim_time_s']) * 1e9)


def test_pause_stops_time_step_and_resume_advance_it(twin):
    _, probe = twin
    assert probe.call(SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    paused_ns = paused_sim_time_ns(probe)
    probe.clear()
    probe.spin_for(1.0)

    def clocks_after_pause():
        return [c for c in (stamp_ns(m.clock) for m in probe.received[interface.CLOCK])
                if c > paused_ns]
    # Clocks still in flight at the pause are from before it; none is newer. (Seen once, beside
    # other work; another twin's /clock in this domain would do it: what arrived is in the message.)
    newer = clocks_after_pause()
    assert not newer, (f'paused at {paused_ns} ns, {len(newer)} of {len(probe.received[interface.CLOCK])} '
                       f'clocks newer: {newer[:5]} ...; simulator now {probe.status(interface.SIMULATOR_NODE)}')
    for k in (1, 2):
        assert probe.call(Trigger, interface.STEP_SERVICE, Trigger.Request()).success
        probe.spin_until(lambda k=k: len(clocks_after_pause()) >= k, 10.0, 'stepped clock')
    clocks = clocks_after_pause()
    # Each step goes to the next state instant: one state period, from wherever it paused.
    assert len(clocks) == 2 and clocks[1] - clocks[0] == STEP_NS
    assert paused_ns < clocks[0] <= paused_ns + STEP_NS and clocks[0] % STEP_NS == 0

    assert probe.call(SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=False)).success
    probe.spin_until(lambda: len(clocks_after_pause()) > 100, 10.0, 'running clock')
    assert clocks_after_pause()[-1] > paused_ns + 100 * STEP_NS


def test_reset_returns_to_rest(twin):
    _, probe = twin
    assert probe.call(SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    paused_sim_time_ns(probe)
    probe.clear()
    assert probe.call(Trigger, interface.RESET_SERVICE, Trigger.Request()).success

    def at_zero(name):  # states still in flight from before the pause are not the reset state
        return [m for m in probe.received[name] if stamp_ns(m.header.stamp) == 0]
    probe.spin_until(lambda: at_zero(interface.FRAME_POSE) and at_zero(interface.JOINT_STATES),
                     10.0, 'the reset state')
    pose, joints = at_zero(interface.FRAME_POSE)[0], at_zero(interface.JOINT_STATES)[0]
    assert list(joints.velocity) == [0.0, 0.0] and list(joints.position) == [0.0, 0.0]
    rest = static_equilibrium('exact', load_params().replace(b_y=30.0))
    p = pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], [rest[1], -rest[2], -rest[0]], atol=1e-12)
    assert probe.call(SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=False)).success


def test_vibsep_ros_cli_status_and_speed(domain_id, twin):
    _, probe = twin
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    command = ['vibsep-ros', '--namespace', NAMESPACE]
    sent = subprocess.run([*command, 'speed', '70'], env=env, capture_output=True, text=True,
                          timeout=60)
    assert sent.returncode == 0, sent.stderr
    assert 'accepted' in sent.stdout
    refused = subprocess.run([*command, 'speed', '-3'], env=env, capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 1 and 'rejected -3.0 rad/s' in refused.stderr
    probe.received[interface.DIAGNOSTICS].clear()
    status = subprocess.run([*command, 'status', '--json', '--window', '1'], env=env,
                            capture_output=True, text=True, timeout=60)
    assert status.returncode == 0, status.stderr
    report = json.loads(status.stdout)
    assert report['namespace'] == NAMESPACE and report['paused'] is False
    assert 0.0 < report['shaft_speed_rad_s'] <= 70.0 * 1.01
    # The real-time factor the simulator reported for its last second, as it reported it: its
    # report of the same simulation time, as this probe received it (the figure itself is one
    # second's, off 1 by how late this machine ran the ticks around the report; it is printed).
    simulator = interface.resolve(NAMESPACE, interface.SIMULATOR_NODE)

    def same_report():
        for array in probe.received[interface.DIAGNOSTICS]:
            for entry in array.status:
                values = {kv.key: kv.value for kv in entry.values}
                if entry.name == simulator and values['sim_time_s'] == f"{report['sim_time_s']:.6f}":
                    return values
        return None
    probe.spin_until(lambda: same_report() is not None, 10.0, 'the report the status gave')
    print(f"status: real-time factor {report['real_time_factor']}")
    assert report['real_time_factor'] == float(same_report()['real_time_factor_achieved']) > 0.0


def test_ctrl_c_stops_every_node_cleanly(twin):
    process, _probe = twin
    pids = [process.child_pid(name) for name in ('simulator', 'motor')]
    assert process.stop() == 0, process.log()
    assert 'stopping' in process.log() and 'twin: stopped' in process.log()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
