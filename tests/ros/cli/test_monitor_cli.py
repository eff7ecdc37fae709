"""``vibsep monitor BAG``: figures from bags written by the project's BagWriter and by rosbags."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import imu_signals
import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vibsep_core.figures import FIGURE_KEYS
from vibsep_core.params import DEFAULT_PARAMS_PATH
from vibsep_ros.analysis.figures import SensorDataError
from vibsep_ros.bag.sensor_data import read_sensor_recording
from vibsep_ros.bag.windows import MARGIN_S, iter_bag_windows
from vibsep_ros.bag.writer import BagWriter

VIBSEP = shutil.which('vibsep') or str(Path(sys.executable).with_name('vibsep'))
RECEIVE_DELAY_NS = 150_000  # receive time after the stamp, as a recorder sees it


def run_vibsep(*args, timeout=120):
    return subprocess.run([VIBSEP, *args], capture_output=True, text=True, timeout=timeout, check=False)


def _imu_topic(namespace, name):
    return f'{namespace}/sensors/{name}/imu'


def write_project_bag(path, data, namespace, *, samples=None, joints=False, joints_until=None):
    """The twin's logger format (vibsep_ros.bag.writer), messages serialized by rclpy; joint
    states (when ``joints``: True the geared shafts of the run, or a function ``(data, k)`` of
    the message) at the samples before ``joints_until``."""
    joint_message = joints if callable(joints) else imu_signals.joint_message
    samples = range(len(data.stamps_ns)) if samples is None else samples
    joints_until = len(data.stamps_ns) if joints_until is None else joints_until
    with BagWriter(path, fsync=False) as writer:
        for name in data.names:
            writer.add_topic(_imu_topic(namespace, name), 'sensor_msgs/msg/Imu')
        if joints:
            writer.add_topic(f'{namespace}/shafts/joint_states', 'sensor_msgs/msg/JointState')
        for k in samples:
            log_time = int(data.stamps_ns[k]) + RECEIVE_DELAY_NS
            for sensor, name in enumerate(data.names):
                writer.write(_imu_topic(namespace, name),
                             serialize_message(imu_signals.imu_message(data, k, sensor)), log_time)
            if joints and k < joints_until:
                writer.write(f'{namespace}/shafts/joint_states',
                             serialize_message(joint_message(data, k)), log_time)
    return path


def write_rosbags_bag(path, data, namespace):
    """An independent writer: rosbags' rosbag2 MCAP storage and CDR serializer."""
    store = get_typestore(Stores.ROS2_JAZZY)
    Imu, Header, Time = (store.types[name] for name in (
        'sensor_msgs/msg/Imu', 'std_msgs/msg/Header', 'builtin_interfaces/msg/Time'))
    Quaternion, Vector3 = store.types['geometry_msgs/msg/Quaternion'], store.types['geometry_msgs/msg/Vector3']
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = [writer.add_connection(_imu_topic(namespace, name), Imu.__msgtype__, typestore=store)
                       for name in data.names]
        for k, stamp in enumerate(data.stamps_ns):
            for sensor, connection in enumerate(connections):
                message = Imu(
                    header=Header(stamp=Time(sec=int(stamp) // 10**9, nanosec=int(stamp) % 10**9),
                                  frame_id=f'vibsep/{data.names[sensor]}'),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=no_orientation,
                    angular_velocity=Vector3(*map(float, data.angular_velocity[k, sensor])),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=Vector3(*map(float, data.linear_acceleration[k, sensor])),
                    linear_acceleration_covariance=np.zeros(9))
                writer.write(connection, int(stamp) + RECEIVE_DELAY_NS,
                             store.serialize_cdr(message, Imu.__msgtype__))
    return path


def assert_json_figures(printed, expected, tolerance=1e-6, *, data=None, end=None, with_shaft=False):
    """The printed figures equal ``expected``; with ``data``, the window is the one of samples
    ``[:end]`` with the speed from the joint states or the fundamental as ``with_shaft`` says."""
    result = json.loads(printed)
    assert set(result) == {'speed_rpm', 'sensors', 'spread', 'window'}
    if data is not None:
        stop = len(data.stamps_ns) if end is None else end
        assert result['window'] == {
            'end_ns': int(data.stamps_ns[stop - 1]), 'samples': round(imu_signals.WINDOW_S * data.rate),
            'rate_hz': pytest.approx(data.rate, rel=1e-9),
            'speed_source': 'shafts/joint_states' if with_shaft else 'fundamental'}
    assert list(result['sensors']) == list(expected.sensors)
    assert_allclose(result['speed_rpm'], expected.speed_rpm, rtol=tolerance)
    for name, point in expected.sensors.items():
        assert set(result['sensors'][name]) == set(FIGURE_KEYS)
        for key in FIGURE_KEYS:
            assert_allclose(result['sensors'][name][key], getattr(point, key), rtol=tolerance,
                            err_msg=f'{name} {key}')
    for key in FIGURE_KEYS:
        assert_allclose(result['spread'][key], expected.spread[key], rtol=tolerance, err_msg=f'spread {key}')


@pytest.fixture(scope='module')
def data():
    return imu_signals.signals()


@pytest.mark.parametrize('writer, namespace', [(write_project_bag, '/vibsep'),
                                               (write_rosbags_bag, '/plant/screen_2')],
                         ids=['BagWriter', 'rosbags'])
def test_json_figures_equal_the_core_figures_of_the_last_window(tmp_path, data, writer, namespace):
    bag = writer(tmp_path / 'bag', data, namespace)
    result = run_vibsep('monitor', str(bag), '--json')
    assert result.returncode == 0, result.stderr
    assert_json_figures(result.stdout, imu_signals.expected_figures(data), data=data)
    # One .mcap file of the bag reads the same.
    single = run_vibsep('monitor', str(next(Path(bag).glob('*.mcap'))), '--json')
    assert single.returncode == 0, single.stderr
    assert json.loads(single.stdout) == json.loads(result.stdout)


def test_window_at_a_time_with_the_shaft_angle_and_the_text_table(tmp_path, data):
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True)
    end = len(data.stamps_ns) - 300
    at_s = data.stamps_ns[end - 1] * 1e-9
    result = run_vibsep('monitor', str(bag), '--json', '--window', '1.5', '--at', f'{at_s:.9f}')
    assert result.returncode == 0, result.stderr
    assert_json_figures(result.stdout, imu_signals.expected_figures(data, end=end, with_shaft=True, window_s=1.5))
    table = run_vibsep('monitor', str(bag))
    assert table.returncode == 0, table.stderr
    lines = table.stdout.splitlines()
    assert 'from shafts/joint_states' in lines[0]
    assert [line.split()[0] for line in lines[2:7]] == [*data.names, 'spread']
    expected = imu_signals.expected_figures(data, with_shaft=True)
    assert_allclose([float(v) for v in lines[2].split()[1:]],
                    [getattr(expected.sensors['corner_1'], key) for key in FIGURE_KEYS], atol=5e-5)


