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
        assert len(found.findings) == 1 and found.findings[0].startswith("exciter 2 at 80 % of its unbalance")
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


@pytest.mark.parametrize("factors", [[0.5, 1, 1, 1, 1, 1, 0, 0], [1, 0.8, 1.2, 0.7, 0.9, 1.1, 0, 0],
                                     [0, 1, 1, 1, 1, 0.5, 0, 0], [1, 1, 1, 1, 1, 1, 5.2, 0],
                                     [1, 0.9, 1, 1, 1, 0.8, 2.0, 0.3]])
def test_affine_fault_model_equals_the_linearised_faulty_machine(paper_params, factors):
    """K(f) affine in the spring factors, F linear in the unbalance factors, the material's
    dynamic stiffness affine in its mass and shaft 2's force turned by the exciters' phase,
    against analysis.linearize of the faulty machine itself (an independent linearisation)."""
    speed = paper_params.omega
    params = paper_params.replace(beta=0.5, material_position=DECK)
    model = diagnosis.fault_model(params, speed)
    faulty = params.replace(spring_stiffness_factors=factors[:4], unbalance_factors=factors[4:6],
                            material_mass=factors[6], gear_phase_error=factors[7])
    direct = diagnosis.fault_model(faulty, speed).readout @ analysis.linearize(faulty, speed=speed).response()
    assert_allclose(model.amplitudes(factors), direct, rtol=0, atol=2e-4 * np.abs(direct).max())


def test_fault_model_jacobian_equals_finite_differences(paper_params):
    model = diagnosis.fault_model(paper_params.replace(beta=0.3, material_position=(-0.1, 0.05, 0.1)),
                                  paper_params.omega)
    point = np.array([0.9, 1.0, 0.7, 1.1, 1.0, 0.95, 3.0, 0.2])
    _, jacobian = model.jacobian(point)
    for column in range(8):
        step = 1e-6 * max(1.0, abs(point[column]))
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


