"""The CPU budget of a fleet (vibsep_ros.supervisor.budget) and twin.sh --strict."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from vibsep_ros.supervisor import budget, main as supervisor

# The per-process figures of RESULTS.md (the budget, 2026-12-24, AMD EPYC: one twin in each
# layout, two rounds in turns), by hand: simulator, logger, visualizer, monitor, diagnosis, motor.
SIX_PROCESSES = 16.2 + 10.05 + 6.85 + 6.0 + 7.9 + 3.6
# The same rounds measured one --shared twin at 39.7 % and one --one-process twin at 30.0 %.
SHARED = 39.7
ONE_PROCESS = 30.0
EXECUTABLES = ('logger', 'visualizer', 'simulator', 'motor', 'monitor', 'diagnosis', 'host')


@pytest.fixture
def executables(tmp_path):
    """A directory holding every node executable (node_commands starts only what is there)."""
    for name in EXECUTABLES:
        (tmp_path / name).touch()
    return tmp_path


def fleet_budget(argv, executables, scale=1.0, cores=2):
    args = supervisor.parse_args(argv)
    nodes = supervisor.node_commands(args, executables, Path('/out'))
    return supervisor.fleet_budget(args, nodes, scale, cores)


PER_NODE = '--process-per-node'


@pytest.mark.parametrize('argv, per_twin', [
    ([], ONE_PROCESS),
    ([PER_NODE], SIX_PROCESSES),
    (['--shared'], SHARED),
    (['--one-process'], ONE_PROCESS),
    ([PER_NODE, '--no-rerun'], SIX_PROCESSES - 6.85),
    ([PER_NODE, '--no-sensors'], SIX_PROCESSES - 7.9 - 16.2 + 16.2 * 9.4 / 14.2),  # no IMUs, no diagnosis
])
def test_a_twin_costs_the_measured_figures_of_the_processes_it_starts(argv, per_twin, executables):
    estimate = fleet_budget(['--fleet', '3', *argv], executables)
    assert_allclose(estimate.per_twin, per_twin, rtol=1e-12)
    assert_allclose(estimate.needed, 3 * per_twin + budget.SUPERVISOR_COST, rtol=1e-12)


@pytest.mark.parametrize('twins, scale, fits', [
    (3, 1.0, True),    # 152 % of the 160 % of two cores
    (4, 1.0, False),   # 202 %
    (3, 1.25, False),  # 190 %: a slower machine
    (4, 0.75, True),   # 152 %: a faster one
])
def test_a_fleet_fits_within_four_fifths_of_the_cores(twins, scale, fits, executables):
    estimate = fleet_budget(['--fleet', str(twins), PER_NODE], executables, scale=scale)
    assert estimate.usable == 160.0
    assert estimate.fits is fits
    assert (scale * (twins * SIX_PROCESSES + 0.1) <= 160.0) is fits
    # The largest fleet that fits, by hand: 160 % over the scaled cost of one twin.
    assert estimate.most_twins == int((160.0 / scale - 0.1) // SIX_PROCESSES)
    assert ('fits within 160 %' in estimate.text()) is fits


def test_five_shared_twins_do_not_fit_on_two_cores_at_the_measured_cost(executables):
    """RESULTS.md: five shared twins held real time only on the mean (170.6 % of two cores),
    four strictly."""
    estimate = fleet_budget(['--fleet', '5', '--shared'], executables)
    assert not estimate.fits and estimate.most_twins == 4
    assert 'at most 4 fit' in estimate.text()


def test_the_calibration_is_its_best_run_over_the_reference():
    scale = budget.calibrate(runs=3)
    print(f'this machine against {budget.REFERENCE_CPU}: x {scale:.2f}')
    assert scale > 0.0


@pytest.mark.parametrize('field, call', [
    ('twins', lambda: budget.estimate(0, [], sensors=True, scale=1.0)),
    ('scale', lambda: budget.estimate(1, [], sensors=True, scale=0.0)),
    ('kind', lambda: budget.process_cost('rviz')),
    ('runs', lambda: budget.calibrate(runs=0)),
])
def test_bad_input_names_the_field(field, call):
    with pytest.raises(ValueError, match=f'^{field}: must'):
        call()


def test_strict_refuses_a_fleet_that_will_not_fit_with_one_line(tmp_path):
    out = tmp_path / 'out'
    result = subprocess.run(
        [sys.executable, '-m', 'vibsep_ros.supervisor.main', '--fleet', '40', '--strict',
         '--duration', '1', '--out', str(out)],
        capture_output=True, text=True, timeout=60, env=dict(os.environ), check=False)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('twin.sh: --fleet 40: will not fit: 40 twins x'), lines
    assert not out.exists()  # nothing started, nothing written


@pytest.mark.parametrize('argv, advice', [
    # Five six-process twins need 253 %; five one-process twins 5 x 30.0 = 150 %: they fit.
    (['--fleet', '5', PER_NODE], '; with --one-process they fit (150 % of 2 cores)'),
    # Six one-process twins need 180 %: at most five fit, by hand 160 / 30.0.
    (['--fleet', '6', '--shared'], '; with --one-process at most 5 fit'),
    (['--fleet', '6', '--one-process'], ''),
    (['--fleet', '6'], ''),
])
def test_a_fleet_that_does_not_fit_is_told_what_one_process_would_do(argv, advice, executables):
    args = supervisor.parse_args(argv)
    assert not fleet_budget(argv, executables).fits
    assert supervisor.one_process_advice(args, executables, 1.0, cores=2) == advice


@pytest.mark.parametrize('argv, advised', [
    (['--fleet', '5'], True),
    (['--fleet', '2', '--process-per-node'], True),
    (['--fleet', '5', '--realtime-priority', '50'], False),
    (['--fleet', '5', '--realtime-priority', '1'], False),
    (['--strict'], False),  # one twin: the budget is told, the advice is for fleets
])
def test_a_fleet_without_realtime_priority_is_told_of_it(argv, advised):
    advice = supervisor.realtime_advice(supervisor.parse_args(argv))
    assert advice == ('; --realtime-priority 50 keeps each physics on time when the machine is busy '
                      '(root or CAP_SYS_NICE)' if advised else '')