def test_the_newest_window_ends_at_the_newest_joint_state(tmp_path, data):
    """Joint states at their own rate end a little before the IMUs: the window ends with them."""
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True, joints_until=len(data.stamps_ns) - 2)
    result = run_vibsep('monitor', str(bag), '--json')
    assert result.returncode == 0, result.stderr
    assert_json_figures(result.stdout, imu_signals.expected_figures(data, end=len(data.stamps_ns) - 2,
                                                                   with_shaft=True),
                        data=data, end=len(data.stamps_ns) - 2, with_shaft=True)


def test_without_joint_states_the_speed_comes_from_the_fundamental(tmp_path, data):
    """--no-joint-states computes what the monitor node does with use_joint_states false."""
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True)
    result = run_vibsep('monitor', str(bag), '--json', '--no-joint-states')
    assert result.returncode == 0, result.stderr
    assert_json_figures(result.stdout, imu_signals.expected_figures(data), data=data)


def _bag_without_imu(path, data):
    with BagWriter(path, fsync=False) as writer:
        writer.add_topic('/vibsep/shafts/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(10):
            writer.write('/vibsep/shafts/joint_states', serialize_message(imu_signals.joint_message(data, k)),
                         int(data.stamps_ns[k]))
    return path


def _cut_bag(path, data):
    write_project_bag(path, data, '/vibsep', samples=range(1200))
    mcap = next(Path(path).glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    return path


def _random_file(path, data):
    path.write_bytes(np.random.default_rng(3).bytes(20000))
    return path


def _short_bag(path, data):
    return write_project_bag(path, data, '/vibsep', samples=range(400))


def _gap_bag(path, data):
    return write_project_bag(path, data, '/vibsep', samples=[k for k in range(len(data.stamps_ns)) if k != 2300])


@pytest.mark.parametrize('make, words', [
    (_bag_without_imu, 'no sensor_msgs/msg/Imu topics'),
    (_cut_bag, 'repair'),
    (_random_file, 'random'),
    (_short_bag, 'too short for the window'),
    (_gap_bag, 'non-uniform stamps'),
    (lambda path, data: path / 'absent', 'no .mcap files'),
], ids=['no-imu', 'cut', 'random', 'short', 'gap', 'absent'])
def test_bad_bags_end_with_one_line_and_exit_2(tmp_path, data, make, words):
    bag = make(tmp_path / 'random' if make is _random_file else tmp_path / 'bag', data)
    result = run_vibsep('monitor', str(bag), '--json')
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('vibsep monitor: ') and words in lines[0], lines[0]


def test_bad_arguments_end_with_one_line_and_exit_2(tmp_path, data):
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', samples=range(1200))
    for args in (['--window', '-1'], ['--window', 'nan'], ['--at', '-2'], ['--harmonics', '0'],
                 ['--namespace', '/other']):
        result = run_vibsep('monitor', str(bag), *args)
        assert result.returncode == 2, args
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_reader_names_missing_sensors_and_machines(tmp_path, data):
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', samples=range(100))
    recording = read_sensor_recording(bag)
    assert recording.namespace == '/vibsep'
    assert list(recording.sensors) == list(data.names)
    assert_allclose(recording.sensors['corner_2'].linear_acceleration, data.linear_acceleration[:100, 1], rtol=0)
    assert_allclose(recording.sensors['corner_2'].rate, data.rate, rtol=1e-12)
    with pytest.raises(SensorDataError, match='missing /vibsep/sensors/corner_9/imu'):
        read_sensor_recording(bag, names=['corner_1', 'corner_9'])
    with pytest.raises(SensorDataError, match='fewer than the 500 needed'):
        read_sensor_recording(bag, min_samples=500)
    with pytest.raises(SensorDataError, match='too short for the window'):
        read_sensor_recording(bag, window_s=1.0)


def spec_file(tmp_path, section):
    """The shipped parameter file with a ``spec:`` section."""
    path = tmp_path / 'machine.yaml'
    path.write_text(DEFAULT_PARAMS_PATH.read_text(encoding='utf-8') + '\n' + yaml.safe_dump({'spec': section}),
                    encoding='utf-8')
    return path


def test_config_spec_gives_each_figures_deviation(tmp_path, data):
    """Deviations against 100 (value - nominal) / nominal of the core's figures of the window."""
    expected = imu_signals.expected_figures(data, with_shaft=True)
    section = {'stroke_mm': {'nominal': 2.6, 'warn_pct': 2, 'error_pct': 5},
               'working_angle_deg': {'nominal': 0.0, 'warn_abs': 3, 'error_abs': 6},
               'speed_rpm': {'nominal': 1000, 'warn_pct': 0.5, 'error_pct': 5}}
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True)
    result = run_vibsep('monitor', str(bag), '--json', '--config', str(spec_file(tmp_path, section)))
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    levels = {}
    for name, point in expected.sensors.items():
        found = printed['spec']['sensors'][name]
        assert list(found) == ['stroke_mm', 'working_angle_deg', 'speed_rpm']
        for key in found:
            value, nominal = (point.speed_rpm if key == 'speed_rpm' else getattr(point, key)), section[key]['nominal']
            assert_allclose(found[key]['deviation'], value - nominal, rtol=1e-6, atol=1e-9)
            if nominal:
                assert_allclose(found[key]['deviation_pct'], 100 * (value - nominal) / nominal, rtol=1e-6)
            else:
                assert found[key]['deviation_pct'] is None
        levels[name] = found['stroke_mm']['level']
        assert found['working_angle_deg']['level'] == 'OK'
        # 990.8 rpm: -0.92 %, past WARN at 0.5 %.
        assert found['speed_rpm']['level'] == 'WARN'
    # Strokes 2.537 and 2.684 mm against 2.6: -2.4 % (WARN) and +3.2 % (WARN).
    assert levels == dict.fromkeys(expected.sensors, 'WARN')
    assert printed['spec']['level'] == 'WARN' and 'past WARN' in printed['spec']['reason']
    assert 'exciters' not in printed  # the geared shafts
    table = run_vibsep('monitor', str(bag), '--config', str(spec_file(tmp_path, section)))
    assert table.returncode == 0, table.stderr
    assert 'against the specification' in table.stdout
    assert [line for line in table.stdout.splitlines() if line.startswith('WARN: ')]


@pytest.mark.parametrize('section, words', [
    ({'stroke_mm': {'nominal': 2.6}}, 'spec.stroke_mm: needs a tolerance'),
    ({'g': {'nominal': 2.6, 'warn_pct': 1}}, 'spec.g: unknown figure'),
])
def test_a_bad_spec_ends_with_one_line_and_exit_2(tmp_path, data, section, words):
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', samples=range(1200))
    result = run_vibsep('monitor', str(bag), '--config', str(spec_file(tmp_path, section)))
    assert result.returncode == 2
    assert result.stderr.strip() == result.stderr.strip().splitlines()[0]
    assert result.stderr.startswith(f'vibsep monitor: --config: {words}'), result.stderr


@pytest.mark.parametrize('slip', [0.0, 3.0], ids=['locked', 'slipping'])
def test_bag_of_self_synchronised_exciters_gives_their_phase(tmp_path, data, slip):
    """Shaft 2 behind shaft 1 by 0.7 rad + slip t: the phase, drift and speeds printed are those."""
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=imu_signals.exciter_joints(0.7, slip))
    result = run_vibsep('monitor', str(bag), '--json')
    assert result.returncode == 0, result.stderr
    exciters = json.loads(result.stdout)['exciters']
    window = slice(len(data.stamps_ns) - round(imu_signals.WINDOW_S * data.rate), len(data.stamps_ns))
    speed_rpm = data.shaft_speed[window].mean() * 60 / (2 * math.pi)
    assert_allclose(exciters['phase_drift_rad_s'], slip, atol=1e-6)
    assert_allclose(exciters['shaft_1_speed_rpm'], speed_rpm, rtol=1e-9)
    assert_allclose(exciters['shaft_2_speed_rpm'], speed_rpm - slip * 60 / (2 * math.pi), rtol=1e-9)
    assert exciters['locked'] is (slip == 0)
    if slip == 0:
        assert_allclose(exciters['phase_difference_rad'], 0.7, atol=1e-9)
        assert 0 < exciters['implied_working_angle_deg'] < 90
    else:
        assert exciters['implied_working_angle_deg'] is None and 'losing step' in exciters['message']
    table = run_vibsep('monitor', str(bag))
    assert table.stdout.splitlines()[-1].startswith('OK: exciters locked' if slip == 0 else 'WARN: exciters losing')


