"""The ``vibsep`` command: simulate and modes as a user runs them, and bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibsep_core import analysis
from vibsep_core.integrate import Trajectory

VIBSEP = shutil.which("vibsep") or str(Path(sys.executable).with_name("vibsep"))


def run_vibsep(*args, timeout=120):
    return subprocess.run([VIBSEP, *args], capture_output=True, text=True, timeout=timeout, check=False)


def test_simulate_json_reports_the_paper_case(tmp_path, paper_runs):
    out = tmp_path / "run.npz"
    result = run_vibsep("simulate", "--duration", "8", "--json", "--out", str(out))
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["model"] == "exact" and report["duration_s"] == 8.0
    for key in ("mean_speed_rad_s", "dominant_frequency_hz", "wall_time_s", "real_time_factor"):
        assert np.isfinite(report[key])
    expected = analysis.steady_state(paper_runs["exact"])
    assert set(report["steady_state"]) == set(expected)
    for name, value in expected.items():
        assert report["steady_state"][name]["amplitude"] == pytest.approx(value["amplitude"], rel=1e-9, abs=1e-15)
    # The paper's Fig. 5: the frame answers at the shaft frequency, about 16.6 Hz.
    assert report["dominant_frequency_hz"] == pytest.approx(report["mean_speed_rad_s"] / (2 * np.pi), rel=0.02)
    assert report["steady_state"]["y"]["amplitude"] == pytest.approx(1.30e-3, rel=0.01)
    saved = Trajectory.load(out)
    assert saved.t[-1] == pytest.approx(8.0)


def test_modes_json(paper_params):
    result = run_vibsep("modes", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    expected = analysis.modes(paper_params)
    assert report["natural_frequencies_hz"] == pytest.approx(expected["natural_frequencies_hz"], rel=1e-9)
    assert report["natural_frequencies_hz"] == sorted(report["natural_frequencies_hz"])
    assert len(report["damping_ratios"]) == len(report["mode_shapes"]) == 6


def test_human_readable_output():
    result = run_vibsep("simulate", "--duration", "2", "--model", "paper")
    assert result.returncode == 0, result.stderr
    assert "model paper" in result.stdout and "amplitude" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("simulate", "--duration", "2", "--set", "k_x=-1"), "k_x: must be >= 0 N/m (got -1.0)"),
        (("simulate", "--duration", "2", "--set", "kx=1"), "kx: unknown parameter; did you mean 'k_x'?"),
        (("modes", "--set", "r_O21=1,2"), "r_O21: must be a vector of 3 lengths in m, got 2 values"),
        (("modes", "--set", "spring_stiffness_factors=1,1,0.6"),
         "spring_stiffness_factors: must be a vector of 4 values, got 3 values"),
        (("modes", "--set", "unbalance_factors=1,-0.5"), "unbalance_factors: component 1 must be >= 0 (got -0.5)"),
        (("simulate", "--duration", "0.5"), "duration: must be >= 1.0 s"),
        (("modes", "--config", "/nonexistent/params.yaml"), "file: cannot read"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, message):
    result = run_vibsep(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_bad_config_file(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("M: [1\n")
    result = run_vibsep("modes", "--config", str(path))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "not valid YAML" in result.stderr
