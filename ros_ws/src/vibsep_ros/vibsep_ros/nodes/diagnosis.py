"""Diagnosis node: which spring is weakening, which exciter is off, re-estimated live.

Subscribes to the four ``sensors/corner_<i>/imu`` of the machine it watches (its own twin's, or
a measured machine's by remapping) and ``shafts/joint_states`` (the phase reference), keeps the
last ``window_s`` of samples in ring buffers and, every ``period_s`` (wall clock; the first after
a random fraction of it, so that the twins of a fleet, started together, do not all estimate at
the same moment and starve each other's physics), estimates the
spring stiffness and unbalance factors against the nominal machine (``params_file`` and
``nominal_overrides``) with :func:`vibsep_ros.analysis.health.window_diagnosis` — the code ``vibsep
diagnose BAG`` runs offline.

The subscriptions are an :class:`vibsep_ros.common.intake.Intake` drained into the rings by a timer
every ``drain_period`` (as the monitor's). The estimate (up to about a second) runs on a worker
thread, off the executor: the drain timer keeps taking samples into the rings meanwhile (the
estimate works on copies taken at the tick). The worker publishes
``monitor/health`` (``diagnostic_msgs/DiagnosticArray``: one status per spring and shaft with
``factor``, ``std`` and ``observable``, one ``findings`` status with ``residual``,
``chi_square``, ``explained``, ``material_mass_kg`` (and its std) and ``phase_difference_rad``)
and the node's ``/diagnostics`` status: WARN "the model does not explain these data ..." when
the fit's residual is above the error model's, ERROR when an observable spring factor is below
``spring_error``, WARN below ``spring_warn``, on an overload (material on the deck, or data
that material and weaker exciters explain alike) or when the
unbalance factors differ by more than ``unbalance_warn`` of their mean, otherwise OK; WARN while
a stream is missing or stale. With ``drive: self_synchronised`` in the nominal machine the
exciters' phase difference is estimated with the faults.
"""

import concurrent.futures
import math
import random
import threading
from typing import Any

import numpy as np
from diagnostic_msgs.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    DiagnosticArray,
    DiagnosticStatus,
)
from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]  # no py.typed
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from vibsep_core.diagnosis import MIN_WINDOW_S, Diagnosis, DiagnosisError, Thresholds
from vibsep_core.names import SPRING_ERROR, SPRING_WARN, UNBALANCE_WARN
from vibsep_core.params import load_params, parse_assignment
from vibsep_ros import interface
from vibsep_ros.analysis.figures import SensorDataError, ShaftSeries
from vibsep_ros.analysis.health import HealthLimits, health_level, since_reference, window_diagnosis
from vibsep_ros.common import status
from vibsep_ros.common.intake import Intake
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.sources import JOINT_STATES_PER_SAMPLE, RING_MARGIN, Source, declare_source_parameters
from vibsep_ros.interface import profiles

#: The diagnosis' parameters (besides its source's, :func:`declare_source_parameters`).
PARAMETERS = (
    ParameterSpec('params_file', '', 'YAML parameter file of the nominal machine (empty: the '
                  'shipped defaults).', read_only=True),
    ParameterSpec('nominal_overrides', [''], 'KEY=VALUE overrides of the nominal machine (SI; '
                  'vectors as a,b,c).', read_only=True),
    ParameterSpec('window_s', MIN_WINDOW_S, 'Window of each estimate, s of samples (steady '
                  'running).', floating=(MIN_WINDOW_S, 120.0), read_only=True),
    ParameterSpec('period_s', 10.0, 'Wall-clock s between estimates.', floating=(1.0, 3600.0)),
    ParameterSpec('spring_warn', SPRING_WARN, 'WARN when a spring stiffness factor is below this.',
                  floating=(0.0, 1.0)),
    ParameterSpec('spring_error', SPRING_ERROR, 'ERROR when a spring stiffness factor is below '
                  'this (<= spring_warn).', floating=(0.0, 1.0)),
    ParameterSpec('unbalance_warn', UNBALANCE_WARN, 'WARN when the unbalance factors differ by '
                  'more than this fraction of their mean.', floating=(0.0, 10.0)),
)
FIXED_AT_START = ('params_file', 'nominal_overrides', 'window_s', 'max_sensor_rate', 'use_joint_states')


