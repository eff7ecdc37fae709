"""Simulator node: the separator model integrated in real time, its state published over ROS 2.

A steady-clock timer fires once per ``states_per_tick`` state periods (in wall time: the
simulated period divided by the real-time factor; 8 x 5 ms by default). Each tick advances the
physics to where the wall clock says simulation time should be, publishing the state at every
state instant it passes (stamps stay on the state period's grid) and the virtual IMUs at every
sensor instant, so a late wake-up is caught up without gaps in the published streams. The
catch-up is bounded (``max_catch_up_steps``); beyond it the lag is dropped and counted as an
overrun.

Executor wake-ups, not the physics, set the node's CPU cost: several states per wake-up, the
messages filled in place, and the physics, the IMU readings and the geometry each computed for
the instants of a tick at once. A wake-up's work runs from cold caches (the 20 steps of a 50 Hz
tick took 290 us when called every 20 ms, 42 us back to back), so each wake-up costs far more
than the work it does: 8 states a wake-up instead of 4 took the simulator from 17 to 12 % of a
core (RESULTS.md).
"""

import functools
import math
import time
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
from geometry_msgs.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    Point,
    Pose,
    PoseArray,
    PoseStamped,
    TwistStamped,
)
from rcl_interfaces.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    ParameterType,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import ReliabilityPolicy
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg  # type: ignore[import-untyped]  # rosidl-generated
from sensor_msgs.msg import Imu, JointState  # type: ignore[import-untyped]  # rosidl-generated
from std_msgs.msg import Bool, ColorRGBA, Float64  # type: ignore[import-untyped]  # rosidl-generated
from std_srvs.srv import SetBool, Trigger  # type: ignore[import-untyped]  # rosidl-generated
from visualization_msgs.msg import Marker, MarkerArray  # type: ignore[import-untyped]  # rosidl-generated

from vibsep_core.integrate import DivergenceError, FixedStepSimulator
from vibsep_core.model import SYNC_STATE_SIZE, VARIANTS, body_points, default_sifting_grid
from vibsep_core.params import (
    CHOICE_KEYS,
    PARAM_KEYS,
    VECTOR_KEYS,
    ParameterError,
    Params,
    load_params,
    rule_text,
)
from vibsep_core.sensors import MAX_RATE_HZ, LiveSensors, SensorSet, corner_positions
from vibsep_ros import interface
from vibsep_ros.common import realtime, shedding
from vibsep_ros.common.cdr import PatchedMessage
from vibsep_ros.common.local_bus import LocalTopic, bus_of
from vibsep_ros.common.pacing import Pacer
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.status import ERROR, OK, WARN, status, status_array
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.interface.conversions import frame_angular_velocity, frame_quaternions

SMALL_ANGLE_LIMIT = math.radians(5.0)  # rad; the paper model's small-angle assumption
TRAIL_MAGNIFICATION = 20.0  # trails magnify the sub-millimetre motion to be visible in RViz
TRAIL_MAX_SAMPLES = 50  # samples per trail marker: bounds the marker size and its cost
MARKER_LAYOUTS_KEPT = 16  # serialized marker layouts (trail lengths) kept for reuse
MODEL_PREFIX = 'model.'
# Parameters read once at start; changing them at run time is refused with this reason.
RESTART_PARAMETERS = ('variant', 'physics_dt', 'params_file', 'sifting_x')
RESTART_REASON = 'needs a restart: set it when starting the simulator (--ros-args -p {name}:=...)'
# ROS parameter -> vibsep_core.sensors.SensorSet field.
SENSOR_FIELDS = {'sensor_names': 'names', 'sensor_positions': 'positions',
                 'sensor_rate': 'rate', 'accel_noise_density': 'accel_noise_density',
                 'accel_bias': 'accel_bias', 'gyro_noise_density': 'gyro_noise_density',
                 'sensor_seed': 'seed'}
_RESTART = ' Needs a restart.'
#: Wall-clock s a stopping simulator waits at most for its readers to acknowledge what it sent.
FINAL_ACK_TIMEOUT_S = 1.0
#: The simulator's own parameters; those of the model and of the IMUs take their defaults from
#: the machine (:func:`model_parameters`, :func:`sensor_parameters`).
PARAMETERS = (
    ParameterSpec('variant', 'exact', 'Model variant: exact (full rotations) or paper '
                  '(small-angle kinematics).' + _RESTART, constraints='one of: ' + ', '.join(VARIANTS)),
    ParameterSpec('physics_dt', 1e-3, 'Fixed physics step, s.' + _RESTART, floating=(1e-5, 1e-2)),
    ParameterSpec('params_file', '', 'vibsep_core parameter YAML file; empty for the shipped '
                  'defaults.' + _RESTART),
    ParameterSpec('sifting_x', float('nan'), 'Paper-frame x of the sifting surface points, m '
                  '(NaN: the springs\' plane x_1).' + _RESTART),
    ParameterSpec('real_time_factor', 1.0, 'Simulated seconds per wall-clock second; 0 runs as '
                  'fast as possible.', floating=(0.0, 1000.0)),
    ParameterSpec('state_rate', 200.0, 'Publish rate of pose, twist, joint states, sifting points '
                  'and /clock, per simulated second, Hz (rounded to a whole number of physics '
                  'steps).', floating=(1.0, 1000.0)),
    ParameterSpec('marker_rate', 10.0, 'Publish rate of the RViz markers per simulated second, '
                  'Hz.', floating=(0.1, 100.0)),
    ParameterSpec('trail_duration', 0.5, 'Length of the sifting-point trails in the markers, '
                  'simulated s.', floating=(0.0, 60.0)),
    ParameterSpec('diagnostics_period', 1.0, 'Period of /diagnostics, wall-clock s.',
                  floating=(0.1, 60.0)),
    # 1 s of physics: a process starved for a moment by its neighbours (another node starting
    # on the same two cores) catches up rather than losing simulation time.
    ParameterSpec('max_catch_up_steps', 1000, 'Most physics steps one late tick may integrate to '
                  'catch up; beyond it the lag is dropped and counted as an overrun.',
                  integer=(1, 1_000_000)),
    ParameterSpec('states_per_tick', 8, 'State instants per timer wake-up: the tick timer runs at '
                  'state_rate / this (fewer wake-ups cost less CPU; states are published up to '
                  'this many periods late).', integer=(1, 100)),
    ParameterSpec('publish_clock', True, 'Publish /clock from simulation time (for use_sim_time '
                  'nodes). One /clock per DDS domain: with several twins in a domain only one '
                  'should publish it.'),
    ParameterSpec('realtime_priority', 0, 'SCHED_FIFO priority of the thread that runs the '
                  'physics (and the drive, in one process with it); 0: normal scheduling. Needs '
                  'root, CAP_SYS_NICE or an rtprio limit (ulimit -r): refused, the twin runs on at '
                  'normal priority and says so. Given up when that thread uses more than '
                  f'{realtime.MAX_CORE_SHARE:g} of a core over {realtime.GUARD_WINDOW_S:g} s.',
                  integer=(0, realtime.MAX_PRIORITY)),
)


