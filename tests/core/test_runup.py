"""Start from rest: run-up time against the motor's first-order law, Sommerfeld capture."""

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, frf, model, params, runup


@pytest.fixture(scope="module")
def strong_start():
    return runup.simulate_runup(params.load_params(), 8.0)


@pytest.fixture(scope="module")
def weak_start():
    # Frictionless bearings: with the default friction (0.06 N m) a 0.1 N m motor stops short
    # of the first resonance, its torque all spent on the bearings.
    return runup.simulate_runup(params.load_params().replace(
        T_s=0.1, bearing_friction_torque=0.0, bearing_viscous_friction=0.0), 16.0)


def test_run_up_time_follows_motor_and_shaft_inertia(strong_start):
    """Shafts of inertia I on the motor line: speed ~ (1 - exp(-t T_s / (I omega))),
    99 % after tau ln 100; the frame's light coupling changes this by a few per cent."""
    p = params.load_params()
    inertia = 2 * (p.J_zd + p.M_d * p.y_d ** 2)
    expected = inertia * p.omega / p.T_s * math.log(100)
    _, result = strong_start
    assert_allclose(result.time_to_99_percent_s, expected, rtol=0.05)
    assert_allclose(result.final_speed_rad_s, p.omega, rtol=0.01)
    assert not result.captured


def test_weak_motor_is_held_at_the_first_resonance(weak_start):
    trajectory, result = weak_start
    assert result.captured
    assert result.final_speed_rad_s < 0.5 * trajectory.params.omega
    assert_allclose(result.final_speed_rad_s / (2 * math.pi),
                    result.nearest_natural_frequency_hz, rtol=runup.CAPTURE_TOLERANCE)


def test_held_motion_is_the_linear_response_at_the_held_speed(weak_start):
    """Held at resonance the frame still answers its speed as the linear model says."""
    trajectory, result = weak_start
    response = frf.frequency_response(trajectory.params, [result.final_speed_rad_s])
    linear = np.abs(response.amplitudes[0])
    simulated = np.array([result.steady_amplitude[n] for n in model.FRAME_COORDINATES])
    keep = simulated > 0.01 * simulated.max()
    assert_allclose(simulated[keep], linear[keep], rtol=0.01)



def test_runup_command_line(capsys, strong_start):
    from vibsep_core import cli

    assert cli.main(["runup", "--duration", "8", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    _, result = strong_start
    assert report["sommerfeld_captured"] is False
    assert report["time_to_99_percent_s"] == result.time_to_99_percent_s
    assert report["peak_displacement"] == result.peak_displacement


@pytest.fixture(scope="module")
def coast_down():
    return runup.simulate_coastdown(params.load_params(), 4.0, 65.0)


def test_coast_down_passes_every_resonance_and_stops(coast_down):
    trajectory, run_up, coast = coast_down
    before = trajectory.t <= coast.switch_off_s
    alone, alone_result = runup.simulate_runup(params.load_params(), 4.0)
    assert_allclose(trajectory.states[before], alone.states, rtol=0, atol=0)  # the run-up is a run-up
    assert run_up == alone_result
    assert np.all(trajectory.torque[~before] == 0.0)  # the motor is off
    assert 10.0 < coast.coast_time_s < 65.0  # tens of seconds
    natural = analysis.modes(trajectory.params)["natural_frequencies_hz"]
    passed = [coast.passages_s[f"{frequency:.3f}"] for frequency in natural if 2 * math.pi * frequency
              < coast.switch_off_speed_rad_s]
    assert len(passed) == 3 and np.all(np.diff(passed) < 0)  # the highest first, each in the coast
    # The sway mode's passage is the coast's largest motion, below its natural frequency: the
    # transient lags behind the falling speed.
    assert 0.75 * natural[0] < coast.peak_shaft_frequency_hz["y"] < natural[0]
    assert coast.peak_displacement["y"] > 2 * run_up.steady_amplitude["y"]
    assert json.loads(json.dumps(coast.as_dict()))["passages_s"] == coast.passages_s


def test_cli_coast_down(tmp_path):
    import subprocess
    import sys

    command = [sys.executable, "-m", "vibsep_core.cli", "runup", "--duration", "3", "--coast-down", "60",
               "--json", "--plot", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=True)
    report = json.loads(done.stdout)
    assert report["coast_down"]["switch_off_s"] == pytest.approx(3.0)
    assert 10.0 < report["coast_down"]["coast_time_s"] < 60.0
    assert (tmp_path / "coast_down.png").stat().st_size > 10_000
    bad = subprocess.run([*command[:6], "--coast-down", "-1"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip() == "vibsep: error: coast-down: must be > 0 s (got -1.0)"