def _factors(values: np.ndarray, stds: np.ndarray, prefix: str, observable: np.ndarray,
             message: str) -> list[DiagnosticStatus]:
    """One ``monitor/health`` status per factor: ``<prefix>_<i>`` with factor, std, observable."""
    return [status.status(f'{prefix}_{i + 1}', status.OK, message,
                          {'factor': repr(float(value)), 'std': repr(float(std)),
                           'observable': str(bool(seen)).lower()})
            for i, (value, std, seen) in enumerate(zip(values, stds, observable, strict=True))]


def health_array(result: Diagnosis, end_ns: int) -> DiagnosticArray:
    """``monitor/health`` of a :class:`vibsep_core.diagnosis.Diagnosis`.

    Parameters
    ----------
    result : vibsep_core.diagnosis.Diagnosis
    end_ns : int
        Stamp of the window's end, ns: the array's stamp.

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticArray
        ``spring_1`` .. ``spring_4``, ``shaft_1``, ``shaft_2`` and ``findings``.
    """
    statuses = [
        *_factors(result.spring_stiffness_factors, result.spring_stiffness_factors_std, 'spring',
                  result.observable[:4], 'stiffness factor'),
        *_factors(result.unbalance_factors, result.unbalance_factors_std, 'shaft',
                  result.observable[4:], 'unbalance factor'),
        status.status('findings', status.OK, '; '.join(result.findings),
                      {'speed_rad_s': repr(result.speed_rad_s), 'residual': repr(result.residual),
                       'chi_square': repr(result.chi_square), 'explained': str(result.explained).lower(),
                       'material_mass_kg': repr(result.material_mass_kg),
                       'material_mass_kg_std': repr(result.material_mass_kg_std),
                       'phase_difference_rad': repr(result.phase_difference_rad),
                       'window_end_ns': str(end_ns),
                       **{f'finding_{k + 1}': text for k, text in enumerate(result.findings)}})]
    return status.status_array(statuses, end_ns)


def _estimate_values(result: Diagnosis) -> dict[str, str]:
    """The ``/diagnostics`` key-values of a diagnosis: each factor with its std, the findings."""
    values = {f'spring_{i + 1}': f'{v:.4f} +- {s:.4f}' for i, (v, s) in enumerate(
        zip(result.spring_stiffness_factors, result.spring_stiffness_factors_std, strict=True))}
    values.update({f'shaft_{j + 1}': f'{v:.4f} +- {s:.4f}' for j, (v, s) in enumerate(
        zip(result.unbalance_factors, result.unbalance_factors_std, strict=True))})
    values['material_mass_kg'] = f'{result.material_mass_kg:.3f} +- {result.material_mass_kg_std:.3f}'
    values['explained'] = str(result.explained).lower()
    values['findings'] = '; '.join(result.findings)
    return values


