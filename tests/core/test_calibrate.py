"""``vibsep_core.calibrate``: the changed machine's parameters recovered from its braked stop or coast-down.

Recordings by the nonlinear twin (FixedStepSimulator + LiveSensors, default noise) of machines
whose frame mass, leaf-spring stiffness and damping differ from the paper's by up to 25 %; the
calibration starts from the paper's machine and must land within 5 % of the changed values or say
that the data do not determine them. At beta = 0 the unbalance force is horizontal (paper y):
nothing drives the vertical spring rate k_x and damping b_x, which must be reported undetermined.
The stated stds are checked against the true errors of machines drawn within 25 % (coverage).
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from passage_recordings import changed_machine, record_passage

from vibsep_core import analysis, calibrate, identify
from vibsep_core.params import ParameterError

TOLERANCE = 0.05  # the issue's acceptance
MACHINES = {
    "heavy-soft": {"mass": 1.25, "k_y": 0.8, "k_z": 1.2, "k_x": 1.2, "damping": 0.75},
    "light-stiff": {"mass": 0.8, "k_y": 1.25, "k_z": 0.8, "k_x": 0.8, "damping": 1.25},
    "heavy-soft-coasting": {"mass": 1.25, "k_y": 0.8, "k_z": 1.2, "k_x": 1.2, "damping": 0.75},
}
#: Bearing friction of the coasting machine, N m per shaft (to rest from 1000 rpm in about 25 s).
COAST_FRICTION = 0.06


def _record(paper_params, name, seed):
    machine = changed_machine(paper_params, **MACHINES[name])
    if name.endswith("coasting"):
        return record_passage(machine.replace(bearing_friction_torque=COAST_FRICTION), duration=35.0, coast=True,
                              seed=seed, rate=500.0)
    return record_passage(machine, seed=seed, rate=500.0)


@pytest.fixture(scope="module")
def recordings(paper_params):
    return {name: _record(paper_params, name, 10 + index) for index, name in enumerate(MACHINES)}


def _passage(recording):
    return identify.passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                         recording.stamps_ns, recording.shaft_angle)


@pytest.mark.parametrize("machine", MACHINES)
def test_changed_parameters_are_recovered_within_5_percent_or_not_determined(paper_params, recordings, machine):
    truth = recordings[machine].params
    result = calibrate.calibrate([_passage(recordings[machine])], paper_params)
    for key in calibrate.DEFAULT_FREE:
        print(machine, key, getattr(truth, key), result.parameters[key], result.std[key],
              key in result.not_determined)
    assert {"k_x", "b_x"} <= set(result.not_determined)
    determined = [key for key in calibrate.DEFAULT_FREE if key not in result.not_determined]
    assert {"M", "k_y", "k_z", "b_y", "b_z", "y_d"} <= set(determined)
    assert_allclose([result.parameters[key] for key in determined], [getattr(truth, key) for key in determined],
                    rtol=TOLERANCE)
    for key in set(result.not_determined) - set(result.effective):  # held at the nominal value
        assert result.parameters[key] == getattr(paper_params, key)
        assert result.std[key] > calibrate.NOT_DETERMINED_STD * getattr(paper_params, key)
    # The calibrated machine's driven modes are the changed machine's (independent: its eigenvalues).
    calibrated, expected = (analysis.modes(params) for params in (result.params, truth))
    for index in (0, 2):
        assert_allclose(calibrated["natural_frequencies_hz"][index], expected["natural_frequencies_hz"][index],
                        rtol=0.01)
    assert set(result.as_dict()) == {"parameters", "std", "not_determined", "why_not_determined", "effective",
                                     "residual"}
    assert set(result.why_not_determined) == set(result.not_determined)


@pytest.mark.parametrize("speed", [20.0, 47.0, 150.0])
def test_the_force_at_any_speed_is_gravity_plus_speed_squared_times_the_unbalance(paper_params, speed):
    """Independent: the linearisation's own force at that speed."""
    pieces = calibrate.linear_pieces(paper_params)
    direct = analysis.linearize(paper_params, speed=speed).force
    assert_allclose(pieces.gravity + speed ** 2 * pieces.unbalance, direct, rtol=1e-9, atol=1e-9 * np.abs(direct).max())


@pytest.mark.parametrize("free, words", [(["M", "M"], "twice"), (["r_O21"], "not a scalar"), (["nope"], "not a scalar"),
                                         ([], "at least one")])
def test_bad_free_keys_name_the_field(paper_params, recordings, free, words):
    with pytest.raises(ParameterError, match=f"free: .*{words}"):
        calibrate.calibrate([_passage(recordings["heavy-soft"])], paper_params, free)


def test_two_recordings_a_braked_stop_and_a_run_up_to_steady_running_fit_together(paper_params, recordings):
    """The run-up from rest and 10 s of steady running of the same machine, with its braked stop."""
    stop = recordings["light-stiff"]
    steady = record_passage(stop.params, duration=12.0, steady_s=12.0, seed=21, rate=500.0)
    result = calibrate.calibrate([_passage(stop), _passage(steady)], paper_params)
    determined = [key for key in calibrate.DEFAULT_FREE if key not in result.not_determined]
    assert {"M", "k_y", "k_z", "b_y", "b_z", "y_d"} <= set(determined)
    assert_allclose([result.parameters[key] for key in determined], [getattr(stop.params, key) for key in determined],
                    rtol=TOLERANCE)


