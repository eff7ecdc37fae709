"""Faults of a real machine in the derived model: weak or broken springs, unequal exciters, a gear
meshed a tooth off — against the hand-built linear model (:mod:`hand_built`), which knows the
documented corner order and nothing of the derivation."""

import numpy as np
import pytest
from hand_built import axial_momentum, hand_built_frequency_response, hand_built_matrices
from numpy.testing import assert_allclose

from vibsep_core import analysis, model
from vibsep_core.integrate import simulate
from vibsep_core.steady import mean_speed

#: One weak spring (corner 3 = (x_1, -y_1, +z_1)), unequal exciters, gears a little off.
FAULTY = {"spring_stiffness_factors": [1.0, 1.0, 0.6, 1.0], "unbalance_factors": [1.0, 0.8],
          "gear_phase_error": 0.1}


def _simulated_amplitudes(run):
    steady = analysis.steady_state(run)
    return np.array([value["amplitude"] * np.exp(1j * value["phase_rad"]) for value in steady.values()])


def _relative_errors(simulated, reference):
    """Relative error of each coordinate above 1 % of the largest of its kind (m or rad)."""
    errors = {}
    for group in (slice(0, 3), slice(3, 6)):
        scale = np.max(np.abs(reference[group]))
        for index in np.arange(6)[group]:
            if abs(reference[index]) > 0.01 * scale:
                error = abs(simulated[index] - reference[index]) / abs(reference[index])
                errors[model.FRAME_COORDINATES[index]] = error
    return errors


@pytest.mark.parametrize(
    "changes",
    [{}, {"spring_stiffness_factors": [0.0, 1.0, 1.0, 1.0]}, {"spring_stiffness_factors": [1.0, 0.5, 1.0, 0.7]},
     {"spring_damping_factors": [1.0, 1.0, 0.2, 1.0]}, {"unbalance_factors": [1.0, 0.3]}],
    ids=["healthy", "corner-1-broken", "corners-2-4-weak", "damper-3-weak", "unequal-shafts"],
)
def test_linear_matrices_follow_the_documented_corners(paper_params, changes):
    """Stiffness and damping at equilibrium (shafts at rest) equal the spring-by-spring sums."""
    params = paper_params.replace(beta=np.deg2rad(20.0), **changes)
    linear = analysis.linearize(params, speed=0.0)
    mass, damping, stiffness = hand_built_matrices(params)
    # Not in the hand-built model: the eccentrics' gravity stiffness and the equilibrium's small
    # rotation under their weight (both about 1e-6 of the springs' terms).
    assert_allclose(linear.stiffness, stiffness, rtol=0, atol=1e-5 * np.max(np.abs(stiffness)))
    assert_allclose(linear.damping, damping, rtol=0, atol=1e-5 * np.max(np.abs(damping)))
    assert_allclose(linear.mass, mass, rtol=0, atol=1e-6 * np.max(np.abs(mass)))


@pytest.mark.parametrize(
    "changes",
    [FAULTY, FAULTY | {"beta": np.deg2rad(45.0)},
     {"spring_stiffness_factors": [0.0, 1.0, 1.0, 1.0], "spring_damping_factors": [1.0, 1.0, 0.3, 1.0],
      "beta": np.deg2rad(30.0)}],
    ids=["weak-spring-unequal-shafts-beta-0", "weak-spring-unequal-shafts-beta-45deg",
         "broken-spring-weak-damper-beta-30deg"],
)
def test_faulty_steady_state_equals_linear_frequency_response(paper_params, changes):
    params = paper_params.replace(**changes)
    run = simulate(params, 8.0, variant="exact")
    expected = hand_built_frequency_response(params, mean_speed(run))
    errors = _relative_errors(_simulated_amplitudes(run), expected)
    assert len(errors) >= 5  # the faults move the frame out of its plane
    assert max(errors.values()) < 5e-3, errors


def test_a_weak_spring_moves_the_frame_out_of_plane(paper_params, paper_runs):
    """At beta = 0 the healthy frame moves in its plane (y, psi, phi); a weak spring adds x, z
    and theta, five orders of magnitude above the healthy machine's round-off."""
    healthy = analysis.steady_state(paper_runs["exact"])
    weak = analysis.steady_state(simulate(paper_params.replace(spring_stiffness_factors=[1, 1, 0.6, 1]), 8.0))
    y = healthy["y"]["amplitude"]
    for steady, low, high in ((healthy, 0.0, 1e-6), (weak, 1e-4, 1e-2)):
        for name, lever in (("x", 1.0), ("z", 1.0), ("theta", paper_params.z_1)):
            assert low * y < steady[name]["amplitude"] * lever < high * y, (name, steady[name])


