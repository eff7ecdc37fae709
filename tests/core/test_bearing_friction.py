"""Bearing friction on the shafts: the energy it takes, the coast-down it gives against the
analytic rate, and the shipped defaults' small effect on the running machine."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import simpson

from vibsep_core import analysis, model
from vibsep_core.integrate import simulate
from vibsep_core.steady import mean_speed

DAMPERS = ("b_x", "b_y", "b_z", "b_x5", "b_y5", "b_z5")
DRIVES = ["geared", "self_synchronised"]


def friction(params, speed):
    """One shaft's bearing torque (N m) at its speed relative to the frame (rad/s)."""
    return (params.bearing_friction_torque * np.tanh(speed / model.FRICTION_SPEED_SCALE)
            + params.bearing_viscous_friction * speed)


def friction_power(run):
    """Power (W) the bearings take from the shafts, (n,): ``sum T_f(w) w`` over the shafts."""
    if run.self_synchronised:
        speeds = run.qd[:, 6:8]  # shaft 2 turns at -phi_2; its friction is odd in its speed alike
        return np.sum(friction(run.params, speeds) * speeds, axis=1)
    return 2 * friction(run.params, run.qd[:, 6]) * run.qd[:, 6]


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_energy_lost_is_the_work_of_the_friction(paper_params, variant, drive):
    params = paper_params.replace(drive=drive, T_s=0.0, T_s_2=0.0, bearing_friction_torque=0.05,
                                  bearing_viscous_friction=2e-4, **{key: 0.0 for key in DAMPERS})
    start = model.static_equilibrium(variant, params)
    n = start.size // 2
    start[n:n + 6] = [1e-3, 2e-2, -1e-2, 0.05, -0.03, 0.02]  # the frame kicked: every coupling acts
    start[n + 6:] = 30.0
    run = simulate(params, 3.0, variant=variant, method="adaptive", initial_state=start, sample_dt=1e-3,
                   rtol=1e-11, atol=1e-13)
    energy = np.array([model.total_energy(variant, state, params) for state in run.states])
    work = np.array([simpson(friction_power(run)[:i + 1], x=run.t[:i + 1]) for i in range(0, run.t.size, 100)])
    lost = energy[0] - energy[::100]
    assert lost[-1] > 0.2 * energy[0]  # a real loss, not a rounding
    assert_allclose(lost, work, rtol=0, atol=1e-6 * lost[-1])


@pytest.mark.parametrize("drive", DRIVES)
def test_coast_down_follows_the_analytic_rate(paper_params, drive):
    """No unbalance (y_d = 0): the frame is not excited and every shaft decelerates alone,
    ``J_zd dw/dt = -(T_c + c w)``: ``w = (w0 + T_c/c) exp(-c t / J_zd) - T_c/c`` until it stops
    at ``t_s = J_zd / c ln(1 + c w0 / T_c)`` (the geared pair: twice the inertia, twice the
    friction)."""
    params = paper_params.replace(drive=drive, y_d=0.0)
    start = model.static_equilibrium("exact", params)
    n = start.size // 2
    w0 = params.omega
    start[n + 6:] = w0
    torque, viscous, inertia = params.bearing_friction_torque, params.bearing_viscous_friction, params.J_zd
    stop = inertia / viscous * np.log(1 + viscous * w0 / torque)
    assert 10.0 < stop < 200.0  # tens of seconds: the defaults' coast-down
    run = simulate(params, 0.95 * stop, initial_state=start, motor_enabled=False, sample_dt=0.01)
    expected = (w0 + torque / viscous) * np.exp(-viscous * run.t / inertia) - torque / viscous
    for shaft in range(6, n):
        assert_allclose(run.qd[:, shaft], expected, rtol=0, atol=1e-6 * w0)
    assert_allclose(run.q[:, :6], np.broadcast_to(start[:6], (run.t.size, 6)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_default_friction_moves_the_running_figures_by_under_one_percent(paper_params, variant, drive):
    params = paper_params.replace(drive=drive)
    frictionless = params.replace(bearing_friction_torque=0.0, bearing_viscous_friction=0.0)
    runs = [simulate(p, 8.0, variant=variant) for p in (params, frictionless)]
    speed, reference_speed = (mean_speed(run) for run in runs)
    assert speed < reference_speed  # the bearings do take torque
    assert_allclose(speed, reference_speed, rtol=0.01)
    steady, reference = (analysis.steady_state(run) for run in runs)
    for names in (("x", "y", "z"), ("psi", "theta", "phi")):
        largest = max(reference[name]["amplitude"] for name in names)
        for name in names:
            if reference[name]["amplitude"] > 0.01 * largest:
                assert_allclose(steady[name]["amplitude"], reference[name]["amplitude"], rtol=0.01, err_msg=name)


def test_switched_off_machine_coasts_through_its_resonances(paper_runs, paper_params):
    running = paper_runs["exact"]
    coast = simulate(paper_params, 70.0, initial_state=running.states[-1], motor_enabled=False, sample_dt=0.01)
    speed = coast.qd[:, 6]
    first_mode = analysis.modes(paper_params)["natural_frequencies_hz"][0] * 2 * np.pi
    below = coast.t[np.argmax(speed < first_mode)]
    assert 10.0 < below < 70.0 and abs(speed[-1]) < 1.0  # tens of seconds, then at rest
    # The passage through the sway mode shakes the frame more than running above it does.
    running_peak = np.max(np.abs(running.q[-1000:, 1]))
    assert np.max(np.abs(coast.q[:, 1])) > 2 * running_peak
