"""Monitor node over real DDS in a private context: synthetic IMU streams in, figures out."""

import functools
import math

import imu_signals
import node_waits
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.testing import assert_allclose
from rclpy.node import Node
from rclpy.parameter import Parameter

from vibsep_core.figures import FIGURE_KEYS
from vibsep_core.params import DEFAULT_PARAMS_PATH
from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.monitor import MonitorNode, deviation_level

TWIN = '/monitortest'
MACHINE = '/measured'
BATCH = 100  # samples per sensor published before waiting for the node to have them

spin_until = functools.partial(node_waits.spin_until, timeout=30.0)


class Feeder:
    """Publishes a machine's IMU (and joint-state) samples in its namespace."""

    def __init__(self, context, add, namespace):
        self.node = add(Node('feeder', namespace=namespace, context=context))
        self.imu = [self.node.create_publisher(profiles.SENSOR_TOPICS[interface.sensor_topic(name)][0],
                                               interface.sensor_topic(name), profiles.SENSOR_QOS)
                    for name in interface.DEFAULT_SENSOR_NAMES]
        self.joints = self.node.create_publisher(profiles.TOPICS[interface.JOINT_STATES][0],
                                                 interface.JOINT_STATES, profiles.STATE_QOS)
        self.sent = 0

    def publish(self, executor, monitor, data, samples, *, joints=False):
        """Publish ``samples`` (a range) of every sensor, in batches the monitor has received
        before the next (the QoS history is 250 deep: nothing is dropped); ``joints``: also the
        joint states (True: the geared shafts of the run; a function ``(data, k)``: its message)."""
        joint_message = joints if callable(joints) else imu_signals.joint_message
        label = self.node.get_namespace()
        samples = list(samples)
        streams = [*interface.DEFAULT_SENSOR_NAMES] + ([interface.JOINT_STATES] if joints else [])
        for start in range(0, len(samples), BATCH):
            batch = samples[start:start + BATCH]
            for k in batch:
                for sensor, publisher in enumerate(self.imu):
                    publisher.publish(imu_signals.imu_message(data, k, sensor))
                if joints:
                    self.joints.publish(joint_message(data, k))
            self.sent += len(batch)
            spin_until(executor, lambda: min(monitor.received()[label][name] for name in streams)
                       >= self.sent, what=f'{self.sent} messages per stream at the monitor')


class Outputs:
    def __init__(self, context, add, namespace):
        self.node = add(Node('outputs', namespace=namespace, context=context))
        self.received = {}
        for name in (*profiles.MONITOR_TOPICS, interface.DIAGNOSTICS):
            self.received[name] = []
            self.node.create_subscription(DiagnosticArray, name, self.received[name].append,
                                          profiles.METRICS_QOS)

    def metrics_ending_at(self, topic, end_ns):
        return [m for m in self.received[topic] if conversions.ns_from_stamp(m.header.stamp) == end_ns]

    def monitor_status(self, suffix=''):
        for array in reversed(self.received[interface.DIAGNOSTICS]):
            for status in array.status:
                if status.name == TWIN + '/' + interface.MONITOR_NODE + suffix:
                    return status
        return None


def values(array):
    """``{status name: {key: value}}`` of a DiagnosticArray."""
    return {status.name: {item.key: item.value for item in status.values} for status in array.status}


def make_monitor(context, add, **parameters):
    overrides = [Parameter(name, value=value) for name, value in
                 {'rate': 5.0, 'stale_timeout': 600.0, **parameters}.items()]
    return add(MonitorNode(namespace=TWIN, context=context, parameter_overrides=overrides))


def assert_figures_equal(published, expected, tolerance=1e-6):
    table = values(published)
    for name, point in expected.sensors.items():
        for key in ('speed_rpm', *FIGURE_KEYS):
            assert_allclose(float(table[name][key]), getattr(point, key), rtol=tolerance, atol=0,
                            err_msg=f'{name} {key}')
    for key in FIGURE_KEYS:
        assert_allclose(float(table['spread'][key]), expected.spread[key], rtol=tolerance, atol=0,
                        err_msg=f'spread {key}')


