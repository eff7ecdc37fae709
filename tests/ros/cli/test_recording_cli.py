"""A plant's recordings through the commands: ``vibsep monitor / diagnose REC --channels MAP`` and
``vibsep bag import``.

The recordings are written here from the model's virtual sensors (``imu_signals``) as a data
logger would: CSV and WAV (int16, float32), each sensor's axes permuted and signs flipped, units
m/s^2, g and mV at 100 mV/g, a 5 V tachometer pulse once per revolution of shaft 1. Through their
channel map they must give the figures and the diagnosis of a bag of the same signals (written by
the project's BagWriter, as in test_monitor_cli), within what the file's rounding and the pulses'
interpolated angle allow; a bag imported from one must open with rosbags, replay, and give
exactly the recording's figures.
"""

import json
import math
import os
import subprocess
import sys
import time
import wave
import xml.etree.ElementTree as ElementTree

import imu_signals
import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from test_diagnose_cli import _signals as diagnosis_signals
from test_monitor_cli import VIBSEP, run_vibsep, write_project_bag

from vibsep_ros.bag.importer import imu_messages, joint_state_encoder, joint_state_message

G = 9.80665
PULSE_WIDTH = 0.5  # rad; the pulse crosses 2.5 V rising at phi_d = 0 (mod 2 pi)
#: Per corner: (sensor axis with sign, unit) of the file's three channels a, b, c.
LAYOUT = {1: (('Y', 'm/s2'), ('-X', 'g'), ('Z', 'mV')),
          2: (('-Z', 'g'), ('X', 'm/s2'), ('-Y', 'mV')),
          3: (('X', 'mV'), ('-Y', 'm/s2'), ('Z', 'g')),
          4: (('Z', 'm/s2'), ('Y', 'g'), ('-X', 'mV'))}
#: WAV full scale per unit (6 g) and of the tach (10 V).
FULL_SCALE = {'m/s2': 6 * G, 'g': 6.0, 'mV': 600.0}
TACH_FULL_SCALE = 10.0


def _channel_values(data, corner, axis, unit):
    """What a logger's channel reading ``axis`` (sign first) of ``corner`` holds, in ``unit``."""
    sign = -1.0 if axis.startswith('-') else 1.0
    value = sign * data.linear_acceleration[:, corner - 1, 'XYZ'.index(axis[-1])]
    return {'m/s2': value, 'g': value / G, 'mV': value / G * 100.0}[unit]


def _tach(angle, pulse_angle=0.0):
    centre = pulse_angle + PULSE_WIDTH * math.sqrt(2 * math.log(2))
    offset = np.angle(np.exp(1j * (angle - centre)))
    return 5.0 * np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2))