#: Every ``model.<key>`` of the machine: the numbers, then the names (``drive``, ``motor_model``).
MODEL_PARAMETER_KEYS = (*PARAM_KEYS, *CHOICE_KEYS)
_CHOICE_DESCRIPTIONS = {
    'drive': 'Drive of the machine: geared (one motor, 7 coordinates) or self_synchronised (a '
             'motor per shaft, no gear, 8 coordinates). A change at run time goes on from rest '
             'at static equilibrium, the clock running on.',
    'motor_model': 'Torque-speed law of the motors: linear (Eq. 23) or induction (Kloss curve).',
}


def model_parameters(base: Params) -> tuple[ParameterSpec, ...]:
    """One ``model.<key>`` parameter per model parameter, its default from ``base``."""
    numbers = tuple(
        ParameterSpec(MODEL_PREFIX + key,
                      list(getattr(base, key)) if key in VECTOR_KEYS else getattr(base, key),
                      f'Model parameter {key} (the paper\'s symbol), SI units.',
                      constraints=rule_text(key),
                      type_=ParameterType.PARAMETER_DOUBLE_ARRAY if key in VECTOR_KEYS
                      else ParameterType.PARAMETER_DOUBLE)
        for key in PARAM_KEYS)
    names = tuple(ParameterSpec(MODEL_PREFIX + key, getattr(base, key), _CHOICE_DESCRIPTIONS[key],
                                constraints=rule_text(key), type_=ParameterType.PARAMETER_STRING)
                  for key in CHOICE_KEYS)
    return numbers + names


def sensor_parameters(model_params: Params) -> tuple[ParameterSpec, ...]:
    """The virtual IMUs' parameters, their defaults the four corner sensors of ``model_params``."""
    corners = SensorSet.corners(model_params)
    return (
        ParameterSpec('sensors_enabled', True, 'Publish the virtual IMUs (sensors/<name>/imu).'),
        ParameterSpec('sensor_names', list(corners.names), 'Names of the virtual IMUs rigidly on '
                      'the frame (topics sensors/<name>/imu, frames vibsep/<name>).',
                      constraints='unique; a letter, then letters, digits or _'),
        ParameterSpec('sensor_positions', corner_positions(model_params).ravel().tolist(),
                      'Positions of the IMUs on the frame, flattened (x, y, z) triples, paper '
                      'body frame, m (default: the four spring points).',
                      constraints='three numbers per sensor name'),
        ParameterSpec('sensor_rate', corners.rate, 'IMU sample rate per simulated second, Hz.',
                      floating=(1.0, MAX_RATE_HZ),
                      constraints='a whole number of physics steps per sample'),
        ParameterSpec('accel_noise_density', corners.accel_noise_density, 'Accelerometer '
                      'white-noise density, m/s^2/sqrt(Hz).', floating=(0.0, 10.0)),
        ParameterSpec('accel_bias', corners.accel_bias, 'Each accelerometer axis draws a constant '
                      'bias in +-this, m/s^2.', floating=(0.0, 100.0)),
        ParameterSpec('gyro_noise_density', corners.gyro_noise_density, 'Gyroscope white-noise '
                      'density, rad/s/sqrt(Hz).', floating=(0.0, 10.0)),
        ParameterSpec('sensor_seed', corners.seed, 'Seed of the IMU noise and biases: same seed, '
                      'same numbers.', integer=(0, 2**31 - 1)),
    )


