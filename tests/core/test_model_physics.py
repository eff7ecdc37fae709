"""The derived equations against independent answers: energy balance, the linear frequency
response built from the spring geometry by hand, symmetry, and the mass matrix."""

import numpy as np
import pytest
from hand_built import hand_built_frequency_response, hand_built_matrices
from numpy.testing import assert_allclose

from vibsep_core import analysis, model
from vibsep_core.integrate import simulate
from vibsep_core.steady import mean_speed, steady_window

DAMPERS = ("b_x", "b_y", "b_z", "b_x5", "b_y5", "b_z5", "bearing_friction_torque", "bearing_viscous_friction")


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_energy_is_conserved_without_damping_and_motor(paper_params, variant):
    params = paper_params.replace(T_s=0.0, **{key: 0.0 for key in DAMPERS})
    start = model.static_equilibrium(variant, params)
    # Shafts at speed and the frame kicked in every coordinate, so all couplings exchange energy.
    start[7:13] = [1e-3, 2e-2, -1e-2, 0.05, -0.03, 0.02]
    start[13] = params.omega
    run = simulate(params, 10.0, variant=variant, method="adaptive", initial_state=start,
                   sample_dt=0.01, rtol=1e-10, atol=1e-13)
    energy = np.array([model.total_energy(variant, state, params) for state in run.states])
    frame_kinetic = 0.5 * params.M * np.sum(start[7:10] ** 2)
    assert frame_kinetic > 1e-6 * energy[0]  # the check would see a lost frame energy
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-8


@pytest.mark.parametrize(
    "changes",
    [{}, {"beta": np.deg2rad(30.0)}, {"y_d": 0.019, "beta": np.deg2rad(60.0)}],
    ids=["paper-case", "beta-30deg", "y_d-19mm-beta-60deg"],
)
def test_steady_state_equals_linear_frequency_response(paper_params, paper_runs, changes):
    params = paper_params.replace(**changes)
    run = paper_runs["exact"] if not changes else simulate(params, 8.0, variant="exact")
    speed = mean_speed(run)
    expected = hand_built_frequency_response(params, speed)
    steady = analysis.steady_state(run)
    simulated = np.array([value["amplitude"] * np.exp(1j * value["phase_rad"]) for value in steady.values()])
    for group in (slice(0, 3), slice(3, 6)):  # m and rad are compared within their own kind
        reference = expected[group]
        significant = np.abs(reference) > 0.01 * np.max(np.abs(reference))
        error = np.abs(simulated[group] - reference)[significant] / np.abs(reference[significant])
        assert np.all(error < 5e-3), (steady, expected)


def test_beta_zero_keeps_motion_in_plane(paper_runs):
    run = paper_runs["exact"]
    window = steady_window(run)
    y = np.ptp(run.q[window, 1])
    for index in (0, 2):  # x and z: the frame stays in the plane of the force
        assert np.ptp(run.q[window, index]) < 1e-3 * y
    assert np.ptp(run.q[window, 4]) * np.hypot(run.params.y_1, run.params.z_1) < 1e-3 * y  # theta


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_no_eccentricity_no_motion(paper_params, variant):
    params = paper_params.replace(y_d=0.0)
    run = simulate(params, 3.0, variant=variant)
    assert run.qd[-1, 6] > 0.9 * params.omega  # the shafts do turn
    assert_allclose(run.q[:, :6], 0.0, atol=1e-15)


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_mass_matrix_symmetric_positive_definite(paper_runs, variant):
    run = paper_runs[variant]
    for q in run.q[::400]:
        mass = model.mass_matrix(variant, q, run.params)
        assert_allclose(mass, mass.T, rtol=0, atol=1e-14)
        assert np.min(np.linalg.eigvalsh(mass)) > 0


def test_mass_matrix_matches_equation_24_at_rest(paper_params):
    """Entries of Eq. 24 that the paper prints correctly, at q = 0."""
    p = paper_params
    for variant in ("paper", "exact"):
        mass = model.mass_matrix(variant, np.zeros(7), p)
        assert_allclose(mass[0, 0], p.M + 2 * p.M_d, rtol=1e-14)
        assert_allclose(mass[6, 6], 2 * p.J_zd + 2 * p.M_d * p.y_d**2, rtol=1e-14)
        # x-phi coupling: -(y_21 + y_22 + 2 c(beta) c(phi_d) y_d) M_d at beta = 0, phi_d = 0
        assert_allclose(mass[0, 5], -(p.r_O21[1] + p.r_O22[1] + 2 * p.y_d) * p.M_d, rtol=1e-14)


def test_modes_match_hand_built_undamped_system(paper_params):
    params = paper_params.replace(**{key: 0.0 for key in DAMPERS})
    mass, _, stiffness = hand_built_matrices(params)
    expected = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)) / (2 * np.pi)
    result = analysis.modes(params)
    assert_allclose(result["natural_frequencies_hz"], expected, rtol=1e-5)
    assert_allclose(result["damping_ratios"], 0.0, atol=1e-9)
    assert len(result["mode_shapes"]) == 6


def test_damping_ratios_match_single_mode_estimate(paper_params):
    """The z mode is uncoupled at beta = 0: zeta = c / (2 sqrt(k m)) from its diagonal terms."""
    mass, damping, stiffness = hand_built_matrices(paper_params)
    result = analysis.modes(paper_params)
    z_mode = int(np.argmax([abs(shape["z"]) for shape in result["mode_shapes"]]))
    expected = damping[2, 2] / (2 * np.sqrt(stiffness[2, 2] * mass[2, 2]))
    assert_allclose(result["damping_ratios"][z_mode], expected, rtol=1e-3)


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_accelerations_solve_the_equations_of_motion(paper_runs, variant):
    """The structured solver (translations eliminated first) against a general dense solve."""
    run = paper_runs[variant]
    for state, setpoint in zip(run.states[::500], run.setpoint[::500], strict=True):
        mass = model.mass_matrix(variant, state[:7], run.params)
        total = run.params.M + 2 * run.params.M_d
        assert_allclose(mass[:3, :3], total * np.eye(3), rtol=1e-14, atol=1e-12)
        force = model.generalized_forces(variant, state, run.params)
        force[6] += run.params.T_s / run.params.omega * (setpoint - state[13])
        assert_allclose(model.accelerations(variant, state, run.params, setpoint),
                        np.linalg.solve(mass, force), rtol=1e-10, atol=1e-12)
