"""Operating figures from accelerometers against analytic signals and the true point trajectories."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import figures, frf, integrate, model, sensors, sifting, spectrum, steady
from vibsep_core.axes import PAPER_TO_ROS

RATE = 500.0
# Samples of the reference trajectories per revolution: the sampled peak of a harmonic is within
# 1 - cos(pi / 360) = 4e-5 of the true one, the second difference within (2 pi / 360)^2 / 12 = 3e-5.
REFERENCE_SAMPLES = 360


def _sensor_axes(paper_vectors):
    return np.asarray(paper_vectors) @ PAPER_TO_ROS.T


def _unit(inclination_deg):
    """Unit vector in the x-y plane inclined from the sifting surface (up = -x)."""
    angle = math.radians(inclination_deg)
    return np.array([-math.sin(angle), math.cos(angle), 0.0])


@pytest.mark.parametrize("stroke_mm", [1.0, 6.5])
@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0, 80.0])
@pytest.mark.parametrize("speed_hz", [12.25, 16.3])
def test_synthetic_ellipse_gives_its_figures(stroke_mm, angle_deg, speed_hz):
    """u = S/2 d cos(W t + p) + m e_z sin(W t + p), e_z across the screen; read as specific force
    with gravity and a bias added. Stroke S, angle of d, lateral 2 m, rectilinearity 2 m / S."""
    speed = 2 * np.pi * speed_hz
    minor = 0.15 * stroke_mm * 1e-3 / 2
    t = np.arange(int(3.1 * RATE)) / RATE
    phase = 0.7
    displacement = (np.outer(np.cos(speed * t + phase), stroke_mm * 1e-3 / 2 * _unit(angle_deg))
                    + np.outer(np.sin(speed * t + phase), [0.0, 0.0, minor]))
    specific_force = -speed**2 * displacement - [9.81, 0.0, 0.0]
    readings = _sensor_axes(specific_force) + np.array([0.04, -0.03, 0.05])  # bias
    result = figures.point_figures(readings, RATE)
    assert_allclose(result.speed_rpm, 60 * speed_hz, rtol=1e-7)
    assert_allclose(result.stroke_mm, stroke_mm, rtol=1e-6)
    assert_allclose(result.acceleration_g, speed**2 * stroke_mm * 1e-3 / 2 / 9.81, rtol=1e-6)
    assert_allclose(result.working_angle_deg, angle_deg, atol=1e-5)
    assert_allclose(result.lateral_mm, 2e3 * minor, rtol=1e-6)
    assert_allclose(result.rectilinearity, 2 * minor / (stroke_mm * 1e-3), rtol=1e-6)
    # A window of whole revolutions of the last 2 s.
    assert result.revolutions == math.floor(2.0 * speed_hz)


def test_harmonics_are_integrated_order_by_order():
    """Displacement harmonics D_k = -A_k / (k W)^2, with the phases of the given shaft angle."""
    speed = 104.0
    t = np.arange(1200) / RATE
    angle = speed * t + 0.3
    first = np.array([1.2e-3, -0.4e-3 + 0.2e-3j, 0.1e-3j])  # paper axes, m
    second = np.array([0.05e-3j, 0.02e-3, -0.01e-3])
    displacement = np.real(np.outer(np.exp(1j * angle), first) + np.outer(np.exp(2j * angle), second))
    acceleration = np.real(-speed**2 * np.outer(np.exp(1j * angle), first)
                           - (2 * speed) ** 2 * np.outer(np.exp(2j * angle), second))
    result = figures.point_figures(_sensor_axes(acceleration - [9.81, 0, 0]), RATE, speed=speed,
                                   shaft_angle=angle, harmonics=3)
    assert_allclose(result.displacement_harmonics[0], first, rtol=0, atol=1e-12)
    assert_allclose(result.displacement_harmonics[1], second, rtol=0, atol=1e-12)
    assert_allclose(result.displacement_harmonics[2], 0.0, rtol=0, atol=1e-12)
    metrics = sifting.trajectory_metrics(displacement[-int(RATE):])  # 1 s: 16.55 revolutions, close
    assert_allclose(result.stroke_mm, 1e3 * metrics.peak_to_peak_m, rtol=2e-3)


def _true_figures(run, local_points):
    """Figures from the true trajectories of the points: body_points over the steady window,
    resampled on whole revolutions, and the sifting metrics of them."""
    window = steady.steady_window(run)
    times, q = spectrum.whole_revolution_samples(run.t[window], run.q[window, 6], run.q[window],
                                                 REFERENCE_SAMPLES)
    positions = model.body_points(run.variant, q, local_points)
    step = times[1] - times[0]
    # Interior second differences (the motion is not periodic to the 1e-10 m that a wrap-around
    # difference would amplify by 1 / step^2).
    acceleration = (positions[2:] - 2 * positions[1:-1] + positions[:-2]) / step**2
    rows = []
    for i in range(len(local_points)):
        metrics = sifting.trajectory_metrics(positions[:, i])
        rows.append({
            "stroke_mm": 1e3 * metrics.peak_to_peak_m,
            "acceleration_g": np.abs(acceleration[:, i] @ metrics.direction).max() / figures.G_LEVEL,
            "working_angle_deg": metrics.direction_deg,
            "lateral_mm": 1e3 * np.ptp(positions[:, i, 2]),
            "rectilinearity": metrics.rectilinearity,
        })
    return rows, steady.mean_speed(run) * 60 / (2 * np.pi)


@pytest.fixture(scope="module")
def inclined_run(paper_params):
    """The paper machine with the force inclined at 45 degrees, 8 s from rest."""
    return integrate.simulate(paper_params.replace(beta=math.pi / 4), 8.0)


def _run(name, paper_runs, inclined_run):
    return paper_runs["exact"] if name == "paper" else inclined_run


def _figures_of(run, sensor_set):
    samples = sensors.read_trajectory(sensor_set, run)
    per_sensor = np.moveaxis(samples.linear_acceleration, 1, 0)
    return figures.machine_figures(dict(zip(samples.names, per_sensor, strict=True)), samples.rate)


@pytest.mark.parametrize("case", ["paper", "beta_45"])
@pytest.mark.parametrize("noisy", [False, True])
def test_sensor_figures_equal_those_of_the_true_trajectories(paper_runs, inclined_run, case, noisy):
    run = _run(case, paper_runs, inclined_run)
    sensor_set = sensors.SensorSet.corners(run.params)
    if not noisy:
        sensor_set = sensor_set.replace(accel_noise_density=0.0, accel_bias=0.0, gyro_noise_density=0.0)
    result = _figures_of(run, sensor_set)
    expected, speed_rpm = _true_figures(run, sensor_set.positions)
    rtol = 0.03 if noisy else 0.01
    assert_allclose(result.speed_rpm, speed_rpm, rtol=rtol)
    # An angle near 0 (beta = 0) is resolved to the noise of the fitted harmonic along the surface
    # normal: a standard error sqrt(2 / n) sigma over n samples, against the peak acceleration.
    fit_error = sensor_set.accel_noise_std * math.sqrt(2 / (figures.DEFAULT_WINDOW_S * RATE))
    for name, row in zip(sensor_set.names, expected, strict=True):
        measured = result.sensors[name]
        angle_atol = math.degrees(5 * fit_error / (measured.acceleration_g * figures.G_LEVEL))
        for key in figures.FIGURE_KEYS:
            assert_allclose(getattr(measured, key), row[key], rtol=rtol,
                            atol=angle_atol if key == "working_angle_deg" else 0.0, err_msg=f"{name} {key}")
    if case == "beta_45":
        assert all(abs(f.working_angle_deg - 45.0) < 1.0 for f in result.sensors.values())


def test_spread_follows_the_linear_model_and_vanishes_for_a_symmetric_machine(paper_params, paper_runs):
    """The paper machine's coupling (at z_5 = -0.32 m) makes the corners at -z move more; without
    it the machine is symmetric and the four corners' figures are equal."""
    run = paper_runs["exact"]
    sensor_set = sensors.SensorSet.corners(paper_params)
    result = _figures_of(run, sensor_set)
    linear = frf.frequency_response(paper_params, [steady.mean_speed(run)], local_points=sensor_set.positions)
    strokes = 2e3 * linear.sifting_amplitude_m[0]
    assert_allclose([f.stroke_mm for f in result.sensors.values()], strokes, rtol=0.01)
    assert_allclose(result.spread["stroke_mm"], figures.relative_spread(strokes), rtol=0.05)
    assert result.spread["stroke_mm"] > 0.03

    symmetric = paper_params.replace(k_x5=0.0, k_y5=0.0, k_z5=0.0, b_x5=0.0, b_y5=0.0, b_z5=0.0)
    sensor_set = sensors.SensorSet.corners(symmetric)
    healthy = _figures_of(integrate.simulate(symmetric, 8.0), sensor_set)
    # What is left is noise: the fitted harmonic's standard error sqrt(2 / n) sigma against the
    # peak acceleration, per sensor; ten of them bound the spread of four sensors.
    acceleration = np.mean([f.acceleration_g for f in healthy.sensors.values()]) * figures.G_LEVEL
    floor = 10 * sensor_set.accel_noise_std * math.sqrt(2 / (figures.DEFAULT_WINDOW_S * RATE)) / acceleration
    assert healthy.spread["stroke_mm"] < floor
    assert healthy.spread["acceleration_g"] < floor
    assert healthy.range["working_angle_deg"] < math.degrees(floor)
    assert floor < 0.1 * result.spread["stroke_mm"]


