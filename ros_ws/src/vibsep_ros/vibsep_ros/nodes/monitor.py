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

The machine's specification (the ``spec:`` section of ``params_file``, :mod:`vibsep_core.spec`)
adds to each sensor's status ``nominal/<figure>``, ``deviation/<figure>``,
``deviation_pct/<figure>`` and ``level/<figure>``, sets the status' level to the worst, and a
``/diagnostics`` status ``<node>/spec`` says WARN or ERROR outside the tolerances, naming the
sensor, figure, value, nominal and deviation.

Self-synchronised exciters (both shafts in ``shafts/joint_states``, not geared): a status
``exciters`` with the phase difference, its drift, the turns slipped, both shaft speeds and the
working angle the phase implies (:mod:`vibsep_ros.analysis.exciters`), and a ``/diagnostics``
status ``<node>/exciters``: WARN when the exciters lose step (``|drift|`` above
``phase_drift_warn_rad_s`` or a whole turn slipped in the window), OK while locked.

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

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    DiagnosticArray,
    DiagnosticStatus,
)
from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]  # no py.typed
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidNamespaceException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.validate_namespace import validate_namespace

from vibsep_core import spec
from vibsep_core.figures import DEFAULT_HARMONICS, DEFAULT_WINDOW_S, FIGURE_KEYS
from vibsep_core.params import ParameterError, load_params
from vibsep_core.sensors import SensorSet
from vibsep_ros import interface
from vibsep_ros.analysis.exciters import (
    PHASE_DRIFT_WARN_RAD_S,
    ImpliedStroke,
    exciter_phase,
    phase_values,
)
from vibsep_ros.analysis.figures import WindowFigures, spec_deviations, spec_values, worst_deviation
from vibsep_ros.common import status
from vibsep_ros.common.intake import Intake
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.sources import (
    JOINT_STATES_PER_SAMPLE,
    RING_MARGIN,
    Source,
    declare_source_parameters,
)
from vibsep_ros.interface import profiles

# Follow mode's thresholds: (parameter, default, unit, highest value).
_THRESHOLDS = (('stroke_warn_fraction', 0.10, 'of the twin\'s stroke', 10.0),
               ('stroke_error_fraction', 0.20, 'of the twin\'s stroke', 10.0),
               ('angle_warn_deg', 3.0, 'deg of working angle', 90.0),
               ('angle_error_deg', 6.0, 'deg of working angle', 90.0))
#: The monitor's parameters (besides its sources', :func:`declare_source_parameters`).
PARAMETERS = (
    ParameterSpec('source_namespace', '', 'Namespace of the machine watched (empty: this twin\'s '
                  'own). Another namespace is follow mode: the own twin\'s figures are compared '
                  'with it.', read_only=True),
    ParameterSpec('sensor_names', list(interface.DEFAULT_SENSOR_NAMES),
                  'Sensors watched: topics sensors/<name>/imu.', read_only=True),
    ParameterSpec('params_file', '', 'vibsep_core parameter YAML of the machine watched (empty: the '
                  'shipped defaults): its spec: section is the specification the figures are '
                  'compared with, its machine gives the working angle of the exciters\' phase.',
                  read_only=True),
    ParameterSpec('phase_drift_warn_rad_s', PHASE_DRIFT_WARN_RAD_S, 'Self-synchronised exciters: WARN '
                  '(losing step) when the phase difference drifts faster than this, rad/s.',
                  floating=(0.0, 100.0)),
    ParameterSpec('window_s', DEFAULT_WINDOW_S,
                  'Window of the figures, s of samples (cut to whole revolutions).',
                  floating=(0.1, 60.0)),
    ParameterSpec('rate', 1.0, 'Publish rate of the figures, Hz (wall clock).',
                  floating=(0.01, 10.0)),
    ParameterSpec('harmonics', DEFAULT_HARMONICS, 'Shaft orders fitted and integrated.',
                  integer=(1, 10)),
    *(ParameterSpec(name, default, f'Follow mode: {"WARN" if "warn" in name else "ERROR"} when '
                    f'measured minus twin exceeds this, {unit}.', floating=(0.0, high))
      for name, default, unit, high in _THRESHOLDS),
)
# Parameters read once at start: they choose the subscriptions.
FIXED_AT_START = ('source_namespace', 'sensor_names', 'params_file')
# (WARN, ERROR) pairs of follow mode's thresholds: a WARN above its ERROR is refused.
_THRESHOLD_PAIRS = (('stroke_warn_fraction', 'stroke_error_fraction'),
                    ('angle_warn_deg', 'angle_error_deg'))


