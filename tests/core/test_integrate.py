"""Integrators: the real-time RK4 step against a tight adaptive solution, time-varying
setpoints, the start from rest, and the stepwise simulator of the live twin."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, model
from vibsep_core.impacts import impact_schedule
from vibsep_core.integrate import DEFAULT_DT, DivergenceError, FixedStepSimulator, setpoint_schedule, simulate
from vibsep_core.steady import mean_speed


@pytest.fixture(scope="module")
def tight_run(paper_params):
    return simulate(paper_params, 8.0, variant="exact", method="adaptive", rtol=1e-11, atol=1e-14)


def test_default_step_meets_steady_accuracy(paper_runs, tight_run):
    fixed = analysis.steady_state(paper_runs["exact"])
    tight = analysis.steady_state(tight_run)
    for names in (("x", "y", "z"), ("psi", "theta", "phi")):
        largest = max(tight[name]["amplitude"] for name in names)
        for name in names:
            if tight[name]["amplitude"] > 0.01 * largest:
                assert fixed[name]["amplitude"] == pytest.approx(tight[name]["amplitude"], rel=1e-4)


def test_rk4_converges_at_fourth_order(paper_params):
    start = model.static_equilibrium("exact", paper_params)
    start[13] = paper_params.omega
    reference = simulate(paper_params, 0.2, method="adaptive", initial_state=start, rtol=1e-12,
                         atol=1e-15, sample_dt=0.2).q[-1]
    errors = [np.max(np.abs(simulate(paper_params, 0.2, dt=dt, sample_dt=0.2, initial_state=start).q[-1, :6]
                            - reference[:6])) for dt in (2e-3, 1e-3)]
    assert 2**3.5 < errors[0] / errors[1] < 2**4.5


def shaft_line(params):
    """Shafts as a rigid inertia ``J`` on the linear motor line ``k (setpoint - w)``,
    ``k = T_s / omega``, against both bearings' friction ``2 (T_c + c w)`` (``w`` well above the
    Coulomb smoothing speed): ``tau dw/dt = gain setpoint - offset - w``.

    Returns ``(tau, gain, offset)``: s, 1, rad/s.
    """
    inertia = 2 * params.J_zd + 2 * params.M_d * params.y_d**2
    slope = params.T_s / params.omega + 2 * params.bearing_viscous_friction
    return (inertia / slope, params.T_s / params.omega / slope, 2 * params.bearing_friction_torque / slope)


def test_setpoint_ramp_is_followed_by_both_integrators(paper_params):
    rate, ramp_end = 80.0, 1.0
    schedule = ([0.0, ramp_end, 2.0, 3.0], [0.0, rate * ramp_end, rate * ramp_end, 40.0])
    fixed = simulate(paper_params, 2.0, setpoint=schedule)
    adaptive = simulate(paper_params, 2.0, setpoint=schedule, method="adaptive")
    assert_allclose(fixed.setpoint[[0, 500, 1000, 2000]], [0.0, 40.0, 80.0, 80.0])
    assert_allclose(fixed.qd[:, 6], adaptive.qd[:, 6], atol=1e-6)
    # First-order lag behind a ramp, then a decay onto the plateau: the frame's load on the
    # shafts is small, so the speed follows within 1 % of the plateau.
    tau, gain, offset = shaft_line(paper_params)
    t = fixed.t
    on_ramp = (gain * rate * (t - tau * (1 - np.exp(-t / tau)))) - offset * (1 - np.exp(-t / tau))
    at_ramp_end = np.interp(ramp_end, t, on_ramp)
    final = gain * rate * ramp_end - offset
    plateau = final - (final - at_ramp_end) * np.exp(-(t - ramp_end) / tau)
    expected = np.where(t <= ramp_end, on_ramp, plateau)
    assert_allclose(fixed.qd[:, 6], expected, atol=0.01 * rate * ramp_end)


def test_start_from_rest_runs_up_through_resonances(paper_runs, paper_params):
    run = paper_runs["exact"]
    assert_allclose(run.q[0], model.static_equilibrium("exact", paper_params)[:7])
    assert_allclose(run.qd[0], 0.0)
    first_mode = analysis.modes(paper_params)["natural_frequencies_hz"][0] * 2 * np.pi
    assert np.any(np.abs(run.qd[:, 6] - first_mode) < 0.05 * first_mode)
    tau, gain, offset = shaft_line(paper_params)
    early = run.t < 3 * tau
    assert_allclose(run.qd[early, 6], (gain * paper_params.omega - offset) * (1 - np.exp(-run.t[early] / tau)),
                    atol=0.01 * paper_params.omega)
    assert mean_speed(run) == pytest.approx(paper_params.omega, rel=0.01)


def test_stepwise_simulator_equals_batch_run(paper_params):
    simulator = FixedStepSimulator("exact", paper_params)
    for _ in range(100):
        simulator.advance(10, paper_params.omega)
    batch = simulate(paper_params, 1.0)
    assert simulator.t == pytest.approx(1.0)
    assert_allclose(simulator.state, batch.states[-1], rtol=0, atol=1e-12)
    assert simulator.torque == pytest.approx(batch.torque[-1])
    simulator.reset()
    assert simulator.t == 0.0 and simulator.step_count == 0
    assert_allclose(simulator.state, batch.states[0])


def test_stepwise_simulator_takes_new_parameters(paper_params):
    simulator = FixedStepSimulator("exact", paper_params)
    simulator.advance(200, paper_params.omega)
    changed = paper_params.replace(y_d=0.019)
    expected = simulate(changed, 0.3, initial_state=simulator.state).states[-1]
    simulator.set_params(changed)
    simulator.advance(300, paper_params.omega)
    assert_allclose(simulator.state, expected, rtol=0, atol=1e-12)


# A deck with material: its random impacts split the stepping inside the recorded span.
IMPACTS = {"material_mass": 5.2, "material_position": [-0.1, 0.08, 0.12], "material_impact_rate": 40.0,
           "material_impact_scale": 0.05, "material_impact_seed": 3}


@pytest.mark.parametrize(
    ("changes", "setpoint_2"),
    [({}, None), (IMPACTS, None), ({"drive": "self_synchronised"}, 95.0)],
    ids=["geared", "material impacts", "self-synchronised"],
)
def test_the_states_recorded_by_one_advance_are_the_batch_runs_steps(paper_params, changes, setpoint_2):
    params = paper_params.replace(**changes)
    setpoint = params.omega
    simulator = FixedStepSimulator("exact", params)
    simulator.advance(137, setpoint, setpoint_2)  # off the recording's grid
    start, steps = simulator.state.copy(), 450
    recorded = np.empty((steps, start.size))
    simulator.advance(steps, setpoint, setpoint_2, states_out=recorded)
    assert_allclose(recorded[-1], simulator.state, rtol=0, atol=0)
    # The batch run from the same state, every step sampled; the impacts' stream restarts with
    # its time, so the impacts case compares the stepwise simulator split at every step instead.
    if changes is IMPACTS:
        reference = FixedStepSimulator("exact", params)
        reference.advance(137, setpoint)
        expected = np.empty_like(recorded)
        for row in range(steps):
            reference.advance(1, setpoint)
            expected[row] = reference.state
        times = impact_schedule(params, (137 + steps) * DEFAULT_DT)[0]
        assert np.count_nonzero(times > 137 * DEFAULT_DT) >= 5
    else:
        run = simulate(params, steps * DEFAULT_DT, sample_dt=DEFAULT_DT, initial_state=start, setpoint=setpoint,
                       setpoint_2=setpoint_2)
        expected = run.states[1:]
    assert_allclose(recorded, expected, rtol=0, atol=1e-12)
    torque, torque_2 = simulator.torques_at(recorded[-1:])
    assert (torque[0], torque_2[0]) == (simulator.torque, simulator.torque_2)


@pytest.mark.parametrize(
    "states_out", [np.empty((9, 14)), np.empty((10, 16)), np.empty((14, 10)).T],
    ids=["too few rows", "a self-synchronised state's size", "not C-contiguous"],
)
def test_a_wrong_states_out_is_refused_and_nothing_stepped(paper_params, states_out):
    simulator = FixedStepSimulator("exact", paper_params)
    with pytest.raises(ValueError, match=r"states_out: must be a C-contiguous \(10, 14\) array"):
        simulator.advance(10, paper_params.omega, states_out=states_out)
    assert simulator.step_count == 0


@pytest.mark.parametrize(
    ("setpoint", "message"),
    [(-1.0, "setpoint"), (float("nan"), "setpoint"), (([0.0, 0.0], [1.0, 2.0]), "increase"),
     (([0.0, 1.0], [1.0, -2.0]), "values"), (([0.0, 1.0], [1.0]), "equal length")],
)
def test_bad_setpoint_is_refused(paper_params, setpoint, message):
    with pytest.raises(ValueError, match=message):
        setpoint_schedule(setpoint, paper_params)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"duration": 0.0}, "duration"), ({"duration": 1.0, "method": "euler"}, "method"),
     ({"duration": 1.0, "sample_dt": 1.5e-3}, "whole multiple"),
     ({"duration": 1.0, "variant": "linear"}, "variant")],
)
def test_bad_simulation_arguments(paper_params, kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulate(paper_params, **kwargs)


@pytest.mark.parametrize("k_x", [1e12, 1e15])
def test_an_unstable_step_is_refused_and_leaves_the_state(paper_params, k_x):
    # The frame's fastest mode sqrt(4 k_x / M) (2.6e5 rad/s at 1e12 N/m) times dt = 1 ms is far
    # beyond RK4's stability limit (about 2.8): the step grows until it overflows.
    simulator = FixedStepSimulator("exact", paper_params.replace(k_x=k_x), DEFAULT_DT)
    with pytest.raises(DivergenceError, match="the step diverged at t = "):
        for _ in range(1000):
            state, t, steps = simulator.state.copy(), simulator.t, simulator.step_count
            simulator.advance(1, 100.0)
    assert_allclose(simulator.state, state, rtol=0, atol=0)
    assert (simulator.t, simulator.step_count) == (t, steps)
    simulator.set_params(paper_params)
    simulator.continue_from(None)
    simulator.advance(100, 100.0)
    assert np.isfinite(simulator.state).all() and simulator.step_count == steps + 100


def test_trajectory_round_trips_through_npz(tmp_path, paper_runs):
    run = paper_runs["paper"]
    path = tmp_path / "run.npz"
    run.save(path)
    loaded = type(run).load(path)
    assert loaded.variant == "paper" and loaded.params == run.params
    assert_allclose(loaded.states, run.states)
    assert DEFAULT_DT == 1e-3
