"""Parameter sweeps: rows equal single runs, interrupted sweeps resume, Dask runs the same."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import cli, params, sweep
from vibsep_core.cli.sweep import EXIT_INTERRUPTED

DURATION = 4.0  # s: the shortest run with a 1 s steady window
SMALL_SWEEP = ["y_d=0.004:0.012:2", "beta=0:0.6:2"]
RESULT_COLUMNS = ("mean_speed_rad_s", "y_amplitude", "y_phase_rad", "psi_amplitude",
                  "phi_amplitude", "sifting_amplitude_mean_m", "sifting_amplitude_spread",
                  "sifting_direction_mean_deg", "sifting_direction_spread_deg")


def _read_csv(path):
    with Path(path).open(encoding="utf-8", newline="") as stream:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(stream)]


def _small_sweep(out, **options):
    axes = [sweep.parse_vary(text) for text in SMALL_SWEEP]
    return sweep.run_sweep(axes, out, duration=DURATION, progress=False, **options)


@pytest.fixture(scope="module")
def local_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "table.csv"
    computed = _small_sweep(out, jobs=2)
    return out, computed


@pytest.mark.parametrize("text, message", [
    ("y_dd=0:1:3", "y_dd: unknown parameter; did you mean 'y_d'"),
    ("y_d=0:1", "y_d: expected KEY=START:STOP:N"),
    ("y_d", "y_d: expected KEY=START:STOP:N"),
    ("y_d=0:0.01:0", "y_d: N must be >= 1"),
    ("y_d=0:0.01:2.5", "y_d: expected START:STOP:N with numbers and an integer N"),
    ("y_d=a:0.01:2", "y_d: expected START:STOP:N"),
    ("r_O21=0:1:2", "r_O21: vector parameters cannot be varied"),
    ("y_d=0:inf:2", "y_d: START and STOP must be finite"),
])
def test_bad_vary_is_rejected_naming_the_key(text, message):
    with pytest.raises(params.ParameterError) as error:
        sweep.parse_vary(text)
    assert str(error.value).startswith(message)


def test_cases_are_the_cartesian_product_last_axis_fastest():
    axes = [sweep.parse_vary("y_d=0:0.01:3"), sweep.parse_vary("beta=0:1:2")]
    cases = sweep.sweep_cases(axes)
    assert len(cases) == 6
    assert [c["y_d"] for c in cases] == [0.0, 0.0, 0.005, 0.005, 0.01, 0.01]
    assert [c["beta"] for c in cases] == [0.0, 1.0] * 3


def test_value_out_of_range_is_refused_before_any_case_runs(tmp_path):
    out = tmp_path / "t.csv"
    with pytest.raises(params.ParameterError, match=r"beta: must be in \[-3.14159, 3.14159\]"):
        sweep.run_sweep([sweep.parse_vary("beta=0:4:3")], out, duration=DURATION, jobs=1,
                        progress=False)
    assert not out.exists()


def test_rows_equal_single_simulate_runs(local_table, capsys):
    out, computed = local_table
    rows = _read_csv(out)
    assert sorted(computed) == [0, 1, 2, 3] and len(rows) == 4
    for row in rows:
        assert cli.main(["simulate", "--duration", str(DURATION), "--json", "--no-progress",
                         "--set", f"y_d={row['y_d']!r}", "--set", f"beta={row['beta']!r}"]) == 0
        single = json.loads(capsys.readouterr().out)
        expected = {
            "mean_speed_rad_s": single["mean_speed_rad_s"],
            "y_amplitude": single["steady_state"]["y"]["amplitude"],
            "y_phase_rad": single["steady_state"]["y"]["phase_rad"],
            "psi_amplitude": single["steady_state"]["psi"]["amplitude"],
            "phi_amplitude": single["steady_state"]["phi"]["amplitude"],
            "sifting_amplitude_mean_m": np.mean([p["amplitude_m"] for p in single["sifting_points"]]),
            "sifting_amplitude_spread": single["sifting_uniformity"]["amplitude_spread"],
            "sifting_direction_mean_deg": np.mean([p["direction_deg"] for p in single["sifting_points"]]),
            "sifting_direction_spread_deg": single["sifting_uniformity"]["direction_spread_deg"],
        }
        assert_allclose([row[c] for c in RESULT_COLUMNS], [expected[c] for c in RESULT_COLUMNS],
                        rtol=1e-12, atol=0)


def test_existing_table_is_never_overwritten(local_table):
    out, _ = local_table
    before = out.read_bytes()
    with pytest.raises(ValueError, match=r"out: .* exists; pass --resume"):
        _small_sweep(out, jobs=1)
    assert out.read_bytes() == before


def test_resuming_a_finished_table_computes_nothing(local_table):
    out, _ = local_table
    assert _small_sweep(out, jobs=1, resume=True) == []


def test_resume_refuses_a_table_of_another_sweep(local_table):
    out, _ = local_table
    with pytest.raises(ValueError, match=r"out: .* different sweep"):
        sweep.run_sweep([sweep.parse_vary("y_d=0.001:0.002:4")], out, duration=DURATION,
                        jobs=1, resume=True, progress=False)


def test_killed_sweep_resumes_without_recomputing_finished_rows(tmp_path):
    out = tmp_path / "killed.csv"
    vary = ["y_d=0.002:0.018:12", "beta=0:1.2:10"]  # 120 cases, several seconds on one core
    command = [sys.executable, "-m", "vibsep_core.cli", "sweep", "--duration", str(DURATION),
               "--jobs", "1", "--no-progress", "--out", str(out)]
    for text in vary:
        command += ["--vary", text]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and process.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 6:  # header + 5 rows
                break
            time.sleep(0.02)
        assert process.poll() is None, process.stderr.read().decode()
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait(timeout=30)
        process.stderr.close()
    finished = {int(row["case_id"]) for row in _read_csv(out)}
    assert 5 <= len(finished) < 120
    # A kill in the middle of writing a row leaves a partial line; resume drops it.
    partial_id = min(set(range(120)) - finished)
    with out.open("a", encoding="utf-8") as stream:
        stream.write(f"{partial_id},0.0")
    axes = [sweep.parse_vary(text) for text in vary]
    computed = sweep.run_sweep(axes, out, duration=DURATION, jobs=2, resume=True, progress=False)
    assert sorted(computed) == sorted(set(range(120)) - finished)
    ids = [int(row["case_id"]) for row in _read_csv(out)]
    assert sorted(ids) == list(range(120))


def test_parquet_table_equals_csv_table(local_table, tmp_path):
    import pyarrow.parquet

    out = tmp_path / "table.parquet"
    _small_sweep(out, jobs=1)
    assert not Path(str(out) + ".partial.csv").exists()
    table = pyarrow.parquet.read_table(out).to_pylist()
    expected = sorted(_read_csv(local_table[0]), key=lambda row: row["case_id"])
    assert [row["case_id"] for row in table] == [0, 1, 2, 3]
    for row, reference in zip(table, expected, strict=True):
        assert_allclose([row[c] for c in RESULT_COLUMNS], [reference[c] for c in RESULT_COLUMNS],
                        rtol=1e-12)
    assert _small_sweep(out, jobs=1, resume=True) == []


def test_dask_cluster_gives_the_same_rows(local_table, tmp_path):
    from distributed import LocalCluster

    out = tmp_path / "dask.csv"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1") as cluster:
        computed = _small_sweep(out, scheduler=cluster.scheduler_address)
    assert sorted(computed) == [0, 1, 2, 3]
    rows = sorted(_read_csv(out), key=lambda row: row["case_id"])
    expected = sorted(_read_csv(local_table[0]), key=lambda row: row["case_id"])
    for row, reference in zip(rows, expected, strict=True):
        assert_allclose([row[c] for c in RESULT_COLUMNS], [reference[c] for c in RESULT_COLUMNS],
                        rtol=1e-12)


def test_cli_bad_vary_is_one_line_and_exit_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "vibsep_core.cli", "sweep", "--vary",
                             "beta=0:1:x", "--out", str(tmp_path / "t.csv")],
                            capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "vibsep: error: beta: expected START:STOP:N with numbers and an integer N, got '0:1:x'"]


def test_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 2)
    out = tmp_path / "t.csv"
    with pytest.raises(ValueError, match=r"scheduler: cannot reach tcp://127\.0\.0\.1:9 within 2 s"):
        _small_sweep(out, scheduler="tcp://127.0.0.1:9")
    assert not out.exists()


def test_killed_sweep_takes_its_workers_with_it(tmp_path):
    import psutil

    out = tmp_path / "orphans.csv"
    process = subprocess.Popen(
        [sys.executable, "-m", "vibsep_core.cli", "sweep", "--duration", str(DURATION), "--jobs",
         "2", "--no-progress", "--out", str(out), "--vary", "y_d=0.002:0.018:100",
         "--vary", "beta=0:1.2:100"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and out.read_text().count("\n") >= 3):
            assert time.monotonic() < deadline and process.poll() is None
            time.sleep(0.02)  # polling a file another process writes; the wait is bounded
        workers = psutil.Process(process.pid).children()
        assert len(workers) >= 2
        process.kill()
        process.wait(timeout=30)
        _, alive = psutil.wait_procs(workers, timeout=30)
        assert not alive, f"workers outlived their killed sweep: {[w.pid for w in alive]}"
    finally:
        process.kill()
        process.wait(timeout=30)


def test_ctrl_c_keeps_finished_rows_and_says_how_to_resume(tmp_path):
    out = tmp_path / "interrupted.csv"
    # 10 000 cases: when the first rows are in (after two chunks of 16), hundreds of chunks
    # remain, so the sweep is still running when the Ctrl-C comes, however fast a case is.
    cases = 100 * 100
    process = subprocess.Popen(
        [sys.executable, "-m", "vibsep_core.cli", "sweep", "--duration", str(DURATION), "--jobs",
         "2", "--no-progress", "--out", str(out), "--vary", "y_d=0.002:0.018:100",
         "--vary", "beta=0:1.2:100"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and out.read_text().count("\n") >= 3):
            assert time.monotonic() < deadline and process.poll() is None, process.stderr.read()
            time.sleep(0.02)  # polling a file another process writes; the wait is bounded
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
        process.wait(timeout=30)
    assert process.returncode == EXIT_INTERRUPTED, stderr
    assert "sweep interrupted; the finished cases are in" in stderr
    assert "Traceback" not in stderr
    rows = _read_csv(out)
    assert 2 <= len(rows) < cases
    assert len({row["case_id"] for row in rows}) == len(rows)


def _interrupting_case(params, variant, duration):
    """A case that stands for a user's Ctrl-C arriving while the case with y_d 3 mm runs."""
    if params.y_d == pytest.approx(0.003):
        signal.raise_signal(signal.SIGINT)
    return {"y_d": params.y_d}


