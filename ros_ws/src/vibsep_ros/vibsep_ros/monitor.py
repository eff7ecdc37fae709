"""Monitor node: the operating figures of a machine's IMUs, live, and a twin's deviation from it.

Subscribes to ``sensors/<name>/imu`` of the machine it watches (parameter
``source_namespace``: empty for its own twin's, or a measured machine's namespace; remapping
works as well) and optionally its ``shafts/joint_states`` (the phase reference), keeps the last
window of samples in preallocated ring buffers and publishes, at ``rate`` Hz, the figures of
:mod:`vibsep_core.figures` on ``monitor/metrics``: a ``diagnostic_msgs/DiagnosticArray``
stamped with the window's last sample, one status per sensor (keys ``speed_rpm`` and
:data:`vibsep_core.figures.FIGURE_KEYS`, values ``repr`` of the float or ``nan``) and one
status ``spread`` (``(max - min) / mean`` across the sensors). The figures come from
:func:`vibsep_ros.monitoring.window_figures`, the code ``vibsep monitor BAG`` runs offline.

Follow mode (``source_namespace`` names another machine): the node also computes its own
twin's figures (``monitor/twin_metrics``) and publishes ``monitor/deviation`` (per sensor and
figure, measured minus twin; ``stroke_fraction`` relative to the twin's stroke), with WARN or
ERROR on ``/diagnostics`` once the stroke deviates by ``stroke_warn_fraction`` /
``stroke_error_fraction`` of the twin's or the working angle by ``angle_warn_deg`` /
``angle_error_deg``.

The subscriptions are an :class:`vibsep_ros.intake.Intake`: a timer takes what arrived every
``drain_period`` into the rings (the IMU samples read from their serialized form, a few
microseconds each), so 2000 samples a second cost some twenty wake-ups, not 2000 callbacks.

``/diagnostics`` carries the node's state: OK while figures are computed, WARN when a stream
has no samples, has been silent for ``stale_timeout`` s, or its samples give no figures.
"""

import math
import struct
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidNamespaceException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.validate_namespace import validate_namespace
from sensor_msgs.msg import Imu, JointState

from vibsep_core.figures import DEFAULT_HARMONICS, DEFAULT_WINDOW_S, FIGURE_KEYS
from vibsep_core.params import ParameterError
from vibsep_core.sensors import SensorSet
from vibsep_ros import interface
from vibsep_ros.intake import Intake, drain
from vibsep_ros.interface import ns_from_stamp, stamp_from_ns
from vibsep_ros.monitoring import ShaftSeries, window_figures
from vibsep_ros.runtime import descriptor, run

#: Extra ring capacity beyond one window at ``max_sensor_rate``: the window is cut at a common
#: end time, so a sensor ahead of the others by a few samples still holds a whole window.
RING_MARGIN = 1.25
#: Joint states are published at most this often per sensor sample (200 Hz against 500 Hz).
JOINT_STATES_PER_SAMPLE = 1.0
LEVEL_NAMES = {DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN',
               DiagnosticStatus.ERROR: 'ERROR'}
# Parameters read once at start: they choose the subscriptions.
FIXED_AT_START = ('source_namespace', 'sensor_names')
#: Default s between drains of the subscription queues (20 Hz: 25 of the 2500 queued IMU
#: samples at 500 Hz, so a drain may come late by almost 5 s before one is lost).
DRAIN_PERIOD_S = 0.05
_STAMP = struct.Struct('<iI')
_FRAME_ID_LENGTH = struct.Struct('<I')
_VECTOR = struct.Struct('<3d')
# Little-endian plain CDR (XCDR1), as every Jazzy rmw serializes by default.
_CDR_LE = b'\x00\x01'
# Bytes of an Imu after its header: orientation (4 doubles), its covariance (9), angular
# velocity (3), its covariance (9), linear acceleration (3), its covariance (9).
_IMU_BODY = 8 * (4 + 9 + 3 + 9 + 3 + 9)
_ACCELERATION_IN_BODY = 8 * (4 + 9 + 3 + 9)