class DiagnosisNode(Node):
    """Spring and unbalance factors of a machine every ``period_s``, with health on /diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(interface.DIAGNOSIS_NODE, **kwargs)
        declare_parameters(self, PARAMETERS)
        declare_source_parameters(self)
        overrides = [text for text in self.get_parameter('nominal_overrides').value if text.strip()]
        self._params = load_params(self.get_parameter('params_file').value or None,
                                   dict(parse_assignment(text) for text in overrides))
        self._intake = Intake(self)
        self._source = self._subscribe()
        self._health_pub = self.create_publisher(DiagnosticArray, interface.MONITOR_HEALTH,
                                                 profiles.METRICS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, interface.DIAGNOSTICS,
                                               profiles.DIAGNOSTICS_QOS)
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix='diagnosis')
        self._busy = threading.Lock()
        self.estimates = 0  # diagnoses published on monitor/health
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._drain_timer = self.create_timer(self.get_parameter('drain_period').value, self._source.drain,
                                              clock=steady)
        # The first period is a random fraction (a phase), then the period itself (_on_tick):
        # five twins' estimates at one moment lagged their physics by 50-110 ms.
        self._phased = False
        self._timer = self.create_timer(random.uniform(0.05, 1.0) * self.get_parameter('period_s').value,
                                        self._on_tick, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.get_logger().info(f'diagnosing {", ".join(interface.DEFAULT_SENSOR_NAMES)} every '
                               f'{self.get_parameter("period_s").value:g} s over '
                               f'{self.get_parameter("window_s").value:g} s')

    def _subscribe(self) -> Source:
        """The four corner sensors' streams and the joint states, rings a window long."""
        samples = self.get_parameter('window_s').value * self.get_parameter('max_sensor_rate').value
        capacity = math.ceil(RING_MARGIN * samples) + 16
        return Source(self, self._intake, '', list(interface.DEFAULT_SENSOR_NAMES), capacity,
                      math.ceil(JOINT_STATES_PER_SAMPLE * capacity),
                      self.get_parameter('use_joint_states').value)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        for name in FIXED_AT_START:
            if name in values:
                return SetParametersResult(successful=False, reason=f'{name}: fixed at start')
        warn = values.get('spring_warn', self.get_parameter('spring_warn').value)
        error = values.get('spring_error', self.get_parameter('spring_error').value)
        if error > warn:
            return SetParametersResult(successful=False,
                                       reason=f'spring_error: must be <= spring_warn ({error:g} > {warn:g})')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters}
        if 'period_s' in names:
            self._timer.timer_period_ns = round(1e9 * self.get_parameter('period_s').value)
        if 'drain_period' in names:
            self._drain_timer.timer_period_ns = round(1e9 * self.get_parameter('drain_period').value)

    def _on_tick(self) -> None:
        """Snapshot the rings (fast, on the executor) and hand the estimate to the worker."""
        if not self._phased:  # the phase has passed: every period_s from now on
            self._phased = True
            self._timer.timer_period_ns = round(1e9 * self.get_parameter('period_s').value)
            self._timer.reset()
        self._source.drain()
        problem = self._source.problem(self, self.get_parameter('stale_timeout').value)
        if problem is not None:
            self._publish_status(status.WARN, problem)
            return
        if not self._busy.acquire(blocking=False):
            self.get_logger().warning('the previous estimate is still running; skipping this one')
            return
        stamps, accelerations = {}, {}
        for name, ring in self._source.rings.items():
            stamps[name], accelerations[name] = ring.ordered()
        shaft = None
        if self._source.shaft.size >= 2:
            shaft_stamps, values = self._source.shaft.ordered()
            shaft = ShaftSeries(stamps_ns=shaft_stamps, angle=values[:, 0], speed=values[:, 1])
            stamps, accelerations = since_reference(stamps, accelerations, shaft)
        limits = HealthLimits(*(self.get_parameter(name).value
                                for name in ('spring_warn', 'spring_error', 'unbalance_warn')))
        future = self._worker.submit(self._estimate, stamps, accelerations, shaft,
                                     self.get_parameter('window_s').value, limits)
        future.add_done_callback(lambda _: self._busy.release())

    def _estimate(self, stamps: dict[str, np.ndarray], accelerations: dict[str, np.ndarray],
                  shaft: ShaftSeries | None, window_s: float, limits: HealthLimits) -> None:
        """On the worker thread: diagnose and publish (rclpy publishers are thread-safe)."""
        try:
            result = window_diagnosis(stamps, accelerations, self._params, shaft=shaft, window_s=window_s,
                                      thresholds=Thresholds())
        except (SensorDataError, DiagnosisError) as error:
            self._publish_status(status.OK, f'no diagnosis: {error}')
            return
        end_ns = min(int(series[-1]) for series in stamps.values())
        self._health_pub.publish(health_array(result, end_ns))
        self.estimates += 1
        level, reason = health_level(result, limits)
        self._publish_status(level, reason, {
            **_estimate_values(result),
            interface.published_count_key(interface.MONITOR_HEALTH): str(self.estimates)})

    def _publish_status(self, level: bytes, message: str, values: dict[str, str] | None = None) -> None:
        self._diag_pub.publish(status.status_array([
            status.status(self.get_fully_qualified_name(), level, message, values)]))

    def destroy_node(self) -> None:
        self._worker.shutdown(wait=True)
        self._intake.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the diagnosis node until interrupted; the process exit code
    (:data:`vibsep_ros.common.runtime.EXIT_BAD_CONFIGURATION` for a bad configuration)."""
    return run(DiagnosisNode, (ValueError,), args, logger_name=interface.DIAGNOSIS_NODE,
               executor_class=EventsExecutor)