#: The coverage test's passages: machines drawn within 25 % of the paper's, braked and coasting,
#: seeds none of the other tests use.
COVERAGE_CASES = 6
#: Parameters a passage at beta = 0 determines.
DRIVEN = ("M", "k_y", "k_z", "b_y", "b_z", "y_d")
#: Stated tolerance of the coverage: a Gaussian puts 99.7 % within 3 stds; the stds are an
#: estimate (the model's error is common to M, k and y_d, and a passage is one draw of it), so at
#: least 80 % within 3 stds and none beyond 4.5. Measured on 16 other passages: 90 %, 3.6.
WITHIN_3_STD, MAX_Z = 0.8, 4.5


def test_the_stated_stds_cover_the_actual_errors(paper_params):
    """Independent of the fit: the changed machines' true values against each stated std."""
    rng = np.random.default_rng(2027)
    ratios = []
    for case in range(COVERAGE_CASES):
        factors = rng.uniform(0.75, 1.25, 6)
        machine = changed_machine(paper_params, mass=factors[0], k_y=factors[1], k_z=factors[2], k_x=factors[3],
                                  damping=factors[4], y_d=factors[5])
        nominal = paper_params
        if case % 2:
            machine = machine.replace(bearing_friction_torque=COAST_FRICTION)
            nominal = paper_params.replace(bearing_friction_torque=COAST_FRICTION)
            recording = record_passage(machine, duration=35.0, coast=True, seed=300 + case, rate=500.0)
        else:
            recording = record_passage(machine, seed=300 + case, rate=500.0)
        result = calibrate.calibrate([_passage(recording)], nominal)
        for key in calibrate.DEFAULT_FREE:
            if key in result.not_determined:
                continue
            truth = getattr(machine, key)
            assert abs(result.parameters[key] / truth - 1) < TOLERANCE, (case, key)
            ratios.append((result.parameters[key] - truth) / result.std[key])
        print(case, {key: (f"{100 * (result.parameters[key] / getattr(machine, key) - 1):+.2f} %",
                           f"{100 * result.std[key] / getattr(machine, key):.2f} %") for key in DRIVEN},
              result.not_determined)
    z = np.abs(ratios)
    print("|error| / std:", np.round(np.sort(z), 2), "rms", float(np.sqrt(np.mean(z ** 2))))
    assert len(z) >= 0.8 * COVERAGE_CASES * len(DRIVEN)  # most are determined (b_y of a coast-down may not be)
    assert np.mean(z <= 3.0) >= WITHIN_3_STD
    assert z.max() <= MAX_Z
    assert np.sqrt(np.mean(z ** 2)) >= 0.5  # and not so wide that they say nothing


#: Largest difference of the calibrated machine's steady response at the running speed from the
#: true machine's, as a fraction of its largest coordinate. Measured 0.0020 with the kept b_x and
#: with the true one; b_x held at nominal instead gives 0.0044.
RESPONSE_TOLERANCE = 0.003


def test_a_damper_whose_modes_were_never_passed_is_not_determined(paper_params):
    """17 s of steady running, then a coast-down, at beta = 45 deg (the force drives the vertical
    modes): the running speed (16.6 Hz) stays below every mode the vertical damping b_x damps,
    which the long steady part would otherwise pull 5-6 % off with a stated std of 1.4 %."""
    nominal = paper_params.replace(beta=np.pi / 4, bearing_friction_torque=COAST_FRICTION)
    machine = changed_machine(nominal, mass=1.2, k_y=0.8, k_z=1.2, k_x=1.2, damping=0.75)
    recording = record_passage(machine, duration=35.0, steady_s=17.0, coast=True, seed=41, rate=500.0)
    result = calibrate.calibrate([_passage(recording)], nominal)
    assert "b_x" in result.not_determined and set(result.not_determined) <= {"b_x", "k_x"}
    assert "none of which the recordings passed" in result.why_not_determined["b_x"]
    assert result.effective == ("b_x",)
    assert_allclose([result.parameters[key] for key in DRIVEN], [getattr(machine, key) for key in DRIVEN],
                    rtol=TOLERANCE)
    # Kept as fitted, the effective b_x gives the machine's steady response at the running speed
    # (independent: the linear frequency response of the true machine).
    ours, theirs = (analysis.linearize(params, speed=machine.omega).response() for params in (result.params, machine))
    assert_allclose(ours, theirs, rtol=0, atol=RESPONSE_TOLERANCE * np.abs(theirs).max())


@pytest.mark.parametrize("top_hz, unpassed", [(16.5, {"b_x"}), (80.0, set()), (5.0, {"b_x", "b_z"})])
def test_dampers_count_as_passed_once_a_band_reaches_a_mode_they_damp(paper_params, top_hz, unpassed):
    """Independent of the shares: b_y and b_z damp the frame's lowest modes (3.2-7.6 Hz), b_x only the
    vertical ones above 30 Hz; stiffnesses and masses are never dampers."""
    found = calibrate.unpassed_dampers(paper_params, calibrate.DEFAULT_FREE, [(0.5, top_hz)])
    assert set(found) == unpassed
    modes = analysis.modes(paper_params)["natural_frequencies_hz"]
    for key in found:
        assert f"{top_hz:.1f} Hz" in found[key]
        assert any(f"{frequency:.3g}" in found[key] for frequency in modes if frequency > top_hz)