@pytest.mark.parametrize('joints', [False, True], ids=['speed-from-fundamental', 'shaft-angle'])
def test_metrics_equal_the_core_figures_of_the_same_window(ros, joints):
    context, executor, add = ros
    data = imu_signals.signals()
    monitor = make_monitor(context, add)
    feeder, outputs = Feeder(context, add, TWIN), Outputs(context, add, TWIN)
    spin_until(executor, lambda: feeder.imu[0].get_subscription_count() > 0, what='discovery')
    # 3 s of samples: the ring holds the last window and more, the first second is overwritten.
    feeder.publish(executor, monitor, data, range(len(data.stamps_ns) - 1500, len(data.stamps_ns)),
                   joints=joints)
    end_ns = int(data.stamps_ns[-1])
    spin_until(executor, lambda: outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns),
               what='metrics of the last window')
    published = outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns)[-1]
    expected = imu_signals.expected_figures(data, with_shaft=joints)
    assert_figures_equal(published, expected)
    table = values(published)
    assert table['corner_1']['speed_source'] == ('shafts/joint_states' if joints else 'fundamental')
    assert int(table['corner_1']['samples']) == round(imu_signals.WINDOW_S * data.rate)
    spin_until(executor, lambda: outputs.monitor_status() is not None
               and outputs.monitor_status().level == DiagnosticStatus.OK, what='OK on /diagnostics')


def test_missing_then_stale_streams_are_warned_and_bad_parameters_refused(ros):
    context, executor, add = ros
    data = imu_signals.signals()
    monitor = make_monitor(context, add, stale_timeout=0.5)
    feeder, outputs = Feeder(context, add, TWIN), Outputs(context, add, TWIN)
    spin_until(executor, lambda: outputs.monitor_status() is not None, what='first /diagnostics')
    status = outputs.monitor_status()
    assert status.level == DiagnosticStatus.WARN
    assert f'no samples on {TWIN}/sensors/corner_1/imu' in status.message
    feeder.publish(executor, monitor, data, range(1000, 2000))
    # Nothing more is published: the streams go stale after stale_timeout.
    spin_until(executor, lambda: 'stale' in outputs.monitor_status().message, what='stale warning')
    assert outputs.monitor_status().level == DiagnosticStatus.WARN
    for name, value in (('window_s', -1.0), ('rate', 0.0), ('stroke_warn_fraction', 0.5),
                        ('angle_warn_deg', 7.0), ('sensor_names', ['a'])):
        result = monitor.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert result.reason
    assert monitor.set_parameters([Parameter('window_s', value=1.0)])[0].successful
    assert monitor.get_parameter('window_s').value == 1.0


@pytest.mark.parametrize('fraction, angle, level', [
    (0.05, 1.0, DiagnosticStatus.OK), (-0.15, 0.0, DiagnosticStatus.WARN),
    (0.25, 0.0, DiagnosticStatus.ERROR), (0.0, 4.0, DiagnosticStatus.WARN),
    (0.0, -6.5, DiagnosticStatus.ERROR), (-0.12, 6.5, DiagnosticStatus.ERROR),
    (math.nan, math.nan, DiagnosticStatus.OK)])
def test_deviation_levels_follow_the_thresholds(fraction, angle, level):
    limits = {'stroke_warn_fraction': 0.10, 'stroke_error_fraction': 0.20,
              'angle_warn_deg': 3.0, 'angle_error_deg': 6.0}
    found, reason = deviation_level('corner_1', fraction, angle, limits)
    assert found == level
    assert (reason is None) == (level == DiagnosticStatus.OK)


