"""Synthetic IMU streams for the monitor tests: vibsep_core's virtual sensors over a simulated run.

The expected figures are :func:`vibsep_core.figures.machine_figures` of the last window of the
same samples, called directly (not through vibsep_ros.analysis.figures).
"""

import dataclasses
import functools

import numpy as np
from sensor_msgs.msg import Imu, JointState

from vibsep_core import figures, integrate, sensors
from vibsep_core.params import load_params
from vibsep_ros import interface
from vibsep_ros.interface import conversions

RUN_S = 5.0
WINDOW_S = 2.0


@dataclasses.dataclass(frozen=True)
class Signals:
    names: tuple
    stamps_ns: np.ndarray  # (n,)
    linear_acceleration: np.ndarray  # (n, sensors, 3)
    angular_velocity: np.ndarray  # (n, sensors, 3)
    shaft_angle: np.ndarray  # (n,) phi_d at the samples
    shaft_speed: np.ndarray  # (n,)
    rate: float


@functools.lru_cache(maxsize=4)
def signals(**changes):
    """Default-noise sensors ``corner_1..4`` at 500 Hz over a run of :data:`RUN_S` s."""
    params = load_params().replace(**changes)
    run = integrate.simulate(params, RUN_S)
    sensor_set = sensors.SensorSet.corners(params)
    samples = sensors.read_trajectory(sensor_set, run)
    ticks = run.t * sensor_set.rate
    on_sample = np.abs(ticks - np.round(ticks)) < 1e-6  # the samples read_trajectory reads
    return Signals(names=samples.names, stamps_ns=np.round(samples.index * 1e9 / samples.rate).astype(np.int64),
                   linear_acceleration=samples.linear_acceleration, angular_velocity=samples.angular_velocity,
                   shaft_angle=run.q[on_sample, 6], shaft_speed=run.qd[on_sample, 6], rate=samples.rate)


def imu_message(data, sample, sensor):
    message = Imu()
    message.header.stamp = conversions.stamp_from_ns(int(data.stamps_ns[sample]))
    message.header.frame_id = interface.sensor_frame(data.names[sensor])
    a, w = data.linear_acceleration[sample, sensor], data.angular_velocity[sample, sensor]
    message.linear_acceleration.x, message.linear_acceleration.y, message.linear_acceleration.z = map(float, a)
    message.angular_velocity.x, message.angular_velocity.y, message.angular_velocity.z = map(float, w)
    message.orientation_covariance[0] = -1.0
    return message


def joint_message(data, sample):
    angle, speed = float(data.shaft_angle[sample]), float(data.shaft_speed[sample])
    message = JointState(name=list(interface.SHAFT_JOINTS))
    message.header.stamp = conversions.stamp_from_ns(int(data.stamps_ns[sample]))
    message.position, message.velocity, message.effort = conversions.shaft_joint_values(angle, speed, 0.0)
    return message


def exciter_joints(delta_0, slip_rad_s):
    """Joint states of a self-synchronised pair, ``(data, sample) -> JointState``: shaft 1 as in
    the run, shaft 2 behind it by ``delta(t) = delta_0 + slip t`` (rad, t in s of the stamps),
    published as the simulator does, ``[phi_1, -phi_2]`` and ``[phi_1_dot, -phi_2_dot]``."""
    def message(data, sample):
        t = data.stamps_ns[sample] * 1e-9
        phi_1, speed_1 = float(data.shaft_angle[sample]), float(data.shaft_speed[sample])
        phi_2 = phi_1 - (delta_0 + slip_rad_s * t)
        result = JointState(name=list(interface.SHAFT_JOINTS))
        result.header.stamp = conversions.stamp_from_ns(int(data.stamps_ns[sample]))
        result.position, result.velocity = [phi_1, -phi_2], [speed_1, -(speed_1 - slip_rad_s)]
        return result
    return message


def expected_figures(data, *, end=None, with_shaft=False, window_s=WINDOW_S):
    """machine_figures of the last window of samples ``[:end]``."""
    stop = len(data.stamps_ns) if end is None else end
    count = round(window_s * data.rate)
    chosen = slice(stop - count, stop)
    accelerations = {name: data.linear_acceleration[chosen, i] for i, name in enumerate(data.names)}
    angles = ({name: data.shaft_angle[chosen] for name in data.names} if with_shaft else None)
    return figures.machine_figures(accelerations, data.rate, shaft_angles=angles, window_s=window_s)
