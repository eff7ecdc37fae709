"""``vibsep_core.identify``: the modes a braked stop or a coast-down excites, found from the nonlinear
twin's noisy IMUs.

The recordings are made by the live twin's path (FixedStepSimulator + LiveSensors, default noise)
of machines whose mass, leaf-spring stiffness and damping differ from the paper's by up to 25 %,
braked to rest by the drive or coasting with the motor switched off;
the independent answer is the linearisation's eigenvalues of that changed machine
(:func:`vibsep_core.analysis.modes`). The identification sees only the accelerations and the
shaft angle.
"""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from passage_recordings import changed_machine, record_passage, write_csv

from vibsep_core import analysis, identify

FREQUENCY_TOLERANCE = 0.02  # the issue's acceptance
DAMPING_TOLERANCE = 0.2
MACHINES = {
    "paper": {},
    "heavy-soft": {"mass": 1.25, "k_y": 0.8, "k_z": 1.2, "damping": 0.75},
    "light-stiff": {"mass": 0.8, "k_y": 1.25, "k_z": 0.8, "k_x": 1.2, "damping": 1.25},
    "heavy-soft-coasting": {"mass": 1.25, "k_y": 0.8, "k_z": 1.2, "damping": 0.75},
}
#: Bearing friction of the coasting machine, N m per shaft: the shafts coast from 1000 rpm to rest
#: in about 25 s with the motor switched off.
COAST_FRICTION = 0.06
#: A mode the unbalance force (along y at beta = 0) drives: its shape moves y or psi.
DRIVEN_SHAPE = 0.1


def _record(paper_params, name, seed):
    machine = changed_machine(paper_params, **MACHINES[name])
    if name.endswith("coasting"):
        return record_passage(machine.replace(bearing_friction_torque=COAST_FRICTION), duration=34.0, coast=True,
                              seed=seed)
    return record_passage(machine, seed=seed)


@pytest.fixture(scope="module")
def recordings(paper_params):
    return {name: _record(paper_params, name, index) for index, name in enumerate(MACHINES)}


def _passage(recording, with_shaft=True):
    return identify.passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                         recording.stamps_ns if with_shaft else None,
                                         recording.shaft_angle if with_shaft else None)


def _driven_modes(params, top_speed):
    """The linearisation's modes below the top speed whose shapes the force along y moves."""
    found = analysis.modes(params)
    return [(frequency, damping) for frequency, damping, shape in zip(
        found["natural_frequencies_hz"], found["damping_ratios"], found["mode_shapes"], strict=True)
        if frequency < top_speed / (2 * math.pi) and max(abs(shape["y"]), abs(shape["psi"])) > DRIVEN_SHAPE]


@pytest.mark.parametrize("machine", MACHINES)
def test_the_driven_modes_are_found_within_2_percent_and_their_damping_within_20(recordings, machine):
    recording = recordings[machine]
    result = identify.identify(_passage(recording))
    expected = _driven_modes(recording.params, recording.shaft_speed.max())
    found = [(mode.frequency_hz, mode.damping_ratio) for mode in result.modes]
    print(machine, "expected", np.round(expected, 4).tolist(), "found", np.round(found, 4).tolist())
    assert len(found) == len(expected) == 2
    assert_allclose([f for f, _ in found], [f for f, _ in expected], rtol=FREQUENCY_TOLERANCE)
    assert_allclose([z for _, z in found], [z for _, z in expected], rtol=DAMPING_TOLERANCE)
    for mode in result.modes:
        assert 0 < mode.frequency_hz_std < 0.01 * mode.frequency_hz
        assert 0 < mode.damping_ratio_std < 0.1 * mode.damping_ratio
    assert set(result.as_dict()["modes"][0]) >= {"frequency_hz", "frequency_hz_std", "damping_ratio",
                                                  "damping_ratio_std"}


def test_the_bode_plot_tracks_every_channel_and_its_peaks_are_not_the_natural_frequencies(recordings):
    """Order tracking over the passage; in the braked stop the quasi-steady peak of the first
    mode lags below its natural frequency by more than the identification's tolerance."""
    recording = recordings["paper"]
    result = identify.identify(_passage(recording))
    track = result.track
    assert track.amplitudes.shape == (track.speed_rad_s.size, 12)
    assert track.speed_rad_s.max() == pytest.approx(recording.shaft_speed.max(), rel=0.01)
    first = result.modes[0].frequency_hz
    nearest = min(track.peaks_hz(), key=lambda peak: abs(peak - first))
    assert abs(nearest - first) > FREQUENCY_TOLERANCE * first


