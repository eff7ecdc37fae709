"""The averaged (Blekhman) theory of :mod:`vibsep_core.synchronisation` against simulations of the
eight-coordinate model: the locked phase, its shift under a motor mismatch, the common speed, no
lock past the capture torque, a tripped motor; and ``vibsep sync`` / ``simulate`` on the command
line.

Tolerance of the phase, derived: the first approximation leaves out the shafts' speed ripple. The
eccentric's weight torques each shaft by ``M_d g y_d`` once a revolution, so each shaft's angle
wobbles by ``a = M_d g y_d / (J W^2)`` about its mean (``J = J_zd + M_d y_d^2``), which moves the
exciters' forces and their interaction by the same order: ``|delta_sim - delta_theory| < 2 a``
(0.005 rad at the paper's 104.7 rad/s, 0.055 rad at 31.4 rad/s), and not below 2e-3 rad (the
last quarter's mean of a run that has settled to that level).

The common speed is compared within 0.1 %: the motors' slip is set by the load, the power fed
into the frame's damping, and the first approximation misses the part carried by the speed
ripple's harmonics (3 % of the load at the paper's case; most of it at 5 Hz, where the
first-order load nearly vanishes at delta = pi); the slip itself stays below 0.1 % of the speed.
"""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibsep_core import analysis, synchronisation
from vibsep_core.integrate import simulate

VIBSEP = shutil.which("vibsep") or str(Path(sys.executable).with_name("vibsep"))

#: Machines: the paper's (shafts on x at +-50 mm, beta = 0: the roll and gravity terms act), beta =
#: 45 deg, shafts offset from the centre of mass, unequal exciters at beta = 0.3 rad, and one
#: running at 5 Hz between the frame's sway (3.2 Hz) and vertical (7.0 Hz) modes.
MACHINES = {
    "paper": ({}, 20.0),
    "beta-45deg": ({"beta": math.radians(45.0)}, 20.0),
    "offset-shafts": ({"r_O21": [-0.05, 0.1, 0.0], "r_O22": [0.05, 0.1, 0.0]}, 20.0),
    "unequal-exciters": ({"unbalance_factors": [1.0, 0.8], "beta": 0.3}, 20.0),
    "5Hz-between-modes": ({"omega": 2 * math.pi * 5.0, "omega_2": 2 * math.pi * 5.0}, 80.0),
}


def tolerance(params, speed):
    inertia = params.J_zd + params.M_d * params.y_d**2
    return max(2 * params.M_d * params.g * params.y_d / (inertia * speed**2), 2e-3)


def phase_error(a, b):
    return abs(synchronisation.wrap(a - b))


def assert_phase_of(simulated, lock, params):
    """The simulated run holds the theory's phase within :func:`tolerance`."""
    error = phase_error(simulated["phase_difference_rad"], lock.phase_difference_rad)
    assert error < tolerance(params, lock.speed_rad_s), (simulated, lock)


@pytest.fixture(scope="module")
def sync_params(paper_params):
    return paper_params.replace(drive="self_synchronised")


@pytest.mark.parametrize("name", list(MACHINES))
def test_simulated_lock_is_the_averaged_theory(sync_params, name):
    changes, duration = MACHINES[name]
    params = sync_params.replace(**changes)
    lock = synchronisation.steady_lock(params)
    run = simulate(params, duration)
    simulated = synchronisation.run_synchronisation(run)
    assert lock.locked and simulated["synchronised"], simulated
    assert_phase_of(simulated, lock, params)
    assert simulated["shaft_speeds_rad_s"] == pytest.approx([lock.speed_rad_s] * 2, rel=1e-3)
    assert lock.interaction.capture_torque > 0


