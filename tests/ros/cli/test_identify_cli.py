"""``vibsep identify`` and ``vibsep calibrate`` on bags: a braked stop of a changed machine made by
the nonlinear twin (FixedStepSimulator + LiveSensors, default noise), written by the project's
BagWriter with its joint states; the answers are the changed machine's linearisation and values."""

import json
import sys
from pathlib import Path

import imu_signals
import pytest
from numpy.testing import assert_allclose
from test_monitor_cli import run_vibsep, write_project_bag

from vibsep_core import analysis
from vibsep_core.params import load_params

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'core'))
from passage_recordings import changed_machine, record_passage

CHANGES = {'mass': 1.2, 'k_y': 0.85, 'k_z': 1.15, 'damping': 0.8}


@pytest.fixture(scope='module')
def recording():
    return record_passage(changed_machine(load_params(), **CHANGES), seed=7, rate=500.0)


@pytest.fixture(scope='module')
def bag(recording, tmp_path_factory):
    data = imu_signals.Signals(names=recording.names, stamps_ns=recording.stamps_ns,
                               linear_acceleration=recording.acceleration, angular_velocity=recording.angular_velocity,
                               shaft_angle=recording.shaft_angle, shaft_speed=recording.shaft_speed,
                               rate=recording.rate)
    path = tmp_path_factory.mktemp('passage') / 'bag'
    return write_project_bag(path, data, '/vibsep', joints=True), data


def test_identify_json_and_bode_plot(bag, recording, tmp_path):
    path, _ = bag
    result = run_vibsep('identify', str(path), '--json', '--plot', str(tmp_path))
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    expected = analysis.modes(recording.params)
    frequencies = [mode['frequency_hz'] for mode in found['modes']]
    assert_allclose(frequencies, [expected['natural_frequencies_hz'][i] for i in (0, 2)], rtol=0.02)
    assert_allclose([mode['damping_ratio'] for mode in found['modes']],
                    [expected['damping_ratios'][i] for i in (0, 2)], rtol=0.2)
    assert all(mode['frequency_hz_std'] > 0 and mode['damping_ratio_std'] > 0 for mode in found['modes'])
    assert (tmp_path / 'bode.png').stat().st_size > 10_000
    text = run_vibsep('identify', str(path))
    assert text.returncode == 0 and 'mode 1:' in text.stdout and 'Bode peaks' in text.stdout


def test_calibrate_writes_a_machine_the_other_commands_load(bag, recording, tmp_path):
    path, _ = bag
    machine = tmp_path / 'machine.yaml'
    result = run_vibsep('calibrate', str(path), '--out', str(machine), '--json')
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert {'parameters', 'std', 'not_determined'} <= set(found)
    determined = [key for key in found['parameters'] if key not in found['not_determined']]
    assert {'M', 'k_y', 'k_z', 'b_y', 'b_z', 'y_d'} <= set(determined)
    assert_allclose([found['parameters'][key] for key in determined],
                    [getattr(recording.params, key) for key in determined], rtol=0.05)
    loaded = load_params(machine)
    assert_allclose([getattr(loaded, key) for key in determined], [found['parameters'][key] for key in determined])
    # The diagnosis reads the file as its nominal machine; a braked stop is no steady window for it.
    diagnosed = run_vibsep('diagnose', str(path), '--config', str(machine), '--json')
    assert diagnosed.returncode == 2 and 'not at steady speed' in diagnosed.stderr, diagnosed.stderr


def test_without_joint_states_it_says_a_speed_reference_is_needed(bag, tmp_path):
    _, data = bag
    path = write_project_bag(tmp_path / 'bag', data, '/vibsep', joints=False)
    for command in ('identify', 'calibrate'):
        extra = ['--out', str(tmp_path / 'm.yaml')] if command == 'calibrate' else []
        result = run_vibsep(command, str(path), *extra)
        assert result.returncode == 2
        assert 'no speed reference' in result.stderr and len(result.stderr.strip().splitlines()) == 1
