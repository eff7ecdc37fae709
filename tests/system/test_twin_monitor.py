"""The monitor in the running twin: live figures equal the offline ones of the recording, and a
twin following another machine reports its deviation."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.testing import assert_allclose
from rosbags.highlevel import AnyReader
from twin_harness import Probe, Twin

from vibsep_core.figures import FIGURE_KEYS
from vibsep_ros import interface
from vibsep_ros.interface import profiles

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

REPO = Path(__file__).resolve().parents[2]
NS = interface.DEFAULT_NAMESPACE
MACHINE = '/machine'
VIBSEP = shutil.which('vibsep') or str(Path(sys.executable).with_name('vibsep'))
VIBSEP_ROS = shutil.which('vibsep-ros') or str(Path(sys.executable).with_name('vibsep-ros'))
DURATION_S = 30
#: The followed machine's weaker exciters: the stroke is 15 % below the twin's (far above
#: resonance the stroke scales with the unbalance).
WEAK_UNBALANCE = 0.85


@pytest.fixture(scope='module')
def recorded_run(domain_id, tmp_path_factory):
    out = tmp_path_factory.mktemp('monitor') / 'run'
    result = subprocess.run(
        ['bash', str(REPO / 'launch_scripts' / 'twin.sh'), '--duration', str(DURATION_S), '--out', str(out),
         '--no-rerun'], env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
        capture_output=True, text=True, timeout=DURATION_S + 150)
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_recorded_figures_equal_the_live_metrics_of_the_same_window(recorded_run):
    bag = recorded_run / 'bag'
    with AnyReader([bag]) as reader:
        topics = {connection.topic for connection in reader.connections}
        metrics_connections = [c for c in reader.connections
                               if c.topic == interface.resolve(NS, interface.MONITOR_METRICS)]
        received = [(log_time, reader.deserialize(raw, connection.msgtype))
                    for connection, log_time, raw in reader.messages(connections=metrics_connections)]
        diagnostics = [c for c in reader.connections if c.topic == interface.DIAGNOSTICS]
        reports = [{item.key: item.value for item in status.values}
                   for connection, _, raw in reader.messages(connections=diagnostics)
                   for status in reader.deserialize(raw, connection.msgtype).status
                   if status.name == interface.resolve(NS, interface.MONITOR_NODE)]
    assert {interface.resolve(NS, topic) for topic in profiles.SENSOR_TOPICS} <= topics
    # A figure at each tick of the monitor (1 Hz, wall clock) once the first 2 s window is
    # full. How many ticks fit in the run depends on how soon this machine started the monitor
    # and how promptly it ran it, so the figures are checked against the monitor's own count:
    # it reports on /diagnostics at every tick, and each report with figures (OK) counted one
    # more published, the others none; the logger recorded every one it counted.
    assert len(received) >= 3, len(received)
    span_s = (received[-1][0] - received[0][0]) * 1e-9
    print(f'{len(received)} figures over {span_s:.1f} s of receive times')
    key = interface.published_count_key(interface.MONITOR_METRICS)
    counted = [int(report[key]) for report in reports if key in report]
    assert counted and counted == list(range(counted[0], counted[0] + len(counted))), counted
    summary = yaml.safe_load((recorded_run / 'bag_summary.yaml').read_text())
    metrics_stats = summary['topics'][interface.resolve(NS, interface.MONITOR_METRICS)]
    assert (metrics_stats['lost'], metrics_stats['publisher_counter_gap']) == (0, 0), metrics_stats
    live = [message for _, message in received]
    newest = live[-1]
    table = {status.name: {item.key: item.value for item in status.values} for status in newest.status}
    window = table['spread']
    end_ns = int(window['window_end_ns'])
    assert end_ns == newest.header.stamp.sec * 10**9 + newest.header.stamp.nanosec
    # The same window means the same samples and the same phase reference: a monitor whose
    # joint-state ring did not cover the window (its reader matched after the IMUs' on a busy
    # machine) took the speed from the fundamental, and so does the offline run then.
    same_reference = [] if window['speed_source'] == 'shafts/joint_states' else ['--no-joint-states']
    result = subprocess.run([VIBSEP, 'monitor', str(bag), '--json', '--at', f'{end_ns * 1e-9:.9f}',
                             *same_reference], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    offline = json.loads(result.stdout)
    assert offline['window'] == {'end_ns': end_ns, 'samples': int(window['samples']),
                                 'rate_hz': float(window['rate_hz']), 'speed_source': window['speed_source']}
    assert list(offline['sensors']) == list(interface.DEFAULT_SENSOR_NAMES)
    # The same samples through the same code (window_figures): equal but for the rounding of a
    # float's repr in the message (17 digits) and summation order.
    rtol = 1e-12
    worst = 0.0
    for name, figures in offline['sensors'].items():
        for key in FIGURE_KEYS:
            assert_allclose(figures[key], float(table[name][key]), rtol=rtol, err_msg=f'{name} {key}')
            worst = max(worst, abs(figures[key] / float(table[name][key]) - 1))
    assert_allclose(offline['speed_rpm'], float(window['speed_rpm']), rtol=rtol)
    for key in FIGURE_KEYS:
        assert_allclose(offline['spread'][key], float(window[key]), rtol=rtol, err_msg=f'spread {key}')
    print(f'live vs offline figures of the window ending at {end_ns * 1e-9:.3f} s '
          f'(speed from {window["speed_source"]}): largest relative difference {worst:.2e}')


def _deviation(probe):
    messages = probe.received['deviation']
    if not messages:
        return None
    return {status.name: (status.level, {item.key: float(item.value) for item in status.values})
            for status in messages[-1].status}


def _deviation_status(probe):
    for array in reversed(probe.received[interface.DIAGNOSTICS]):
        for status in array.status:
            if status.name == f'{NS}/{interface.MONITOR_NODE}/deviation':
                return status
    return None


def test_a_twin_following_a_machine_reports_its_weaker_exciters(domain_id, tmp_path):
    domain = domain_id
    machine = Twin(tmp_path / 'machine.log', '--namespace', MACHINE, '--no-monitor', domain_id=domain)
    follower = Twin(tmp_path / 'follower.log', '--namespace', NS, '--follow', MACHINE, domain_id=domain)
    probe = Probe(domain, NS)
    probe.received['deviation'] = []
    probe.node.create_subscription(DiagnosticArray, interface.MONITOR_DEVIATION,
                                   probe.received['deviation'].append, profiles.METRICS_QOS)
    try:
        probe.wait_for_twin()
        # Healthy machine: the twin runs at its speed and its figures agree with it.
        probe.spin_until(lambda: _deviation(probe) is not None and all(
            abs(values['stroke_fraction']) < 0.02 and abs(values['speed_rpm']) < 1.0
            for _, values in _deviation(probe).values()), 120, 'twin and machine agreeing')
        assert all(level == DiagnosticStatus.OK for level, _ in _deviation(probe).values())
        result = subprocess.run([VIBSEP_ROS, '--namespace', MACHINE, 'set', 'simulator',
                                 'model.unbalance_factors', f'{WEAK_UNBALANCE},{WEAK_UNBALANCE}'],
                                env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stdout + result.stderr
        probe.received[interface.DIAGNOSTICS].clear()
        probe.spin_until(lambda: _deviation_status(probe) is not None
                         and _deviation_status(probe).level == DiagnosticStatus.WARN
                         and 'stroke' in _deviation_status(probe).message, 60, 'the deviation WARN')
        # Once the transient has left the window the stroke is 15 % short at every corner.
        probe.spin_until(lambda: all(
            abs(values['stroke_fraction'] - (WEAK_UNBALANCE - 1)) < 0.01
            for _, values in _deviation(probe).values()), 60, 'the steady deviation')
        assert all(level == DiagnosticStatus.WARN for level, _ in _deviation(probe).values())
        print('deviation (measured - twin):', {name: round(values['stroke_fraction'], 4)
                                              for name, (_, values) in _deviation(probe).items()})
    finally:
        probe.close()
        for twin in (follower, machine):
            twin.kill()
    assert follower.started_pid('monitor') is not None and machine.started_pid('monitor') is None
