"""Live diagnosis: a fault switched on in a running twin raises WARN/ERROR on /diagnostics."""

import os
import re
import subprocess

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from twin_harness import Probe, Twin

from vibsep_core import diagnosis
from vibsep_ros import interface
from vibsep_ros.interface import profiles

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/diag_live'
#: The first estimate needs the start-up, 20 s of samples and one 10 s period.
FIRST_ESTIMATE_TIMEOUT_S = 120.0
#: The issue's bound from switching the fault on to the WARN/ERROR.
FAULT_TIMEOUT_S = 30.0


@pytest.fixture(scope='module')
def live(domain_id, tmp_path_factory):
    domain = domain_id
    twin = Twin(tmp_path_factory.mktemp('diagnosis') / 'twin.log', '--namespace', NAMESPACE, domain_id=domain)
    probe = Probe(domain, NAMESPACE)
    health = []
    probe.node.create_subscription(DiagnosticArray, interface.MONITOR_HEALTH, health.append,
                                   profiles.METRICS_QOS)
    try:
        probe.wait_for_twin()
        yield twin, probe, health, domain
    finally:
        probe.close()
        twin.kill()


def _diagnosis_status(probe):
    wanted = interface.resolve(NAMESPACE, interface.DIAGNOSIS_NODE)
    for array in reversed(probe.received[interface.DIAGNOSTICS]):
        for status in array.status:
            if status.name == wanted and any(kv.key == 'findings' for kv in status.values):
                return status
    return None


def test_fault_switched_on_at_run_time_raises_warn_or_error(live):
    _, probe, health, domain = live
    probe.spin_until(lambda: _diagnosis_status(probe) is not None and health, FIRST_ESTIMATE_TIMEOUT_S,
                     'the first diagnosis of the healthy twin')
    healthy = _diagnosis_status(probe)
    assert healthy.level == DiagnosticStatus.OK, healthy.message
    assert {s.name for s in health[-1].status} >= {'spring_1', 'spring_4', 'shaft_2', 'findings'}
    result = subprocess.run(['vibsep-ros', '--namespace', NAMESPACE, 'set', 'simulator',
                             'model.spring_stiffness_factors', '1,1,0.6,1'],
                            capture_output=True, text=True, timeout=60,
                            env={**os.environ, 'ROS_DOMAIN_ID': str(domain)})
    assert result.returncode == 0, result.stderr
    probe.received[interface.DIAGNOSTICS].clear()

    def raised():
        status = _diagnosis_status(probe)
        return status is not None and status.level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)

    probe.spin_until(raised, FAULT_TIMEOUT_S, 'WARN/ERROR after the fault')
    status = _diagnosis_status(probe)
    assert status.message.startswith('spring 3 '), status.message


def _vibsep_ros_set(domain, key, value):
    result = subprocess.run(['vibsep-ros', '--namespace', NAMESPACE, 'set', 'simulator', key, value],
                            capture_output=True, text=True, timeout=60,
                            env={**os.environ, 'ROS_DOMAIN_ID': str(domain)})
    assert result.returncode == 0, result.stderr


def test_material_put_on_the_deck_at_run_time_is_an_overload(live):
    """5.2 kg (10 % of the frame) at the deck's assumed place, the springs healthy again: the
    live diagnosis says WARN with about 5.2 kg on the deck, "overload: ..." or, as the twin runs
    at beta = 0 with the material at the centre of mass, that the data cannot tell it from both
    exciters turned down (the alternative it names), not a spring fault."""
    _, probe, _, domain = live
    _vibsep_ros_set(domain, 'model.spring_stiffness_factors', '1,1,1,1')
    _vibsep_ros_set(domain, 'model.material_mass', '5.2')
    probe.received[interface.DIAGNOSTICS].clear()
    seen = []

    def material_named():
        # The first estimates see a window partly before the change (a smaller mass).
        status = _diagnosis_status(probe)
        if status is None:
            return False
        if not seen or seen[-1] != status.message:
            seen.append(status.message)
            print(f'live diagnosis: {status.level!r} {status.message}')
        named = re.search(r'about ([0-9.e+-]+)(?: \u00b1 [0-9.e+-]+)? kg on the deck', status.message)
        return (status.level == DiagnosticStatus.WARN and named is not None
                and status.message.startswith(('overload: ', diagnosis.AMBIGUOUS))
                and abs(float(named.group(1)) - 5.2) < 0.2 * 5.2)

    probe.spin_until(material_named, 2 * FAULT_TIMEOUT_S, 'WARN with 5.2 kg +- 20 % on the deck')
