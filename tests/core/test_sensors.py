"""Virtual IMUs against finite differences of the model's point kinematics, and their noise."""

import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from vibsep_core import integrate, model, sensors
from vibsep_core.axes import PAPER_TO_ROS
from vibsep_core.params import ParameterError

VARIANTS = ("paper", "exact")
EPS = np.finfo(float).eps


def _skew(vectors):
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def _expected_force(variant, q, point_acceleration, gravity):
    """``PAPER_TO_ROS R^T (a_p - g e_x)`` with R from the model, shape (n, n_sensors, 3)."""
    rotation = model.frame_rotation(variant, q[:, 3:6])
    relative = point_acceleration - np.array([gravity, 0.0, 0.0])
    return np.einsum("ij,nkj,nsk->nsi", PAPER_TO_ROS, rotation, relative)


def _second_derivative(positions, h):
    """Acceleration from samples (n, ...) at spacing h, for the samples 4 .. n-5, and its error.

    Central second differences at h, 2h and 4h; Richardson's extrapolation of the first two
    cancels the h^2 term, and the same extrapolation of the last two estimates the h^4 term that
    remains (16 times larger there). The bound adds the round-off of the differences.
    """
    n = len(positions)

    def difference(m):
        return (positions[4 + m:n - 4 + m] - 2 * positions[4:n - 4] + positions[4 - m:n - 4 - m]) / (m * h) ** 2

    fine, middle, coarse = difference(1), difference(2), difference(4)
    extrapolated = (4 * fine - middle) / 3
    truncation = np.abs((4 * middle - coarse) / 3 - extrapolated).max() / 15
    round_off = 32 * EPS * np.abs(positions).max() / h**2
    return extrapolated, truncation, round_off


# A large, smooth motion (angles up to 0.4 rad) that no simulation of this machine reaches, so the
# rotational terms (centripetal, Eq. 13's couplings) are far above the finite-difference error.
_AMPLITUDE = np.array([0.02, -0.03, 0.015, 0.4, -0.3, 0.35, 2.0])
_FREQUENCY = np.array([3.0, 4.5, 5.0, 6.0, 7.0, 3.5, 1.0])  # rad/s
_PHASE = np.array([0.1, 0.7, -0.4, 1.1, 0.3, -0.9, 0.0])


def _analytic(t):
    argument = np.outer(t, _FREQUENCY) + _PHASE
    return (_AMPLITUDE * np.sin(argument), _AMPLITUDE * _FREQUENCY * np.cos(argument),
            -_AMPLITUDE * _FREQUENCY**2 * np.sin(argument))


@pytest.mark.parametrize("variant", VARIANTS)
def test_specific_force_is_the_second_derivative_of_the_point_positions(paper_params, variant):
    h = 1e-4
    t = np.linspace(0.0, 2.0, 41)
    stencil = t[:, None] + h * np.arange(-4, 5)
    q, q_dot, q_ddot = _analytic(t)
    points = sensors.corner_positions(paper_params)
    force, _ = sensors.ideal_readings(variant, q, q_dot, q_ddot, points, paper_params.g)
    positions = model.body_points(variant, _analytic(stencil.ravel())[0].reshape(len(t), 9, 7), points)
    acceleration, truncation, round_off = _second_derivative(np.moveaxis(positions, 1, 0), h)
    expected = _expected_force(variant, q, acceleration[0], paper_params.g)
    assert truncation < 1e-8 * np.abs(acceleration).max()  # the check resolves the rotational terms
    assert np.abs(force - expected).max() <= 2 * truncation + round_off


@pytest.fixture(scope="module")
def tight_runs(paper_params):
    """1.5 s of run-up from rest, adaptive and tight, sampled at 0.5 ms, per variant."""
    return {variant: integrate.simulate(paper_params, 1.5, variant=variant, method="adaptive",
                                        sample_dt=5e-4) for variant in VARIANTS}


