"""The ungeared machine (``drive = self_synchronised``, eight coordinates) against independent
answers: energy balance, the geared model as the limit of a stiff torsional coupling, and its
own parameters, state and drive API."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, model
from vibsep_core.integrate import FixedStepSimulator, simulate
from vibsep_core.params import ParameterError, load_params, parse_assignment

DAMPERS = ("b_x", "b_y", "b_z", "b_x5", "b_y5", "b_z5", "bearing_friction_torque", "bearing_viscous_friction")


@pytest.fixture(scope="module")
def sync_params(paper_params):
    return paper_params.replace(drive="self_synchronised")


@pytest.mark.parametrize("variant", ["paper", "exact"])
@pytest.mark.parametrize("k_t", [0.0, 50.0], ids=["free-shafts", "torsional-coupling"])
def test_energy_is_conserved_without_damping_and_motors(sync_params, variant, k_t):
    params = sync_params.replace(T_s=0.0, T_s_2=0.0, k_t=k_t, **{key: 0.0 for key in DAMPERS})
    start = model.static_equilibrium(variant, params)
    # The frame kicked in every coordinate and the shafts at different speeds, so that the phase
    # difference runs through every value (free shafts) or the coupling twists and swings.
    start[8:14] = [1e-3, 2e-2, -1e-2, 0.05, -0.03, 0.02]
    start[14], start[15] = params.omega, 0.9 * params.omega
    run = simulate(params, 10.0, variant=variant, method="adaptive", initial_state=start,
                   sample_dt=0.01, rtol=1e-10, atol=1e-13)
    energy = np.array([model.total_energy(variant, state, params) for state in run.states])
    assert np.ptp(run.phase_difference) > (100.0 if k_t == 0 else 0.1)
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-8


@pytest.mark.parametrize(
    "changes",
    [{}, {"beta": np.deg2rad(45.0), "y_d": 0.012, "gear_phase_error": 0.3}],
    ids=["paper-case", "beta-45deg-gear-error"])
def test_stiff_torsional_coupling_reproduces_the_geared_model(paper_params, changes):
    """A coupling ``k_t (phi_1 - phi_2 - gear_phase_error)`` stiff enough stands in for the gear.

    Tolerance, derived: the coupling carries what the gear carried, chiefly the two eccentrics'
    opposite gravity torques ``M_d g y_d`` and the torques of the frame's acceleration on them,
    ``M_d y_d a`` (``a = W^2 |y|``), so it twists by ``eps = M_d y_d (g + a) / k_t`` (quasi-
    statically: its torsional mode, ``sqrt(2 k_t / J_zd)`` = 1150 rad/s, is 11 times the
    running speed). A twist ``eps`` moves shaft 2's force by ``eps`` of itself: the frame's
    motion differs by that fraction. Both runs start at rest with half the stall torque on each
    shaft (the geared motor's torque, shared); compared sample by sample within ``10 eps``.
    """
    geared = paper_params.replace(**changes)
    k_t = 1e4
    ungeared = geared.replace(drive="self_synchronised", T_s=geared.T_s / 2, T_s_2=geared.T_s / 2, k_t=k_t,
                              initial_phase_difference=geared.gear_phase_error)
    reference = simulate(geared, 6.0, dt=1e-4)
    run = simulate(ungeared, 6.0, dt=1e-4)
    y_peak = np.max(np.abs(reference.q[:, 1] - reference.q[0, 1]))
    eps = geared.M_d * geared.y_d * (geared.g + geared.omega**2 * y_peak) / k_t
    twist = run.phase_difference - geared.gear_phase_error
    assert np.max(np.abs(twist)) < 2 * eps
    for group in (slice(0, 3), slice(3, 6)):
        scale = np.max(np.abs(reference.q[:, group] - reference.q[0, group]))
        assert np.max(np.abs(run.q[:, group] - reference.q[:, group])) < 10 * eps * scale
    assert np.max(np.abs(run.q[:, 6] - reference.q[:, 6])) < 10 * eps
    steady, expected = analysis.steady_state(run), analysis.steady_state(reference)
    for name in ("y", "psi"):
        assert steady[name]["amplitude"] == pytest.approx(expected[name]["amplitude"], rel=10 * eps)


def test_mass_matrix_of_eight_coordinates(sync_params):
    """Symmetric positive definite; the shafts' own inertias on the diagonal, no direct coupling."""
    p = sync_params
    for variant in model.VARIANTS:
        mass = model.mass_matrix(variant, np.zeros(8), p)
        assert mass.shape == (8, 8)
        assert_allclose(mass, mass.T, atol=1e-14)
        assert np.min(np.linalg.eigvalsh(mass)) > 0
        assert_allclose(mass[:3, :3], (p.M + 2 * p.M_d) * np.eye(3), rtol=1e-14)
        assert_allclose([mass[6, 6], mass[7, 7]], p.J_zd + p.M_d * p.y_d**2, rtol=1e-14)
        assert mass[6, 7] == 0.0
        # The geared shaft's inertia is the two shafts' together (phi_d = phi_1 = phi_2).
        geared = model.mass_matrix(variant, np.zeros(7), p.replace(drive="geared"))
        assert_allclose(geared[6, 6], mass[6, 6] + mass[7, 7], rtol=1e-14)


def test_start_and_state(sync_params):
    params = sync_params.replace(initial_phase_difference=1.2)
    start = model.static_equilibrium("exact", params)
    assert start.shape == (16,) and start[6] == 0.0 and start[7] == -1.2
    assert_allclose(model.generalized_forces("exact", start, params)[:6], 0.0, atol=1e-9)  # at rest
    assert model.coordinates(params) == ("x", "y", "z", "psi", "theta", "phi", "phi_1", "phi_2")
    with pytest.raises(ValueError, match=r"state must have shape \(16,\)"):
        model.generalized_forces("exact", np.zeros(14), params)


def test_parameters_of_the_drive(paper_params):
    assert paper_params.drive == "geared" and paper_params.motor_model == "linear"
    assert (paper_params.T_s_2, paper_params.omega_2) == (paper_params.T_s, paper_params.omega)
    assert paper_params.as_vector().shape == (52,)  # the drive's keys are not the derivation's
    assert parse_assignment("drive=self_synchronised") == ("drive", "self_synchronised")
    for text, message in [("drive=gear", "drive: must be one of geared, self_synchronised (got 'gear')"),
                          ("motor_model=2", "motor_model: must be one of linear, induction (got '2')"),
                          ("s_k=0", "s_k: must be in [0.001, 1]"), ("T_k_2=-1", "T_k_2: must be >= 0 N m"),
                          ("k_t=nan", "k_t: must be >= 0 N m/rad"), ("omega_2=0", "omega_2: must be > 0 rad/s"),
                          ("initial_phase_difference=4", "initial_phase_difference: must be in [-3.14159")]:
        with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)")
                           .replace("[", r"\[")):
            key, value = parse_assignment(text)
            load_params(overrides={key: value})
    with pytest.raises(ParameterError, match="drive: must be one of"):
        load_params(overrides={"drive": 1.0})