def marker_template(points: int, samples: int) -> tuple[Any, list[str], list[str]]:
    """The sifting markers of ``points`` points with trails of ``samples`` samples, their point
    coordinates and stamps to fill: ``(MarkerArray, field paths, stamp paths)``
    (:class:`vibsep_ros.common.cdr.PatchedMessage`). The surface's points come first, then each
    point's trail."""
    markers = MarkerArray()
    surface = Marker(type=Marker.SPHERE_LIST, action=Marker.ADD, ns='sifting_points', id=0)
    surface.scale.x = surface.scale.y = surface.scale.z = 0.02
    surface.color = ColorRGBA(r=0.9, g=0.6, b=0.1, a=1.0)
    surface.points = [Point() for _ in range(points)]
    markers.markers.append(surface)
    for index in range(points):
        trail = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns='sifting_trails', id=index)
        trail.scale.x = 0.003
        trail.color = ColorRGBA(r=0.1, g=0.5, b=0.9, a=1.0)
        trail.points = [Point() for _ in range(samples)]
        markers.markers.append(trail)
    for marker in markers.markers:
        marker.header.frame_id = interface.WORLD_FRAME
    fields = [f'markers.{m}.points.{i}.{a}' for m, count in enumerate([points] + [samples] * points)
              for i in range(count) for a in 'xyz']
    return markers, fields, [f'markers.{m}.header.stamp' for m in range(len(markers.markers))]