def write_recording(directory, data, kind, *, tach=True, clip=None, pulse_angle=0.0):
    """A recording of ``data`` as ``kind`` ('csv', 'int16', 'float32') and its channel map;
    ``clip``: a channel name whose samples past a fifth of full scale are saturated;
    ``pulse_angle``: the shaft angle of the tachometer's pulse, rad."""
    columns, channels = [], {}
    for corner, layout in LAYOUT.items():
        for letter, (axis, unit) in zip('abc', layout, strict=True):
            name = f'c{corner}{letter}'
            columns.append((name, _channel_values(data, corner, axis, unit), FULL_SCALE[unit]))
            channels[name if kind == 'csv' else len(channels)] = {
                'corner': corner, 'axis': axis, 'unit': unit,
                **({'sensitivity_mV_per_g': 100} if unit == 'mV' else {}),
                **({} if kind == 'csv' else {'full_scale': FULL_SCALE[unit]})}
    mapping = {'sample_rate_hz': data.rate, 'channels': channels}
    if tach == 'rpm':
        columns.append(('rpm', data.shaft_speed * 30 / math.pi, 2000.0))
        mapping['speed'] = {'channel': 'rpm' if kind == 'csv' else len(columns) - 1, 'kind': 'rpm',
                            **({} if kind == 'csv' else {'full_scale': 2000.0})}
    elif tach:
        key = 'tach' if kind == 'csv' else len(columns)
        columns.append(('tach', _tach(data.shaft_angle, pulse_angle), TACH_FULL_SCALE))
        mapping['speed'] = {'channel': key, 'kind': 'pulse',
                            **({} if kind == 'csv' else {'full_scale': TACH_FULL_SCALE})}
    if kind == 'csv':
        columns.append(('temperature', np.full(len(data.stamps_ns), 21.5), 1.0))
        mapping['ignore'] = ['temperature']
        path = directory / f'{kind}.csv'
        header = ','.join(name for name, _, _ in columns)
        np.savetxt(path, np.column_stack([values for _, values, _ in columns]), fmt='%.9g', delimiter=',',
                   header=header, comments='')
    else:
        scaled = np.column_stack([values / scale for _, values, scale in columns])
        if clip is not None:
            index = [name for name, _, _ in columns].index(clip)
            scaled[:, index] = np.clip(scaled[:, index] * 5, -1.0, 1.0)
        path = directory / f'{kind}.wav'
        if kind == 'int16':
            samples = np.clip(np.round(scaled * 32768), -32768, 32767).astype('<i2')
            with wave.open(str(path), 'wb') as stream:
                stream.setnchannels(samples.shape[1])
                stream.setsampwidth(2)
                stream.setframerate(round(data.rate))
                stream.writeframes(samples.tobytes())
        else:
            from scipy.io import wavfile
            wavfile.write(path, round(data.rate), scaled.astype(np.float32))
    map_path = directory / f'{kind}.yaml'
    map_path.write_text(yaml.safe_dump(mapping))
    return path, map_path


@pytest.fixture(scope='module')
def data():
    return imu_signals.signals()


@pytest.fixture(scope='module')
def bags(data, tmp_path_factory):
    """The same signals as the twin's bags, with and without joint states."""
    directory = tmp_path_factory.mktemp('bags')
    return {True: write_project_bag(directory / 'joints', data, '/vibsep', joints=True),
            False: write_project_bag(directory / 'plain', data, '/vibsep')}


@pytest.fixture(scope='module')
def recordings(data, tmp_path_factory):
    """Recordings of the signals: kind -> tach -> (file, map)."""
    directory = tmp_path_factory.mktemp('recordings')
    made = {}
    for kind in ('csv', 'int16', 'float32'):
        for tach in (False, True):
            sub = directory / f'{kind}_{tach}'
            sub.mkdir()
            made[kind, tach] = write_recording(sub, data, kind, tach=tach)
    return made


def monitor_json(*args):
    result = run_vibsep('monitor', *map(str, args), '--json')
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


#: Relative agreement of the figures with the bag's: CSV 9 digits; int16 half a step of 6 g
#: (9e-4 m/s^2 against ~14 m/s^2 of acceleration, averaged over a window of 1000 samples);
#: float32 2^-24. With the tach the pulses' interpolated angle (a few mrad against the simulated
#: phi_d, tests/core/test_recordings.py) adds 2e-4 of the stroke: 1e-3 as in
#: tests/ros/analysis/test_recording_windows.py.
TOLERANCE = {('csv', False): 1e-6, ('int16', False): 1e-4, ('float32', False): 1e-6,
             ('csv', True): 1e-3, ('int16', True): 1e-3, ('float32', True): 1e-3}


def assert_same_figures(got, want, relative):
    assert set(got['sensors']) == set(want['sensors'])
    assert got['speed_rpm'] == pytest.approx(want['speed_rpm'], rel=relative)
    for name, point in want['sensors'].items():
        other = got['sensors'][name]
        stroke = point['stroke_mm']
        assert other['stroke_mm'] == pytest.approx(stroke, rel=relative), name
        assert other['acceleration_g'] == pytest.approx(point['acceleration_g'], rel=relative), name
        assert other['lateral_mm'] == pytest.approx(point['lateral_mm'], abs=relative * stroke), name
        assert other['working_angle_deg'] == pytest.approx(point['working_angle_deg'],
                                                           abs=math.degrees(relative)), name
        assert other['rectilinearity'] == pytest.approx(point['rectilinearity'], abs=relative), name


