"""Two hosts: the twin in one network namespace, the user's commands in another.

The namespaces are joined by a veth pair with a multicast route, as two machines on one
subnet. Fast DDS is limited to UDP so nothing can pass through shared memory between them.
"""

import json
import os
import shutil
import subprocess

import pytest

from twin_harness import Twin, domain_for

DOMAIN_ID = domain_for(2)
NAMESPACE = '/nettest'
SUBNET_PREFIX = '10.213.7.'  # addresses inside the test's own network namespaces only


def ip(*args):
    subprocess.run(['ip', *args], check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip('needs root to create network namespaces (CI runs as root)')
    if shutil.which('ip') is None:
        pytest.skip('needs iproute2 (apt-get install iproute2)')
    tag = os.getpid() % 100000
    names = (f'vibsep_a{tag}', f'vibsep_b{tag}')
    links = (f'vsa{tag}', f'vsb{tag}')
    created = []
    try:
        for name in names:
            ip('netns', 'add', name)
            created.append(name)
        ip('link', 'add', links[0], 'type', 'veth', 'peer', 'name', links[1])
        for index, (name, link) in enumerate(zip(names, links)):
            ip('link', 'set', link, 'netns', name)
            ip('-n', name, 'addr', 'add', f'{SUBNET_PREFIX}{index + 1}/24', 'dev', link)
            ip('-n', name, 'link', 'set', 'lo', 'up')
            ip('-n', name, 'link', 'set', link, 'up')
            ip('-n', name, 'route', 'add', '224.0.0.0/4', 'dev', link)
        yield names, links
    finally:
        for name in created:
            ip('netns', 'del', name)  # removes the veth pair with it


def received_packets(namespace, link):
    done = subprocess.run(['ip', '-n', namespace, '-j', '-s', 'link', 'show', link], check=True,
                          capture_output=True, text=True, timeout=30)
    return json.loads(done.stdout)[0]['stats64']['rx']['packets']


def test_twin_and_user_on_two_hosts(hosts, tmp_path):
    (twin_host, user_host), (_, user_link) = hosts
    network = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--speed', '0', '--network',
                domain_id=DOMAIN_ID, env=network, prefix=('ip', 'netns', 'exec', twin_host))
    user_env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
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
        status = vibsep_ros('status', '--json', '--window', '3')
        assert status.returncode == 0, status.stderr
        report = json.loads(status.stdout)
        assert report['shaft_speed_rad_s'] > 10.0
        assert report['pose_amplitude_mm']['X'] > 0.0
        assert received_packets(user_host, user_link) > packets_before + 500

        # From this machine's own network (neither namespace) the twin is out of reach.
        unreachable = vibsep_ros('--timeout', '3', 'status', '--window', '1', host=None)
        assert unreachable.returncode == 1
        assert twin.stop() == 0, twin.log()
    finally:
        twin.kill()
