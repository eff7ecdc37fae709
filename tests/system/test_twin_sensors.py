"""A twin started by twin.sh publishes the four virtual IMUs."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from sensor_msgs.msg import Imu
from twin_harness import Probe, Twin, stamp_ns

from vibsep_core.params import load_params
from vibsep_ros import interface
from vibsep_ros.interface import profiles

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/imutest'
SAMPLE_NS = 2_000_000  # the default 500 Hz


def test_twin_publishes_the_four_imu_topics(domain_id, tmp_path):
    twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--speed', '0',
                domain_id=domain_id)
    probe = Probe(domain_id, NAMESPACE)
    received = {name: [] for name in interface.DEFAULT_SENSOR_NAMES}
    for name, messages in received.items():
        probe.node.create_subscription(Imu, interface.sensor_topic(name), messages.append,
                                       profiles.SENSOR_QOS)
    try:
        probe.wait_for_twin()
        probe.spin_until(lambda: all(len(m) >= 5 for m in received.values()), 30.0,
                         'first IMU samples')
        for messages in received.values():
            messages.clear()
        probe.spin_until(lambda: all(len(m) >= 200 for m in received.values()), 30.0,
                         '200 samples per IMU')
        assert twin.stop() == 0
    finally:
        probe.close()
        twin.kill()
    g = load_params().g
    for name, messages in received.items():
        assert {m.header.frame_id for m in messages} == {f'vibsep/{name}'}
        stamps = np.array([stamp_ns(m.header.stamp) for m in messages])
        assert np.all(np.diff(stamps) == SAMPLE_NS), name
        # Shafts at rest (--speed 0): the specific force is +g up, within the 0.05 m/s^2 bias
        # and the averaged noise.
        force = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                           m.linear_acceleration.z] for m in messages])
        assert_allclose(force.mean(axis=0), [0.0, 0.0, g], atol=0.06)