@pytest.mark.parametrize("variant", VARIANTS)
def test_specific_force_along_a_simulated_run(paper_params, tight_runs, variant):
    run = tight_runs[variant]
    sensor_set = sensors.SensorSet.corners(paper_params, rate=1000.0, accel_noise_density=0.0,
                                           accel_bias=0.0, gyro_noise_density=0.0)
    samples = sensors.read_trajectory(sensor_set, run)
    assert_allclose(samples.t, run.t[::2], rtol=0, atol=1e-12)
    h = 5e-4
    positions = model.body_points(variant, run.q, sensor_set.positions)
    acceleration, truncation, round_off = _second_derivative(positions, h)
    # Sensor samples fall on the even run samples; those with a full stencil are 4 .. n-5.
    expected = _expected_force(variant, run.q[4:-4], acceleration, paper_params.g)[::2]
    read = samples.linear_acceleration[2:-2]
    # The frame's own acceleration is large (the check is not a comparison of two gravities).
    assert np.abs(acceleration).max() > 5.0
    assert np.abs(read - expected).max() <= 2 * truncation + round_off


@pytest.mark.parametrize("variant", VARIANTS)
def test_body_rate_is_the_rate_of_the_rotation(paper_params, variant):
    h = 1e-5
    t = np.linspace(0.0, 2.0, 21)
    q, q_dot, q_ddot = _analytic(t)
    _, rate = sensors.ideal_readings(variant, q, q_dot, q_ddot, sensors.corner_positions(paper_params),
                                     paper_params.g)
    assert_array_equal(rate, np.repeat(rate[:, :1], 4, axis=1))  # one rigid body
    body_rate = rate[:, 0] @ PAPER_TO_ROS  # back to paper body axes
    def rotation_rate(step):
        ahead = model.frame_rotation(variant, _analytic(t + step)[0][:, 3:6])
        behind = model.frame_rotation(variant, _analytic(t - step)[0][:, 3:6])
        return (ahead - behind) / (2 * step)

    fine, coarse = rotation_rate(h), rotation_rate(2 * h)
    # Central-difference error: Richardson's estimate of the h^2 term, plus round-off.
    tolerance = 2 * np.abs(coarse - fine).max() / 3 + 8 * EPS / h
    if variant == "exact":
        # omega_b^ = R^T R_dot for the orthogonal R = Rx Ry Rz (Eq. 13).
        rotation = model.frame_rotation(variant, q[:, 3:6])
        measured = np.swapaxes(rotation, 1, 2) @ fine
    else:
        # The paper's R = I + [a]x is linear in the angles: its rate is R_dot = [a_dot]x (Eq. 14).
        measured = fine
    assert np.abs(measured - _skew(body_rate)).max() <= tolerance


@pytest.mark.parametrize("variant", VARIANTS)
def test_at_rest_a_sensor_reads_plus_g_up(paper_params, variant):
    state = model.static_equilibrium(variant, paper_params)
    live = sensors.LiveSensors(sensors.SensorSet.corners(paper_params), variant, paper_params)
    force, rate = live.read(state, 0.0)
    # The unbalances' weight tilts the frame at equilibrium; gravity then leans by that angle.
    tilt = np.abs(state[3:6]).max()
    assert 0 < tilt < 1e-5
    g = paper_params.g
    assert_allclose(force, np.tile([0.0, 0.0, g], (4, 1)), rtol=0, atol=1.001 * g * tilt)
    assert_allclose(np.linalg.norm(force, axis=1), g, rtol=g * tilt**2)
    assert_array_equal(rate, 0.0)


def test_live_readings_equal_the_offline_ones(paper_params, paper_runs):
    run = paper_runs["exact"]
    sensor_set = sensors.SensorSet.corners(paper_params)
    offline = sensors.read_trajectory(sensor_set, run)
    live = sensors.LiveSensors(sensor_set, "exact", paper_params)
    steps = sensor_set.steps_per_sample(1e-3)
    for row in (0, 511, 512, 1500, len(offline.t) - 1):
        k = offline.index[row]
        force, rate = live.read(np.hstack([run.q[k * steps], run.qd[k * steps]]), run.setpoint[k * steps], k)
        assert_allclose(force, offline.linear_acceleration[row], rtol=1e-13, atol=1e-13)
        assert_allclose(rate, offline.angular_velocity[row], rtol=1e-13, atol=1e-16)


