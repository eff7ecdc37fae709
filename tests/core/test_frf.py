"""Frequency response of the linearised model against simulated steady states."""

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, cli, frf, model, params, sifting
from vibsep_core.steady import mean_speed

TOLERANCE = 5e-3  # the model issue's: 0.5 % on every component above 1 % of the largest


@pytest.fixture(scope="module")
def paper_run(paper_runs):
    return paper_runs["exact"]


@pytest.fixture(scope="module")
def paper_response(paper_run):
    return frf.frequency_response(paper_run.params, [mean_speed(paper_run)])


def _significant(values):
    values = np.abs(np.asarray(values))
    return values > 0.01 * values.max()


def test_frame_response_at_paper_speed_equals_simulated_steady_state(paper_run, paper_response):
    steady = analysis.steady_state(paper_run)
    simulated = np.array([steady[name]["amplitude"] for name in model.FRAME_COORDINATES])
    linear = np.abs(paper_response.amplitudes[0])
    keep = _significant(simulated)
    assert keep.sum() >= 2  # y and psi at least: the comparison is not empty
    assert_allclose(linear[keep], simulated[keep], rtol=TOLERANCE)
    phases = np.array([steady[name]["phase_rad"] for name in model.FRAME_COORDINATES])
    phase_error = np.angle(np.exp(1j * (np.angle(paper_response.amplitudes[0]) - phases)))
    assert_allclose(phase_error[keep], 0.0, atol=TOLERANCE)


def test_sifting_response_equals_simulated_trajectories(paper_run, paper_response):
    simulated = sifting.analyse(paper_run)
    amplitudes = np.array([m.amplitude_m for m in simulated.points])
    assert_allclose(paper_response.sifting_amplitude_m[0], amplitudes, rtol=TOLERANCE)
    assert_allclose(paper_response.sifting_direction_deg[0],
                    [m.direction_deg for m in simulated.points], atol=1e-3)
    assert_allclose(paper_response.sifting_rectilinearity[0],
                    [m.rectilinearity for m in simulated.points], atol=1e-3)


def test_point_jacobian_of_a_pure_rotation():
    """Small rotations move a point by (angles x position): the Jacobian's rotation columns."""
    p = params.load_params()
    point = np.array([[0.1, -0.235, 0.29]])
    jacobian = frf.point_jacobian(p, point)[0]
    assert_allclose(jacobian[:, :3], np.eye(3), atol=1e-9)
    cross = np.array([np.cross(axis, point[0]) for axis in np.eye(3)]).T
    assert_allclose(jacobian[:, 3:], cross, atol=1e-6)


def test_response_peaks_at_the_natural_frequencies():
    """|y| rises at least tenfold from well below the first mode to its resonance."""
    p = params.load_params()
    natural = analysis.modes(p)["natural_frequencies_hz"]
    lowest = 2 * math.pi * natural[0]
    response = frf.frequency_response(p, [0.3 * lowest, lowest, p.omega])
    y = np.abs(response.amplitudes[:, 1])
    assert y[1] > 10 * y[0]
    assert_allclose(response.natural_frequencies_hz, natural, rtol=1e-12)


def test_bad_speeds_are_rejected():
    with pytest.raises(ValueError, match="speeds_rad_s"):
        frf.frequency_response(params.load_params(), [0.0, 10.0])


def test_frf_command_line(tmp_path, capsys):
    out, picture = tmp_path / "frf.csv", tmp_path / "frf.png"
    assert cli.main(["frf", "--points", "30", "--json", "--out", str(out),
                     "--plot", str(picture)]) == 0
    report = json.loads(capsys.readouterr().out)
    p = params.load_params()
    assert_allclose(report["natural_frequencies_hz"], analysis.modes(p)["natural_frequencies_hz"],
                    rtol=1e-12)
    direct = frf.frequency_response(p, [p.omega])
    assert report["at_omega"]["speed_rad_s"] == p.omega
    assert_allclose([report["at_omega"][n] for n in model.FRAME_COORDINATES],
                    np.abs(direct.amplitudes[0]), rtol=1e-12)
    assert len(out.read_text().splitlines()) == 1 + len(report["speed_rad_s"])
    assert picture.stat().st_size > 20_000


def test_frf_command_line_rejects_an_empty_band(capsys):
    assert cli.main(["frf", "--min-hz", "5", "--max-hz", "2"]) == 2
    assert "min-hz, max-hz: need 0 < min-hz < max-hz" in capsys.readouterr().err


@pytest.mark.parametrize("drive, speed", [("geared", 0.0), ("geared", 104.72), ("self_synchronised", 80.0)])
@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_stiffness_and_force_alone_are_those_of_the_whole_linear_model(paper_params, drive, speed, variant):
    """What the fault model takes of a linearisation without the rest of it (its springs'
    stiffness, its shafts' forces) is the linear model's own, a faulty machine's included."""
    machine = paper_params.replace(drive=drive, spring_stiffness_factors=[1.0, 0.7, 1.0, 1.2],
                                   unbalance_factors=[1.0, 0.0], beta=0.4)
    whole = analysis.linearize(machine, speed=speed, variant=variant)
    assert_allclose(analysis.frame_stiffness(machine, variant), whole.stiffness, rtol=1e-13,
                    atol=1e-13 * np.abs(whole.stiffness).max())
    assert_allclose(analysis.unbalance_force(machine, speed, variant), whole.force, rtol=1e-13,
                    atol=1e-13 * np.abs(whole.force).max())