def test_ctrl_c_in_a_chunk_finishes_that_chunk_and_stops_before_the_next(tmp_path):
    out = tmp_path / "stopped.csv"
    # Whatever the suite was started with (a shell's background job ignores SIGINT).
    before = signal.getsignal(signal.SIGINT)
    # 40 cases in one process: chunks of 5 (8 per worker), the Ctrl-C in the first chunk.
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep([sweep.parse_vary("y_d=0.001:0.040:40")], out, duration=DURATION,
                        jobs=1, progress=False, case_function=_interrupting_case)
    ids = sorted(int(row["case_id"]) for row in _read_csv(out))
    assert ids == list(range(5))
    # The handler the sweep found is back.
    assert signal.getsignal(signal.SIGINT) is before
    resumed = sweep.run_sweep([sweep.parse_vary("y_d=0.001:0.040:40")], out, duration=DURATION,
                              jobs=1, progress=False, resume=True,
                              case_function=lambda p, v, d: {"y_d": p.y_d})
    assert sorted(resumed) == list(range(5, 40))


def test_a_case_the_model_refuses_is_named_and_earlier_rows_stay(tmp_path):
    out = tmp_path / "t.csv"
    # At 0.5 rad/s the shafts turn less than once in the steady window.
    with pytest.raises(ValueError, match=r"case 1 \(omega=0\.5\): the shafts make less than one"):
        sweep.run_sweep([sweep.parse_vary("omega=104.72:0.5:2")], out, duration=DURATION, jobs=1,
                        progress=False)
    assert [int(row["case_id"]) for row in _read_csv(out)] == [0]