def test_induction_motor_follows_the_kloss_curve(sync_params):
    params = sync_params.replace(motor_model="induction", T_k=6.0, s_k=0.3, T_k_2=4.0, s_k_2=0.2)
    speeds = np.array([0.0, 50.0, 100.0, 104.72, 110.0])
    for motor, (t_k, s_k) in ((1, (6.0, 0.3)), (2, (4.0, 0.2))):
        slip = 1 - speeds / params.omega
        with np.errstate(divide="ignore", invalid="ignore"):
            kloss = np.where(slip == 0, 0.0, 2 * t_k / (slip / s_k + s_k / slip))
        assert_allclose(model.motor_torques(params, speeds, params.omega, motor), kloss, rtol=1e-12, atol=1e-15)
    # Breakdown torque at the breakdown slip, in the compiled kernel too.
    state = model.static_equilibrium("exact", params)
    state[14], state[15] = (1 - 0.3) * params.omega, (1 - 0.2) * params.omega
    free = model.generalized_forces("exact", state, params)
    mass = model.mass_matrix("exact", state[:8], params)
    torque = mass @ model.accelerations("exact", state, params, params.omega) - free
    assert_allclose(torque[6:], [6.0, 4.0], rtol=1e-9)


def test_fixed_step_simulator_with_two_setpoints(sync_params):
    """The live twin's API: one setpoint per motor; the default puts both on one supply."""
    sim = FixedStepSimulator("exact", sync_params)
    assert sim.state.shape == (16,) and sim.self_synchronised
    sim.advance(2000, 80.0, 60.0)
    assert sim.setpoint == 80.0 and sim.setpoint_2 == 60.0
    assert sim.state[14] > sim.state[15] > 0  # motor 2 is held back
    assert sim.torque > 0 and sim.torque_2 > 0
    run = simulate(sync_params, 2.0, setpoint=80.0, setpoint_2=60.0)
    assert_allclose(sim.state, run.states[-1], rtol=1e-12, atol=1e-15)
    sim.advance(10, 50.0)  # one supply: motor 2 at 50 omega_2 / omega
    assert sim.setpoint_2 == pytest.approx(50.0 * sync_params.omega_2 / sync_params.omega)
    sim.set_params(sync_params.replace(drive="geared"))  # another machine: from rest, time kept
    assert sim.state.shape == (14,) and sim.t == pytest.approx(2.01)