def test_speed_of_several_sensors_is_one(paper_runs, paper_params):
    run = paper_runs["exact"]
    samples = sensors.read_trajectory(sensors.SensorSet.corners(paper_params), run)
    accelerations = np.moveaxis(samples.linear_acceleration, 1, 0)
    joint = figures.shaft_speed(list(accelerations), RATE)
    assert_allclose(joint, steady.mean_speed(run), rtol=1e-4)
    given = figures.machine_figures(dict(zip(samples.names, accelerations, strict=True)), RATE, speed=joint)
    assert all(f.speed_rpm == given.speed_rpm for f in given.sensors.values())
    shape = given.as_dict()
    assert set(shape) == {"speed_rpm", "sensors", "spread"}
    assert set(shape["sensors"]["corner_1"]) == set(figures.FIGURE_KEYS) == set(shape["spread"])


def _ellipse(samples=1500):
    t = np.arange(samples) / RATE
    return _sensor_axes(np.outer(np.cos(100.0 * t), [0.0, -13.0, 0.0]))


@pytest.mark.parametrize(("call", "message"), [
    (lambda: figures.point_figures(_ellipse()[:, :2], RATE), r"acceleration: must have shape \(n, 3\)"),
    (lambda: figures.point_figures(_ellipse(900), RATE), "needs window_s = 2 s of samples"),
    (lambda: figures.point_figures(np.full((1500, 3), np.nan), RATE), "acceleration: must be finite"),
    (lambda: figures.point_figures(_ellipse(), 0.0), "rate: must be a sampling rate > 0 Hz"),
    (lambda: figures.point_figures(_ellipse(), RATE, window_s=-1.0), "window_s: must be > 0 s"),
    (lambda: figures.point_figures(_ellipse(), RATE, harmonics=0), "harmonics: must be an integer >= 1"),
    (lambda: figures.point_figures(_ellipse(), RATE, speed=100.0, harmonics=30), "above the Nyquist"),
    (lambda: figures.point_figures(_ellipse(), RATE, speed=-3.0), "speed: must be a shaft speed > 0"),
    (lambda: figures.point_figures(_ellipse(), RATE, speed=1.0), "less than one revolution"),
    (lambda: figures.point_figures(_ellipse(), RATE, shaft_angle=np.zeros(3)), "shaft_angle: must be 1500"),
    (lambda: figures.machine_figures({}, RATE), "accelerations: need at least one sensor"),
])
def test_bad_input_names_the_field(call, message):
    with pytest.raises(ValueError, match=message):
        call()
