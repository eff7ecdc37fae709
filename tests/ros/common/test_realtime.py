"""Real-time scheduling of one thread (vibsep_ros.common.realtime) and the guard's arithmetic."""

import os
import resource
import shutil
import subprocess
import sys

import pytest
from node_waits import in_new_thread

from vibsep_ros.common import realtime
from vibsep_ros.common.realtime import RealtimeGuard

PRIORITY = 20


def may_use_fifo(priority=PRIORITY):
    """Whether this process may put a thread under SCHED_FIFO at ``priority``."""
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= priority


@pytest.mark.skipif(not may_use_fifo(), reason=f'needs root, CAP_SYS_NICE or ulimit -r >= {PRIORITY}')
def test_only_the_calling_thread_goes_real_time_and_back():
    def go_and_return():
        realtime.set_priority(PRIORITY)
        under = (os.sched_getscheduler(0), realtime.thread_priority())
        # The process's other threads (pytest's) keep the normal scheduling.
        others = os.sched_getscheduler(os.getpid())
        realtime.set_priority(0)
        return under, others, (os.sched_getscheduler(0), realtime.thread_priority())

    under, others, after = in_new_thread(go_and_return, timeout=30)
    assert under == (os.SCHED_FIFO, PRIORITY)
    assert others == os.SCHED_OTHER
    assert after == (os.SCHED_OTHER, 0)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_an_unprivileged_process_is_refused_with_what_it_needs():
    probe = ('from vibsep_ros.common import realtime\n'
             'try:\n'
             f'    realtime.set_priority({PRIORITY})\n'
             'except PermissionError as error:\n'
             f'    print(realtime.refusal({PRIORITY}, error))\n'
             'else:\n'
             '    raise SystemExit("granted")\n')
    if os.geteuid() == 0:
        # Root without CAP_SYS_NICE is held to its rtprio limit, set to 0 below.
        if shutil.which('setpriv') is None:
            pytest.skip('needs setpriv (util-linux) to drop CAP_SYS_NICE')
        prefix = ['setpriv', '--bounding-set=-sys_nice']
    elif may_use_fifo():
        pytest.skip('this process may use SCHED_FIFO and cannot drop the right to')
    else:
        prefix = []
    result = subprocess.run(
        [*prefix, sys.executable, '-c', probe], capture_output=True, text=True, timeout=60,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)))
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip() == (
        f'SCHED_FIFO {PRIORITY} refused (Operation not permitted): it needs root, CAP_SYS_NICE or '
        f'an rtprio limit of at least {PRIORITY} (ulimit -r)')


@pytest.mark.parametrize('priority', [-1, 100, 1.5, True, '50'])
def test_a_bad_priority_names_the_parameter_and_its_range(priority):
    with pytest.raises(ValueError, match=r'^realtime_priority: must be an integer in \[0, 99\]'):
        realtime.set_priority(priority)


def test_the_guard_reports_a_window_above_its_share_and_nothing_below():
    guard = RealtimeGuard(max_share=0.8, window_s=1.0)
    assert guard.update(10.0, 5.0) is None  # the window starts
    assert guard.update(10.5, 5.49) is None  # not a whole window yet
    # 1.0 s of wall clock, 0.9 s of the thread's CPU: above 0.8.
    assert guard.update(11.0, 5.9) == pytest.approx(0.9, rel=1e-12)
    assert guard.update(12.0, 6.6) is None  # the next window: 0.7
    guard.restart()
    assert guard.update(20.0, 6.6) is None  # a new window after the restart, not 8 s long
    assert guard.update(22.0, 8.4) == pytest.approx(0.9, rel=1e-12)


@pytest.mark.parametrize('field, kwargs', [
    ('max_share', {'max_share': 0.0}),
    ('max_share', {'max_share': 1.5}),
    ('window_s', {'window_s': 0.0}),
])
def test_bad_guard_settings_name_the_field(field, kwargs):
    with pytest.raises(ValueError, match=f'^{field}: must'):
        RealtimeGuard(**kwargs)
