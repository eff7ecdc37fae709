"""A weak spring changes the operating figures at the supports as the linear model predicts."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import figures, frf, integrate, sensors, steady

WEAK_CORNER = 3  # corner_3 = (x_1, -y_1, +z_1)


def _measured_and_linear(params):
    run = integrate.simulate(params, 8.0)
    sensor_set = sensors.SensorSet.corners(params, accel_noise_density=0.0, accel_bias=0.0,
                                           gyro_noise_density=0.0)
    samples = sensors.read_trajectory(sensor_set, run)
    per_sensor = np.moveaxis(samples.linear_acceleration, 1, 0)
    measured = figures.machine_figures(dict(zip(samples.names, per_sensor, strict=True)), samples.rate)
    linear = frf.frequency_response(params, [steady.mean_speed(run)], local_points=sensor_set.positions)
    predicted = {"stroke_mm": 2e3 * linear.sifting_amplitude_m[0],
                 "working_angle_deg": linear.sifting_direction_deg[0],
                 "rectilinearity": linear.sifting_rectilinearity[0]}
    read = {key: np.array([getattr(f, key) for f in measured.sensors.values()]) for key in predicted}
    return read, predicted


@pytest.fixture(scope="module")
def healthy_and_weak(paper_params):
    factors = [1.0] * 4
    factors[WEAK_CORNER - 1] = 0.6
    return (_measured_and_linear(paper_params),
            _measured_and_linear(paper_params.replace(spring_stiffness_factors=factors)))


@pytest.mark.parametrize("key", ["stroke_mm", "working_angle_deg", "rectilinearity"])
def test_weak_spring_changes_the_figures_as_the_linear_model_predicts(healthy_and_weak, key):
    (healthy, healthy_linear), (weak, weak_linear) = healthy_and_weak
    change, predicted_change = weak[key] - healthy[key], weak_linear[key] - healthy_linear[key]
    # The change is resolved: well above the sensors' agreement with the true motion (1e-3 relative).
    assert np.abs(predicted_change).max() > 5e-3 * np.abs(healthy[key]).max()
    assert_allclose(change, predicted_change, rtol=0.05, atol=0.02 * np.abs(predicted_change).max())


def test_weak_spring_tilts_its_own_corner_most(healthy_and_weak):
    (healthy, _), (weak, _) = healthy_and_weak
    change = np.abs(weak["working_angle_deg"] - healthy["working_angle_deg"])
    assert int(np.argmax(change)) == WEAK_CORNER - 1