@pytest.mark.parametrize('tach', [False, True], ids=['signals', 'tach'])
@pytest.mark.parametrize('kind', ['csv', 'int16', 'float32'])
def test_monitor_of_a_recording_gives_the_bags_figures(recordings, bags, kind, tach):
    """Without the tach the speed comes from the signals (the bag without joint states); with
    it the pulses are the phase reference as joint states are for the bag (over the same window:
    the recording's ends at its last pulse, the bag's is asked for that end with --at)."""
    recording, channel_map = recordings[kind, tach]
    got = monitor_json(recording, '--channels', channel_map)
    assert got['recording'] == {'path': str(recording), 'notes': []}
    at = [] if not tach else ['--at', f'{got["window"]["end_ns"] * 1e-9:.9f}']
    want = monitor_json(bags[tach], *at)
    assert got['window'] == {**want['window'], 'rate_hz': pytest.approx(want['window']['rate_hz'], rel=1e-9)}
    assert got['window']['speed_source'] == ('shafts/joint_states' if tach else 'fundamental')
    assert_same_figures(got, want, TOLERANCE[kind, tach])
    print(f'{kind} tach={tach}: stroke corner_1 {got["sensors"]["corner_1"]["stroke_mm"]:.6f} mm, '
          f'bag {want["sensors"]["corner_1"]["stroke_mm"]:.6f} mm')


def test_the_text_table_names_the_recording_and_the_speed_source(recordings):
    recording, channel_map = recordings['csv', True]
    result = run_vibsep('monitor', str(recording), '--channels', str(channel_map), '--window', '1.5')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f'{recording}: 1.500 s window') and 'from the speed channel' in lines[0]
    assert [line.split()[0] for line in lines[2:7]] == ['corner_1', 'corner_2', 'corner_3', 'corner_4', 'spread']


def test_a_clipped_channel_is_flagged_not_refused(data, tmp_path):
    recording, channel_map = write_recording(tmp_path, data, 'int16', clip='c2b')
    got = monitor_json(recording, '--channels', channel_map)
    assert len(got['recording']['notes']) == 1 and got['recording']['notes'][0].startswith(
        'channel 4 clipped: '), got['recording']
    table = run_vibsep('monitor', str(recording), '--channels', str(channel_map))
    assert table.returncode == 0 and 'note: channel 4 clipped: ' in table.stdout, table.stdout + table.stderr


@pytest.fixture(scope='module')
def faulty(tmp_path_factory):
    """28 s of a machine with spring 3 at 60 %: its recordings (CSV, int16) and its bag."""
    signals = diagnosis_signals((1.0, 1.0, 0.6, 1.0))
    directory = tmp_path_factory.mktemp('faulty')
    return (write_project_bag(directory / 'bag', signals, '/vibsep', joints=True),
            {kind: write_recording(directory, signals, kind) for kind in ('csv', 'int16')})


@pytest.mark.parametrize('kind', ['csv', 'int16'])
def test_diagnose_of_a_recording_gives_the_bags_diagnosis(faulty, kind):
    """The recording's phase from its tachometer pulses (the angle at the pulse estimated), the
    bag's from the signals (--no-joint-states): the file's rounding moves the factors by a small
    part of their standard deviations."""
    bag, made = faulty
    recording, channel_map = made[kind]
    result = run_vibsep('diagnose', str(recording), '--channels', str(channel_map), '--json')
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert got.pop('recording') == {'path': str(recording), 'phase': 'pulses', 'notes': []}
    bag_result = run_vibsep('diagnose', str(bag), '--json', '--no-joint-states')
    assert bag_result.returncode == 0, bag_result.stderr
    want = json.loads(bag_result.stdout)
    share = {'csv': 0.01, 'int16': 0.1}[kind]
    assert_allclose(got['spring_stiffness_factors'], want['spring_stiffness_factors'],
                    atol=share * min(want['spring_stiffness_factors_std']))
    assert_allclose(got['unbalance_factors'], want['unbalance_factors'],
                    atol=share * min(want['unbalance_factors_std']))
    assert got['findings'] == want['findings'] and got['findings'][0].startswith('spring 3 '), got['findings']
    print(f'{kind}: spring factors {np.round(got["spring_stiffness_factors"], 4)}, '
          f'bag {np.round(want["spring_stiffness_factors"], 4)}')
    text = run_vibsep('diagnose', str(recording), '--channels', str(channel_map))
    assert text.returncode == 0 and 'note: speed and phase from the tachometer pulses' in text.stdout, \
        text.stdout + text.stderr


