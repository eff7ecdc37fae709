"""Monitor node: the operating figures of a machine's IMUs, live, and a twin's deviation from it.

Subscribes to ``sensors/<name>/imu`` of the machine it watches (parameter
``source_namespace``: empty for its own twin's, or a measured machine's namespace; remapping
works as well) and optionally its ``shafts/joint_states`` (the phase reference), keeps the last
window of samples in preallocated ring buffers and publishes, at ``rate`` Hz, the figures of
:mod:`vibsep_core.figures` on ``monitor/metrics``: a ``diagnostic_msgs/DiagnosticArray``
stamped with the window's last sample, one status per sensor (keys ``speed_rpm`` and
:data:`vibsep_core.figures.FIGURE_KEYS`, values ``repr`` of the float or ``nan``) and one
status ``spread`` (``(max - min) / mean`` across the sensors). The figures come from
:func:`vibsep_ros.analysis.figures.window_figures`, the code ``vibsep monitor BAG`` runs offline.

Follow mode (``source_namespace`` names another machine): the node also computes its own
twin's figures (``monitor/twin_metrics``) and publishes ``monitor/deviation`` (per sensor and
figure, measured minus twin; ``stroke_fraction`` relative to the twin's stroke), with WARN or
ERROR on ``/diagnostics`` once the stroke deviates by ``stroke_warn_fraction`` /
``stroke_error_fraction`` of the twin's or the working angle by ``angle_warn_deg`` /
``angle_error_deg``.

The subscriptions are an :class:`vibsep_ros.common.intake.Intake`: a timer takes what arrived every
``drain_period`` into the rings (the IMU samples read from their serialized form, a few
microseconds each), so 2000 samples a second cost some twenty wake-ups, not 2000 callbacks.

``/diagnostics`` carries the node's state: OK while figures are computed, WARN when a stream
has no samples, has been silent for ``stale_timeout`` s, or its samples give no figures.
"""

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidNamespaceException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.validate_namespace import validate_namespace

from vibsep_core.figures import DEFAULT_HARMONICS, DEFAULT_WINDOW_S, FIGURE_KEYS
from vibsep_core.params import ParameterError
from vibsep_core.sensors import SensorSet
from vibsep_ros import interface
from vibsep_ros.common.intake import Intake
from vibsep_ros.common.runtime import descriptor, run
from vibsep_ros.common.sources import (
    JOINT_STATES_PER_SAMPLE,
    RING_MARGIN,
    Source,
    declare_source_parameters,
)
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import stamp_from_ns

LEVEL_NAMES = {DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN',
               DiagnosticStatus.ERROR: 'ERROR'}
# Parameters read once at start: they choose the subscriptions.
FIXED_AT_START = ('source_namespace', 'sensor_names')
def _value(number):
    return repr(float(number)) if math.isfinite(number) else 'nan'


def metrics_array(result, hardware_id):
    """``monitor/metrics`` of a :class:`vibsep_ros.analysis.figures.WindowFigures`."""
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
        qos = profiles.METRICS_QOS
        self._metrics_pub = self.create_publisher(DiagnosticArray, interface.MONITOR_METRICS, qos)
        self._twin_pub = (self.create_publisher(DiagnosticArray, interface.MONITOR_TWIN_METRICS, qos)
                          if self._follow else None)
        self._deviation_pub = (self.create_publisher(DiagnosticArray, interface.MONITOR_DEVIATION, qos)
                               if self._follow else None)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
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