def imu_acceleration(data):
    """Stamp and linear acceleration of one serialized ``sensor_msgs/Imu``.

    Parameters
    ----------
    data : bytes
        The message as the rmw delivers it (CDR with its 4-byte encapsulation header).

    Returns
    -------
    (int, tuple of 3 float)
        ``header.stamp`` in ns and ``linear_acceleration`` (x, y, z), m/s^2. Read in place for
        little-endian CDR (the header's frame_id is the only field of variable length); any
        other encoding is deserialized by rclpy.
    """
    if data[:2] == _CDR_LE and len(data) >= 16:
        (frame_id_length,) = _FRAME_ID_LENGTH.unpack_from(data, 12)
        # Doubles are aligned to 8 bytes from the end of the 4-byte encapsulation header.
        body = 4 + (12 + frame_id_length + 7) // 8 * 8
        if len(data) == body + _IMU_BODY:
            sec, nanosec = _STAMP.unpack_from(data, 4)
            return sec * 1_000_000_000 + nanosec, _VECTOR.unpack_from(data, body + _ACCELERATION_IN_BODY)
    message = deserialize_message(data, Imu)
    a = message.linear_acceleration
    return ns_from_stamp(message.header.stamp), (a.x, a.y, a.z)


class Ring:
    """The newest stamped samples of one stream in preallocated arrays.

    Parameters
    ----------
    capacity : int
        Samples kept.
    width : int
        Values per sample.
    """

    def __init__(self, capacity, width):
        self.resize(capacity, width)
        self.received = 0  # samples ever added
        self.last_receive = None  # time.monotonic() of the newest sample

    def resize(self, capacity, width):
        """Hold ``capacity`` samples from now on (the held ones are dropped)."""
        self.stamps = np.zeros(capacity, dtype=np.int64)
        self.values = np.zeros((capacity, width))
        self.size = 0  # samples held
        self.next = 0  # slot of the next sample

    def extend(self, stamps_ns, values):
        """Add samples in arrival order: stamps (n,) int64 ns and values (n, width)."""
        count = len(stamps_ns)
        if not count:
            return
        self.received += count
        self.last_receive = time.monotonic()
        held = self.stamps[[self.next - 1]] if self.size else self.stamps[:0]  # the newest
        back = np.flatnonzero(np.diff(np.concatenate((held, stamps_ns))) < 0)
        if back.size:
            # Simulation time went back (a reset): what came before belongs to another run.
            self.size = 0
            start = back[-1] + 1 - len(held)
            stamps_ns, values = stamps_ns[start:], values[start:]
        capacity = len(self.stamps)
        stamps_ns, values = stamps_ns[-capacity:], values[-capacity:]
        slots = (self.next + np.arange(len(stamps_ns))) % capacity
        self.stamps[slots] = stamps_ns
        self.values[slots] = values
        self.next = (self.next + len(stamps_ns)) % capacity
        self.size = min(self.size + len(stamps_ns), capacity)

    def ordered(self):
        """``(stamps, values)`` of the held samples, oldest first (copies)."""
        start = (self.next - self.size) % len(self.stamps)
        order = (start + np.arange(self.size)) % len(self.stamps)
        return self.stamps[order], self.values[order]


def declare_source_parameters(node: Node) -> None:
    """Declare the parameters of a node's :class:`Source` (the monitor's, the diagnosis')."""
    double, boolean = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_BOOL
    node.declare_parameter('max_sensor_rate', 1000.0, descriptor(
        'Highest sensor rate the ring buffers hold a window of, Hz.', double,
        floating=(1.0, 20000.0)))
    node.declare_parameter('use_joint_states', True, descriptor(
        'Take the shaft angle of shafts/joint_states as the phase reference when present '
        '(else the speed comes from the signals\' fundamental).', boolean))
    node.declare_parameter('stale_timeout', 2.0, descriptor(
        'Wall-clock s without a sample after which a stream is reported stale.', double,
        floating=(0.1, 600.0)))
    node.declare_parameter('drain_period', DRAIN_PERIOD_S, descriptor(
        'Wall-clock s between drains of the subscription queues into the rings.', double,
        floating=(0.005, 0.5)))


