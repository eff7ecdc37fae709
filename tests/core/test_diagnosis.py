"""Model-based diagnosis: faults injected into the nonlinear twin are found from its noisy IMUs.

The data come from the nonlinear model (vibsep_core.integrate, RK4) read by the virtual sensors
with the default noise and bias; the diagnosis only sees the accelerations (and the shaft angle
where stated) and the nominal parameters.
"""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, diagnosis, integrate, sensors

SETTLE_S = 8.0  # the slowest mode (3.2 Hz, zeta 0.07) decays by e^-11 in this time
STEADY_S = 20.0
FACTOR_TOLERANCE = 0.05  # the acceptance: every factor within +/- 0.05
BETAS = {"beta0": 0.0, "beta45": math.pi / 4}
CASES = {
    "healthy": ([1, 1, 1, 1], [1, 1]),
    "corner1": ([0.6, 1, 1, 1], [1, 1]),
    "corner2": ([1, 0.6, 1, 1], [1, 1]),
    "corner3": ([1, 1, 0.6, 1], [1, 1]),
    "corner4": ([1, 1, 1, 0.6], [1, 1]),
    "shaft2": ([1, 1, 1, 1], [1, 0.8]),
}


def _twin_readings(params, *, seed=0, noise=True, duration=SETTLE_S + STEADY_S, setpoint=None):
    run = integrate.simulate(params, duration, setpoint=setpoint)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(params, seed=seed), run, noise=noise)
    shaft_angle = np.interp(samples.t, run.t, run.q[:, 6])
    return samples.linear_acceleration, samples.rate, shaft_angle


@pytest.fixture(scope="module")
def nominal(paper_params):
    return {name: paper_params.replace(beta=beta) for name, beta in BETAS.items()}


