"""The soak script (launch_scripts/soak.sh): its measures on synthetic data, and a 60 s run of
the full twin (logger and Rerun on) that must pass every check."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / 'launch_scripts'))
import soak  # noqa: E402


@pytest.mark.parametrize('rtf', [1.0, 0.99, 1.02])
def test_achieved_rtf_ignores_late_deliveries(rtf):
    """Poses at 200 Hz of simulation time, delivered after 0-100 ms (a few after 2 s)."""
    rng = np.random.default_rng(3)
    stamps = np.arange(0, 60_000_000_000, 5_000_000)
    latency = rng.exponential(2e6, stamps.size) + np.where(rng.random(stamps.size) < 0.01,
                                                           rng.uniform(0, 2e9, stamps.size), 0)
    received = 7e17 + stamps / rtf + latency
    poses = list(zip(stamps.tolist(), received.astype(np.int64).tolist(), strict=True))
    # One delivery latency (ms, exponential) at each end of 60 s: 1e-4 at most.
    assert soak.achieved_rtf(poses) == pytest.approx(rtf, abs=1e-4)
    # The initial state, published 50 ms before the simulator's schedule begins, is left out:
    # taken as the first window's prompt pose it would add 50 ms of wall time (below 0.9995).
    early = [(0, poses[0][1] - 50_000_000), *poses[1:]]
    assert soak.achieved_rtf(early) == pytest.approx(rtf, abs=1e-4)
    assert (poses[-1][0] - early[0][0]) / (poses[-1][1] - early[0][1]) < rtf - 5e-4


def test_rss_growth_is_measured_over_the_window():
    samples = [(t, 100.0 + (50.0 if t < 30 else 0.1 * (t - 30)), 0.0) for t in range(0, 61, 10)]
    assert soak.rss_window_start(60.0) == 40.0
    assert soak.rss_growth(samples, 40.0) == pytest.approx(2.0 / 101.0)
    assert soak.rss_window_start(600.0) == 120.0


@pytest.mark.parametrize('clock, pose, passed', [
    ({'lost': 44, 'publisher_counter_gap': 44}, {'lost': 0, 'publisher_counter_gap': 0}, True),
    ({'lost': 0}, {'lost': 0, 'publisher_counter_gap': 1}, False),
    ({'lost': 0}, {'lost': 2, 'publisher_counter_gap': 0}, False),
])
def test_losses_fail_on_reliable_topics_only(clock, pose, passed):
    summary = {'messages': 1000, 'status': 'ok',
               'topics': {'/clock': clock, '/soak/frame/pose': pose}}
    text, ok = soak.loss_check(summary, {'/clock'})
    assert ok is passed, text
    assert ('/clock 44' in text) is (clock['lost'] == 44)


@pytest.mark.twin
def test_soak_of_60_s_passes_every_check(tmp_path):
    result = subprocess.run(['bash', str(REPO / 'launch_scripts' / 'soak.sh'), '--duration', '60',
                             '--out', str(tmp_path / 'soak')], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    verdicts = [line for line in result.stdout.splitlines() if line.startswith(('PASS', 'FAIL'))]
    assert verdicts and all(line.startswith('PASS') for line in verdicts), result.stdout
    names = '\n'.join(verdicts)
    for check in ('lost messages', 'poses published vs recorded', 'real-time factor',
                  'pose count vs 200 x recorded span', 'RSS growth host'):
        assert check in names, result.stdout
