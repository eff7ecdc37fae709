"""Two hosts: the twin in one network namespace, the user's commands in another.

The namespaces are joined by a veth pair with a multicast route, as two machines on one
subnet. Fast DDS is limited to UDP so nothing can pass through shared memory between them.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from twin_harness import Twin, ip, two_hosts, wait_for

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'launch_scripts'))
import soak

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/nettest'
SUBNET_PREFIX = '10.213.7.'  # addresses inside the test's own network namespaces only


@pytest.fixture
def hosts():
    with two_hosts('ab', SUBNET_PREFIX) as created:
        yield created


STARTED_WITHIN_S = 120.0  # s for the remote user to see the shafts turning


def received_packets(namespace, link):
    done = subprocess.run(['ip', '-n', namespace, '-j', '-s', 'link', 'show', link], check=True,
                          capture_output=True, text=True, timeout=30)
    return json.loads(done.stdout)[0]['stats64']['rx']['packets']


def test_twin_and_user_on_two_hosts(domain_id, hosts, tmp_path):
    (twin_host, user_host), (_, user_link) = hosts
    network = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--speed', '0', '--network',
                domain_id=domain_id, env=network, prefix=('ip', 'netns', 'exec', twin_host))
    user_env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                    ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', **network)

    def vibsep_ros(*args, host=user_host):
        prefix = ('ip', 'netns', 'exec', host) if host else ()
        return subprocess.run([*prefix, 'vibsep-ros', '--namespace', NAMESPACE, *args],
                              env=user_env, capture_output=True, text=True, timeout=120)

    try:
        twin.child_pid('simulator')
        packets_before = received_packets(user_host, user_link)
        sent = vibsep_ros('--timeout', '60', 'speed', '50')
        assert sent.returncode == 0, sent.stderr + twin.log()
        # The command is in force once the drive took it; the simulator may still be starting
        # (its kernels loading) and the shafts ramping up: ask until the status shows them
        # turning, as long as this machine takes.
        deadline = time.monotonic() + STARTED_WITHIN_S
        while True:
            status = vibsep_ros('status', '--json', '--window', '3')
            report = json.loads(status.stdout) if status.returncode == 0 else None
            if report is not None and report['shaft_speed_rad_s'] > 10.0:
                break
            assert time.monotonic() < deadline, status.stdout + status.stderr + twin.log()
        assert report['pose_amplitude_mm']['X'] > 0.0
        assert received_packets(user_host, user_link) > packets_before + 500

        # From this machine's own network (neither namespace) the twin is out of reach.
        unreachable = vibsep_ros('--timeout', '3', 'status', '--window', '1', host=None)
        assert unreachable.returncode == 1
        assert twin.stop() == 0, twin.log()
    finally:
        twin.kill()


CUT_S = 10.0  # the cut
BACK_WITHIN_S = 5.0  # poses again within this after the link is back
LISTENER = Path(__file__).with_name('remote_listener.py')


def listened(path):
    """``(pose lines, sim lines)`` the remote listener wrote so far: ``(monotonic s, stamp ns,
    source ns, received ns)`` per pose, float tuples per report."""
    poses, reports = [], []
    for line in path.read_text().splitlines():
        kind, *fields = line.split()
        if kind == 'pose' and len(fields) == 4:
            poses.append((float(fields[0]), *map(int, fields[1:])))
        elif kind == 'sim' and len(fields) == 4:
            reports.append(tuple(float(f) for f in fields))
    return poses, reports


def test_a_cut_link_heals_without_the_twin_noticing(domain_id, hosts, tmp_path):
    """Link down 10 s, up again: poses back within 5 s, no node exits, the pace is kept."""
    (twin_host, user_host), (_, user_link) = hosts
    network = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--speed', '50', '--network',
                '--no-monitor', domain_id=domain_id, env=network,
                prefix=('ip', 'netns', 'exec', twin_host))
    user_env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                    ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', **network)
    output = tmp_path / 'listener.txt'
    output.touch()
    listener = subprocess.Popen(
        ['ip', 'netns', 'exec', user_host, sys.executable, str(LISTENER), NAMESPACE, str(output)],
        env=user_env, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: len(listened(output)[1]) >= 3, 90.0, 'the twin over the link')
        wait_for(lambda: len(listened(output)[1]) >= 5, 30.0, 'five simulator reports')
        before = listened(output)[1][-1]
        ip('-n', user_host, 'link', 'set', user_link, 'down')
        cut_at, cut_ns = time.monotonic(), time.time_ns()
        while time.monotonic() < cut_at + CUT_S:  # the cut lasts its 10 s: nothing arrives
            time.sleep(0.1)
        # Nothing published once the link was down came through it (by the simulator's own
        # publication times: what was on its way before may still be taken meanwhile, however
        # late this machine lets the listener run).
        poses, _ = listened(output)
        assert not [p for p in poses if p[2] > cut_ns], 'poses arrived through a cut link'
        ip('-n', user_host, 'link', 'set', user_link, 'up')
        # An administratively downed link loses the routes through it; the host's network
        # configuration puts them back when it comes up, as here.
        ip('-n', user_host, 'route', 'replace', '224.0.0.0/4', 'dev', user_link)
        back_at, back_ns = time.monotonic(), time.time_ns()
        wait_for(lambda: any(p[3] > back_ns for p in listened(output)[0]), BACK_WITHIN_S,
                 'poses after the link came back')
        first = min(p[3] for p in listened(output)[0] if p[3] > back_ns)
        print(f'poses back {(first - back_ns) * 1e-9:.2f} s after the link')
        # The twin's pace over the whole cut, between the promptly published poses of the last
        # second before it and of a second 3 s after it: by the simulator's publication times,
        # which no delivery or scheduling of the listener moves (a report or pose delivered late
        # on a loaded machine moved the old estimate from reports by 2 %). Delivered in order:
        # once a later pose is in, every earlier one still held for the listener is.
        wait_for(lambda: listened(output)[0][-1][2] > back_ns + 4_000_000_000, 30.0,
                 'poses after the cut')
        wait_for(lambda: listened(output)[1][-1][0] > back_at + 3.0, 30.0, 'fresh reports')
        around = [(stamp, source) for _, stamp, source, _ in listened(output)[0]
                  if cut_ns - 1_000_000_000 <= source <= back_ns + 4_000_000_000]
        rtf = soak.achieved_rtf(around, window_ns=1_000_000_000)
        span_s = (around[-1][0] - around[0][0]) * 1e-9
        after = listened(output)[1][-1]
        print(f'RTF over the cut {rtf:.5f} ({span_s:.1f} s of poses), overruns {after[3]:g}')
        # Tolerance: the smallest publication lag in each 1 s window is a prompt tick's, within
        # a few ms of the other's (a tick publishes its states at once: the newest is the
        # prompt one).
        assert abs(rtf - 1.0) < 0.02 / span_s
        assert after[3] == before[3] == 0
        status = subprocess.run(['ip', 'netns', 'exec', user_host, 'vibsep-ros', '--namespace',
                                 NAMESPACE, '--timeout', '30', 'status', '--window', '1'],
                                env=user_env, capture_output=True, text=True, timeout=120)
        assert status.returncode == 0, status.stderr
        assert twin.process.poll() is None and 'exited' not in twin.log(), twin.log()
        assert twin.stop() == 0, twin.log()
    finally:
        listener.send_signal(signal.SIGINT)
        try:
            listener.wait(timeout=20)
        except subprocess.TimeoutExpired:
            listener.kill()
        twin.kill()