def test_follow_mode_publishes_measured_minus_twin_and_warns(ros):
    """The measured machine's exciters are weaker (unbalance 0.85): stroke 15 % below the twin's."""
    context, executor, add = ros
    twin_data, machine_data = imu_signals.signals(), imu_signals.signals(unbalance_factors=(0.85, 0.85))
    monitor = make_monitor(context, add, source_namespace=MACHINE)
    assert monitor.following
    twin_feeder, machine_feeder = Feeder(context, add, TWIN), Feeder(context, add, MACHINE)
    outputs = Outputs(context, add, TWIN)
    samples = range(len(twin_data.stamps_ns) - 1100, len(twin_data.stamps_ns))
    spin_until(executor, lambda: machine_feeder.imu[0].get_subscription_count() > 0, what='discovery')
    machine_feeder.publish(executor, monitor, machine_data, samples)
    twin_feeder.publish(executor, monitor, twin_data, samples)
    end_ns = int(twin_data.stamps_ns[-1])
    spin_until(executor, lambda: all(outputs.metrics_ending_at(topic, end_ns) for topic in profiles.MONITOR_TOPICS),
               what='metrics, twin metrics and deviation of the last window')
    # The first deviation of that window may come from a tick before the twin's last samples
    # were drained: the next one is of both complete windows.
    seen = len(outputs.metrics_ending_at(interface.MONITOR_DEVIATION, end_ns))
    spin_until(executor, lambda: len(outputs.metrics_ending_at(interface.MONITOR_DEVIATION, end_ns)) > seen,
               what='a deviation of both complete windows')
    measured = imu_signals.expected_figures(machine_data)
    twin = imu_signals.expected_figures(twin_data)
    assert_figures_equal(outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns)[-1], measured)
    assert_figures_equal(outputs.metrics_ending_at(interface.MONITOR_TWIN_METRICS, end_ns)[-1], twin)
    deviation = outputs.metrics_ending_at(interface.MONITOR_DEVIATION, end_ns)[-1]
    for status in deviation.status:
        table = {item.key: float(item.value) for item in status.values}
        point, reference = measured.sensors[status.name], twin.sensors[status.name]
        for key in FIGURE_KEYS:
            assert_allclose(table[key], getattr(point, key) - getattr(reference, key), rtol=1e-6,
                            atol=1e-12, err_msg=f'{status.name} {key}')
        # The exciters' force scales with y_d: the stroke far above resonance too.
        assert_allclose(table['stroke_fraction'], -0.15, atol=0.01)
        assert status.level == DiagnosticStatus.WARN
    # Earlier ticks (before the twin's window was full) said why there was no deviation yet.
    spin_until(executor, lambda: 'stroke' in outputs.monitor_status('/deviation').message,
               what='the deviation of the stroke on /diagnostics')
    status = outputs.monitor_status('/deviation')
    assert status.level == DiagnosticStatus.WARN
    assert 'past WARN at 10 %' in status.message


def spec_file(tmp_path, section):
    """The shipped parameter file with a ``spec:`` section."""
    path = tmp_path / 'machine.yaml'
    path.write_text(DEFAULT_PARAMS_PATH.read_text(encoding='utf-8') + '\n' + yaml.safe_dump({'spec': section}),
                    encoding='utf-8')
    return path


def test_figures_against_the_specification(ros, tmp_path):
    """Nominal stroke 15 % above the largest sensor's (WARN past 10 %), speed at the machine's: each
    sensor's deviation is 100 (value - nominal) / nominal of the core's figures."""
    context, executor, add = ros
    data = imu_signals.signals()
    expected = imu_signals.expected_figures(data)
    stroke = max(point.stroke_mm for point in expected.sensors.values())  # 2.54 .. 2.68 mm
    section = {'stroke_mm': {'nominal': round(1.15 * stroke, 3), 'warn_pct': 10, 'error_pct': 25},
               'speed_rpm': {'nominal': round(expected.speed_rpm), 'warn_pct': 2, 'error_pct': 5}}
    monitor = make_monitor(context, add, params_file=str(spec_file(tmp_path, section)))
    feeder, outputs = Feeder(context, add, TWIN), Outputs(context, add, TWIN)
    spin_until(executor, lambda: feeder.imu[0].get_subscription_count() > 0, what='discovery')
    feeder.publish(executor, monitor, data, range(len(data.stamps_ns) - 1100, len(data.stamps_ns)))
    end_ns = int(data.stamps_ns[-1])
    spin_until(executor, lambda: outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns), what='metrics')
    published = outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns)[-1]
    table, levels = values(published), {status.name: status.level for status in published.status}
    for name, point in expected.sensors.items():
        nominal = section['stroke_mm']['nominal']
        assert_allclose(float(table[name]['deviation_pct/stroke_mm']), 100 * (point.stroke_mm - nominal) / nominal,
                        rtol=1e-5)
        assert_allclose(float(table[name]['nominal/stroke_mm']), nominal, rtol=1e-12)
        assert table[name]['level/stroke_mm'] == 'WARN' and table[name]['level/speed_rpm'] == 'OK'
        assert levels[name] == DiagnosticStatus.WARN
    spin_until(executor, lambda: outputs.monitor_status('/spec') is not None, what='the spec on /diagnostics')
    status = outputs.monitor_status('/spec')
    assert status.level == DiagnosticStatus.WARN
    assert 'stroke_mm' in status.message and 'past WARN at \u00b110 %' in status.message
    assert {item.key: item.value for item in status.values}['figure'] == 'stroke_mm'