@pytest.mark.parametrize("drive", ["geared", "self_synchronised"])
def test_a_tick_of_live_readings_equals_the_offline_ones(paper_params, drive):
    # One call for samples that straddle a noise block (511, 512), as a simulator tick reads them.
    params = paper_params.replace(drive=drive)
    run = integrate.simulate(params, 1.1, setpoint_2=95.0 if drive == "self_synchronised" else None)
    sensor_set = sensors.SensorSet.corners(params)
    offline = sensors.read_trajectory(sensor_set, run)
    rows = np.arange(505, 517)
    steps = offline.index[rows] * sensor_set.steps_per_sample(1e-3)
    live = sensors.LiveSensors(sensor_set, "exact", params)
    force, rate = live.read_many(np.hstack([run.q[steps], run.qd[steps]]), run.setpoint[steps[0]],
                                 offline.index[rows], None if run.setpoint_2 is None else run.setpoint_2[steps[0]])
    assert force.shape == rate.shape == (rows.size, 4, 3)
    assert_allclose(force, offline.linear_acceleration[rows], rtol=1e-13, atol=1e-13)
    assert_allclose(rate, offline.angular_velocity[rows], rtol=1e-13, atol=1e-16)


def test_zero_noise_gives_the_exact_readings(paper_params, paper_runs):
    quiet = sensors.SensorSet.corners(paper_params, accel_noise_density=0.0, accel_bias=0.0,
                                      gyro_noise_density=0.0, seed=7)
    run = paper_runs["paper"]
    noisy_path = sensors.read_trajectory(quiet, run, noise=True)
    exact = sensors.read_trajectory(quiet, run, noise=False)
    assert_array_equal(noisy_path.linear_acceleration, exact.linear_acceleration)
    assert_array_equal(noisy_path.angular_velocity, exact.angular_velocity)


def test_noise_statistics(paper_params):
    sensor_set = sensors.SensorSet.corners(paper_params)
    count = 40 * sensors.NOISE_BLOCK_SAMPLES
    noise = sensor_set.noise(np.arange(count))
    biases = sensor_set.accel_biases()
    assert np.all(np.abs(biases) <= sensor_set.accel_bias) and np.ptp(biases) > 0
    # Standard error of a sample std is std / sqrt(2 n): 5 % is over ten of them.
    assert_allclose(noise[..., :3].std(axis=0), sensor_set.accel_noise_std, rtol=0.05)
    assert_allclose(noise[..., 3:].std(axis=0), sensor_set.gyro_noise_std, rtol=0.05)
    assert_allclose(sensor_set.accel_noise_std, 1.5e-3 * math.sqrt(500.0), rtol=1e-15)
    assert_allclose(sensor_set.accel_covariance, 1.5e-3**2 * 500.0, rtol=1e-15)
    assert_allclose(sensor_set.gyro_covariance, 5e-5**2 * 500.0, rtol=1e-15)
    # Means: the bias within five standard errors; no gyroscope bias.
    standard_error = 5 * sensor_set.accel_noise_std / math.sqrt(count)
    assert_allclose(noise[..., :3].mean(axis=0), biases, rtol=0, atol=standard_error)
    assert_allclose(noise[..., 3:].mean(axis=0), 0.0, rtol=0, atol=5 * sensor_set.gyro_noise_std / math.sqrt(count))
    # Independent axes, sensors and samples.
    flat = noise.reshape(count, -1)
    correlation = np.corrcoef(flat.T) - np.eye(flat.shape[1])
    assert np.abs(correlation).max() < 5 / math.sqrt(count)
    lagged = np.mean((flat[1:] - flat.mean(0)) * (flat[:-1] - flat.mean(0)), axis=0) / flat.var(axis=0)
    assert np.abs(lagged).max() < 5 / math.sqrt(count)