@pytest.mark.parametrize(
    ("changes", "equivalent"),
    [({"spring_stiffness_factors": [0.5] * 4}, {"k_x": 0.5 * 882143.2, "k_y": 0.5 * 4801.0, "k_z": 0.5 * 18946.3}),
     ({"spring_damping_factors": [2.0] * 4}, {"b_x": 2 * 273.5, "b_y": 2 * 26.5, "b_z": 2 * 77.0}),
     ({"unbalance_factors": [0.4, 0.4]}, {"y_d": 0.4 * 0.0057}),
     ({"gear_phase_error": 0.0}, {})],
    ids=["stiffness", "damping", "unbalance", "no-phase-error"],
)
def test_uniform_factors_equal_scaled_parameters(paper_params, changes, equivalent):
    """A factor equal on every spring (shaft) is the scaled paper parameter: the defaults, all
    factors 1, are the paper's machine."""
    assert paper_params.k_x == 882143.2 and paper_params.b_x == 273.5 and paper_params.y_d == 0.0057
    faulty, scaled = paper_params.replace(**changes), paper_params.replace(**equivalent)
    rng = np.random.default_rng(11)
    for variant in ("paper", "exact"):
        for _ in range(3):
            state = np.concatenate([rng.uniform(-0.01, 0.01, 6), rng.uniform(-3, 3, 1),
                                    rng.uniform(-0.5, 0.5, 6), [100.0]])
            assert_allclose(model.generalized_forces(variant, state, faulty),
                            model.generalized_forces(variant, state, scaled), rtol=1e-12, atol=1e-9)
            assert_allclose(model.mass_matrix(variant, state[:7], faulty),
                            model.mass_matrix(variant, state[:7], scaled), rtol=1e-13, atol=1e-15)


def test_gear_phase_error_turns_shaft_two(paper_params):
    """Shaft 2 at -phi_d + eps: the phase error is the same as turning shaft 2 alone by eps,
    seen in the x force of the frame at rest (only shaft 2 eccentric)."""
    params = paper_params.replace(unbalance_factors=[0.0, 1.0], gear_phase_error=0.3, g=0.0)
    state = np.zeros(14)
    state[13] = params.omega
    for phi_d in np.linspace(0, 2 * np.pi, 7):
        state[6] = phi_d
        force = model.generalized_forces("exact", state, params)
        # Centrifugal force of the eccentric at angle eps - phi_d from frame y (beta = 0).
        angle = params.gear_phase_error - phi_d
        expected = params.M_d * params.y_d * params.omega**2 * np.array([-np.sin(angle), np.cos(angle)])
        assert_allclose(force[:2], expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("changes", [{}, FAULTY, FAULTY | {"gear_phase_error": -0.5}],
                         ids=["healthy", "faulty", "large-phase-error"])
def test_static_equilibrium_moves_with_the_faults(paper_params, changes):
    """At rest with the shafts at phi_d = 0 the eccentrics' weight is a moment about z,
    ``-M_d g (e_1 + e_2 cos eps)``; the frame settles where the hand-built springs balance it
    (the frame's own weight is balanced by the springs' preload in either model)."""
    params = paper_params.replace(**changes)
    e_1, e_2 = (factor * params.y_d for factor in params.unbalance_factors)
    load = np.zeros(6)
    load[5] = -params.M_d * params.g * (e_1 + e_2 * np.cos(params.gear_phase_error))
    _, _, stiffness = hand_built_matrices(params)
    expected = np.linalg.solve(stiffness, load)
    settled = model.static_equilibrium("exact", params)[:6]
    assert_allclose(settled, expected, rtol=0, atol=1e-4 * np.max(np.abs(expected)))


@pytest.mark.parametrize("unbalance_factors", [[1.0, 1.0], [1.0, 0.8], [0.5, 1.0], [1.0, 0.0]])
@pytest.mark.parametrize("j_zd", [0.015, 1e-6])
def test_gyroscopic_coupling_is_the_unequal_eccentrics_momentum(paper_params, unbalance_factors, j_zd):
    """The frame's psi-theta coupling at speed is the shafts' net axial momentum ``h``.

    The shafts' own spins ``J_zd speed`` cancel (one turns each way, both have ``J_zd``) with
    equal or unequal unbalances; the eccentric masses' ``M_d e_i^2 speed`` cancel only when
    the eccentricities are equal.
    """
    params = paper_params.replace(unbalance_factors=unbalance_factors, J_zd=j_zd, y_d=0.019)
    damping = analysis.linearize(params).damping
    coupling = (damping[3, 4] - damping[4, 3]) / 2
    expected = axial_momentum(params, params.omega)
    spin_scale = 0.015 * params.omega  # what J_zd's spins would give if they did not cancel
    assert abs(coupling - expected) < 1e-6 * spin_scale
    if unbalance_factors[0] != unbalance_factors[1]:
        assert abs(coupling) > 1e-2 * spin_scale


def test_gyroscopic_coupling_shows_in_the_simulated_response(paper_params):
    """With very unequal shafts (one without eccentric, 19 mm on the other) the simulated steady
    state agrees with the linear response with the gyroscopic coupling, not without it."""
    params = paper_params.replace(y_d=0.019, unbalance_factors=[1.0, 0.0], beta=np.deg2rad(45.0),
                                  spring_stiffness_factors=[1.0, 0.5, 1.0, 1.0])
    run = simulate(params, 8.0, variant="exact")
    speed = mean_speed(run)
    simulated = _simulated_amplitudes(run)
    with_coupling = hand_built_frequency_response(params, speed)
    without = hand_built_frequency_response(params, speed, gyroscopic=False)
    theta = 4
    effect = abs(with_coupling[theta] - without[theta]) / abs(with_coupling[theta])
    assert effect > 5e-4  # large enough to see against the linear model's own error
    assert abs(simulated[theta] - with_coupling[theta]) / abs(with_coupling[theta]) < 0.6 * effect