def _value(number: float) -> str:
    return repr(float(number)) if math.isfinite(number) else 'nan'


def _text(value: float | str | bool) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    return value if isinstance(value, str) else _value(value)


def metrics_array(result: WindowFigures, hardware_id: str, *,
                  deviations: Mapping[str, Mapping[str, spec.Deviation]] | None = None,
                  exciters: tuple[Mapping[str, float | bool], str] | None = None) -> DiagnosticArray:
    """``monitor/metrics`` of a :class:`vibsep_ros.analysis.figures.WindowFigures`.

    Parameters
    ----------
    result : WindowFigures
        One machine's figures of one window.
    hardware_id : str
        The machine (its namespace), each status' ``hardware_id``.
    deviations : mapping, optional
        Sensor -> figure -> deviation from the specification
        (:func:`vibsep_ros.analysis.figures.spec_deviations`): added to the sensors' statuses.
    exciters : (mapping, str), optional
        The exciters' :func:`vibsep_ros.analysis.exciters.phase_values` and their sentence: a
        status ``exciters``, WARN when not ``locked``.

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticArray
        Stamped with the window's end; one status per sensor, one ``spread`` and, with
        ``exciters``, one ``exciters``.
    """
    machine = result.figures
    common = {'window_end_ns': str(result.end_ns), 'samples': str(result.samples),
              'rate_hz': _value(result.rate), 'speed_source': result.speed_source}
    statuses = []
    for name, point in machine.sensors.items():
        values = {'speed_rpm': _value(point.speed_rpm),
                  **{key: _value(getattr(point, key)) for key in FIGURE_KEYS},
                  'revolutions': str(point.revolutions), **common}
        level, message = status.OK, f'{point.revolutions} revolutions'
        found = (deviations or {}).get(name, {})
        values.update({key: _text(value) for key, value in spec_values(found).items()})
        worst = spec.worst(found)
        if worst is not None and worst.level > spec.Level.OK:
            level, message = bytes([worst.level]), worst.reason
        statuses.append(status.status(name, level, message, values, hardware_id=hardware_id))
    spread = {key: _value(machine.spread[key]) for key in FIGURE_KEYS}
    spread.update({f'range/{key}': _value(machine.range[key]) for key in FIGURE_KEYS})
    spread['speed_rpm'] = _value(machine.speed_rpm)
    statuses.append(status.status('spread', status.OK, '(max - min) / mean across the sensors',
                                  {**spread, **common}, hardware_id=hardware_id))
    if exciters is not None:
        phase, sentence = exciters
        statuses.append(status.status('exciters', status.OK if phase['locked'] else status.WARN, sentence,
                                      {**{key: _text(value) for key, value in phase.items()}, **common},
                                      hardware_id=hardware_id))
    return status.status_array(statuses, result.end_ns)


@dataclasses.dataclass(frozen=True)
class _OwnTwin:
    """Follow mode's side of the node: the own twin's streams and what is compared with them."""

    source: Source
    metrics: Publisher  # monitor/twin_metrics
    deviation: Publisher  # monitor/deviation