def test_same_seed_same_noise_other_seed_other_noise(paper_params):
    indices = np.array([0, 3, 511, 512, 100_000])
    first = sensors.SensorSet.corners(paper_params, seed=3).noise(indices)
    assert_array_equal(first, sensors.SensorSet.corners(paper_params, seed=3).noise(indices))
    # Any sample alone gives the same numbers as within a range.
    assert_array_equal(first[2], sensors.SensorSet.corners(paper_params, seed=3).noise(np.arange(505, 515))[6])
    other = sensors.SensorSet.corners(paper_params, seed=4).noise(indices)
    assert np.all(first != other)


@pytest.mark.parametrize(("changes", "field", "message"), [
    ({"names": ()}, "names", "non-empty"),
    ({"names": "corner_1"}, "names", "non-empty list"),
    ({"names": ("a", "b", "c", "a")}, "names", "unique"),
    ({"names": ("a", "b", "c", "4th")}, "names", "letter followed by"),
    ({"names": ("a", "b", "c", "d/e")}, "names", "letter followed by"),
    ({"positions": np.zeros((3, 3))}, "positions", "4 (x, y, z) triples"),
    ({"positions": [[0, 0, math.nan]] * 4}, "positions", "finite"),
    ({"positions": "here"}, "positions", "numbers in m"),
    ({"rate": 0.0}, "rate", "(0, 1000] Hz"),
    ({"rate": 1000.5}, "rate", "(0, 1000] Hz"),
    ({"rate": math.inf}, "rate", ">= 0 Hz"),
    ({"accel_noise_density": -1e-3}, "accel_noise_density", ">= 0 m/s^2/sqrt(Hz)"),
    ({"accel_bias": math.nan}, "accel_bias", ">= 0 m/s^2"),
    ({"gyro_noise_density": "low"}, "gyro_noise_density", "number >= 0 rad/s/sqrt(Hz)"),
    ({"seed": -1}, "seed", "integer >= 0"),
    ({"seed": 1.5}, "seed", "integer >= 0"),
])
def test_bad_sensor_settings_name_field_and_range(paper_params, changes, field, message):
    with pytest.raises(ParameterError, match=f"^{field}: .*{re.escape(message)}") as caught:
        sensors.SensorSet.corners(paper_params).replace(**changes)
    assert caught.value.field == field


def test_flattened_positions_and_defaults(paper_params):
    corners = sensors.SensorSet.corners(paper_params)
    assert corners.names == ("corner_1", "corner_2", "corner_3", "corner_4")
    p = paper_params
    assert_array_equal(corners.positions, [[p.x_1, p.y_1, p.z_1], [p.x_1, p.y_1, -p.z_1],
                                           [p.x_1, -p.y_1, p.z_1], [p.x_1, -p.y_1, -p.z_1]])
    flat = corners.replace(positions=corners.positions.ravel().tolist())
    assert_array_equal(flat.positions, corners.positions)
    assert (corners.rate, corners.accel_noise_density, corners.accel_bias, corners.gyro_noise_density,
            corners.seed) == (500.0, 1.5e-3, 0.05, 5e-5, 0)


@pytest.mark.parametrize(("rate", "dt", "steps"), [(500.0, 1e-3, 2), (1000.0, 1e-3, 1), (200.0, 5e-4, 10)])
def test_steps_per_sample(paper_params, rate, dt, steps):
    assert sensors.SensorSet.corners(paper_params, rate=rate).steps_per_sample(dt) == steps


@pytest.mark.parametrize(("rate", "dt"), [(500.0, 3e-4), (1000.0, 2e-3), (300.0, 1e-3)])
def test_rate_must_be_whole_physics_steps(paper_params, rate, dt):
    with pytest.raises(ParameterError, match=r"^rate: must be a whole number of physics steps"):
        sensors.SensorSet.corners(paper_params, rate=rate).steps_per_sample(dt)
