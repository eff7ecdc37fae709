"""``vibsep diagnose BAG``: faults found from bags written by rosbags (an independent writer)
and by the project's BagWriter, from signals the test builds with the core's nonlinear model
and virtual sensors (default noise); bad bags end with one line and exit 2."""

import functools
import json
import math

import imu_signals
import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose
from test_monitor_cli import run_vibsep, write_project_bag, write_rosbags_bag

from vibsep_core import integrate, sensors
from vibsep_core.params import load_params

RUN_S = 28.0  # 8 s of start-up, then the 20 s window
TOLERANCE = 0.05  # the acceptance: every factor within +/- 0.05
DECK = (-0.1, 0.0, 0.0)  # material 0.1 m above the frame's centre of mass (paper x points down)
JSON_KEYS = ['spring_stiffness_factors', 'spring_stiffness_factors_std', 'unbalance_factors',
             'unbalance_factors_std', 'material_mass_kg', 'material_mass_kg_std', 'material_unbalance_correlation',
             'phase_difference_rad', 'speed_rad_s', 'residual', 'chi_square', 'explained', 'findings']


@functools.lru_cache(maxsize=4)
def _signals(springs=(1.0, 1.0, 1.0, 1.0), shafts=(1.0, 1.0), beta=0.0, run_s=RUN_S, setpoint=None,
             material_kg=0.0):
    params = load_params().replace(spring_stiffness_factors=list(springs), unbalance_factors=list(shafts), beta=beta)
    params = params.replace(material_mass=material_kg, material_position=DECK)
    run = integrate.simulate(params, run_s, setpoint=setpoint)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(params), run)
    return imu_signals.Signals(
        names=samples.names, stamps_ns=np.round(samples.index * 1e9 / samples.rate).astype(np.int64),
        linear_acceleration=samples.linear_acceleration, angular_velocity=samples.angular_velocity,
        shaft_angle=np.interp(samples.t, run.t, run.q[:, 6]), shaft_speed=np.interp(samples.t, run.t, run.qd[:, 6]),
        rate=samples.rate)


@pytest.mark.parametrize('springs, shafts, beta, named', [
    ((1.0, 1.0, 0.6, 1.0), (1.0, 1.0), 0.0, 'spring 3 (\u2212y, +z) at 6'),
    ((1.0, 1.0, 1.0, 1.0), (1.0, 0.8), math.pi / 4, 'exciter 2 at 80 % of its unbalance'),
    ((1.0, 1.0, 1.0, 1.0), (1.0, 1.0), 0.0, 'no fault found'),
], ids=['corner3-beta0', 'shaft2-beta45', 'healthy'])
@pytest.mark.parametrize('writer', ['rosbags', 'BagWriter+joint_states'])
def test_json_names_the_injected_fault(tmp_path, springs, shafts, beta, named, writer):
    data = _signals(springs, shafts, beta)
    bag = (write_rosbags_bag(tmp_path / 'bag', data, '/plant') if writer == 'rosbags'
           else write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True))
    result = run_vibsep('diagnose', str(bag), '--json', '--set', f'beta={beta!r}')
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert list(found) == JSON_KEYS
    assert found['explained'] is True and found['chi_square'] <= 4.0
    assert_allclose(found['spring_stiffness_factors'], springs, atol=TOLERANCE)
    assert_allclose(found['unbalance_factors'], shafts, atol=TOLERANCE)
    assert_allclose(found['speed_rad_s'], np.mean(data.shaft_speed[-10000:]), rtol=1e-3)
    assert len(found['findings']) == 1 and found['findings'][0].startswith(named), found['findings']


@pytest.mark.parametrize('writer', ['rosbags', 'BagWriter+joint_states'])
def test_material_on_the_deck_is_named_where_the_nominal_puts_it_and_unexplained_elsewhere(tmp_path, writer):
    """The issue's case: 5.2 kg (10 % of the frame) 0.1 m above the centre of mass, beta = 45 deg.
    With the deck's position in the nominal (``--set material_position=...``) it is an overload
    of about 5.2 kg; against a nominal with material at the centre of mass the data are not
    explained (``explained: false`` with the residual), not four confident spring faults."""
    data = _signals(beta=math.pi / 4, material_kg=5.2)
    bag = (write_rosbags_bag(tmp_path / 'bag', data, '/plant') if writer == 'rosbags'
           else write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=True))
    beta = f'beta={math.pi / 4!r}'
    result = run_vibsep('diagnose', str(bag), '--json', '--set', beta, '--set', 'material_position=-0.1,0,0')
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert found['explained'] is True
    assert_allclose(found['material_mass_kg'], 5.2, rtol=0.2)
    assert found['findings'] == [f'overload: about {found["material_mass_kg"]:.2g} kg on the deck '
                                 f'(\u00b1 {found["material_mass_kg_std"]:.2g} kg; none nominal)'], found['findings']
    result = run_vibsep('diagnose', str(bag), '--json', '--set', beta)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert list(found) == JSON_KEYS
    assert found['explained'] is False and found['chi_square'] > 4.0
    assert found['findings'] == [found['findings'][0]]
    assert found['findings'][0].startswith('the model does not explain these data: relative residual '
                                           f'{found["residual"]:.2g}')
    report = run_vibsep('diagnose', str(bag), '--set', beta)
    assert report.returncode == 0 and '  - the model does not explain these data' in report.stdout, report.stdout


