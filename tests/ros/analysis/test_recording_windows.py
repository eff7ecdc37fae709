"""A plant's recording read by vibsep_core.recordings plugs into the bag path's window code.

``vibsep_ros.analysis.figures.window_figures`` and ``vibsep_ros.analysis.health.window_diagnosis``
take per-sensor stamps and accelerations and a ``ShaftSeries``; ``read_sensor_recording`` gives
them from a bag. The same signals written as a CSV with a tach pulse and read through a channel
map must give the same windows and figures (what ``vibsep monitor REC --channels MAP`` and
``vibsep diagnose REC --channels MAP`` will print), and ``iter_windows`` windows must be whole
windows for ``window_figures``.
"""

import math

import numpy as np
import pytest

from vibsep_core import integrate, sensors
from vibsep_core.channel_map import channel_map_from_dict
from vibsep_core.params import load_params
from vibsep_core.recordings import iter_windows, read_recording
from vibsep_ros.analysis.figures import ShaftSeries, window_figures
from vibsep_ros.analysis.health import window_diagnosis

RATE = 500.0
RUN_S = 28.0  # 8 s to settle, 20 s for the diagnosis
NAMES = ('corner_1', 'corner_2', 'corner_3', 'corner_4')
PULSE_WIDTH = 0.5  # rad; the 5 V pulse crosses 2.5 V rising at phi_d = 0 (mod 2 pi)


@pytest.fixture(scope='module')
def machine():
    """The model's default-noise sensors, shaft 1 at the samples (the bag path's arrays)."""
    params = load_params()
    run = integrate.simulate(params, RUN_S)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(params), run)
    on_sample = np.abs(run.t * RATE - np.round(run.t * RATE)) < 1e-6
    stamps = np.round(samples.index * 1e9 / RATE).astype(np.int64)
    shaft = ShaftSeries(stamps_ns=stamps, angle=run.q[on_sample, 6], speed=run.qd[on_sample, 6])
    return params, stamps, samples.linear_acceleration, shaft


@pytest.fixture(scope='module')
def recording_file(machine, tmp_path_factory):
    """The same samples as a logger's CSV (m/s^2, the twin's axes) with a tach column."""
    _, _, acceleration, shaft = machine
    centre = PULSE_WIDTH * math.sqrt(2 * math.log(2))
    offset = np.angle(np.exp(1j * (shaft.angle - centre)))
    tach = 5.0 * np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2))
    header = [f'{name}_{axis}' for name in NAMES for axis in 'XYZ'] + ['tach']
    path = tmp_path_factory.mktemp('recording') / 'machine.csv'
    np.savetxt(path, np.column_stack([acceleration.reshape(len(tach), -1), tach]), fmt='%.9g', delimiter=',',
               header=','.join(header), comments='')
    channels = {f'{name}_{axis}': {'corner': corner, 'axis': axis}
                for corner, name in enumerate(NAMES, start=1) for axis in 'XYZ'}
    return path, channel_map_from_dict({'sample_rate_hz': RATE, 'channels': channels,
                                        'speed': {'channel': 'tach', 'kind': 'pulse', 'angle_at_pulse_rad': 0.0}})


def _series(shaft):
    return None if shaft is None else ShaftSeries(stamps_ns=shaft.stamps_ns, angle=shaft.angle, speed=shaft.speed)


def _bag_arrays(machine):
    _, stamps, acceleration, _ = machine
    return {name: stamps for name in NAMES}, {name: acceleration[:, i] for i, name in enumerate(NAMES)}


def _assert_same_figures(got, want, relative):
    assert (got.end_ns, got.samples, got.rate, got.speed_source) == \
        (want.end_ns, want.samples, pytest.approx(want.rate, rel=1e-12), want.speed_source)
    for name, point in want.figures.sensors.items():
        other = got.figures.sensors[name]
        assert other.stroke_mm == pytest.approx(point.stroke_mm, rel=relative)
        assert other.acceleration_g == pytest.approx(point.acceleration_g, rel=relative)
        assert other.lateral_mm == pytest.approx(point.lateral_mm, abs=relative * point.stroke_mm)
        assert other.working_angle_deg == pytest.approx(point.working_angle_deg, abs=math.degrees(relative))


def test_without_the_speed_channel_the_figures_are_the_bags(machine, recording_file):
    """Speed from the signals, as for a bag without joint states: only the CSV's 9 digits differ."""
    path, channel_map = recording_file
    recording = read_recording(path, channel_map)
    stamps, accelerations = _bag_arrays(machine)
    want = window_figures(stamps, accelerations)
    got = window_figures(recording.stamps, recording.accelerations)
    _assert_same_figures(got, want, 1e-6)


def test_with_the_tach_the_window_and_figures_are_those_with_joint_states(machine, recording_file):
    """The pulses' angle against the simulated one: a few mrad, 2e-4 of the stroke
    (tests/core/test_recordings.py derives the bounds; 1e-3 here)."""
    path, channel_map = recording_file
    recording = read_recording(path, channel_map)
    got = window_figures(recording.stamps, recording.accelerations, shaft=_series(recording.shaft))
    assert got.speed_source == 'shafts/joint_states'
    stamps, accelerations = _bag_arrays(machine)
    want = window_figures(stamps, accelerations, shaft=machine[3], end_ns=got.end_ns)
    _assert_same_figures(got, want, 1e-3)


def test_every_window_of_iter_windows_is_a_whole_window(machine, recording_file):
    path, channel_map = recording_file
    stamps, accelerations = _bag_arrays(machine)
    windows = list(iter_windows(path, channel_map, every_s=4.0, window_s=2.0))
    assert len(windows) == 7
    for window in windows:
        got = window_figures(window.stamps, window.accelerations, window_s=2.0, shaft=_series(window.shaft))
        want = window_figures(stamps, accelerations, window_s=2.0, end_ns=int(window.stamps_ns[-1]),
                              shaft=_series(window.shaft))
        assert got.samples == 1000
        _assert_same_figures(got, want, 1e-6)


def test_the_diagnosis_of_the_recording_is_the_bags(machine, recording_file):
    """The last 20 s, the phase from the signals: the CSV's 9 digits move nothing."""
    params = machine[0]
    path, channel_map = recording_file
    recording = read_recording(path, channel_map, last_s=21.0)
    got = window_diagnosis(recording.stamps, recording.accelerations, params)
    want = window_diagnosis(*_bag_arrays(machine), params)
    np.testing.assert_allclose(got.spring_stiffness_factors, want.spring_stiffness_factors,
                               atol=0.01 * want.spring_stiffness_factors_std.min())
    np.testing.assert_allclose(got.unbalance_factors, want.unbalance_factors,
                               atol=0.01 * want.unbalance_factors_std.min())
    assert got.findings == want.findings