@pytest.mark.parametrize("name", ["paper", "beta-45deg", "5Hz-between-modes"])
@pytest.mark.parametrize("ratio", [0.5, -0.8])
def test_torque_mismatch_shifts_the_phase_by_asin_of_its_ratio_to_the_capture_torque(sync_params, name, ratio):
    """Motor 2's no-load speed lowered (or raised) with the same slope: ``dL = (T_s / omega) dw``."""
    changes, duration = MACHINES[name]
    params = sync_params.replace(**changes)
    equal = synchronisation.steady_lock(params)
    slope = params.T_s / params.omega
    shift = ratio * equal.interaction.capture_torque / slope
    omega_2 = params.omega - shift
    mismatched = params.replace(omega_2=omega_2, T_s_2=slope * omega_2)
    lock = synchronisation.steady_lock(mismatched)
    interaction = lock.interaction
    assert lock.torque_mismatch_nm == pytest.approx(slope * shift, rel=1e-9)
    # sin(delta - delta_0) = dT / T_c (the offset D_0 is below 1e-3 T_c on these machines).
    assert abs(interaction.offset) < 1e-3 * interaction.capture_torque
    expected_shift = math.asin(lock.torque_mismatch_nm / interaction.capture_torque)
    assert phase_error(lock.phase_difference_rad - interaction.stable_phase, expected_shift) < 2e-3
    run = simulate(mismatched, duration)
    simulated = synchronisation.run_synchronisation(run)
    assert simulated["synchronised"], simulated
    allowed = tolerance(params, lock.speed_rad_s)
    assert phase_error(simulated["phase_difference_rad"], lock.phase_difference_rad) < allowed
    assert phase_error(simulated["phase_difference_rad"] - equal.phase_difference_rad, expected_shift) < 2 * allowed
    assert simulated["shaft_speeds_rad_s"] == pytest.approx([lock.speed_rad_s] * 2, rel=1e-3)


@pytest.mark.parametrize("name", ["paper", "beta-45deg"])
def test_no_lock_past_the_capture_torque(sync_params, name):
    params = sync_params.replace(**MACHINES[name][0])
    capture = synchronisation.steady_lock(params).interaction.capture_torque
    slope = params.T_s / params.omega
    omega_2 = params.omega - 1.5 * capture / slope
    mismatched = params.replace(omega_2=omega_2, T_s_2=slope * omega_2)
    assert not synchronisation.steady_lock(mismatched).locked
    simulated = synchronisation.run_synchronisation(simulate(mismatched, 20.0))
    assert not simulated["synchronised"]
    assert simulated["shaft_speeds_rad_s"][0] > simulated["shaft_speeds_rad_s"][1] + 0.1


def test_above_every_mode_the_exciters_lock_in_phase(sync_params):
    """At 45 Hz, above the frame's stiff modes (36.5, 41.4 Hz), the lock turns to delta = 0 (the
    geared machine's phasing). The 10 N m motors cannot pass the 36.5 Hz resonance from rest, nor
    hold 45 Hz while the phase passes pi, where the load is 3 N m (Sommerfeld): 100 N m motors, the
    run starting at speed, 2.5 rad out of phase."""
    params = sync_params.replace(omega=2 * math.pi * 45, omega_2=2 * math.pi * 45, initial_phase_difference=2.5,
                                 T_s=100.0, T_s_2=100.0)
    lock = synchronisation.steady_lock(params)
    assert abs(lock.phase_difference_rad) < 0.01
    start = synchronisation_start(params, lock.speed_rad_s)
    simulated = synchronisation.run_synchronisation(simulate(params, 20.0, initial_state=start))
    assert simulated["synchronised"]
    assert_phase_of(simulated, lock, params)


def synchronisation_start(params, speed):
    from vibsep_core import model

    start = model.static_equilibrium("exact", params)
    start[14] = start[15] = speed
    return start