class Source:
    """The IMU (and shaft) streams of one machine, subscribed on ``intake`` and drained by
    :meth:`drain` into the rings."""

    def __init__(self, node, intake, namespace, names, capacity, joint_capacity, use_joint_states):
        self.namespace = namespace  # '' for the node's own (relative names, remappable)
        self.rings = {name: Ring(capacity, 3) for name in names}
        self.shaft = Ring(joint_capacity, 2)
        self.topics = {name: self.topic(node, interface.sensor_topic(name)) for name in names}
        self._imu_subscriptions = {name: intake.subscribe(Imu, self.topics[name], interface.SENSOR_QOS,
                                                          raw=True) for name in names}
        self._joint_subscription = (intake.subscribe(JointState, self.topic(node, interface.JOINT_STATES),
                                                     interface.STATE_QOS)
                                    if use_joint_states else None)

    def topic(self, node, relative):
        """Name to subscribe to: relative in the node's own namespace, else absolute."""
        return interface.resolve(self.namespace, relative) if self.namespace else relative

    def label(self, node):
        return self.namespace or node.get_namespace()

    def drain(self):
        """Take every queued sample into the rings."""
        for name, subscription in self._imu_subscriptions.items():
            stamps, accelerations = [], []
            for data, _ in drain(subscription):
                stamp_ns, acceleration = imu_acceleration(data)
                stamps.append(stamp_ns)
                accelerations.append(acceleration)
            if stamps:
                self.rings[name].extend(np.array(stamps, dtype=np.int64), np.array(accelerations))
        if self._joint_subscription is not None:
            stamps, values = [], []
            for message, _ in drain(self._joint_subscription):
                if message.position and message.velocity:
                    stamps.append(ns_from_stamp(message.header.stamp))
                    values.append((message.position[0], message.velocity[0]))
            if stamps:
                self.shaft.extend(np.array(stamps, dtype=np.int64), np.array(values))

    def resize(self, capacity, joint_capacity):
        for ring in self.rings.values():
            ring.resize(capacity, 3)
        self.shaft.resize(joint_capacity, 2)

    def problem(self, node, stale_timeout):
        """What keeps this machine from giving figures (a sentence), or None."""
        now = time.monotonic()
        for name, ring in self.rings.items():
            topic = interface.resolve(self.label(node), self.topics[name])
            if ring.received == 0:
                return f'no samples on {topic} yet'
            if now - ring.last_receive > stale_timeout:
                return f'stale: no sample on {topic} for {now - ring.last_receive:.1f} s'
        return None

    def figures(self, window_s, harmonics):
        stamps, accelerations = {}, {}
        for name, ring in self.rings.items():
            stamps[name], accelerations[name] = ring.ordered()
        shaft = None
        if self.shaft.size >= 2:
            shaft_stamps, values = self.shaft.ordered()
            shaft = ShaftSeries(stamps_ns=shaft_stamps, angle=values[:, 0], speed=values[:, 1])
        return window_figures(stamps, accelerations, window_s=window_s, harmonics=harmonics,
                              shaft=shaft)


def _value(number):
    return repr(float(number)) if math.isfinite(number) else 'nan'