#: Material 0.1 m above the frame's centre of mass (paper x points down), on the deck.
DECK = (-0.1, 0.0, 0.0)


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
@pytest.mark.parametrize("change", ["material_off_its_assumed_place", "roll_inertia_plus_10_percent"])
def test_a_change_outside_the_fault_model_is_reported_unexplained(nominal, change, phase_reference):
    """The issue's false alarm: 5.2 kg (10 % of the frame) 0.1 m above the centre of mass at
    beta = 45 deg, diagnosed against a nominal that puts material at the centre of mass (springs
    at 45 % and 145 % before); and a frame whose roll inertia is 10 % above nominal. Neither is a
    combination of springs, unbalances and material where the nominal says: the fit's residual is
    far above the error model's, and the diagnosis says so instead of reporting factors."""
    params = nominal["beta45"]
    changed = (params.replace(material_mass=0.1 * params.M, material_position=DECK)
               if change.startswith("material") else params.replace(J_x1=1.1 * params.J_x1))
    acceleration, rate, angle = _twin_readings(changed)
    found = diagnosis.diagnose(acceleration, rate, params,
                               shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert not found.explained and found.chi_square > diagnosis.Thresholds().max_chi_square
    assert not found.observable.any()
    assert len(found.findings) == 1 and found.findings[0].startswith(diagnosis.UNEXPLAINED)
    assert f"relative residual {found.residual:.2g}" in found.findings[0]
    # The healthy machine's residual (noise and model error) is some 7e-5; this one is well above.
    assert found.residual > 4e-4


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
@pytest.mark.parametrize("case", ["overload", "weak_exciter"])
def test_material_on_the_deck_is_told_from_a_weak_exciter(nominal, case, phase_reference):
    """The issue's acceptance at beta = 45 deg: 10 % of the frame's mass on the deck (at the
    position the nominal gives) is recovered within 20 % and named "overload"; exciter 2 at 0.8
    within 0.05 and named, with no material found."""
    params = nominal["beta45"].replace(material_position=DECK)
    mass = 0.1 * params.M
    changed = (params.replace(material_mass=mass) if case == "overload" else params.replace(unbalance_factors=[1, 0.8]))
    acceleration, rate, angle = _twin_readings(changed)
    found = diagnosis.diagnose(acceleration, rate, params,
                               shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert found.explained
    if case == "overload":
        assert found.material_found
        assert_allclose(found.material_mass_kg, mass, rtol=0.2)
        assert_allclose(found.unbalance_factors, [1, 1], atol=FACTOR_TOLERANCE)
        assert len(found.findings) == 1 and found.findings[0].startswith(
            f"overload: about {found.material_mass_kg:.2g} kg on the deck"), found.findings
    else:
        assert not found.material_found
        assert_allclose(found.unbalance_factors, [1, 0.8], atol=FACTOR_TOLERANCE)
        assert abs(found.material_mass_kg) < 0.02 * params.M
        std = 100 * found.unbalance_factors_std[1]
        assert found.findings == (f"exciter 2 at 80 % of its unbalance (\u00b1 {std:.1f} %)",)
    assert_allclose(found.spring_stiffness_factors, [1, 1, 1, 1], atol=FACTOR_TOLERANCE)
    # The estimate is as good as its stated uncertainty.
    assert abs(found.material_mass_kg - (mass if case == "overload" else 0.0)) <= 4 * found.material_mass_kg_std + 0.01


def test_without_a_phase_reference_at_beta_0_material_and_unbalance_are_not_told_apart(nominal):
    """Far above resonance with the force along the soft springs (beta = 0) and the material at
    the centre of mass, the response scales as u / (M + m): without the shaft angle the fit cannot
    separate material from the exciters' unbalance (their correlation near 1 in the covariance),
    and says so and what would. (Material 0.1 m above the centre adds roll inertia: separable.)"""
    params = nominal["beta0"]
    acceleration, rate, _ = _twin_readings(params.replace(material_mass=0.1 * params.M))
    found = diagnosis.diagnose(acceleration, rate, params)
    assert found.explained
    assert found.material_unbalance_correlation > 0.99
    assert any(text.startswith("these data cannot tell material on the deck from the exciters' unbalance")
               and "a coast-down" in text and "beta \u2260 0" in text for text in found.findings), found.findings
    # The shaft angle separates them even at beta = 0 (through the phase of the stiffness-controlled share).
    acceleration, rate, angle = _twin_readings(params.replace(material_mass=0.1 * params.M))
    referenced = diagnosis.diagnose(acceleration, rate, params, shaft_angle=angle)
    assert referenced.material_found and referenced.findings[0].startswith("overload")
    assert_allclose(referenced.material_mass_kg, 0.1 * params.M, rtol=0.2)


@pytest.fixture(scope="module")
def self_synchronised_run(paper_params):
    """40 s of the 8-DOF machine (no gear) with spring 3 at 0.6, stepped 1 ms at a time by the
    live twin's integrate.FixedStepSimulator: the exciters lock in the first 20 s, the last 20 s
    are diagnosed."""
    params = paper_params.replace(drive="self_synchronised")
    simulator = integrate.FixedStepSimulator(params=params.replace(spring_stiffness_factors=[1, 1, 0.6, 1]))
    states = [simulator.state.copy()]
    for _ in range(40000):
        simulator.advance(1, params.omega)
        states.append(simulator.state.copy())
    states = np.array(states)
    count = len(states)
    run = integrate.Trajectory(t=np.arange(count) * simulator.dt, q=states[:, :8], qd=states[:, 8:],
                               torque=np.zeros(count), setpoint=np.full(count, params.omega), variant="exact",
                               params=simulator.params, torque_2=np.zeros(count),
                               setpoint_2=np.full(count, params.omega_2))
    samples = sensors.read_trajectory(sensors.SensorSet.corners(params, seed=0), run)
    steady = run.t >= 20.0
    delta = float(np.angle(np.mean(np.exp(1j * (run.q[steady, 6] - run.q[steady, 7])))))
    return params, samples, np.interp(samples.t, run.t, run.q[:, 6]), delta


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
def test_a_self_synchronised_machine_is_diagnosed_with_the_exciters_phase_estimated(self_synchronised_run,
                                                                                    phase_reference):
    """Without a gear the phase between the shafts is the machine's own: the fit estimates it
    (against the simulated phi_1 - phi_2) beside the faults, and finds the weak spring."""
    params, samples, angle, delta = self_synchronised_run
    found = diagnosis.diagnose(samples.linear_acceleration, samples.rate, params,
                               shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert found.explained
    assert_allclose(found.spring_stiffness_factors, [1, 1, 0.6, 1], atol=FACTOR_TOLERANCE)
    assert_allclose(found.unbalance_factors, [1, 1], atol=FACTOR_TOLERANCE)
    assert abs(np.angle(np.exp(1j * (found.phase_difference_rad - delta)))) < 0.01
    assert found.findings[0].startswith(f"spring 3 ({diagnosis.CORNER_LABELS[2]}) at "), found.findings
    # With the phase held at the nominal's (the geared fit of today) these data are not explained.
    geared = diagnosis.diagnose(samples.linear_acceleration, samples.rate, params.replace(drive="geared"),
                                shaft_angle=angle if phase_reference == "shaft_angle" else None)
    assert not geared.explained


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


@pytest.fixture(scope="module")
def start_from_rest(nominal):
    """The live twin's start: at rest until the drive comes up (3 s), its 50 rad/s^2 ramp to the
    paper's 1000 rpm, then the motor settling."""
    params = nominal["beta0"]
    ramp = (np.array([0.0, 3.0, 3.0 + 104.72 / 50.0]), np.array([0.0, 0.0, 104.72]))
    return params, *_twin_readings(params, duration=STEADY_S + 9.0, setpoint=ramp)


@pytest.mark.parametrize("phase_reference", ["shaft_angle", "signals"])
@pytest.mark.parametrize("start_s", np.arange(0.0, 9.01, 0.5))
def test_a_window_over_the_start_is_refused_or_right(start_from_rest, phase_reference, start_s):
    """Every 20 s window from the first sample on, as a live diagnosis takes them: one that holds
    part of the run-up is refused as not steady, never read as weaker exciters or material (from
    the signals' phase a run-up at its start read as exciters at 69-93 %)."""
    params, acceleration, rate, angle = start_from_rest
    window = slice(round(start_s * rate), round((start_s + STEADY_S) * rate))
    try:
        found = diagnosis.diagnose(acceleration[window], rate, params,
                                   shaft_angle=angle[window] if phase_reference == "shaft_angle" else None)
    except diagnosis.DiagnosisError as error:
        assert str(error).startswith(("not at steady speed", "not at steady running")), error
        assert start_s < 6.0  # the motor has settled 1 s after its ramp: such windows are steady
    else:
        assert_allclose(found.unbalance_factors, [1, 1], atol=FACTOR_TOLERANCE)
        assert found.findings == (diagnosis.NO_FAULT,)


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
                          "unbalance_factors_std", "material_mass_kg", "material_mass_kg_std",
                          "material_unbalance_correlation", "phase_difference_rad", "speed_rad_s", "residual",
                          "chi_square", "explained", "findings"]