def test_induction_motors_and_a_tripped_motor(sync_params):
    """Kloss motors whose synchronous speeds differ by 0.5 rad/s lock where the theory says; when
    motor 2 trips its shaft is carried along in step by the vibration, against its bearings."""
    params = sync_params.replace(motor_model="induction", omega_2=sync_params.omega - 0.5)
    lock = synchronisation.steady_lock(params)
    run = simulate(params, 20.0)
    simulated = synchronisation.run_synchronisation(run)
    assert 0.3 < lock.torque_mismatch_nm / lock.interaction.capture_torque < 0.7
    assert_phase_of(simulated, lock, params)
    tripped = sync_params.replace(T_s_2=0.0)
    lock = synchronisation.steady_lock(tripped)
    locked_run = simulate(sync_params, 20.0)
    after = synchronisation.run_synchronisation(simulate(tripped, 20.0, initial_state=locked_run.states[-1]))
    assert lock.locked and after["synchronised"]
    assert phase_error(after["phase_difference_rad"], lock.phase_difference_rad) < tolerance(tripped, lock.speed_rad_s)


def test_coupling_model_is_the_linearised_frame_at_any_speed(sync_params):
    """Two linearisations fix the speed dependence exactly: the model at another speed and phase
    is :func:`vibsep_core.analysis.linearize` of the geared machine at gear_phase_error = delta."""
    coupling = synchronisation.exciter_coupling(sync_params)
    speed, delta = 60.0, 0.4
    direct = analysis.linearize(sync_params.replace(drive="geared", gear_phase_error=delta), speed)
    expected = direct.stiffness - speed**2 * direct.mass + 1j * speed * direct.damping
    assert np.max(np.abs(coupling.dynamic_stiffness(speed) - expected)) < 1e-9 * np.max(np.abs(expected))
    f_1, f_2 = coupling.forces(speed, delta)
    # The exciters alone are evaluated at their own static equilibria (their weight): 1e-5.
    assert np.max(np.abs(f_1 + f_2 - direct.force)) < 1e-5 * np.max(np.abs(direct.force))
    response = direct.response()
    assert np.max(np.abs(coupling.response(speed, delta) - response)) < 1e-4 * np.max(np.abs(response))


@pytest.mark.parametrize("changes", [{}, {"beta": 0.7}, {"omega": 31.4}], ids=["paper", "beta-0.7", "5Hz"])
def test_averaged_loads_are_the_eight_coordinate_models_torques(sync_params, changes):
    """Step 3 of the theory, ``P_j = 1/2 Im(f_j . conj X)``, against the derived 8-DOF equations:
    the torque each motor must give, ``(M q_ddot - force)_j``, along the linear steady motion
    (frame at ``Re(X exp(i phi_1))``, shafts at constant speed and phase difference), averaged
    over a revolution. They differ by terms of third order in the vibration: 3e-6 T_c measured."""
    from vibsep_core import model

    # The frame's loads: without the bearings, which the generalised forces also hold.
    params = sync_params.replace(bearing_friction_torque=0.0, bearing_viscous_friction=0.0, **changes)
    coupling = synchronisation.exciter_coupling(params)
    speed = params.omega
    capture = coupling.interaction(speed).capture_torque
    equilibrium = model.static_equilibrium("exact", params)
    for delta in (0.0, 1.0, math.pi - 0.3):
        response = coupling.response(speed, delta)
        torques = np.zeros(2)
        angles = 2 * np.pi * np.arange(64) / 64
        for angle in angles:
            motion = response * np.exp(1j * angle)
            state = equilibrium.copy()
            state[:6] += motion.real
            state[8:14] = (1j * speed * motion).real
            state[6], state[7], state[14], state[15] = angle, angle - delta, speed, speed
            acceleration = np.zeros(8)
            acceleration[:6] = (-speed**2 * motion).real
            mass = model.mass_matrix("exact", state[:8], params)
            torques += (mass @ acceleration - model.generalized_forces("exact", state, params))[6:]
        assert np.max(np.abs(torques / angles.size - coupling.loads(speed, delta))) < 1e-4 * capture