@pytest.mark.parametrize("frequency_hz, damping_ratio, speed", [(3.2, 0.07, 20.0), (7.6, 0.14, 104.7),
                                                                (3.2, 0.07, 104.7)])
def test_mode_response_at_constant_speed_is_the_steady_linear_response(frequency_hz, damping_ratio, speed):
    """Independent answer: eta = w / (w_n^2 - W^2 + 2 i zeta w_n W) for w = W^2 exp(i W t)."""
    t = np.arange(4000) / 2000.0
    angle = speed * t
    motion = identify.ShaftMotion(t=t, angle=angle, speed=np.full(t.size, speed), acceleration=np.zeros(t.size),
                                  step=1, forcing=identify.ShaftMotion.unbalance_forcing(
                                      angle, np.full(t.size, speed), np.zeros(t.size)))
    eta, rate = identify.mode_response(motion, frequency_hz, damping_ratio)
    natural = 2 * math.pi * frequency_hz
    steady = motion.forcing / (natural ** 2 - speed ** 2 + 2j * damping_ratio * natural * speed)
    assert_allclose(eta, steady, rtol=2e-3, atol=2e-3 * np.abs(steady).max())
    assert_allclose(rate, 1j * speed * steady, rtol=2e-3, atol=2e-3 * speed * np.abs(steady).max())


def test_without_a_speed_reference_it_says_one_is_needed(recordings):
    with pytest.raises(identify.IdentificationError, match="no speed reference"):
        _passage(recordings["paper"], with_shaft=False)


def test_steady_running_is_no_passage(recordings):
    recording = recordings["paper"]
    steady = slice(round(2.0 * recording.rate), round(5.0 * recording.rate))
    passage = identify.passage_from_sensors(recording.stamps_ns[steady], recording.acceleration[steady],
                                            recording.names, recording.stamps_ns[steady],
                                            recording.shaft_angle[steady])
    with pytest.raises(identify.IdentificationError, match="no speed passage"):
        identify.identify(passage)


def test_a_lost_sample_is_named(recordings):
    recording = recordings["paper"]
    keep = np.ones(recording.stamps_ns.size, dtype=bool)
    keep[1000] = False
    with pytest.raises(identify.IdentificationError, match=r"must be uniform.*t = 4\.995 s"):
        identify.passage_from_sensors(recording.stamps_ns[keep], recording.acceleration[keep], recording.names,
                                      recording.stamps_ns, recording.shaft_angle)


def test_samples_outside_the_shaft_angle_are_left_out(recordings):
    """A live twin's first joint state comes a few ms after its first IMU sample (and its last
    before the last): the passage keeps the samples the shaft angle spans, at their own times."""
    recording = recordings["paper"]
    inner = slice(3, -2)
    passage = identify.passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                            recording.stamps_ns[inner], recording.shaft_angle[inner])
    assert passage.t.size == recording.stamps_ns.size - 5
    assert_allclose(passage.acceleration, recording.acceleration[inner].reshape(passage.t.size, -1), rtol=0)
    assert passage.shaft_t[0] == passage.t[0] == 0.0 and passage.shaft_t[-1] == passage.t[-1]
    identify.shaft_motion(passage)  # covered now
    with pytest.raises(identify.IdentificationError, match="spans 50 of the"):
        identify.passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                      recording.stamps_ns[:50], recording.shaft_angle[:50])


def test_vibsep_identify_reads_a_csv_recording_with_an_rpm_channel(recordings, tmp_path, capsys):
    """The command on a plant's CSV through a channel map; the answer is the bag path's (the same
    samples and the speed integrated from the rpm channel, whose angle offset does not matter)."""
    import json

    import yaml

    from vibsep_core.cli import main

    recording = recordings["heavy-soft"]
    path, map_path = write_csv(recording, tmp_path)
    assert main(["identify", str(path), "--channels", str(map_path), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)["modes"]
    expected = _driven_modes(recording.params, recording.shaft_speed.max())
    assert_allclose([mode["frequency_hz"] for mode in found], [f for f, _ in expected], rtol=FREQUENCY_TOLERANCE)
    assert_allclose([mode["damping_ratio"] for mode in found], [z for _, z in expected], rtol=DAMPING_TOLERANCE)
    channel_map = yaml.safe_load(map_path.read_text(encoding="utf-8"))
    del channel_map["speed"]
    channel_map["ignore"] = ["rpm"]
    map_path.write_text(yaml.safe_dump(channel_map), encoding="utf-8")
    assert main(["identify", str(path), "--channels", str(map_path)]) == 2
    assert "no speed reference" in capsys.readouterr().err
