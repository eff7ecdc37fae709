"""The live diagnosis takes its windows with the shaft angle as their phase reference.

Its rings of the four IMUs may start before its ring of joint states (the subscriptions match
one by one); :func:`vibsep_ros.analysis.health.since_reference` drops the samples from before
the first joint state, so that a window is either diagnosed against the shaft angle or too
short for now, never diagnosed from the signals' phase alone when the joint states are there.
"""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from vibsep_core import diagnosis, integrate, sensors
from vibsep_core.params import load_params
from vibsep_ros.analysis.figures import SensorDataError, ShaftSeries
from vibsep_ros.analysis.health import since_reference, window_diagnosis

NAMES = ('corner_1', 'corner_2', 'corner_3', 'corner_4')
NOMINAL = load_params().replace(beta=math.pi / 4)
SETTLE_S = 8.0


@pytest.fixture(scope='module')
def streams():
    """The IMUs' stamps and accelerations from the end of the settling, the joint states of
    the whole run (stamps ns, angle, speed)."""
    run = integrate.simulate(NOMINAL, SETTLE_S + 24.0)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(NOMINAL), run)
    stamps = np.round(samples.t * 1e9).astype(np.int64)
    kept = samples.t >= SETTLE_S
    imu_stamps = {name: stamps[kept] for name in NAMES}
    accelerations = {name: samples.linear_acceleration[kept, i] for i, name in enumerate(NAMES)}
    joint_stamps = np.round(run.t * 1e9).astype(np.int64)
    return imu_stamps, accelerations, (joint_stamps, run.q[:, 6], run.qd[:, 6]), samples


def _joint_states_from(joints, start_s):
    stamps, angle, speed = joints
    kept = stamps >= round(start_s * 1e9)
    return ShaftSeries(stamps_ns=stamps[kept], angle=angle[kept], speed=speed[kept])


@pytest.mark.parametrize('delay_s', [0.0012, 1.0, 3.5])
def test_samples_before_the_first_joint_state_are_dropped(streams, delay_s):
    stamps, accelerations, joints, _ = streams
    shaft = _joint_states_from(joints, SETTLE_S + delay_s)
    kept_stamps, kept_accelerations = since_reference(stamps, accelerations, shaft)
    for name in NAMES:
        keep = stamps[name] >= shaft.stamps_ns[0]
        assert_array_equal(kept_stamps[name], stamps[name][keep])
        assert_array_equal(kept_accelerations[name], accelerations[name][keep])


def test_a_window_the_joint_states_do_not_cover_waits_for_them(streams):
    """20 s of IMU samples, the joint states from 3 s later: 17 s are referenced, too short for
    now; with 4 s more the window is the shaft-referenced one."""
    stamps, accelerations, joints, samples = streams
    upto = round((SETTLE_S + 24.0 - 4.0) * 1e9)
    shaft = _joint_states_from(joints, SETTLE_S + 3.0)
    early = ({n: s[s <= upto] for n, s in stamps.items()},
             {n: a[stamps[n] <= upto] for n, a in accelerations.items()})
    with pytest.raises(SensorDataError, match='too short'):
        window_diagnosis(*since_reference(*early, shaft), NOMINAL, shaft=shaft)
    found = window_diagnosis(*since_reference(stamps, accelerations, shaft), NOMINAL, shaft=shaft)
    window = slice(-round(diagnosis.MIN_WINDOW_S * samples.rate), None)
    angle = np.interp(samples.t, joints[0] * 1e-9, joints[1])
    expected = diagnosis.diagnose(samples.linear_acceleration[window], samples.rate, NOMINAL,
                                  shaft_angle=angle[window])
    assert_allclose(found.unbalance_factors, expected.unbalance_factors, rtol=1e-9)
    assert_allclose(found.spring_stiffness_factors, expected.spring_stiffness_factors, rtol=1e-9)
    assert_allclose(found.speed_rad_s, expected.speed_rad_s, rtol=1e-12)
