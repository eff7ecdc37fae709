"""A peer of another DDS vendor across a cut link: Eclipse Cyclone DDS reads the twin's poses.

Two network namespaces joined by a veth pair with a multicast route, as in
``test_twin_network.py``: the twin (Fast DDS) in one, a plain Cyclone DDS participant
(``cyclone_listener.py``, Cyclone's defaults: participant lease 10 s, an announcement every
8 s) in the other. Each side drops the other once it has heard nothing from it for the lease
the other announces. The twin's profile (``config/fastdds_twin.xml``) sets its lease, its
announcement period and its writers' heartbeat period; the two cuts check what follows:

- the issue's 10 s cut, longer than the peer's lease and shorter than the twin's: the twin
  drops the peer, the peer keeps the twin and does not answer its announcements (they are not
  new to it), and the twin finds the peer again at the peer's next announcement;
- a cut longer than both leases: both have dropped each other, the twin's next announcement is
  new to the peer, which answers at once, and the poses follow the writer's next heartbeat (a
  second more if the peer's own announcement reached the twin first: the twin's endpoints then
  reach the peer before it knows the twin, and go again at the next discovery heartbeat).

The bounds are those periods plus one discovery round, measured at the start of the same run.
The twin's lease must stay longer than the peer's plus an announcement period: a peer that
drops the twin while the twin still holds it never gets the twin's endpoints again (a 5 s lease:
no poses 150 s after a 7 s cut; doc/operations.md).
"""

import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
from twin_harness import REPO, Twin, ip, two_hosts, wait_for

pytestmark = pytest.mark.twin  # starts a whole twin (twin.sh)

NAMESPACE = '/cyclonetest'
SUBNET_PREFIX = '10.213.8.'  # addresses inside the test's own network namespaces only
CUT_S = 10.0  # the cut
PEER_LEASE_S = 10.0  # Cyclone DDS's default participant lease
LONG_CUT_SLACK_S = 2.0  # a cut this much longer than the twin's lease outlasts it
# Fast DDS's discovery (SEDP) writers repeat unacknowledged data after this period, fixed in its
# code (EDPSimple.cpp): the twin's endpoints sent to a peer that had not yet taken the twin's
# announcement are dropped there and sent again a period later.
EDP_HEARTBEAT_S = 1.0
PROFILE = REPO / 'ros_ws' / 'src' / 'vibsep_ros' / 'config' / 'fastdds_twin.xml'
LISTENER = Path(__file__).with_name('cyclone_listener.py')
SAFETY_TIMEOUT_S = 60.0  # only so that no wait is unbounded; the assertions are the bounds
FASTDDS_XML = '{http://www.eprosima.com}'


@pytest.fixture
def hosts():
    with two_hosts('cd', SUBNET_PREFIX) as created:
        yield created


def profile_in_force():
    """The Fast DDS profile file the twin's processes load (twin.sh keeps a user's own)."""
    for variable in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        if os.environ.get(variable):
            return Path(os.environ[variable])
    return PROFILE


def _seconds(element):
    if element is None:
        return None
    return (float(element.findtext(f'{FASTDDS_XML}sec', '0'))
            + float(element.findtext(f'{FASTDDS_XML}nanosec', '0')) * 1e-9)


def _default_profile(root, kind):
    for profile in root.iter(f'{FASTDDS_XML}{kind}'):
        if profile.get('is_default_profile') == 'true':
            return profile
    return None


def twin_timing(path):
    """``(lease, announcement period, heartbeat period)``, s, of the default participant and
    data writer profiles of ``path`` (Fast DDS's defaults 20, 3 and 3 s where it sets none)."""
    root = ElementTree.parse(path).getroot()
    lease = period = heartbeat = None
    participant = _default_profile(root, 'participant')
    if participant is not None:
        config = participant.find(f'{FASTDDS_XML}rtps/{FASTDDS_XML}builtin/'
                                  f'{FASTDDS_XML}discovery_config')
        if config is not None:
            lease = _seconds(config.find(f'{FASTDDS_XML}leaseDuration'))
            period = _seconds(config.find(f'{FASTDDS_XML}leaseAnnouncement'))
    writer = _default_profile(root, 'data_writer')
    if writer is not None:
        heartbeat = _seconds(writer.find(f'{FASTDDS_XML}times/{FASTDDS_XML}heartbeatPeriod'))
    return (20.0 if lease is None else lease, 3.0 if period is None else period,
            3.0 if heartbeat is None else heartbeat)


def cyclone_announcement_period(lease_s):
    """Cyclone DDS's default SPDP interval for a participant lease (``spdp_intv`` in its
    ``ddsi_spdp_schedule.c``): 80 % of a lease under 10 s, else the lease less 2 s, at most 30 s."""
    return min(0.8 * lease_s if lease_s < 10.0 else lease_s - 2.0, 30.0)


class Peer:
    """The Cyclone DDS listener's output file, parsed on each look."""

    def __init__(self, path):
        self.path = path

    def lines(self):
        return [line.split() for line in self.path.read_text().splitlines()]

    def poses(self):
        return [float(fields[1]) for fields in self.lines() if fields[0] == 'pose' and len(fields) == 3]

    def events(self, kind):
        """``[(time, state, participant guid)]`` of ``participant`` or ``writer`` lines."""
        return [(float(fields[1]), fields[2], fields[3]) for fields in self.lines()
                if fields[0] == kind and len(fields) == 4]

    def simulator(self):
        """GUID of the participant whose writer publishes the poses (None before it is known)."""
        found = [guid for _, state, guid in self.events('writer') if state == 'alive']
        return found[-1] if found else None

    def participant_times(self, guid, state):
        return [t for t, s, g in self.events('participant') if g == guid and s == state]


