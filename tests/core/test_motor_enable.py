"""Switching a motor off: no torque whatever the setpoint, in the offline runs and the live
simulator, compared with a motor that has no torque to give (stall torque 0)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import model
from vibsep_core.integrate import FixedStepSimulator, simulate


@pytest.fixture(scope="module")
def sync_params(paper_params):
    return paper_params.replace(drive="self_synchronised")


def spinning_start(params, variant="exact"):
    """Static equilibrium with every shaft at the rated speed."""
    state = model.static_equilibrium(variant, params)
    n = state.size // 2
    state[n + 6:] = params.omega
    return state


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_geared_motor_off_is_a_motor_without_torque(paper_params, variant):
    start = spinning_start(paper_params, variant)
    off = simulate(paper_params, 0.5, variant=variant, initial_state=start, motor_enabled=False)
    no_torque = simulate(paper_params.replace(T_s=0.0), 0.5, variant=variant, initial_state=start)
    assert_allclose(off.states, no_torque.states, rtol=0, atol=1e-12)
    assert_allclose(off.torque, 0.0, rtol=0, atol=0)


@pytest.mark.parametrize(("enabled", "changes"), [((True, False), {"T_s_2": 0.0}),
                                                  ((False, True), {"T_s": 0.0}),
                                                  ((False, False), {"T_s": 0.0, "T_s_2": 0.0})])
def test_ungeared_motors_switch_off_one_by_one(sync_params, enabled, changes):
    start = spinning_start(sync_params)
    off = simulate(sync_params, 0.5, initial_state=start, motor_enabled=enabled)
    no_torque = simulate(sync_params.replace(**changes), 0.5, initial_state=start)
    assert_allclose(off.states, no_torque.states, rtol=0, atol=1e-12)
    assert_allclose(off.torque, no_torque.torque, rtol=0, atol=1e-12)
    assert_allclose(off.torque_2, no_torque.torque_2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("drive", ["geared", "self_synchronised"])
def test_live_simulator_switches_off_and_on(paper_params, drive):
    params = paper_params.replace(drive=drive)
    motor = 2 if drive == "self_synchronised" else 1
    live = FixedStepSimulator("exact", params)
    live.continue_from(spinning_start(params))
    live.set_motor_enabled(motor, False)
    assert live.motor_enabled == ((True, False) if motor == 2 else (False, True))
    live.advance(300, params.omega)
    enabled = (True, False) if motor == 2 else False
    offline = simulate(params, 0.3, initial_state=spinning_start(params), setpoint=params.omega,
                       motor_enabled=enabled)
    assert_allclose(live.state, offline.states[-1], rtol=0, atol=1e-12)
    assert (live.torque_2 if motor == 2 else live.torque) == 0.0
    live.set_motor_enabled(motor, True)
    assert live.motor_enabled == (True, True)
    assert (live.torque_2 if motor == 2 else live.torque) > 0.0  # the shaft slowed: the motor pulls


def test_geared_drive_has_no_motor_2(paper_params):
    live = FixedStepSimulator("exact", paper_params)
    with pytest.raises(ValueError, match="motor 2"):
        live.set_motor_enabled(2, False)
    with pytest.raises(ValueError, match="motor must be 1 or 2"):
        live.set_motor_enabled(3, False)
    with pytest.raises(TypeError, match="enabled"):
        live.set_motor_enabled(1, 0)
    with pytest.raises(ValueError, match="motor 2"):
        simulate(paper_params, 0.01, motor_enabled=(True, False))


def test_switch_kept_across_a_change_of_parameters(sync_params):
    live = FixedStepSimulator("exact", sync_params)
    live.set_motor_enabled(2, False)
    live.set_params(sync_params.replace(k_t=10.0))
    assert live.motor_enabled == (True, False)
    live.set_params(sync_params.replace(drive="geared"))
    assert live.motor_enabled == (True, True)
    assert np.all(np.isfinite(live.state))


@pytest.mark.parametrize("drive", ["geared", "self_synchronised"])
def test_virtual_sensors_of_a_coast_down_read_no_motor(paper_params, drive):
    """The IMUs of a run whose motor was switched off part-way read what those of the same
    run with a motor of no torque read (the recorded switches, not the setpoint, tell)."""
    from vibsep_core import sensors
    from vibsep_core.integrate import continue_run

    params = paper_params.replace(drive=drive)
    start = spinning_start(params)
    running = simulate(params, 0.5, initial_state=start)
    coast = continue_run(running, simulate(params, 0.5, initial_state=running.states[-1], motor_enabled=False))
    changes = {"T_s": 0.0, "T_s_2": 0.0} if drive == "self_synchronised" else {"T_s": 0.0}
    no_torque = continue_run(running, simulate(params.replace(**changes), 0.5, initial_state=running.states[-1]))
    assert coast.motor_on is not None and not coast.motor_on[-1, 0] and coast.motor_on[0, 0]
    sensor_set = sensors.SensorSet.corners(params, rate=1000.0)
    read, expected = (sensors.read_trajectory(sensor_set, run, noise=False) for run in (coast, no_torque))
    after = coast.t > 0.5
    assert_allclose(read.linear_acceleration[after], expected.linear_acceleration[after], rtol=0, atol=1e-9)
    before = ~after
    on = sensors.read_trajectory(sensor_set, running, noise=False)
    assert_allclose(read.linear_acceleration[before], on.linear_acceleration, rtol=0, atol=0)