def test_a_recording_is_diagnosed_with_the_sensors_where_its_channel_map_puts_them(tmp_path):
    """Sensors 0.1 m below the spring points (paper +x, toward the deck's underside) on a machine
    with spring 3 at 0.6, beta = 45 deg, recorded as CSV with a tachometer pulse: through a map
    that gives their positions the weak spring is found with the phase from the pulses (their
    angle at the pulse estimated); a map without positions (the spring points) reads the same
    data as a machine the model does not explain."""
    from test_recording_cli import write_recording  # the recordings' writer of the channel-map tests

    params = load_params().replace(beta=math.pi / 4)
    points = sensors.corner_positions(params) + np.array([0.1, 0.0, 0.0])
    run = integrate.simulate(params.replace(spring_stiffness_factors=[1.0, 1.0, 0.6, 1.0]), RUN_S)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(params).replace(positions=points), run)
    data = imu_signals.Signals(
        names=samples.names, stamps_ns=np.round(samples.index * 1e9 / samples.rate).astype(np.int64),
        linear_acceleration=samples.linear_acceleration, angular_velocity=samples.angular_velocity,
        shaft_angle=np.interp(samples.t, run.t, run.q[:, 6]), shaft_speed=np.interp(samples.t, run.t, run.qd[:, 6]),
        rate=samples.rate)
    recording, channel_map = write_recording(tmp_path, data, 'csv')
    mapping = yaml.safe_load(channel_map.read_text())
    placed = tmp_path / 'placed.yaml'
    placed.write_text(yaml.safe_dump({**mapping, 'positions': {i + 1: [float(v) for v in point]
                                                               for i, point in enumerate(points)}}))
    beta = f'beta={math.pi / 4!r}'
    result = run_vibsep('diagnose', str(recording), '--channels', str(placed), '--json', '--set', beta)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert found['recording']['phase'] == 'pulses' and found['explained'] is True
    assert_allclose(found['spring_stiffness_factors'], [1.0, 1.0, 0.6, 1.0], atol=TOLERANCE)
    assert len(found['findings']) == 1 and found['findings'][0].startswith('spring 3 '), found['findings']
    result = run_vibsep('diagnose', str(recording), '--channels', str(channel_map), '--json', '--set', beta)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)['explained'] is False


def _no_imu_bag(path):
    data = _signals()
    write_project_bag(path, data, '/vibsep', samples=[], joints=True)
    return path


def _short_bag(path):
    return write_rosbags_bag(path, _signals(run_s=12.0), '/vibsep')


def _run_up_bag(path):
    ramp = (np.array([0.0, 4.0, 26.0]), np.array([60.0, 60.0, 104.72]))
    return write_project_bag(path, _signals(run_s=26.0, setpoint=(tuple(ramp[0]), tuple(ramp[1]))), '/vibsep',
                             joints=True)


@pytest.mark.parametrize('make, words', [
    (_no_imu_bag, 'corner_1/imu has 0 samples'),
    (_short_bag, 'too short:'),
    (_run_up_bag, 'not at steady speed:'),
    (lambda path: path / 'absent', 'no .mcap files'),
], ids=['no-imu', 'short', 'run-up', 'absent'])
def test_bad_bags_end_with_one_line_and_exit_2(tmp_path, make, words):
    bag = make(tmp_path / 'bag')
    result = run_vibsep('diagnose', str(bag), '--json')
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('vibsep diagnose: ') and words in lines[0], result.stderr


@pytest.mark.parametrize('args, words', [
    (['--window', '5'], '--window: must be >= 20 s'),
    (['--set', 'k_y=-1'], 'k_y: must be >= 0'),
    (['--set', 'nonsense=1'], 'nonsense: unknown parameter'),
])
def test_bad_arguments_end_with_one_line_and_exit_2(tmp_path, args, words):
    bag = write_rosbags_bag(tmp_path / 'bag', _signals(run_s=12.0), '/vibsep')
    result = run_vibsep('diagnose', str(bag), *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.stderr