def test_simulate_json_reports_the_phase_and_both_speeds(tmp_path):
    result = subprocess.run([VIBSEP, "simulate", "--duration", "12", "--set", "drive=self_synchronised", "--json",
                             "--plot", str(tmp_path)], capture_output=True, text=True, timeout=180, check=False)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["drive"] == "self_synchronised" and report["synchronised"] is True
    assert -math.pi < report["phase_difference_rad"] <= math.pi
    assert abs(abs(report["phase_difference_rad"]) - math.pi) < 0.01  # the paper's machine: anti-phase
    assert len(report["shaft_speeds_rad_s"]) == 2
    assert report["steady_state"]["x"]["amplitude"] == pytest.approx(3.28e-4, rel=0.01)
    assert report["steady_state"]["y"]["amplitude"] < 1e-3 * 1.30e-3
    assert (tmp_path / "synchronisation.png").stat().st_size > 20_000


def test_sync_json_answers_the_design_questions(tmp_path):
    picture = tmp_path / "sync.png"
    result = subprocess.run([VIBSEP, "sync", "--json", "--plot", str(picture)], capture_output=True, text=True,
                            timeout=180, check=False)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["synchronised"] is True
    assert abs(abs(report["stable_phase_difference_rad"]) - math.pi) < 1e-3
    assert report["capture_torque_nm"] == pytest.approx(0.378, rel=0.01)
    assert report["max_torque_mismatch_nm"] == pytest.approx(report["capture_torque_nm"], rel=1e-3)
    assert report["self_synchronised"]["working_angle_deg"] == pytest.approx(90.0, abs=0.1)
    assert report["geared"]["working_angle_deg"] == pytest.approx(0.0, abs=0.1)
    assert report["geared"]["stroke_mm"] == pytest.approx(2.60, rel=0.01)
    assert report["motor_2_tripped"]["synchronised"] is True
    assert len(report["curve"]["speed_rad_s"]) == len(report["curve"]["capture_torque_nm"])
    assert picture.stat().st_size > 20_000
    text = subprocess.run([VIBSEP, "sync", "--set", "beta=0.5"], capture_output=True, text=True, timeout=180,
                          check=False)
    assert text.returncode == 0 and "locks at" in text.stdout and "capture torque" in text.stdout


def test_a_sweep_over_motor_2s_speed_finds_the_mismatch_that_still_locks(sync_params, tmp_path):
    """How much mismatch the motors tolerate, as a sweep: motor 2's no-load speed 6, 3 and 0 rad/s
    below motor 1's; the theory's limit is 3.96 rad/s (``T_c / (T_s / omega)``)."""
    import csv

    from vibsep_core import sweep

    out = tmp_path / "mismatch.csv"
    low = sync_params.omega - 6.0
    sweep.run_sweep([sweep.parse_vary(f"omega_2={low}:{sync_params.omega}:3")], out, base=sync_params,
                    duration=20.0, jobs=1, progress=False)
    with out.open(encoding="utf-8") as stream:
        rows = sorted(csv.DictReader(stream), key=lambda row: float(row["omega_2"]))
    assert [float(row["synchronised"]) for row in rows] == [0.0, 1.0, 1.0]
    for row in rows[1:]:
        lock = synchronisation.steady_lock(sync_params.replace(omega_2=float(row["omega_2"])))
        assert phase_error(float(row["phase_difference_rad"]), lock.phase_difference_rad) < 5e-3
        assert float(row["shaft_1_speed_rad_s"]) == pytest.approx(float(row["shaft_2_speed_rad_s"]), rel=1e-6)
    assert float(rows[0]["shaft_1_speed_rad_s"]) > float(rows[0]["shaft_2_speed_rad_s"]) + 1.0


def test_simulate_trips_motor_2(capsys):
    from vibsep_core import cli

    assert cli.main(["simulate", "--duration", "20", "--set", "drive=self_synchronised", "--trip-motor-2", "10",
                     "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["motor_2_trip_s"] == 10.0 and report["synchronised"] is True
    assert report["phase_difference_rad"] == pytest.approx(-3.0040, abs=2e-3)  # the theory's -3.00396
    assert cli.main(["simulate", "--duration", "3", "--trip-motor-2", "1"]) == 2
    assert "trip-motor-2: needs --set drive=self_synchronised" in capsys.readouterr().err
