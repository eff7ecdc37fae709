"""Recordings of speed passages made by the nonlinear twin, for the identification tests.

The live twin's own path: :class:`vibsep_core.integrate.FixedStepSimulator` stepped one sensor
period at a time and read by :class:`vibsep_core.sensors.LiveSensors` with the default noise and
bias, the shaft angle taken at every sample (what ``shafts/joint_states`` carries). The machine
starts from rest, runs up, runs steady, then the drive's setpoint falls linearly to 0: the DC
motor brakes the shafts down through the frame's resonances. With ``coast=True`` the motor is
switched off instead (``FixedStepSimulator.set_motor_enabled``) and the shafts coast down against
their bearings' friction.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from vibsep_core.integrate import FixedStepSimulator
from vibsep_core.names import DEFAULT_SENSOR_NAMES
from vibsep_core.params import Params
from vibsep_core.sensors import LiveSensors, SensorSet


@dataclasses.dataclass(frozen=True)
class PassageRecording:
    """What a recording holds: stamps (n,) ns, specific force and body rate (n, 4, 3) m/s^2 and
    rad/s, shaft angle (n,) rad and speed (n,) rad/s at the samples."""

    stamps_ns: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    shaft_angle: np.ndarray
    shaft_speed: np.ndarray
    names: tuple[str, ...]
    rate: float
    params: Params


def record_passage(params: Params, *, duration: float = 30.0, steady_s: float = 5.0, ramp_s: float = 22.0,
                   rate: float = 200.0, seed: int = 0, speed: float | None = None, coast: bool = False,
                   variant: str = "exact") -> PassageRecording:
    """Run up from rest to ``speed`` (default ``params.omega``), hold to ``steady_s``, then brake the
    setpoint linearly to 0 over ``ramp_s`` (``coast``: switch the motor off at ``steady_s``);
    record the corner IMUs at ``rate`` for ``duration`` s."""
    speed = params.omega if speed is None else speed
    simulator = FixedStepSimulator(variant, params)
    sensor_set = SensorSet.corners(params, rate=rate, seed=seed)
    live = LiveSensors(sensor_set, variant, params)
    steps = sensor_set.steps_per_sample(simulator.dt)
    count = round(duration * rate)
    acceleration = np.empty((count, len(DEFAULT_SENSOR_NAMES), 3))
    angular_velocity = np.empty_like(acceleration)
    angle, shaft_speed = np.empty(count), np.empty(count)
    for k in range(count):
        t = k / rate
        if coast and t >= steady_s and simulator.motor_enabled[0]:
            simulator.set_motor_enabled(1, False)
        setpoint = speed if coast else speed * float(np.clip(1.0 - (t - steady_s) / ramp_s, 0.0, 1.0))
        # LiveSensors computes the accelerations with the motor on: a switched-off motor is one
        # whose setpoint is the shaft's speed (the DC line gives no torque there).
        in_effect = simulator.setpoint if simulator.motor_enabled[0] else float(simulator.state[13])
        acceleration[k], angular_velocity[k] = live.read(simulator.state, in_effect, k)
        angle[k], shaft_speed[k] = simulator.state[6], simulator.state[13]
        simulator.advance(steps, setpoint)
    stamps = np.round(np.arange(count) / rate * 1e9).astype(np.int64)
    return PassageRecording(stamps_ns=stamps, acceleration=acceleration, angular_velocity=angular_velocity,
                            shaft_angle=angle, shaft_speed=shaft_speed,
                            names=DEFAULT_SENSOR_NAMES, rate=rate, params=params)


def changed_machine(params: Params, *, mass: float = 1.0, k_y: float = 1.0, k_z: float = 1.0, k_x: float = 1.0,
                    damping: float = 1.0, y_d: float = 1.0) -> Params:
    """``params`` with the frame mass, the leaf springs' stiffnesses, their damping and the
    eccentricity multiplied by the factors given."""
    return params.replace(M=params.M * mass, k_x=params.k_x * k_x, k_y=params.k_y * k_y, k_z=params.k_z * k_z,
                          b_x=params.b_x * damping, b_y=params.b_y * damping, b_z=params.b_z * damping,
                          y_d=params.y_d * y_d)


def write_csv(recording: PassageRecording, directory: Path) -> tuple[Path, Path]:
    """Write ``recording`` as a plant's CSV (time, twelve accelerometer channels, an rpm channel)
    with its channel map; return the CSV's and the map's paths."""
    columns = {f"a{corner}{axis}": recording.acceleration[:, corner - 1, index]
               for corner in range(1, 5) for index, axis in enumerate("XYZ")}
    table = np.column_stack([recording.stamps_ns * 1e-9, *columns.values(), recording.shaft_speed * 30 / math.pi])
    csv_path, map_path = directory / "passage.csv", directory / "map.yaml"
    np.savetxt(csv_path, table, delimiter=",", header=",".join(["time_s", *columns, "rpm"]), comments="",
               fmt="%.9g")
    channel_map = {"channels": {name: {"corner": int(name[1]), "axis": name[2]} for name in columns},
                   "speed": {"channel": "rpm", "kind": "rpm"}}
    map_path.write_text(yaml.safe_dump(channel_map), encoding="utf-8")
    return csv_path, map_path
