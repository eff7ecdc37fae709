"""The exciters' phase over a window of joint states, against synthetic shafts of known phase."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, synchronisation
from vibsep_core.params import load_params
from vibsep_ros.analysis.exciters import (
    PHASE_DRIFT_WARN_RAD_S,
    ImpliedStroke,
    exciter_phase,
    phase_values,
)
from vibsep_ros.analysis.figures import ShaftSeries

RATE_HZ = 200.0  # the simulator's joint states
SPEED = 104.72  # rad/s
WOBBLE = 0.003  # rad: a locked pair's phase ripple at twice the shaft frequency


def shafts(delta_0, slip_rad_s=0.0, *, duration_s=4.0, wrap=False, speed=SPEED):
    """Joint states of shafts at ``phi_1 = W t`` and ``phi_2 = phi_1 - delta(t)``,
    ``delta(t) = delta_0 + slip t + wobble``, published as ``[phi_1, -phi_2]`` (each shaft in its
    own sense; ``wrap``: each angle wrapped to one turn, as some sources give them)."""
    t = np.arange(round(duration_s * RATE_HZ)) / RATE_HZ
    delta = delta_0 + slip_rad_s * t + WOBBLE * np.sin(2 * speed * t)
    phi_1 = speed * t
    phi_2 = phi_1 - delta
    speed_2 = speed - slip_rad_s - 2 * speed * WOBBLE * np.cos(2 * speed * t)
    position_1, position_2 = phi_1, -phi_2
    if wrap:
        position_1, position_2 = np.angle(np.exp(1j * position_1)), np.angle(np.exp(1j * position_2))
    return ShaftSeries(stamps_ns=np.round(t * 1e9).astype(np.int64) + 5_000_000_000, angle=position_1,
                       speed=np.full_like(t, speed), shaft_2_position=position_2, shaft_2_velocity=-speed_2)


@pytest.mark.parametrize('delta_0', [0.0, 0.4, -1.2, math.pi - 0.002, -math.pi + 0.002])
@pytest.mark.parametrize('wrap', [False, True], ids=['unwrapped', 'wrapped'])
def test_locked_pair_gives_its_phase(delta_0, wrap):
    phase = exciter_phase(shafts(delta_0, wrap=wrap), window_s=2.0)
    # Circular mean: near +-pi the answer is the same angle, on either side of the cut.
    assert_allclose(math.remainder(phase.phase_difference_rad - delta_0, 2 * math.pi), 0.0, atol=1e-3)
    assert -math.pi < phase.phase_difference_rad <= math.pi
    assert_allclose(phase.phase_drift_rad_s, 0.0, atol=0.01)
    assert_allclose([phase.shaft_1_speed_rpm, phase.shaft_2_speed_rpm], SPEED * 60 / (2 * math.pi), rtol=1e-3)
    assert phase.locked()
    assert phase.status()[1].startswith('exciters locked')
    assert phase.samples == round(2.0 * RATE_HZ)


@pytest.mark.parametrize('slip', [0.5, -3.0, 20.0])
def test_slipping_pair_gives_its_slip_rate_and_warns(slip):
    window_s = 2.0
    phase = exciter_phase(shafts(0.3, slip), window_s=window_s)
    assert_allclose(phase.phase_drift_rad_s, slip, rtol=1e-3, atol=1e-3)
    span = (round(window_s * RATE_HZ) - 1) / RATE_HZ  # the window's first to last joint state
    assert_allclose(phase.phase_slip_turns, slip * span / (2 * math.pi), rtol=1e-3, atol=2e-3)
    assert_allclose(phase.shaft_2_speed_rpm, (SPEED - slip) * 60 / (2 * math.pi), rtol=1e-4)
    assert not phase.locked(PHASE_DRIFT_WARN_RAD_S)
    locked, sentence = phase.status()
    assert not locked and 'losing step' in sentence
    assert ('turns slipped' in sentence) == (abs(slip) * span >= 2 * math.pi)


def test_a_whole_turn_slipped_is_losing_step_under_a_loose_drift_limit():
    phase = exciter_phase(shafts(0.0, 4.0), window_s=2.0)
    assert phase.locked(drift_limit=10.0) is False  # 1.27 turns in 2 s


def test_window_end_selects_the_joint_states():
    series = shafts(0.0, 1.0, duration_s=6.0)
    end_ns = int(series.stamps_ns[0]) + 3_000_000_000
    phase = exciter_phase(series, window_s=1.0, end_ns=end_ns)
    # delta = 1 rad/s t: over the window (2 s, 3 s] of the series its mean is 2.5 rad.
    assert_allclose(phase.phase_difference_rad, 2.5, atol=0.01)


def test_geared_or_single_shaft_joint_states_give_no_phase():
    series = shafts(0.0)
    geared = ShaftSeries(series.stamps_ns, series.angle, series.speed, -series.angle, -series.speed)
    assert exciter_phase(geared, window_s=2.0) is None
    assert exciter_phase(ShaftSeries(series.stamps_ns, series.angle, series.speed), window_s=2.0) is None
    nan = np.full_like(series.angle, np.nan)
    assert exciter_phase(ShaftSeries(series.stamps_ns, series.angle, series.speed, nan, nan), 2.0) is None


@pytest.mark.parametrize('delta', [0.0, 0.8, 2.0])
def test_implied_working_angle_is_the_geared_machine_at_that_phase(delta):
    """The geared model with its shaft 2 at ``gear_phase_error = delta`` (one linearisation, its
    force with both exciters together) against the exciters' superposed forces of
    :class:`ImpliedStroke`, at a speed other than the one the coupling was built at."""
    params = load_params()
    speed = 95.0
    implied = ImpliedStroke(params)
    angle, stroke_mm = implied(speed, delta)
    geared = analysis.linearize(params.replace(gear_phase_error=delta), speed)
    response = np.linalg.solve(geared.stiffness - speed**2 * geared.mass + 1j * speed * geared.damping, geared.force)
    expected = synchronisation.stroke(params, response)
    # Both from finite-difference linearisations (of different machines: one exciter, both).
    assert_allclose(angle, expected['working_angle_deg'], atol=1e-3)
    assert_allclose(stroke_mm, expected['stroke_mm'], rtol=1e-5)
    values = phase_values(exciter_phase(shafts(delta, speed=speed), 2.0), implied)
    assert values['locked']
    assert_allclose(values['implied_working_angle_deg'], angle, atol=0.05)


def test_phase_values_leave_the_stroke_out_while_slipping():
    values = phase_values(exciter_phase(shafts(0.0, 5.0), 2.0), ImpliedStroke(load_params()))
    assert values['locked'] is False
    assert math.isnan(values['implied_working_angle_deg']) and math.isnan(values['implied_stroke_mm'])
    assert_allclose(values['phase_drift_rad_s'], 5.0, rtol=1e-3)