@pytest.mark.parametrize("beta_name", BETAS)
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
def test_injected_faults_are_recovered_and_named(nominal, beta_name, case, phase_reference):
    params = nominal[beta_name]
    springs, shafts = CASES[case]
    acceleration, rate, angle = _twin_readings(params.replace(spring_stiffness_factors=springs,
                                                              unbalance_factors=shafts))
    found = diagnosis.diagnose(acceleration, rate, params,
                               shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert_allclose(found.spring_stiffness_factors, springs, atol=FACTOR_TOLERANCE)
    assert_allclose(found.unbalance_factors, shafts, atol=FACTOR_TOLERANCE)
    assert found.observable.all()
    assert found.explained and found.chi_square <= diagnosis.Thresholds().max_chi_square
    # The estimate is as good as its stated uncertainty (4 sigma: 48 estimates over the table).
    error = np.concatenate([found.spring_stiffness_factors - springs, found.unbalance_factors - shafts])
    stds = np.concatenate([found.spring_stiffness_factors_std, found.unbalance_factors_std])
    assert np.all(np.abs(error) <= 4 * stds + 1e-3)
    if case == "healthy":
        assert found.findings == (diagnosis.NO_FAULT,)
        assert found.spring_stiffness_factors.min() > 0.9
    elif case.startswith("corner"):
        corner = int(case[-1])
        assert len(found.findings) == 1
        assert found.findings[0].startswith(f"spring {corner} ({diagnosis.CORNER_LABELS[corner - 1]}) at 6")
    else:
        assert len(found.findings) == 1 and found.findings[0].startswith("shaft 2's unbalance 80 % of nominal")
    # Noise and the linear model's error leave ~1e-4; an unexplained 0.6 spring would leave ~5e-3.
    assert found.residual < 1e-3


@pytest.mark.parametrize("beta_name", BETAS)
def test_linear_model_predicts_the_noise_free_sensors_within_the_model_error(nominal, beta_name):
    """The floor MODEL_ERROR in the weights is what the linear model misses of the nonlinear twin."""
    params = nominal[beta_name].replace(spring_stiffness_factors=[1, 1, 0.6, 1], unbalance_factors=[1, 0.9])
    acceleration, rate, angle = _twin_readings(params, noise=False)
    measured = diagnosis.first_harmonics(acceleration, rate, shaft_angle=angle)
    model = diagnosis.fault_model(params, measured.speed_rad_s)
    predicted = model.amplitudes([1, 1, 0.6, 1, 1, 0.9])
    largest = np.abs(measured.amplitudes).max()
    assert np.abs(measured.amplitudes.reshape(-1) - predicted).max() <= diagnosis.MODEL_ERROR * largest


@pytest.mark.parametrize("factors", [[0.5, 1, 1, 1, 1, 1], [1, 0.8, 1.2, 0.7, 0.9, 1.1], [0, 1, 1, 1, 1, 0.5]])
def test_affine_fault_model_equals_the_linearised_faulty_machine(paper_params, factors):
    """K(f) affine in the spring factors and F linear in the unbalance factors, against
    analysis.linearize of the faulty machine itself (an independent linearisation)."""
    speed = paper_params.omega
    model = diagnosis.fault_model(paper_params, speed)
    faulty = paper_params.replace(spring_stiffness_factors=factors[:4], unbalance_factors=factors[4:])
    direct = diagnosis.fault_model(faulty, speed).readout @ analysis.linearize(faulty, speed=speed).response()
    assert_allclose(model.amplitudes(factors), direct, rtol=0, atol=2e-4 * np.abs(direct).max())


def test_fault_model_jacobian_equals_finite_differences(paper_params):
    model = diagnosis.fault_model(paper_params.replace(beta=0.3), paper_params.omega)
    point = np.array([0.9, 1.0, 0.7, 1.1, 1.0, 0.95])
    _, jacobian = model.jacobian(point)
    step = 1e-6
    for column in range(6):
        ahead, behind = point.copy(), point.copy()
        ahead[column] += step
        behind[column] -= step
        difference = (model.amplitudes(ahead) - model.amplitudes(behind)) / (2 * step)
        assert_allclose(jacobian[:, column], difference, rtol=1e-6, atol=1e-6 * np.abs(difference).max())


def test_noisy_sensors_at_beta_0_report_the_springs_not_observable(nominal):
    """At beta = 0 the force is along the springs' soft direction, far above resonance, so the
    springs are seen through a small share of the response (see the README's table); with
    sensors 30 times noisier than the default (a cheap MEMS part) their factors are reported as
    not observable instead of as numbers, while the unbalances stay measured."""
    params = nominal["beta0"]
    run = integrate.simulate(params.replace(spring_stiffness_factors=[1, 1, 0.6, 1]), SETTLE_S + STEADY_S)
    noisy = sensors.SensorSet.corners(params, accel_noise_density=30 * 1.5e-3)
    samples = sensors.read_trajectory(noisy, run)
    found = diagnosis.diagnose(samples.linear_acceleration, samples.rate, params,
                               shaft_angle=np.interp(samples.t, run.t, run.q[:, 6]))
    assert not found.observable[:4].any() and found.observable[4:].all()
    assert np.all(found.spring_stiffness_factors_std > diagnosis.Thresholds().max_observable_std)
    for corner in range(1, 5):
        assert any(f.startswith(f"spring {corner} ") and "not observable" in f for f in found.findings)
    assert_allclose(found.unbalance_factors, [1, 1], atol=FACTOR_TOLERANCE)


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
@pytest.mark.parametrize("change", ["frame_mass_plus_10_percent", "roll_inertia_plus_10_percent"])
def test_a_change_outside_the_fault_model_is_reported_unexplained(nominal, change, phase_reference):
    """A machine heavier than its nominal is no combination of springs and unbalances: the fit's
    residual is far above the error model's (reduced chi-square > the limit), and the diagnosis
    says so instead of reporting the compromise factors as faults."""
    params = nominal["beta45"]
    changed = (params.replace(M=1.1 * params.M) if change.startswith("frame_mass")
               else params.replace(J_x1=1.1 * params.J_x1))
    acceleration, rate, angle = _twin_readings(changed)
    found = diagnosis.diagnose(acceleration, rate, params,
                               shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert not found.explained and found.chi_square > diagnosis.Thresholds().max_chi_square
    assert not found.observable.any()
    assert len(found.findings) == 1 and found.findings[0].startswith(diagnosis.UNEXPLAINED)
    assert f"relative residual {found.residual:.2g}" in found.findings[0]
    # The healthy machine's residual (noise and model error) is some 7e-5; this one is well above.
    assert found.residual > 4e-4


def test_too_short_data_is_refused(nominal):
    params = nominal["beta0"]
    acceleration, rate, angle = _twin_readings(params, duration=SETTLE_S + 10.0)
    with pytest.raises(diagnosis.DiagnosisError, match="too short: 18 s of sensor data, needs 20 s"):
        diagnosis.diagnose(acceleration, rate, params, shaft_angle=angle)


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
def test_a_run_up_is_not_steady(nominal, phase_reference):
    params = nominal["beta0"]
    ramp = (np.array([0.0, 4.0, 24.0]), np.array([60.0, 60.0, 104.72]))
    acceleration, rate, angle = _twin_readings(params, duration=24.0, setpoint=ramp)
    with pytest.raises(diagnosis.DiagnosisError, match="not at steady speed: the speed changes by"):
        diagnosis.diagnose(acceleration, rate, params,
                           shaft_angle=angle if phase_reference == "shaft_angle" else None)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"acceleration": np.zeros((100, 4))}, "acceleration: must have shape"),
    ({"acceleration": np.full((12000, 4, 3), np.nan)}, "acceleration: must be finite"),
    ({"rate": -1.0}, "rate: must be a sampling rate > 0 Hz"),
    ({"shaft_angle": np.zeros(5)}, "shaft_angle: must be 12000 finite angles"),
    ({"window_s": 5.0}, "window_s: must be >= 20 s"),
])
def test_malformed_input_names_the_field(paper_params, kwargs, message):
    arguments = {"acceleration": np.zeros((12000, 4, 3)), "rate": 500.0, **kwargs}
    acceleration, rate = arguments.pop("acceleration"), arguments.pop("rate")
    with pytest.raises(diagnosis.DiagnosisError, match=message):
        diagnosis.diagnose(acceleration, rate, paper_params, **arguments)


def test_json_keys(nominal):
    params = nominal["beta45"]
    acceleration, rate, angle = _twin_readings(params)
    keys = diagnosis.diagnose(acceleration, rate, params, shaft_angle=angle).as_dict().keys()
    assert list(keys) == ["spring_stiffness_factors", "spring_stiffness_factors_std", "unbalance_factors",
                          "unbalance_factors_std", "speed_rad_s", "residual", "chi_square", "explained",
                          "findings"]