def test_every_on_a_bag_gives_each_windows_figures_in_bounded_memory(tmp_path, data):
    """Windows ending every 0.5 s from 2 s after the first sample: each row is the core's figures
    of the samples up to that end; no window holds more than its length and the margin."""
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=imu_signals.exciter_joints(0.7, 0.0))
    every, window_s = 0.5, imu_signals.WINDOW_S
    held = [max(series.stamps_ns.size for series in window.recording.sensors.values())
            for window in iter_bag_windows(bag, every, window_s)]
    assert max(held) <= round((window_s + MARGIN_S) * data.rate) + 1
    csv_path, plot = tmp_path / 'trend.csv', tmp_path / 'trend.svg'
    result = run_vibsep('monitor', str(bag), '--every', str(every), '--json', '--csv', str(csv_path),
                        '--plot', str(plot))
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    first = int(data.stamps_ns[0])
    ends = [first + round((window_s + k * every) * 1e9) for k in range(len(rows))]
    assert len(rows) == len(held) == int((data.stamps_ns[-1] - first) * 1e-9 // every) - 3  # (5 s - 2 s) / 0.5 s
    for row, end in zip(rows, ends, strict=True):
        stop = int(np.searchsorted(data.stamps_ns, end, side='right'))
        assert row['window']['end_ns'] == int(data.stamps_ns[stop - 1])
        expected = imu_signals.expected_figures(data, end=stop, with_shaft=True)
        for name, point in expected.sensors.items():
            assert_allclose(row['sensors'][name]['stroke_mm'], point.stroke_mm, rtol=1e-6)
        assert_allclose(row['exciters']['phase_difference_rad'], 0.7, atol=1e-9)
    header = csv_path.read_text(encoding='utf-8').splitlines()[0].split(',')
    assert 'exciters.phase_difference_rad' in header and 'corner_4.stroke_mm' in header
    assert plot.read_text(encoding='utf-8').startswith('<svg') and 'phase difference, rad' in plot.read_text()


def test_every_on_a_bag_with_a_spec_gives_the_deviations(tmp_path, data):
    bag = write_project_bag(tmp_path / 'bag', data, '/vibsep', samples=range(len(data.stamps_ns) - 1800,
                                                                            len(data.stamps_ns)))
    section = {'stroke_mm': {'nominal': 2.6, 'warn_pct': 10, 'error_pct': 25}}
    result = run_vibsep('monitor', str(bag), '--every', '1', '--json', '--config', str(spec_file(tmp_path, section)))
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert rows
    for row in rows:
        for name, values in row['sensors'].items():
            assert_allclose(row['spec']['deviation_pct'][name]['stroke_mm'], 100 * (values['stroke_mm'] - 2.6) / 2.6,
                            rtol=1e-9)
        assert row['spec']['level'] == 'OK' and 'exciters' not in row
    text = run_vibsep('monitor', str(bag), '--every', '1', '--config', str(spec_file(tmp_path, section)))
    assert text.stdout.splitlines()[0].split()[-2:] == ['spec', 'notes']
    short = run_vibsep('monitor', str(bag), '--every', '1', '--window', '10')
    assert short.returncode == 2 and 'no whole window of --window 10 s' in short.stderr