class MonitorNode(Node):
    """Operating figures of a machine's sensors at 1 Hz; deviation from the own twin in follow mode."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(interface.MONITOR_NODE, **kwargs)
        declare_parameters(self, PARAMETERS)
        declare_source_parameters(self)
        source, sensor_names = self._source_namespace(), self._sensor_names()
        follow = bool(source) and interface.resolve(source, '') != interface.resolve(
            self.get_namespace(), '')
        params_file = self.get_parameter('params_file').value.strip() or None
        try:
            self._spec = spec.load_spec(params_file)
            self._implied = ImpliedStroke(load_params(params_file))
        except ParameterError as error:
            raise ValueError(f'params_file: {error}') from None
        self._intake = Intake(self)
        self._measured = self._source(source if follow else '', sensor_names)
        self._own = self._own_twin(sensor_names) if follow else None
        self._metrics_pub = self.create_publisher(
            DiagnosticArray, interface.MONITOR_METRICS, profiles.METRICS_QOS)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        self.published = 0  # monitor/metrics messages sent
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._drain_timer = self.create_timer(self.get_parameter('drain_period').value, self._drain,
                                              clock=steady)
        self._timer = self.create_timer(1.0 / self.get_parameter('rate').value, self._on_tick,
                                        clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.get_logger().info(
            f'watching {len(sensor_names)} sensors of {self._measured.label(self)}'
            + (f', compared with this twin ({self.get_namespace()})' if follow else '')
            + ('' if self._spec is None else f', against the specification of {", ".join(self._spec.keys)}'))

    def _source_namespace(self) -> str:
        """``source_namespace``, checked: empty or an absolute namespace."""
        source = self.get_parameter('source_namespace').value.strip()
        if source:
            try:
                validate_namespace(source)
            except InvalidNamespaceException as error:
                raise ValueError(f'source_namespace: must be an absolute ROS namespace such as /machine '
                                 f'(got {source!r}: {error})'.replace('\n', ' ')) from None
        return source

    def _sensor_names(self) -> list[str]:
        """``sensor_names``, checked as a sensor set's names."""
        sensor_names = list(self.get_parameter('sensor_names').value)
        try:
            SensorSet(names=tuple(sensor_names), positions=np.zeros((len(sensor_names), 3)))
        except ParameterError as error:
            raise ValueError(f'sensor_names: {error}') from None
        return sensor_names

    def _source(self, namespace: str, sensor_names: Sequence[str]) -> Source:
        """The streams of the machine in ``namespace`` ('' for the own), subscribed on the intake."""
        capacity, joint_capacity = self._capacities()
        return Source(self, self._intake, namespace, sensor_names, capacity, joint_capacity,
                      self.get_parameter('use_joint_states').value)

    def _own_twin(self, sensor_names: Sequence[str]) -> _OwnTwin:
        qos = profiles.METRICS_QOS
        return _OwnTwin(source=self._source('', sensor_names),
                        metrics=self.create_publisher(DiagnosticArray, interface.MONITOR_TWIN_METRICS, qos),
                        deviation=self.create_publisher(DiagnosticArray, interface.MONITOR_DEVIATION, qos))

    @property
    def following(self) -> bool:
        """True in follow mode (watching another machine than the own twin)."""
        return self._own is not None

    def _sources(self) -> list[Source]:
        return [self._measured] + ([self._own.source] if self._own is not None else [])

    def received(self) -> dict[str, dict[str, int]]:
        """Messages received so far: ``{machine namespace: {sensor name or JOINT_STATES: count}}``."""
        return {source.label(self): {**{name: ring.received for name, ring in source.rings.items()},
                                     interface.JOINT_STATES: source.shaft.received}
                for source in self._sources()}

    def _capacities(self) -> tuple[int, int]:
        samples = self.get_parameter('window_s').value * self.get_parameter('max_sensor_rate').value
        capacity = math.ceil(RING_MARGIN * samples) + 16
        return capacity, math.ceil(JOINT_STATES_PER_SAMPLE * capacity)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        for name in FIXED_AT_START:
            if name in values:
                return SetParametersResult(successful=False, reason=f'{name}: fixed at start')

        def current(name: str) -> float:
            return values.get(name, self.get_parameter(name).value)

        for warn, error in _THRESHOLD_PAIRS:
            if current(warn) > current(error):
                return SetParametersResult(
                    successful=False,
                    reason=f'{warn}: must be <= {error} ({current(warn):g} > {current(error):g})')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters}
        if names & {'window_s', 'max_sensor_rate'}:
            for source in self._sources():
                source.resize(*self._capacities())
        if 'rate' in names:
            self._timer.timer_period_ns = round(1e9 / self.get_parameter('rate').value)
        if 'drain_period' in names:
            self._drain_timer.timer_period_ns = round(1e9 * self.get_parameter('drain_period').value)

    def _drain(self) -> None:
        for source in self._sources():
            source.drain()

    def _compute(self, source: Source) -> WindowFigures | str:
        """The figures of one machine, or the sentence saying why there are none."""
        problem = source.problem(self, self.get_parameter('stale_timeout').value)
        if problem is not None:
            return problem
        try:
            return source.figures(self.get_parameter('window_s').value,
                                  self.get_parameter('harmonics').value)
        except ValueError as error:
            return f'no figures: {error}'

    def _on_tick(self) -> None:
        self._drain()  # the figures' window ends at the newest sample
        measured = self._compute(self._measured)
        exciters = self._exciters(None if isinstance(measured, str) else measured.end_ns)
        statuses = [self._health_status(measured)]
        if not isinstance(measured, str):
            deviations = None if self._spec is None else spec_deviations(self._spec, measured.figures)
            self._metrics_pub.publish(metrics_array(measured, self._measured.label(self),
                                                    deviations=deviations, exciters=exciters))
            self.published += 1
            if deviations is not None:
                statuses.append(self._spec_status(deviations))
        if exciters is not None:
            statuses.append(status.status(self.get_fully_qualified_name() + '/exciters',
                                          status.OK if exciters[0]['locked'] else status.WARN, exciters[1],
                                          {key: _text(value) for key, value in exciters[0].items()}))
        if self._own is not None:
            statuses.append(self._follow_status(self._own, measured))
        self._diag_pub.publish(status.status_array(statuses))

    def _exciters(self, end_ns: int | None) -> tuple[dict[str, float | bool], str] | None:
        """The exciters' phase values and sentence over the window ending at ``end_ns`` (default
        the newest joint state); None for a geared machine or without shaft 2."""
        shaft = self._measured.shaft_series()
        phase = None if shaft is None else exciter_phase(shaft, self.get_parameter('window_s').value, end_ns)
        if phase is None:
            return None
        limit = self.get_parameter('phase_drift_warn_rad_s').value
        return phase_values(phase, self._implied, limit), phase.status(limit)[1]

    def _spec_status(self, deviations: Mapping[str, Mapping[str, spec.Deviation]]) -> DiagnosticStatus:
        """The ``/diagnostics`` status of the figures against the specification: the worst one."""
        worst = worst_deviation(deviations)
        name = self.get_fully_qualified_name() + '/spec'
        if worst is None or worst.level == spec.Level.OK:
            return status.status(name, status.OK, 'every figure within the specification\'s tolerances',
                                 {'source': self._measured.label(self)})
        sensor = next(sensor for sensor, items in deviations.items() if items.get(worst.key) is worst)
        return status.status(name, bytes([worst.level]), worst.reason,
                             {'source': self._measured.label(self), 'sensor': sensor, 'figure': worst.key,
                              'value': _value(worst.value), 'nominal': _value(worst.nominal),
                              'deviation_pct': _value(worst.deviation_pct)})

    def _follow_status(self, own: _OwnTwin, measured: WindowFigures | str) -> DiagnosticStatus:
        """Publish the own twin's figures and the deviation; the deviation's status."""
        twin = self._compute(own.source)
        if not isinstance(twin, str):
            own.metrics.publish(metrics_array(twin, own.source.label(self)))
        if isinstance(twin, str) or isinstance(measured, str):
            problem = twin if isinstance(twin, str) else measured
            return status.status(self.get_fully_qualified_name() + '/deviation', status.WARN,
                                 f'no deviation: {problem}')
        deviation, summary = self._deviation(measured, twin, own.source)
        own.deviation.publish(deviation)
        return summary

    def _health_status(self, result: WindowFigures | str) -> DiagnosticStatus:
        source = self._measured.label(self)
        if isinstance(result, str):
            return status.status(self.get_fully_qualified_name(), status.WARN, result,
                                 {'source': source})
        return status.status(
            self.get_fully_qualified_name(), status.OK,
            f'figures of {len(result.figures.sensors)} sensors at {result.figures.speed_rpm:.1f} rpm',
            {'source': source, 'window_end_ns': str(result.end_ns),
             interface.published_count_key(interface.MONITOR_METRICS): str(self.published)})

    def _deviation(self, measured: WindowFigures, twin: WindowFigures,
                   twin_source: Source) -> tuple[DiagnosticArray, DiagnosticStatus]:
        """``monitor/deviation`` and the /diagnostics status of measured minus twin."""
        limits = {name: self.get_parameter(name).value for name, *_ in _THRESHOLDS}
        statuses, worst, worst_reason = [], status.OK, 'within the thresholds'
        for name, point in measured.figures.sensors.items():
            reference = twin.figures.sensors[name]
            values = {key: getattr(point, key) - getattr(reference, key) for key in FIGURE_KEYS}
            values['speed_rpm'] = point.speed_rpm - reference.speed_rpm
            values['stroke_fraction'] = (values['stroke_mm'] / reference.stroke_mm
                                         if reference.stroke_mm > 0 else math.nan)
            level, reason = deviation_level(name, values['stroke_fraction'],
                                            values['working_angle_deg'], limits)
            if level > worst:
                worst, worst_reason = level, reason or worst_reason
            statuses.append(status.status(name, level, reason or 'ok',
                                          {key: _value(value) for key, value in values.items()},
                                          hardware_id=self._measured.label(self)))
        summary = status.status(self.get_fully_qualified_name() + '/deviation', worst, worst_reason,
                                {'measured': self._measured.label(self),
                                 'twin': twin_source.label(self)})
        return status.status_array(statuses, measured.end_ns), summary

    def destroy_node(self) -> None:
        self._intake.destroy()
        super().destroy_node()