def cut_link(host, link, seconds):
    """Take ``link`` of namespace ``host`` down for ``seconds``; ``(down at, up at)``, monotonic."""
    ip('-n', host, 'link', 'set', link, 'down')
    cut_at = time.monotonic()
    while time.monotonic() < cut_at + seconds:  # the cut lasts its time: nothing arrives
        time.sleep(0.1)
    ip('-n', host, 'link', 'set', link, 'up')
    # A downed link loses its routes; the host's network configuration puts them back.
    ip('-n', host, 'route', 'replace', '224.0.0.0/4', 'dev', link)
    return cut_at, time.monotonic()


def test_a_cut_link_heals_with_a_cyclone_dds_peer(domain_id, hosts, tmp_path):
    """The issue's 10 s cut, then one longer than the twin's lease: after each the Cyclone peer
    has poses again within the announcement (and heartbeat) periods the mechanism waits for,
    plus a discovery round; no node exits."""
    profile = profile_in_force()
    lease_s, period_s, heartbeat_s = twin_timing(profile)
    peer_period_s = cyclone_announcement_period(PEER_LEASE_S)
    print(f'twin profile {profile}: lease {lease_s:g} s, announcements every {period_s:g} s, '
          f'heartbeats every {heartbeat_s:g} s; peer lease {PEER_LEASE_S:g} s, announcements '
          f'every {peer_period_s:g} s')
    # Never a lease the peer can outlive first (module docstring); and the cut drops
    # the peer (its lease) but not the twin.
    assert lease_s >= PEER_LEASE_S + period_s + 1.0, f'twin lease {lease_s:g} s'
    assert PEER_LEASE_S <= CUT_S < lease_s
    long_cut_s = lease_s + LONG_CUT_SLACK_S
    (twin_host, peer_host), (_, peer_link) = hosts
    twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--speed', '50', '--network',
                '--no-monitor', domain_id=domain_id, prefix=('ip', 'netns', 'exec', twin_host))
    output = tmp_path / 'cyclone.txt'
    output.touch()
    peer = Peer(output)
    listener = None
    try:
        # The peer joins a running twin, so that its first discovery round is the one after a
        # cut (the twin's participants and writers all exist already).
        wait_for(lambda: 'simulating the' in twin.log() or twin.process.poll() is not None,
                 240.0, 'the simulator')  # a fresh clone compiles the kernels first (~60 s)
        assert twin.process.poll() is None, twin.log()
        peer_env = {key: value for key, value in os.environ.items() if key != 'CYCLONEDDS_URI'}
        listener = subprocess.Popen(
            ['ip', 'netns', 'exec', peer_host, sys.executable, str(LISTENER), str(domain_id),
             NAMESPACE, str(output)],
            env=peer_env, stderr=subprocess.PIPE, text=True, start_new_session=True)
        wait_for(lambda: peer.poses() or listener.poll() is not None, 90.0,
                 'poses at the Cyclone peer')
        assert listener.poll() is None, listener.stderr.read()
        simulator = peer.simulator()
        assert simulator is not None, output.read_text()
        round_s = peer.poses()[0] - peer.participant_times(simulator, 'alive')[0]
        print(f'discovery round at the start: poses {round_s:.2f} s after the peer found the '
              f'simulator\'s participant')
        margin_s = 2.0 * max(round_s, 0.0)

        healed = []
        for cut_s, waits_for, bound_s in (
                (CUT_S, "the peer's announcement", peer_period_s + margin_s),
                (long_cut_s, "the twin's announcement, discovery and writer heartbeats",
                 period_s + EDP_HEARTBEAT_S + heartbeat_s + margin_s)):
            wait_for(lambda: peer.poses()[-1] > time.monotonic() - 0.5, 30.0, 'fresh poses')
            cut_at, back_at = cut_link(peer_host, peer_link, cut_s)
            assert not [t for t in peer.poses() if cut_at + 0.5 < t < back_at], \
                'poses arrived through a cut link'
            wait_for(lambda back_at=back_at: any(t > back_at for t in peer.poses()),
                     SAFETY_TIMEOUT_S, f'poses after the {cut_s:g} s cut')
            heal_s = min(t for t in peer.poses() if t > back_at) - back_at
            dropped = [t - cut_at for t in peer.participant_times(simulator, 'gone')
                       if cut_at < t < back_at]
            print(f'{cut_s:g} s cut: poses back {heal_s:.2f} s after the link (bound {bound_s:.2f} s:'
                  f' {waits_for} plus the margin); the peer '
                  + (f'dropped the twin {dropped[0]:.2f} s into the cut' if dropped
                     else 'kept the twin'))
            healed.append((cut_s, heal_s, bound_s, dropped))

        (_, heal_s, bound_s, dropped), (_, long_heal_s, long_bound_s, long_dropped) = healed
        assert not dropped, 'the peer dropped the twin within its lease'
        assert long_dropped, 'the peer kept the twin past its lease'
        assert heal_s <= bound_s, f'poses back {heal_s:.2f} s after the 10 s cut'
        assert long_heal_s <= long_bound_s, f'poses back {long_heal_s:.2f} s after the long cut'
        assert twin.process.poll() is None and 'exited' not in twin.log(), twin.log()
        assert twin.stop() == 0, twin.log()
    finally:
        if listener is not None:
            listener.send_signal(signal.SIGINT)
            try:
                listener.wait(timeout=20)
            except subprocess.TimeoutExpired:
                listener.kill()
                listener.wait()
        twin.kill()