class SimulatorNode(Node):
    """Integrates the separator model paced by the wall clock and publishes its state."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(interface.SIMULATOR_NODE, **kwargs)
        declare_parameters(self, PARAMETERS)
        self._sim = self._create_model()
        self._pending_params = self._sim.params  # validated by the on-set callback, applied after
        declare_parameters(self, sensor_parameters(self._sim.params))
        self._sensor_set = self._pending_sensors = self._sensor_set_from([])
        # The first step compiles the integrator; do it now rather than in the first tick.
        self._sim.advance(1, 0.0)
        self._sim.reset()
        sifting_x = self.get_parameter('sifting_x').value
        self._sifting_local = default_sifting_grid(
            self._sim.params, None if math.isnan(sifting_x) else sifting_x)
        self._sifting_local_ros = conversions.vector_to_ros(self._sifting_local)
        self._build_messages()
        self._init_run_state()
        self._create_endpoints()
        self._apply_sensors()
        self._start_timers()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._record_state()
        self._publish_states()
        # Pace from the first tick: the time until spinning starts is not lag to catch up.
        self._pacer.unanchor()
        self.get_logger().info(
            f'simulating the {self._sim.variant} model, {self._sim.params.drive} drive, dt {self._sim.dt:g} s, '
            f'real-time factor {self._pacer.real_time_factor:g}, '
            f'state at {1.0 / self._publish_period_s():g} Hz, '
            + (f'{len(self._sensor_set.names)} IMUs at {self._sensor_set.rate:g} Hz'
               if self._sensor_set else 'no IMUs'))

    def _create_model(self) -> FixedStepSimulator:
        """The integrator of the configured machine; ParameterError naming a bad parameter."""
        base = load_params(self.get_parameter('params_file').value or None)
        declare_parameters(self, model_parameters(base))
        # Overrides from the command line or a ROS parameter file are validated like changes.
        model_params = base.replace(**self._model_changes(
            [self.get_parameter(MODEL_PREFIX + key) for key in MODEL_PARAMETER_KEYS]))
        variant = self.get_parameter('variant').value
        if variant not in VARIANTS:
            raise ParameterError('variant', f'must be one of {", ".join(VARIANTS)} (got {variant!r})')
        return FixedStepSimulator(variant, model_params, self.get_parameter('physics_dt').value)

    def _build_messages(self) -> None:
        """The published messages, filled in place and reused for every publish.

        Building them (nine Pose objects per PoseArray) cost more than the physics. They go
        out as CDR bytes rewritten in place (:mod:`vibsep_ros.common.cdr`), in the order
        :meth:`_publish_states` fills them.
        """
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = interface.WORLD_FRAME
        self._twist_msg = TwistStamped()
        self._twist_msg.header.frame_id = interface.WORLD_FRAME
        self._joint_msg = JointState(name=list(interface.SHAFT_JOINTS))
        self._points_msg = PoseArray(poses=[Pose() for _ in self._sifting_local])
        self._points_msg.header.frame_id = interface.WORLD_FRAME
        self._clock_msg = ClockMsg()
        pose_fields = ['position.x', 'position.y', 'position.z', 'orientation.x',
                       'orientation.y', 'orientation.z', 'orientation.w']
        self._pose_bytes = PatchedMessage(self._pose_msg, [f'pose.{f}' for f in pose_fields])
        self._twist_bytes = PatchedMessage(self._twist_msg, [
            f'twist.{v}.{a}' for v in ('linear', 'angular') for a in 'xyz'])
        self._joint_msg.position = self._joint_msg.velocity = self._joint_msg.effort = [0.0, 0.0]
        self._joint_bytes = PatchedMessage(self._joint_msg, [
            f'{v}.{i}' for v in ('position', 'velocity', 'effort') for i in (0, 1)])
        self._points_bytes = PatchedMessage(self._points_msg, [
            f'poses.{i}.{f}' for i in range(len(self._points_msg.poses)) for f in pose_fields])
        self._clock_bytes = PatchedMessage(self._clock_msg, [], stamp='clock')
        # The markers' bytes by the trails' (points, samples), each made when first needed.
        self._marker_bytes: dict[tuple[int, int], PatchedMessage] = {}
        # (step, state copy, motor 1's torque, motor 2's) of the instants passed this tick
        self._state_batch: list[tuple[int, np.ndarray, float, float]] = []
        # (publisher, bytes, topic, local topic) of the IMU samples read this tick, published
        # with the states
        self._sensor_batch: list[tuple[Publisher, bytes, str, LocalTopic]] = []

    def _init_run_state(self) -> None:
        self._setpoint = 0.0
        # Motor 2's setpoint from the drive; None until it sends one: both motors on one supply.
        self._setpoint_2: float | None = None
        # Whether the drive has each motor switched on (motor_enabled of the core applies the
        # second to the self-synchronised drive only).
        self._motors_on = [True, True]
        self._paused = False
        self._published = {name: 0 for name in (
            interface.FRAME_POSE, interface.FRAME_TWIST, interface.JOINT_STATES,
            interface.SIFTING_POINTS, interface.SIFTING_MARKERS, interface.CLOCK)}
        # Sensor name -> (publisher, its message's bytes, its relative topic, its topic on the
        # process' local bus).
        self._sensor_pubs: dict[str, tuple[Publisher, PatchedMessage, str, LocalTopic]] = {}
        self._live_sensors: LiveSensors | None = None
        self._divergences = 0
        self._divergence_report = ''
        # (parameters, ROS values, state) before the last model change: what a diverged step
        # goes back to.
        self._rollback: tuple[Params, list[Parameter], np.ndarray] | None = None
        self._pending_rollback: list[Parameter] = []
        self._reverting = False
        self._step_wall_s = 0.0
        self._steps_timed = 0
        self._trails: deque[np.ndarray] = deque()
        # realtime_priority still to apply to the ticking thread at its next tick (None: nothing
        # to apply; a thread starts normal), and what the diagnostics say of its scheduling.
        self._priority_pending: int | None = self.get_parameter('realtime_priority').value or None
        self._scheduling = 'normal'
        self._realtime_guard = realtime.RealtimeGuard()

    def _create_endpoints(self) -> None:
        def publisher(name: str) -> Publisher:
            message_type, qos = profiles.TOPICS[name]
            return self.create_publisher(message_type, name, qos)

        self._pose_pub = publisher(interface.FRAME_POSE)
        self._twist_pub = publisher(interface.FRAME_TWIST)
        self._joint_pub = publisher(interface.JOINT_STATES)
        self._points_pub = publisher(interface.SIFTING_POINTS)
        # The readers of this process (a whole twin in one) take the state streams in memory
        # (common/local_bus.py); DDS carries them to the others.
        self._bus = bus_of(self.context)
        self._local = {name: self._bus.offer(pub.topic_name) for name, pub in (
            (interface.FRAME_POSE, self._pose_pub), (interface.FRAME_TWIST, self._twist_pub),
            (interface.JOINT_STATES, self._joint_pub), (interface.SIFTING_POINTS, self._points_pub))}
        self._marker_pub = publisher(interface.SIFTING_MARKERS)
        self._clock_pub = publisher(interface.CLOCK)
        self._diag_pub = publisher(interface.DIAGNOSTICS)
        self._setpoint_sub = self.create_subscription(
            Float64, interface.SETPOINT, self._on_setpoint, profiles.LATEST_SETPOINT_QOS)
        self._setpoint_2_sub = self.create_subscription(
            Float64, interface.SETPOINT_2, self._on_setpoint_2, profiles.LATEST_SETPOINT_QOS)
        self._enabled_subs = [
            self.create_subscription(Bool, topic, functools.partial(self._on_motor_enabled, motor),
                                     profiles.LATEST_ENABLED_QOS)
            for motor, topic in enumerate(interface.MOTOR_ENABLED, start=1)]
        self._reset_srv = self.create_service(Trigger, interface.RESET_SERVICE, self._on_reset)
        self._pause_srv = self.create_service(SetBool, interface.PAUSE_SERVICE, self._on_pause)
        self._step_srv = self.create_service(Trigger, interface.STEP_SERVICE, self._on_step)

    def _start_timers(self) -> None:
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._pacer = Pacer(self._sim.dt)
        # Overload: the markers, then the IMU rate shed on the lag (common/shedding.py).
        self._shedding = shedding.Shedding(shedding.SIMULATOR_SHEDS, shedding.SIMULATOR_SETTINGS)
        self._tick_timer: Timer | None = None
        self._tick_wall_period: float | None = None
        self._diag_timer: Timer | None = None
        self._apply_rates()
        self._restart_diagnostics_timer()
        self._diag_anchor = (time.monotonic(), self._sim.step_count)

    def _sensor_set_from(self, parameters: list[Parameter]) -> SensorSet | None:
        """The validated SensorSet of the sensor parameters with ``parameters`` applied.

        Returns None when ``sensors_enabled`` is false (the other values are still checked).

        Raises
        ------
        ParameterError
            Naming the ROS parameter and its rule.
        """
        values = {name: self.get_parameter(name).value
                  for name in ('sensors_enabled', *SENSOR_FIELDS)}
        values.update({p.name: p.value for p in parameters if p.name in values})
        fields: dict[str, Any] = {
            field: (values[name] if isinstance(values[name], (int, float, str)) else list(values[name]))
            for name, field in SENSOR_FIELDS.items()}
        try:
            sensors = SensorSet(**fields)
            sensors.steps_per_sample(self._sim.dt)
        except ParameterError as error:
            ros_name = {field: name for name, field in SENSOR_FIELDS.items()}[error.field]
            raise ParameterError(ros_name, str(error)[len(error.field) + 2:]) from None
        return sensors if values['sensors_enabled'] else None

    # -- parameters ------------------------------------------------------------------------

    @staticmethod
    def _model_changes(parameters: list[Parameter]) -> dict[str, Any]:
        """``Params.replace`` keywords of the ``model.<key>`` parameters ``parameters``."""
        changes = {}
        for parameter in parameters:
            key = parameter.name[len(MODEL_PREFIX):]
            changes[key] = list(parameter.value) if key in VECTOR_KEYS else parameter.value
        return changes

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        model = [p for p in parameters if p.name.startswith(MODEL_PREFIX)]
        for parameter in parameters:
            if parameter.name in RESTART_PARAMETERS:
                return SetParametersResult(
                    successful=False,
                    reason=f'{parameter.name}: ' + RESTART_REASON.format(name=parameter.name))
        sensor_changes = [p for p in parameters
                          if p.name in SENSOR_FIELDS or p.name == 'sensors_enabled']
        try:
            self._pending_params = self._sim.params.replace(**self._model_changes(model))
            self._pending_rollback = [Parameter(p.name, value=self.get_parameter(p.name).value) for p in model]
            if sensor_changes:
                self._pending_sensors = self._sensor_set_from(sensor_changes)
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        if any(p.name.startswith(MODEL_PREFIX) for p in parameters):
            if not self._reverting:
                self._rollback = (self._sim.params, self._pending_rollback, self._sim.state.copy())
            self._sim.set_params(self._pending_params)
            self._apply_motors_on()
        if any(p.name in SENSOR_FIELDS or p.name == 'sensors_enabled' for p in parameters):
            self._sensor_set = self._pending_sensors
            self._apply_sensors()
        self._apply_rates()
        if any(p.name == 'realtime_priority' for p in parameters):
            # Asked again at the next tick, also after a refusal or a give-up.
            self._priority_pending = self.get_parameter('realtime_priority').value
        if any(p.name == 'diagnostics_period' for p in parameters):
            self._restart_diagnostics_timer()
        self.get_logger().info('parameters set: ' + ', '.join(
            f'{p.name}={p.value}' for p in parameters))

    def _apply_rates(self) -> None:
        """Read the rate parameters and (re)start the tick timer with its wall period."""
        dt = self._sim.dt
        self._steps_per_state = max(1, round(1.0 / (self.get_parameter('state_rate').value * dt)))
        self._steps_per_marker = self._steps_per_state * max(1, round(
            1.0 / (self.get_parameter('marker_rate').value * self._steps_per_state * dt)))
        self._trail_samples = round(self.get_parameter('trail_duration').value
                                    / self._publish_period_s())
        self._publish_clock = self.get_parameter('publish_clock').value
        self._pacer.set_pace(
            self.get_parameter('real_time_factor').value,
            self._steps_per_state * self.get_parameter('states_per_tick').value,
            self.get_parameter('max_catch_up_steps').value)
        wall_period = self._pacer.tick_period
        if self._tick_timer is not None and wall_period == self._tick_wall_period:
            # Unchanged pace: a new timer (first tick a period away) and a new anchor at every
            # parameter set would stall the twin under sets faster than the tick (100/s).
            return
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
        self._tick_timer = self.create_timer(wall_period, self._on_tick, clock=self._steady_clock)
        self._tick_wall_period = wall_period
        self._pacer.anchor(self._sim.step_count)

    def _apply_sensors(self) -> None:
        """(Re)create the IMU publishers and the live reader for the current SensorSet."""
        self._sensor_batch = []  # between ticks: empty
        for publisher, _, _, _ in self._sensor_pubs.values():
            self.destroy_publisher(publisher)
        self._sensor_pubs = {}
        self._live_sensors = None
        sensors = self._sensor_set
        if sensors is None:
            return
        self._live_sensors = LiveSensors(sensors, self._sim.variant, self._sim.params)
        self._live_sensors.set_params(self._sim.params, self._sim.motor_enabled)
        # The first reading loads the compiled kernels: now, rather than stalling a tick.
        self._live_sensors.read(self._sim.state, self._sim.setpoint, setpoint_2=self._sim.setpoint_2)
        self._steps_per_sample = sensors.steps_per_sample(self._sim.dt)
        for name in sensors.names:
            message = Imu()
            message.header.frame_id = interface.sensor_frame(name)
            message.orientation_covariance[0] = -1.0  # no orientation estimate
            for diagonal in (0, 4, 8):
                message.linear_acceleration_covariance[diagonal] = sensors.accel_covariance
                message.angular_velocity_covariance[diagonal] = sensors.gyro_covariance
            topic = interface.sensor_topic(name)
            sensor_publisher = self.create_publisher(Imu, topic, profiles.SENSOR_QOS)
            self._sensor_pubs[name] = (
                sensor_publisher,
                PatchedMessage(message, [f'{v}.{a}' for v in ('linear_acceleration',
                                                              'angular_velocity') for a in 'xyz']),
                topic, self._bus.offer(sensor_publisher.topic_name))
            self._published.setdefault(topic, 0)

    def _restart_diagnostics_timer(self) -> None:
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
        self._diag_timer = self.create_timer(self.get_parameter('diagnostics_period').value,
                                             self._publish_diagnostics, clock=self._steady_clock)

    def _publish_period_s(self) -> float:
        """Simulated s between published states."""
        return self._steps_per_state * self._sim.dt

    # -- pacing ----------------------------------------------------------------------------

    def _anchor(self) -> None:
        """Restart the wall-clock schedule from the current simulation state."""
        self._pacer.anchor(self._sim.step_count)

    def _on_tick(self) -> None:
        self._keep_scheduling()
        if self._paused:
            return
        tick = self._pacer.tick(self._sim.step_count)
        event = self._shedding.update(time.monotonic(), self._pacer.lag_s)
        if event is not None:
            self.get_logger().warning(event.text('lag', 's'))
            # Each step announced when it is taken, not only in the next periodic report.
            self._diag_pub.publish(status_array([self._shedding_status(None)], self._sim_time_ns()))
        self._advance_to(tick.target_step)
        if tick.overrun:
            self._anchor()  # the lag is dropped: pace on from here

    def _keep_scheduling(self) -> None:
        """Give the ticking thread its realtime_priority, and take it back if the thread uses
        too much of a core (:mod:`vibsep_ros.common.realtime`)."""
        wanted, self._priority_pending = self._priority_pending, None
        if wanted is not None:
            try:
                realtime.set_priority(wanted)
            except PermissionError as error:
                if realtime.thread_priority():
                    realtime.set_priority(0)  # not the old priority under a new setting
                self._scheduling = 'normal: ' + realtime.refusal(wanted, error)
                self.get_logger().warning(f'realtime_priority {wanted}: {self._scheduling}')
                return
            self._scheduling = f'SCHED_FIFO {wanted}' if wanted else 'normal'
            self._realtime_guard.restart()
            self.get_logger().info(f'physics thread: {self._scheduling}')
        in_force = realtime.thread_priority()
        if in_force:
            share = self._realtime_guard.update(time.monotonic(), time.thread_time())
            if share is not None:
                realtime.set_priority(0)
                guard = self._realtime_guard
                self._scheduling = (f'normal: SCHED_FIFO {in_force} given up (the thread used '
                                    f'{share:.2f} of a core over {guard.window_s:g} s, more than '
                                    f'{guard.max_share:g})')
                self.get_logger().warning(f'realtime_priority: {self._scheduling}')

    def _advance_to(self, target_step: int) -> None:
        """Integrate up to ``target_step`` in one call, then publish every state and sensor
        instant passed.

        The physics, the IMU readings and the state geometry each run once per tick over all of
        its instants.
        """
        sim = self._sim
        first = sim.step_count
        if target_step > first:
            states = np.empty((target_step - first, sim.state.size))
            started = time.perf_counter()
            try:
                sim.advance(target_step - first, self._setpoint, self._setpoint_2, states_out=states)
            except DivergenceError as error:
                self._recover_from(error)
            else:
                self._step_wall_s += time.perf_counter() - started
                self._steps_timed += target_step - first
                steps = np.arange(first + 1, target_step + 1)
                if self._live_sensors is not None:
                    self._read_sensors(self._live_sensors, steps, states)
                at_state = steps % self._steps_per_state == 0
                recorded = states[at_state]
                torques, torques_2 = sim.torques_at(recorded)
                self._state_batch.extend(zip(steps[at_state].tolist(), recorded, torques.tolist(),
                                             torques_2.tolist(), strict=True))
        self._publish_states()

    def _recover_from(self, error: DivergenceError) -> None:
        """Keep running after an unstable step: the model parameters before the last change back.

        The tick's states are not published (the step was unstable for all of them); time goes
        on from the tick's start, so the published stream keeps its grid.
        """
        self._divergences += 1
        # The steps since the change that made the step unstable grew wild before they overflowed:
        # go on (the clock running on) from the state at that change, or from rest.
        if self._rollback is not None:
            params, values, state = self._rollback
            self._rollback = None
            self._reverting = True
            try:
                self.set_parameters(values)
            finally:
                self._reverting = False
            self._sim.set_params(params)
            self._sim.continue_from(state)
            action = ('reverted ' + ', '.join(f'{v.name}={v.value}' for v in values)
                      + ', going on from the state at that change')
        else:
            self._sim.continue_from(None)
            action = 'going on from rest'
        self._divergence_report = f'physics diverged: {error}; {action}'
        self.get_logger().error(self._divergence_report)
        self._anchor()

    # -- publishing ------------------------------------------------------------------------

    def _step_ns(self, step: int) -> int:
        """Simulation time of step number ``step``, ns: the stamp of what is published there."""
        return round(step * self._sim.dt * 1e9)

    def _sim_time_ns(self) -> int:
        return round(self._sim.t * 1e9)

    def _record_state(self) -> None:
        """Keep the state at this state instant for the batch published at the end of the tick."""
        self._state_batch.append((self._sim.step_count, self._sim.state.copy(), self._sim.torque,
                                  self._sim.torque_2))

    def _publish_states(self) -> None:
        """Publish the IMU samples read this tick, then the recorded state instants in order,
        their geometry computed at once.

        The whole tick goes out in one burst: a reading process's Fast DDS receive thread is
        woken once for many messages instead of once for each sample published between two
        physics steps (py-spy: the ``sem_post`` of those wake-ups was 37 % of the simulator's
        busy time).
        """
        sensor_batch, self._sensor_batch = self._sensor_batch, []
        for publisher, data, topic, local in sensor_batch:
            publisher.publish(data)
            local.deliver(data)
            self._published[topic] += 1
        batch, self._state_batch = self._state_batch, []
        if not batch:
            return
        variant = self._sim.variant
        states = np.array([state for _, state, _, _ in batch])  # (n, 14), or (n, 16) ungeared
        n_coordinates = states.shape[1] // 2  # 7 geared, 8 self-synchronised
        positions = conversions.vector_to_ros(states[:, 0:3]).tolist()
        quaternions = frame_quaternions(variant, states[:, 3:6]).tolist()
        velocities = conversions.vector_to_ros(states[:, n_coordinates:n_coordinates + 3]).tolist()
        rates = conversions.vector_to_ros(frame_angular_velocity(variant, states)).tolist()
        points = conversions.vector_to_ros(body_points(variant, states[:, :6], self._sifting_local))
        for index, (step, state, torque, torque_2) in enumerate(batch):
            stamp_ns = self._step_ns(step)
            sec, nanosec = divmod(stamp_ns, 1_000_000_000)
            quaternion = quaternions[index]
            self._publish(self._pose_pub, interface.FRAME_POSE, self._pose_bytes.fill(
                sec, nanosec, positions[index] + quaternion))
            self._publish(self._twist_pub, interface.FRAME_TWIST, self._twist_bytes.fill(
                sec, nanosec, velocities[index] + rates[index]))
            position, velocity, effort = self._joint_values(state, torque, torque_2)
            self._publish(self._joint_pub, interface.JOINT_STATES, self._joint_bytes.fill(
                sec, nanosec, [*position, *velocity, *effort]))
            # Every sifting point carries the frame's orientation.
            self._publish(self._points_pub, interface.SIFTING_POINTS, self._points_bytes.fill(
                sec, nanosec, [value for point in points[index].tolist()
                               for value in (*point, *quaternion)]))

            if self._publish_clock:
                self._publish(self._clock_pub, interface.CLOCK,
                              self._clock_bytes.fill(sec, nanosec))

            self._trails.append(points[index])
            while len(self._trails) > max(1, self._trail_samples):
                self._trails.popleft()
            if step % self._steps_per_marker == 0 and not self._shedding.is_shed(shedding.MARKERS):
                self._publish_markers(stamp_ns)

    @staticmethod
    def _joint_values(state: np.ndarray, torque: float,
                      torque_2: float) -> tuple[list[float], list[float], list[float]]:
        """``shafts/joint_states`` values of a state (14,) or (16,) and its motor torques, N m."""
        if state.size == SYNC_STATE_SIZE:
            return conversions.shaft_joint_values(float(state[6]), float(state[14]), torque,
                                                  float(state[7]), float(state[15]), torque_2)
        return conversions.shaft_joint_values(float(state[6]), float(state[13]), torque)

    def _shaft_speeds(self) -> tuple[float, float]:
        """Speeds of the shaft coordinates (phi_d, or phi_1 and phi_2), rad/s; (phi_d, phi_d) geared."""
        state = self._sim.state
        shaft = state.size // 2 + 6
        return float(state[shaft]), float(state[shaft + 1] if self._sim.self_synchronised else state[shaft])

    def _motor_count(self) -> int:
        return 2 if self._sim.self_synchronised else 1

    def _read_sensors(self, sensors: LiveSensors, steps: np.ndarray, states: np.ndarray) -> None:
        """Read every IMU at the sensor instants among ``steps`` (the states after them, ``states``)
        for the tick's burst (:meth:`_publish_states`); one sample in RATE_DIVISORS[IMU_RATE]
        while that is shed."""
        samples, within = np.divmod(steps, self._steps_per_sample)
        chosen = within == 0
        if self._shedding.is_shed(shedding.IMU_RATE):
            chosen &= samples % shedding.RATE_DIVISORS[shedding.IMU_RATE] == 0
        if not chosen.any():
            return
        accelerations, rates = sensors.read_many(states[chosen], self._sim.setpoint, samples[chosen],
                                                 setpoint_2=self._sim.setpoint_2)
        readings = np.concatenate((accelerations, rates), axis=2).tolist()  # (samples, sensors, 6)
        for step, sample_readings in zip(steps[chosen].tolist(), readings, strict=True):
            sec, nanosec = divmod(self._step_ns(step), 1_000_000_000)
            for (publisher, message, topic, local), values in zip(
                    self._sensor_pubs.values(), sample_readings, strict=True):
                self._sensor_batch.append((publisher, message.fill(sec, nanosec, values), topic, local))

    def _publish(self, publisher: Publisher, name: str, message: Any) -> None:
        publisher.publish(message)
        local = self._local.get(name)
        if local is not None:
            local.deliver(message)
        self._published[name] += 1

    def _publish_markers(self, stamp_ns: int) -> None:
        history = np.array(self._trails)  # (samples, points, 3)
        stride = math.ceil(len(history) / TRAIL_MAX_SAMPLES)
        history = history[::-stride][::-1]  # evenly thinned, newest sample kept
        current = history[-1]
        # Trails show the motion about each point's mean position, magnified to be visible.
        mean = history.mean(axis=0)
        magnified = mean + TRAIL_MAGNIFICATION * (history - mean)  # (samples, points, 3)
        layout = (current.shape[0], history.shape[0])
        if layout not in self._marker_bytes:
            # The layout changes only while the trails fill up (after a start or a reset), to
            # a handful of sizes: each is made once (about 50 ms).
            if len(self._marker_bytes) >= MARKER_LAYOUTS_KEPT:
                self._marker_bytes.clear()
            self._marker_bytes[layout] = PatchedMessage(*marker_template(*layout))
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        values = np.concatenate((current.ravel(), magnified.transpose(1, 0, 2).ravel()))
        self._publish(self._marker_pub, interface.SIFTING_MARKERS,
                      self._marker_bytes[layout].fill(sec, nanosec, values.tolist()))

    def destroy_node(self) -> None:
        """Hand the readers what was published, then go.

        At a stop the recorders outlive the simulator; a writer that exits takes the samples
        they have not acknowledged with it, so without this wait the bag could end a few
        states short of what a faster reader (the monitor) had received.
        """
        deadline = time.monotonic() + FINAL_ACK_TIMEOUT_S
        for publisher in self.publishers:
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        super().destroy_node()

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        wall_elapsed = now - self._diag_anchor[0]
        sim_elapsed = (self._sim.step_count - self._diag_anchor[1]) * self._sim.dt
        achieved_rtf = sim_elapsed / wall_elapsed if wall_elapsed > 0 else 0.0
        step_time_us = 1e6 * self._step_wall_s / self._steps_timed if self._steps_timed else 0.0
        self._diag_anchor = (now, self._sim.step_count)
        self._step_wall_s, self._steps_timed = 0.0, 0

        level, message = OK, 'paused' if self._paused else 'running'
        angles = np.abs(self._sim.state[3:6])
        small_angles = bool(np.all(angles <= SMALL_ANGLE_LIMIT))
        if self._sim.variant == 'paper' and not small_angles:
            level, message = WARN, 'angles beyond +-5 deg: paper model invalid'
        if self._divergence_report:
            level, message = ERROR, self._divergence_report
            self._divergence_report = ''
        values = {
            'sim_time_s': f'{self._sim.t:.6f}',
            'paused': str(self._paused),
            'variant': self._sim.variant,
            'real_time_factor_target': f'{self._pacer.real_time_factor:g}',
            'real_time_factor_achieved': f'{achieved_rtf:.4f}',
            'step_time_us': f'{step_time_us:.2f}',
            'late_ticks': str(self._pacer.late_ticks),
            # The most delayed tick of this report's span: real time as readers see it.
            'worst_lag_ms': f'{1e3 * self._pacer.take_worst_lag():.1f}',
            'overruns': str(self._pacer.overruns),
            'divergences': str(self._divergences),
            'drive': self._sim.params.drive,
            'setpoint_rad_s': f'{self._setpoint:.6g}',
            'shaft_speed_rad_s': f'{self._shaft_speeds()[0]:.6g}',
            'motor_enabled': ', '.join(str(on) for on in self._sim.motor_enabled[:self._motor_count()]),
            'max_angle_deg': f'{math.degrees(float(angles.max())):.4g}',
            'small_angle_ok': str(small_angles),
            'scheduling': self._scheduling,
        }
        if self._sim.self_synchronised:
            values.update({'setpoint_2_rad_s': f'{self._sim.setpoint_2:.6g}',
                           'shaft_2_speed_rad_s': f'{self._shaft_speeds()[1]:.6g}'})
        values.update({interface.published_count_key(name): str(count)
                       for name, count in self._published.items()})
        self._diag_pub.publish(status_array(
            [status(self.get_fully_qualified_name(), level, message, values),
             self._shedding_status(achieved_rtf)], self._sim_time_ns()))

    def _shedding_status(self, real_time_factor: float | None) -> DiagnosticStatus:
        """The shedding's status, with the IMU topics announced shed while their rate is."""
        announced = {} if not self._shedding.is_shed(shedding.IMU_RATE) or self._sensor_set is None else {
            shedding.shed_key(interface.sensor_topic(name)): shedding.shed_rate_note(
                shedding.IMU_RATE, self._sensor_set.rate) for name in self._sensor_set.names}
        return self._shedding.status(self.get_fully_qualified_name() + '/shedding', real_time_factor,
                                     announced)

    # -- subscriptions and services ----------------------------------------------------------

    def _on_setpoint(self, message: Float64) -> None:
        if math.isfinite(message.data) and message.data >= 0.0:
            self._setpoint = message.data
        else:
            self.get_logger().warn(
                f'setpoint {message.data!r} rad/s ignored: must be a finite speed >= 0 rad/s')

    def _on_setpoint_2(self, message: Float64) -> None:
        if math.isfinite(message.data) and message.data >= 0.0:
            self._setpoint_2 = message.data
        else:
            self.get_logger().warn(
                f'setpoint_2 {message.data!r} rad/s ignored: must be a finite speed >= 0 rad/s')

    def _on_motor_enabled(self, motor: int, message: Bool) -> None:
        on = bool(message.data)
        if on == self._motors_on[motor - 1]:
            return
        self._motors_on[motor - 1] = on
        self._apply_motors_on()
        applies = motor <= self._motor_count()
        self.get_logger().info(f'motor {motor} switched {"on" if on else "off"} at t = {self._sim.t:.3f} s'
                               + ('' if applies else ' (the geared drive has motor 1 only: no effect)'))

    def _apply_motors_on(self) -> None:
        """Give the model the motors' switches (motor 2's to the self-synchronised drive only)."""
        for motor in range(1, self._motor_count() + 1):
            if self._sim.motor_enabled[motor - 1] != self._motors_on[motor - 1]:
                self._sim.set_motor_enabled(motor, self._motors_on[motor - 1])
        if self._live_sensors is not None:
            self._live_sensors.set_params(self._sim.params, self._sim.motor_enabled)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._sim.reset()
        self._trails.clear()
        self._anchor()
        self._record_state()
        self._publish_states()
        response.success, response.message = True, 'reset to rest at static equilibrium, t = 0'
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self._paused = bool(request.data)
        self._anchor()
        response.success = True
        response.message = (f'paused at t = {self._sim.t:.6f} s' if self._paused
                            else f'running from t = {self._sim.t:.6f} s')
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._paused:
            response.success, response.message = False, 'step only while paused'
            return response
        # To the next state instant, so each step publishes exactly one state.
        self._advance_to((self._sim.step_count // self._steps_per_state + 1)
                         * self._steps_per_state)
        response.success, response.message = True, f't = {self._sim.t:.6f} s'
        return response


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until interrupted; exit code 2 (usage) for a bad configuration."""
    return run(SimulatorNode, (ParameterError, OSError), args,
               logger_name=interface.SIMULATOR_NODE, executor_class=EventsExecutor)