def metrics_array(result, hardware_id):
    """``monitor/metrics`` of a :class:`vibsep_ros.monitoring.WindowFigures`."""
    machine = result.figures
    common = {'window_end_ns': str(result.end_ns), 'samples': str(result.samples),
              'rate_hz': _value(result.rate), 'speed_source': result.speed_source}
    statuses = []
    for name, point in machine.sensors.items():
        values = {'speed_rpm': _value(point.speed_rpm),
                  **{key: _value(getattr(point, key)) for key in FIGURE_KEYS},
                  'revolutions': str(point.revolutions), **common}
        statuses.append(_status(name, hardware_id, DiagnosticStatus.OK,
                                f'{point.revolutions} revolutions', values))
    spread = {key: _value(machine.spread[key]) for key in FIGURE_KEYS}
    spread.update({f'range/{key}': _value(machine.range[key]) for key in FIGURE_KEYS})
    spread['speed_rpm'] = _value(machine.speed_rpm)
    statuses.append(_status('spread', hardware_id, DiagnosticStatus.OK,
                            '(max - min) / mean across the sensors', {**spread, **common}))
    array = DiagnosticArray(status=statuses)
    array.header.stamp = stamp_from_ns(result.end_ns)
    return array


def _status(name, hardware_id, level, message, values):
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message)
    status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
    return status