def deviation_level(name: str, stroke_fraction: float, angle_deg: float,
                    limits: Mapping[str, float]) -> tuple[bytes, str | None]:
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
    (bytes, str or None)
        A ``DiagnosticStatus`` level and the sentence naming the worst exceeded threshold.
    """
    checks = [(abs(stroke_fraction), 'stroke_error_fraction', 'stroke_warn_fraction',
               f'{name} stroke {100 * stroke_fraction:+.1f} % of the twin\'s', 100.0, '%'),
              (abs(angle_deg), 'angle_error_deg', 'angle_warn_deg',
               f'{name} working angle {angle_deg:+.2f} deg from the twin\'s', 1.0, 'deg')]
    level, reason = status.OK, None
    for size, error, warn, text, scale, unit in checks:
        if not math.isfinite(size):
            continue
        for key, candidate in ((error, status.ERROR), (warn, status.WARN)):
            if size > limits[key] and candidate > level:
                level = candidate
                reason = f'{text} (past {status.LEVEL_NAMES[candidate]} at {scale * limits[key]:g} {unit})'
                break
    return level, reason


def main(args: list[str] | None = None) -> int:
    """Run the monitor node until interrupted; the process exit code
    (:data:`vibsep_ros.common.runtime.EXIT_BAD_CONFIGURATION` for a bad configuration)."""
    return run(MonitorNode, (ValueError,), args, logger_name=interface.MONITOR_NODE,
               executor_class=EventsExecutor)