def test_a_bag_imported_from_a_tachometer_is_diagnosed_as_its_recording(tmp_path):
    """The pulse 1 rad past the shaft's zero, its angle not in the map: the bag's joint states
    are 1 rad off (its metadata says their offset is arbitrary) and end at the last pulse, so the
    bag's diagnosis, with no flag, takes the phase from the signals and finds the same spring as
    the recording's, whose fit estimates the angle at the pulse."""
    recording, channel_map = write_recording(tmp_path, diagnosis_signals((1.0, 1.0, 0.6, 1.0)), 'csv',
                                             pulse_angle=1.0)
    bag = tmp_path / 'bag'
    imported = run_vibsep('bag', 'import', str(recording), '--channels', str(channel_map), '--out', str(bag))
    assert imported.returncode == 0, imported.stderr
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['custom_data']['vibsep.shaft_phase'] == 'arbitrary'
    results = [run_vibsep('diagnose', *args, '--json') for args in ([str(bag)], [str(recording), '--channels',
                                                                                  str(channel_map)])]
    assert all(result.returncode == 0 for result in results), [result.stderr for result in results]
    got, want = (json.loads(result.stdout) for result in results)
    assert_allclose(got['spring_stiffness_factors'], want['spring_stiffness_factors'],
                    atol=0.1 * min(want['spring_stiffness_factors_std']))
    assert got['findings'] == want['findings'] and got['findings'][0].startswith('spring 3 '), got['findings']


def test_the_imu_and_joint_state_bytes_are_rosbags_cdr():
    """The hand-packed Imu and the JointState serialize as rosbags does."""
    store = get_typestore(Stores.ROS2_JAZZY)
    stamps = np.array([0, 1_999_999_999, 7_200_000_000_123], dtype=np.int64)
    acceleration = np.array([[0.1, -0.2, 9.81], [1.0, 2.0, 3.0], [-4.0, 5.5, 6.25]])
    for stamp, acc, packed in zip(stamps, acceleration, imu_messages(stamps, acceleration, 'vibsep/corner_1'),
                                  strict=True):
        message = store.deserialize_cdr(packed, 'sensor_msgs/msg/Imu')
        assert (message.header.stamp.sec, message.header.stamp.nanosec) == divmod(int(stamp), 10**9)
        assert message.header.frame_id == 'vibsep/corner_1'
        assert message.orientation_covariance[0] == -1 and message.angular_velocity_covariance[0] == -1
        assert (message.orientation.w, message.linear_acceleration.z) == (1.0, acc[2])
        assert store.serialize_cdr(message, 'sensor_msgs/msg/Imu') == packed
    packed = joint_state_message(joint_state_encoder(), 3_000_000_001, 12.5, 104.0)
    state = store.deserialize_cdr(packed, 'sensor_msgs/msg/JointState')
    assert list(state.name) == ['shaft_1', 'shaft_2'] and list(state.position) == [12.5, -12.5]
    assert list(state.velocity) == [104.0, -104.0] and len(state.effort) == 0
    assert store.serialize_cdr(state, 'sensor_msgs/msg/JointState') == packed