def test_virtual_sensors_read_the_ungeared_machine(sync_params):
    """The IMUs of a self-synchronised run: recorded and live readings agree, and the centre
    point's specific force is the frame's acceleration minus gravity (second differences of the
    recorded positions, within their (W dt)^2 / 12 = 1e-3 and the small angles' g phi = 3e-3)."""
    from vibsep_core import sensors
    from vibsep_core.axes import PAPER_TO_ROS

    run = simulate(sync_params, 3.0)
    centre = sensors.SensorSet(names=("centre",), positions=np.zeros((1, 3)), rate=1000.0, accel_noise_density=0.0,
                               accel_bias=0.0, gyro_noise_density=0.0, seed=0)
    samples = sensors.read_trajectory(centre, run, noise=False)
    live = sensors.LiveSensors(centre, "exact", sync_params)
    k = len(run.t) - 1
    force, rate = live.read(run.states[k], float(run.setpoint[k]), None, float(run.setpoint_2[k]))
    assert_allclose(force, samples.linear_acceleration[k], rtol=1e-12, atol=1e-12)
    assert_allclose(rate, samples.angular_velocity[k], rtol=1e-12, atol=1e-15)
    dt = run.t[1] - run.t[0]
    acceleration = (run.q[2:, :3] - 2 * run.q[1:-1, :3] + run.q[:-2, :3]) / dt**2
    expected = (acceleration - [sync_params.g, 0.0, 0.0]) @ PAPER_TO_ROS.T
    measured = samples.linear_acceleration[1:-1, 0]  # the samples with both neighbours
    half = measured.shape[0] // 2  # the second half: locked, steady
    error = np.max(np.abs(measured[half:] - expected[half:]))
    assert error < 5e-3 * np.max(np.abs(acceleration[half:])) + 5e-3


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_gear_constraint_of_the_eight_coordinates_gives_the_seven(paper_params, variant):
    """The gear is the linear constraint ``phi_1 = phi_d``, ``phi_2 = phi_d - gear_phase_error``,
    ``q_8 = T q_7 + c``: the geared equations must be ``M_7 = T^T M_8 T`` and ``f_7 = T^T f_8``
    (virtual work) at every state, faults included: two derivations checked against each other."""
    geared = paper_params.replace(spring_stiffness_factors=[1.0, 0.6, 1.0, 0.9],
                                  spring_damping_factors=[1.0, 1.0, 0.5, 1.0], unbalance_factors=[1.0, 0.8],
                                  gear_phase_error=0.3, beta=0.4)
    ungeared = geared.replace(drive="self_synchronised")  # k_t = 0: no torsional coupling
    to_eight = np.zeros((8, 7))
    to_eight[:7, :7] = np.eye(7)
    to_eight[7, 6] = 1.0
    rng = np.random.default_rng(3)
    for _ in range(5):
        state = np.concatenate([rng.uniform(-0.05, 0.05, 6), [rng.uniform(-3, 3)],
                                rng.uniform(-0.5, 0.5, 6), [rng.uniform(50, 110)]])
        eight = np.concatenate([to_eight @ state[:7], to_eight @ state[7:]])
        eight[7] -= geared.gear_phase_error
        mass_7, mass_8 = model.mass_matrix(variant, state[:7], geared), model.mass_matrix(variant, eight[:8], ungeared)
        assert_allclose(to_eight.T @ mass_8 @ to_eight, mass_7, rtol=1e-12, atol=1e-14)
        force_7 = model.generalized_forces(variant, state, geared)
        force_8 = model.generalized_forces(variant, eight, ungeared)
        assert_allclose(to_eight.T @ force_8, force_7, rtol=1e-10, atol=1e-9 * np.max(np.abs(force_7)))