def test_a_bad_specification_stops_the_node_naming_the_field(ros, tmp_path):
    context, _, add = ros
    path = spec_file(tmp_path, {'stroke_mm': {'nominal': 8, 'warn_pct': 30, 'error_pct': 20}})
    with pytest.raises(ValueError, match=r'params_file: spec\.stroke_mm: the WARN band'):
        make_monitor(context, add, params_file=str(path))


@pytest.mark.parametrize(('slip', 'level'), [(0.0, DiagnosticStatus.OK), (2.0, DiagnosticStatus.WARN)],
                         ids=['locked', 'losing-step'])
def test_exciters_phase_and_losing_step(ros, slip, level):
    context, executor, add = ros
    data = imu_signals.signals()
    delta_0 = 0.6
    monitor = make_monitor(context, add)
    feeder, outputs = Feeder(context, add, TWIN), Outputs(context, add, TWIN)
    spin_until(executor, lambda: feeder.imu[0].get_subscription_count() > 0, what='discovery')
    feeder.publish(executor, monitor, data, range(len(data.stamps_ns) - 1100, len(data.stamps_ns)),
                   joints=imu_signals.exciter_joints(delta_0, slip))
    end_ns = int(data.stamps_ns[-1])
    spin_until(executor, lambda: outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns), what='metrics')
    published = outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns)[-1]
    exciters = values(published)['exciters']
    assert_allclose(float(exciters['phase_drift_rad_s']), slip, atol=1e-6)
    speed_rpm = data.shaft_speed[-1000:].mean() * 60 / (2 * math.pi)
    assert_allclose(float(exciters['shaft_2_speed_rpm']), speed_rpm - slip * 60 / (2 * math.pi), rtol=1e-3)
    assert exciters['locked'] == ('true' if slip == 0 else 'false')
    if slip == 0:
        assert_allclose(float(exciters['phase_difference_rad']), delta_0, atol=1e-9)
        assert 0 < float(exciters['implied_working_angle_deg']) < 90
    else:
        assert exciters['implied_working_angle_deg'] == 'nan'
    spin_until(executor, lambda: outputs.monitor_status('/exciters') is not None, what='exciters on /diagnostics')
    status = outputs.monitor_status('/exciters')
    assert status.level == level
    assert ('losing step' in status.message) == (slip != 0)


def test_geared_joint_states_report_no_exciters(ros):
    context, executor, add = ros
    data = imu_signals.signals()
    monitor = make_monitor(context, add)
    feeder, outputs = Feeder(context, add, TWIN), Outputs(context, add, TWIN)
    spin_until(executor, lambda: feeder.imu[0].get_subscription_count() > 0, what='discovery')
    feeder.publish(executor, monitor, data, range(len(data.stamps_ns) - 1100, len(data.stamps_ns)), joints=True)
    end_ns = int(data.stamps_ns[-1])
    spin_until(executor, lambda: outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns), what='metrics')
    assert 'exciters' not in values(outputs.metrics_ending_at(interface.MONITOR_METRICS, end_ns)[-1])
    assert outputs.monitor_status('/exciters') is None