@pytest.fixture(scope='module')
def imported(recordings, tmp_path_factory):
    """``vibsep bag import`` of the CSV with the tach, in chunks of 1.3 s (pulses shared)."""
    recording, channel_map = recordings['csv', True]
    out = tmp_path_factory.mktemp('imported') / 'bag'
    result = run_vibsep('bag', 'import', str(recording), '--channels', str(channel_map), '--out', str(out),
                        '--chunk', '1.3')
    assert result.returncode == 0, result.stderr
    print(result.stdout)
    return out


def test_an_imported_bag_opens_with_rosbags(imported, data):
    with AnyReader([imported]) as reader:
        topics = {connection.topic: connection.msgcount for connection in reader.connections}
        n = len(data.stamps_ns)
        pulses = topics.pop('/vibsep/shafts/joint_states')
        assert topics == {f'/vibsep/sensors/corner_{i}/imu': n for i in range(1, 5)}
        revolutions = (data.shaft_angle[-1] - data.shaft_angle[0]) / (2 * math.pi)
        assert abs(pulses - revolutions) <= 2, (pulses, revolutions)
        imu = [c for c in reader.connections if c.topic == '/vibsep/sensors/corner_3/imu']
        stamps, values = [], []
        for connection, timestamp, raw in reader.messages(connections=imu):
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
            assert timestamp == stamp and message.header.frame_id == 'vibsep/corner_3'
            stamps.append(stamp)
            values.append((message.linear_acceleration.x, message.linear_acceleration.y,
                           message.linear_acceleration.z))
        assert_allclose(np.array(stamps), data.stamps_ns, rtol=0, atol=0)
        assert_allclose(np.array(values), data.linear_acceleration[:, 2], rtol=1e-8, atol=1e-8)
        joints = [c for c in reader.connections if c.topic == '/vibsep/shafts/joint_states']
        angles = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages(connections=joints)]
        assert_allclose(np.diff(angles), 2 * math.pi, rtol=1e-12)  # one a pulse, none twice
    custom = yaml.safe_load((imported / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['custom_data']
    assert custom['vibsep.shaft_phase'] == 'arbitrary'


def test_the_imported_bag_gives_the_recordings_figures(imported, recordings):
    recording, channel_map = recordings['csv', True]
    got = monitor_json(recording, '--channels', channel_map)
    got.pop('recording')
    assert monitor_json(imported) == got
    at = f'{(got["window"]["end_ns"] - 400_000_000) * 1e-9:.9f}'
    earlier = monitor_json(recording, '--channels', channel_map, '--at', at)
    earlier.pop('recording')
    assert monitor_json(imported, '--at', at) == earlier


def test_an_imported_bag_replays(imported, ros, data):
    """``vibsep replay BAG --rate 20`` publishes every sample of a sensor and ends with 0."""
    from sensor_msgs.msg import Imu

    context, executor, add = ros
    import rclpy
    node = add(rclpy.create_node('recording_probe', context=context))
    received = []
    node.create_subscription(Imu, '/vibsep/sensors/corner_1/imu',
                             lambda message: received.append(message.linear_acceleration.z), 5000)
    process = subprocess.Popen([str(VIBSEP), 'replay', str(imported), '--rate', '20', '--wait-for-subscribers',
                                '--topics', '/vibsep/sensors/corner_1/imu'],
                               env=dict(os.environ, ROS_DOMAIN_ID=str(context.get_domain_id())),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while process.poll() is None or len(received) < len(data.stamps_ns):
        assert time.monotonic() < deadline, f'received {len(received)} of {len(data.stamps_ns)}'
        executor.spin_once(timeout_sec=0.01)
        if process.poll() not in (None, 0):
            break
    output, _ = process.communicate(timeout=10)
    assert process.returncode == 0, output
    assert_allclose(received, data.linear_acceleration[:, 0, 2], rtol=1e-8)


def test_an_imported_bag_converts_to_rerun(imported, tmp_path):
    result = run_vibsep('rerun', str(imported), '-o', str(tmp_path / 'plant.rrd'))
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / 'plant.rrd').stat().st_size > 0


@pytest.mark.parametrize('kind, speed', [('int16', True), ('csv', 'rpm')], ids=['int16-tach', 'csv-rpm'])
def test_an_imported_wav_or_rpm_recording_gives_its_figures(data, bags, tmp_path, kind, speed):
    """A WAV with its tach, a CSV with an rpm channel (a joint state per sample): the imported
    bag's figures are the recording's; with rpm as with joint states, the bag's of the same
    signals within 1e-3 (the angle integrated from the rpm: its offset does not matter)."""
    recording, channel_map = write_recording(tmp_path, data, kind, tach=speed)
    out = tmp_path / 'bag'
    result = run_vibsep('bag', 'import', str(recording), '--channels', str(channel_map), '--out', str(out))
    assert result.returncode == 0, result.stderr
    got = monitor_json(recording, '--channels', channel_map)
    got.pop('recording')
    assert monitor_json(out) == got
    assert got['window']['speed_source'] == 'shafts/joint_states'
    want = monitor_json(bags[True], '--at', f'{got["window"]["end_ns"] * 1e-9:.9f}')
    assert_same_figures(got, want, 1e-3)


def _wav_without_rate(tmp_path, recording, channel_map):
    return _bad_map(tmp_path, recording, channel_map, lambda m: m.pop('sample_rate_hz'))


def _uint8_wav(tmp_path, recording, channel_map):
    path = tmp_path / 'bad.wav'
    with wave.open(str(path), 'wb') as stream:
        stream.setnchannels(12)
        stream.setsampwidth(1)
        stream.setframerate(500)
        stream.writeframes(bytes(12 * 1000))
    return path, channel_map


@pytest.mark.parametrize('make, words', [
    (_wav_without_rate, 'sample_rate_hz: required for a WAV recording'),
    (_uint8_wav, 'uint8 samples; the reader takes int16'),
], ids=['no-rate', 'uint8'])
def test_a_bad_wav_ends_with_one_line_and_exit_2(recordings, tmp_path, make, words):
    recording, channel_map = make(tmp_path, *recordings['int16', False])
    result = run_vibsep('monitor', str(recording), '--channels', str(channel_map))
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('vibsep monitor: ') and words in lines[0], result.stderr


def test_every_window_gives_a_row_as_monitor_at_its_end(recordings, tmp_path):
    recording, channel_map = recordings['csv', True]
    csv_path, plot = tmp_path / 'trend.csv', tmp_path / 'trend.svg'
    result = run_vibsep('monitor', str(recording), '--channels', str(channel_map), '--every', '1', '--json',
                        '--csv', str(csv_path), '--plot', str(plot))
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(rows) == 4  # 5 s: windows of 2 s ending at 2, 3, 4, 5 s
    for row in rows:
        assert row.pop('clipped') == [] and row.pop('error') is None
        want = monitor_json(recording, '--channels', channel_map, '--at', f'{row["window"]["end_ns"] * 1e-9:.9f}')
        want.pop('recording')
        assert row['window'] == want['window']
        assert_same_figures(row, want, 1e-12)
    table = np.genfromtxt(csv_path, delimiter=',', names=True, dtype=None, encoding='utf-8')
    assert len(table) == 4
    assert_allclose(table['corner_1stroke_mm'], [row['sensors']['corner_1']['stroke_mm'] for row in rows])
    ElementTree.parse(plot)  # well-formed SVG
    text = run_vibsep('monitor', str(recording), '--channels', str(channel_map), '--every', '1')
    assert text.returncode == 0, text.stderr
    assert text.stdout.splitlines()[0].split()[:3] == ['end_s', 'speed_rpm', 'stroke_1']
    assert len(text.stdout.splitlines()) == 5


def _long_wav(path, hours, rate=500.0, drift_from_h=1.0):
    """``hours`` of a steady machine at 1000 rpm as an int16 WAV of 12 tracks and a tach, written
    in blocks; from ``drift_from_h`` on the stroke grows by 10 % an hour."""
    speed = 1000 * math.pi / 30
    total = round(hours * 3600 * rate)
    with wave.open(str(path), 'wb') as stream:
        stream.setnchannels(13)
        stream.setsampwidth(2)
        stream.setframerate(round(rate))
        for first in range(0, total, 500_000):
            t = np.arange(first, min(total, first + 500_000)) / rate
            angle = speed * t
            gain = 1 + 0.1 * np.maximum(0.0, t / 3600 - drift_from_h)
            columns = []
            for corner in range(4):
                x = gain * 14.0 * np.cos(angle + 0.1 * corner)
                y = 0.3 * np.cos(2 * angle)
                z = G + gain * 0.5 * np.sin(angle)
                columns += [x, y, z]
            scaled = np.column_stack([*(c / (6 * G) for c in columns), _tach(angle) / TACH_FULL_SCALE])
            stream.writeframes(np.round(scaled * 32767).astype('<i2').tobytes())
    mapping = {'sample_rate_hz': rate,
               'channels': {3 * corner + k: {'corner': corner + 1, 'axis': 'XYZ'[k], 'full_scale': 6 * G}
                            for corner in range(4) for k in range(3)},
               'speed': {'channel': 12, 'kind': 'pulse', 'full_scale': TACH_FULL_SCALE}}
    map_path = path.with_suffix('.yaml')
    map_path.write_text(yaml.safe_dump(mapping))
    return path, map_path


#: Runs ``vibsep ARGS`` and prints its peak resident memory, kB, last on stderr: VmHWM (getrusage's
#: ru_maxrss keeps the forking pytest process's peak across exec).
RSS_PROBE = ('import runpy, sys\n'
             'sys.argv = ["vibsep", *sys.argv[1:]]\n'
             'try:\n'
             '    runpy.run_module("vibsep_core.cli", run_name="__main__")\n'
             'except SystemExit as stop:\n'
             '    code = stop.code\n'
             'peak = [line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM")]\n'
             'print(peak[0], file=sys.stderr)\n'
             'sys.exit(code)\n')


def _peak_rss(*args):
    started = time.monotonic()
    result = subprocess.run([sys.executable, '-c', RSS_PROBE, *map(str, args)], capture_output=True, text=True,
                            timeout=900, check=False)
    assert result.returncode == 0, result.stderr
    return result, int(result.stderr.strip().splitlines()[-1]) / 1024, time.monotonic() - started


def test_a_two_hour_recording_is_summarised_in_little_memory(tmp_path):
    """2 h at 500 Hz, 13 int16 tracks (94 MB; 330 MB as float64): the summary's peak resident
    memory is that of a 10-minute file's within a few MB (145 MB, 0.4 MB more, when
    written), and the stroke's drift shows."""
    long_path, long_map = _long_wav(tmp_path / 'long.wav', 2.0)
    short_path, short_map = _long_wav(tmp_path / 'short.wav', 1 / 6)
    csv_path = tmp_path / 'long.csv'
    _, short_rss, _ = _peak_rss('monitor', short_path, '--channels', short_map, '--every', '60', '--json')
    result, long_rss, seconds = _peak_rss('monitor', long_path, '--channels', long_map, '--every', '60', '--json',
                                          '--csv', csv_path, '--plot', tmp_path / 'long.svg')
    samples_mb = 2 * 3600 * 500 * 12 * 8 / 2**20
    print(f'peak RSS: 2 h recording {long_rss:.1f} MB, 10 min {short_rss:.1f} MB (growth '
          f'{long_rss - short_rss:.1f} MB; the samples as float64: {samples_mb:.0f} MB); {seconds:.1f} s')
    assert long_rss - short_rss < 30
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(rows) == 120
    stroke = np.array([row['sensors']['corner_1']['stroke_mm'] for row in rows])
    ends = np.array([row['window']['end_ns'] for row in rows]) * 1e-9 / 3600
    assert_allclose(stroke[ends < 1.0], stroke[0], rtol=1e-3)
    assert_allclose(stroke[-1] / stroke[0], 1 + 0.1 * (ends[-1] - 1.0), rtol=1e-3)
    # The first window starts before the first pulse: its speed is the signals'.
    assert [row['window']['speed_source'] for row in rows[:2]] == ['fundamental', 'shafts/joint_states']
    assert all(row['window']['speed_source'] == 'shafts/joint_states' for row in rows[1:])
    ElementTree.parse(tmp_path / 'long.svg')


def _bad_map(tmp_path, recording, channel_map, change):
    mapping = yaml.safe_load(channel_map.read_text())
    change(mapping)
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(mapping))
    return recording, path


def _bad_unit(tmp_path, recording, channel_map):
    return _bad_map(tmp_path, recording, channel_map, lambda m: m['channels']['c1a'].update(unit='G'))


def _missing_column(tmp_path, recording, channel_map):
    return _bad_map(tmp_path, recording, channel_map, lambda m: m['channels'].update(
        c9a=m['channels'].pop('c1a')) or m['ignore'].append('c1a'))


def _not_a_number(tmp_path, recording, channel_map):
    lines = recording.read_text().splitlines()
    fields = lines[30].split(',')
    fields[2] = '1.2.3'
    lines[30] = ','.join(fields)
    path = tmp_path / 'bad.csv'
    path.write_text('\n'.join(lines) + '\n')
    return path, channel_map


def _ragged(tmp_path, recording, channel_map):
    lines = recording.read_text().splitlines()
    lines[40] = lines[40].rsplit(',', 1)[0]
    path = tmp_path / 'bad.csv'
    path.write_text('\n'.join(lines) + '\n')
    return path, channel_map


def _absent(tmp_path, recording, channel_map):
    return tmp_path / 'absent.csv', channel_map


def _no_map(tmp_path, recording, channel_map):
    return recording, tmp_path / 'absent.yaml'


@pytest.mark.parametrize('make, words', [
    (_bad_unit, 'channels.c1a.unit: must be one of'),
    (_missing_column, "no column 'c9a'"),
    (_not_a_number, "line 31: column 'c1c': '1.2.3' is not a number"),
    (_ragged, 'line 41: 12 fields, the header has 13'),
    (_absent, 'absent.csv: cannot read it'),
    (_no_map, 'absent.yaml'),
], ids=['unit', 'column', 'number', 'ragged', 'absent', 'no-map'])
@pytest.mark.parametrize('command', ['monitor', 'diagnose', 'bag import', 'monitor --every'])
def test_a_bad_file_ends_with_one_line_naming_it_and_exit_2(recordings, tmp_path, make, words, command):
    recording, channel_map = make(tmp_path, *recordings['csv', False])
    out = tmp_path / 'out'
    extra = {'bag import': ['--out', str(out)], 'monitor --every': ['--every', '1']}.get(command, [])
    words_of = command.split()
    result = run_vibsep(*words_of[:2] if command == 'bag import' else words_of[:1], str(recording),
                        '--channels', str(channel_map), *extra)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    prefix = 'vibsep bag import: ' if command == 'bag import' else f'vibsep {words_of[0]}: '
    assert len(lines) == 1 and lines[0].startswith(prefix) and words in lines[0], result.stderr
    if command == 'bag import':
        assert not out.exists()


@pytest.mark.parametrize('args, words', [
    (['--every', '0'], '--every: must be > 0 s'),  # on a bag as on a recording
    (['--channels', 'm.yaml', '--every', '0'], '--every: must be > 0 s'),
    (['--channels', 'm.yaml', '--csv', 'x.csv'], '--csv: needs --every'),
    (['--channels', 'm.yaml', '--namespace', '/x'], '--namespace: a recording'),
])
def test_bad_recording_arguments_end_with_one_line_and_exit_2(tmp_path, args, words):
    result = run_vibsep('monitor', str(tmp_path / 'rec.csv'), *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.stderr