class MonitorNode(Node):
    """Operating figures of a machine's sensors at 1 Hz; deviation from the own twin in follow mode."""

    def __init__(self, **kwargs):
        super().__init__(interface.MONITOR_NODE, **kwargs)
        string, double, integer = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                                   ParameterType.PARAMETER_INTEGER)
        fixed = descriptor('Namespace of the machine watched (empty: this twin\'s own). Another '
                           'namespace is follow mode: the own twin\'s figures are compared with it.',
                           string)
        fixed.read_only = True
        self.declare_parameter('source_namespace', '', fixed)
        names = descriptor('Sensors watched: topics sensors/<name>/imu.',
                           ParameterType.PARAMETER_STRING_ARRAY)
        names.read_only = True
        self.declare_parameter('sensor_names', list(interface.DEFAULT_SENSOR_NAMES), names)
        self.declare_parameter('window_s', DEFAULT_WINDOW_S, descriptor(
            'Window of the figures, s of samples (cut to whole revolutions).', double,
            floating=(0.1, 60.0)))
        self.declare_parameter('rate', 1.0, descriptor(
            'Publish rate of the figures, Hz (wall clock).', double, floating=(0.01, 10.0)))
        self.declare_parameter('harmonics', DEFAULT_HARMONICS, descriptor(
            'Shaft orders fitted and integrated.', integer, integer=(1, 10)))
        declare_source_parameters(self)
        for name, default, unit, high in (
                ('stroke_warn_fraction', 0.10, 'of the twin\'s stroke', 10.0),
                ('stroke_error_fraction', 0.20, 'of the twin\'s stroke', 10.0),
                ('angle_warn_deg', 3.0, 'deg of working angle', 90.0),
                ('angle_error_deg', 6.0, 'deg of working angle', 90.0)):
            level = 'WARN' if 'warn' in name else 'ERROR'
            self.declare_parameter(name, default, descriptor(
                f'Follow mode: {level} when measured minus twin exceeds this, {unit}.', double,
                floating=(0.0, high)))

        source = self.get_parameter('source_namespace').value.strip()
        if source:
            try:
                validate_namespace(source)
            except InvalidNamespaceException as error:
                raise ValueError(f'source_namespace: must be an absolute ROS namespace such as /machine '
                                 f'(got {source!r}: {error})'.replace('\n', ' ')) from None
        sensor_names = list(self.get_parameter('sensor_names').value)
        try:
            SensorSet(names=tuple(sensor_names), positions=np.zeros((len(sensor_names), 3)))
        except ParameterError as error:
            raise ValueError(f'sensor_names: {error}') from None
        self._follow = bool(source) and interface.resolve(source, '') != interface.resolve(
            self.get_namespace(), '')
        capacity, joint_capacity = self._capacities()
        use_joints = self.get_parameter('use_joint_states').value
        self._intake = Intake(self)
        self._measured = Source(self, self._intake, source if self._follow else '', sensor_names,
                                capacity, joint_capacity, use_joints)
        self._twin = (Source(self, self._intake, '', sensor_names, capacity, joint_capacity, use_joints)
                      if self._follow else None)
        self._drain_timer = self.create_timer(self.get_parameter('drain_period').value, self._drain,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        qos = interface.METRICS_QOS
        self._metrics_pub = self.create_publisher(DiagnosticArray, interface.MONITOR_METRICS, qos)
        self._twin_pub = (self.create_publisher(DiagnosticArray, interface.MONITOR_TWIN_METRICS, qos)
                          if self._follow else None)
        self._deviation_pub = (self.create_publisher(DiagnosticArray, interface.MONITOR_DEVIATION, qos)
                               if self._follow else None)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, interface.DIAGNOSTICS_QOS)
        self.published = 0  # monitor/metrics messages sent
        self._timer = self.create_timer(1.0 / self.get_parameter('rate').value, self._on_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        watched = self._measured.label(self)
        self.get_logger().info(
            f'watching {len(sensor_names)} sensors of {watched}'
            + (f', compared with this twin ({self.get_namespace()})' if self._follow else ''))

    @property
    def following(self):
        """True in follow mode (watching another machine than the own twin)."""
        return self._follow

    def received(self):
        """Messages received so far: ``{machine namespace: {sensor name or JOINT_STATES: count}}``."""
        sources = [self._measured] + ([self._twin] if self._twin else [])
        return {source.label(self): {**{name: ring.received for name, ring in source.rings.items()},
                                     interface.JOINT_STATES: source.shaft.received}
                for source in sources}

    def _capacities(self):
        samples = self.get_parameter('window_s').value * self.get_parameter('max_sensor_rate').value
        capacity = math.ceil(RING_MARGIN * samples) + 16
        return capacity, math.ceil(JOINT_STATES_PER_SAMPLE * capacity)

    def _on_set_parameters(self, parameters):
        values = {p.name: p.value for p in parameters}
        for name in FIXED_AT_START:
            if name in values:
                return SetParametersResult(successful=False, reason=f'{name}: fixed at start')
        current = lambda name: values.get(name, self.get_parameter(name).value)  # noqa: E731
        for warn, error in (('stroke_warn_fraction', 'stroke_error_fraction'),
                            ('angle_warn_deg', 'angle_error_deg')):
            if current(warn) > current(error):
                return SetParametersResult(
                    successful=False,
                    reason=f'{warn}: must be <= {error} ({current(warn):g} > {current(error):g})')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        names = {p.name for p in parameters}
        if names & {'window_s', 'max_sensor_rate'}:
            for source in (self._measured, self._twin):
                if source is not None:
                    source.resize(*self._capacities())
        if 'rate' in names:
            self._timer.timer_period_ns = round(1e9 / self.get_parameter('rate').value)
        if 'drain_period' in names:
            self._drain_timer.timer_period_ns = round(1e9 * self.get_parameter('drain_period').value)

    def _drain(self):
        for source in (self._measured, self._twin):
            if source is not None:
                source.drain()

    def _compute(self, source):
        """``(WindowFigures or None, problem sentence or None)`` of one machine."""
        problem = source.problem(self, self.get_parameter('stale_timeout').value)
        if problem is not None:
            return None, problem
        try:
            return source.figures(self.get_parameter('window_s').value,
                                  self.get_parameter('harmonics').value), None
        except ValueError as error:
            return None, f'no figures: {error}'

    def _on_tick(self):
        self._drain()  # the figures' window ends at the newest sample
        statuses = []
        measured, problem = self._compute(self._measured)
        if measured is not None:
            self._metrics_pub.publish(metrics_array(measured, self._measured.label(self)))
            self.published += 1
        statuses.append(self._health_status(problem, measured))
        if self._follow:
            twin, twin_problem = self._compute(self._twin)
            if twin is not None:
                self._twin_pub.publish(metrics_array(twin, self._twin.label(self)))
            if measured is not None and twin is not None:
                deviation, status = self._deviation(measured, twin)
                self._deviation_pub.publish(deviation)
                statuses.append(status)
            else:
                statuses.append(_status(
                    self.get_fully_qualified_name() + '/deviation', 'vibsep', DiagnosticStatus.WARN,
                    'no deviation: ' + (twin_problem or problem or 'waiting for figures'), {}))
        self._diag_pub.publish(DiagnosticArray(status=statuses))

    def _health_status(self, problem, result):
        if problem is not None:
            return _status(self.get_fully_qualified_name(), 'vibsep', DiagnosticStatus.WARN, problem,
                           {'source': self._measured.label(self)})
        return _status(self.get_fully_qualified_name(), 'vibsep', DiagnosticStatus.OK,
                       f'figures of {len(result.figures.sensors)} sensors at '
                       f'{result.figures.speed_rpm:.1f} rpm',
                       {'source': self._measured.label(self),
                        'window_end_ns': str(result.end_ns),
                        interface.published_count_key(interface.MONITOR_METRICS): str(self.published)})

    def _deviation(self, measured, twin):
        """``monitor/deviation`` and the /diagnostics status of measured minus twin."""
        limits = {name: self.get_parameter(name).value for name in (
            'stroke_warn_fraction', 'stroke_error_fraction', 'angle_warn_deg', 'angle_error_deg')}
        statuses, worst, worst_reason = [], DiagnosticStatus.OK, 'within the thresholds'
        for name, point in measured.figures.sensors.items():
            reference = twin.figures.sensors[name]
            values = {key: getattr(point, key) - getattr(reference, key) for key in FIGURE_KEYS}
            values['speed_rpm'] = point.speed_rpm - reference.speed_rpm
            values['stroke_fraction'] = (values['stroke_mm'] / reference.stroke_mm
                                         if reference.stroke_mm > 0 else math.nan)
            level, reason = deviation_level(name, values['stroke_fraction'],
                                            values['working_angle_deg'], limits)
            if level > worst:
                worst, worst_reason = level, reason
            statuses.append(_status(name, self._measured.label(self), level, reason or 'ok',
                                    {key: _value(value) for key, value in values.items()}))
        array = DiagnosticArray(status=statuses)
        array.header.stamp = stamp_from_ns(measured.end_ns)
        summary = _status(self.get_fully_qualified_name() + '/deviation', 'vibsep', worst,
                          worst_reason, {'measured': self._measured.label(self),
                                         'twin': self._twin.label(self)})
        return array, summary

    def destroy_node(self):
        self._intake.destroy()
        return super().destroy_node()


def deviation_level(name, stroke_fraction, angle_deg, limits):
    """Level and reason of one sensor's deviation from the twin.

    Parameters
    ----------
    name : str
        Sensor.
    stroke_fraction : float
        (measured - twin) stroke / twin stroke.
    angle_deg : float
        Measured minus twin working angle, deg (NaN where a sensor does not move).
    limits : mapping
        ``stroke_warn_fraction``, ``stroke_error_fraction``, ``angle_warn_deg``, ``angle_error_deg``.

    Returns
    -------
    (int, str or None)
        A ``DiagnosticStatus`` level and the sentence naming the worst exceeded threshold.
    """
    checks = [(abs(stroke_fraction), 'stroke_error_fraction', 'stroke_warn_fraction',
               f'{name} stroke {100 * stroke_fraction:+.1f} % of the twin\'s', 100.0, '%'),
              (abs(angle_deg), 'angle_error_deg', 'angle_warn_deg',
               f'{name} working angle {angle_deg:+.2f} deg from the twin\'s', 1.0, 'deg')]
    level, reason = DiagnosticStatus.OK, None
    for size, error, warn, text, scale, unit in checks:
        if not math.isfinite(size):
            continue
        for key, candidate in ((error, DiagnosticStatus.ERROR), (warn, DiagnosticStatus.WARN)):
            if size > limits[key] and candidate > level:
                level = candidate
                reason = f'{text} (past {LEVEL_NAMES[candidate]} at {scale * limits[key]:g} {unit})'
                break
    return level, reason


def main(args=None):
    """Run the monitor node until interrupted; exit code 2 for a bad configuration."""
    return run(MonitorNode, (ValueError,), args, logger_name=interface.MONITOR_NODE,
               executor_class=EventsExecutor)
