"""Visualizer node: the live twin in Rerun (3D scene, figures, time series, spectrum).

The views are those of :mod:`vibsep_ros.viz.scene`, the same ones ``vibsep rerun BAG``
writes offline. Sinks (parameter ``sink``, :mod:`vibsep_ros.viz.sink`): ``file`` (default,
headless: the ``.rrd`` at ``output``), ``spawn`` (start a native viewer), ``connect`` (a
running viewer at ``connect_url``), ``serve`` (gRPC server plus the web viewer on
``web_port``, listening on ``bind``, 127.0.0.1 unless told otherwise).

The subscriptions are an :class:`vibsep_ros.common.intake.Intake`: a timer takes what arrived every
``drain_period`` and the scene sends each ``batch_period`` of simulation time as columns,
instead of one executor wake-up and a dozen ``log`` calls per message. The 3D scene is drawn
every ``scene_period`` (50 Hz), the plots keep every sample. Besides the twin's state it shows
the monitor's ``monitor/metrics`` (each sensor's operating figures, against the machine's
specification when ``params_file`` has a ``spec:`` section or the monitor reports one) and the
diagnosis node's ``monitor/health`` (the springs coloured by their stiffness factor), when those
nodes run.

Every ``diagnostics_period`` it reports on ``/diagnostics`` how many messages of each topic it
has shown (``shown/<topic>``) and the simulation time shown last: whether the viewer gets the
twin's data, which a subscription alone does not tell (matching with each publisher can lag
behind it).
"""

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # type: ignore[import-untyped]  # rosidl-generated
from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]  # no py.typed
from rclpy.node import Node
from rclpy.parameter import Parameter

from vibsep_core.params import ParameterError, load_params
from vibsep_core.spec import load_spec
from vibsep_ros import interface
from vibsep_ros.common import cdr, shedding, status
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.local_bus import LocalReader
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.sources import read_joint_state
from vibsep_ros.interface import profiles
from vibsep_ros.viz.scene import SPECTRUM_COORDINATES, SeparatorScene, log_message
from vibsep_ros.viz.sink import (
    SINKS,
    RrdSegments,
    live_recording,
    open_sink,
    stop_server,
    unused_path,
)

NODE_NAME = 'visualizer'
#: The visualizer's parameters.
PARAMETERS = (
    ParameterSpec('sink', 'file', 'where the recording goes: ' + ', '.join(SINKS),
                  constraints=str(SINKS)),
    ParameterSpec('output', 'vibsep.rrd', '.rrd file written by the file sink (one already there '
                  'is kept: the recording goes to <stem>.1.rrd ..., or its segments continue the '
                  'numbering)'),
    ParameterSpec('connect_url', 'rerun+http://127.0.0.1:9876/proxy',
                  'gRPC URL of a running viewer (connect sink)'),
    ParameterSpec('grpc_port', 9876, 'gRPC port of the serve sink', integer=(1024, 65535)),
    ParameterSpec('web_port', 9090, 'HTTP port of the web viewer (serve sink, localhost)',
                  integer=(1024, 65535)),
    ParameterSpec('bind', '127.0.0.1', 'address the serve sink listens on (0.0.0.0: every network)'),
    ParameterSpec('record_namespace', '', 'twin namespace shown (empty: the node\'s own, or '
                  f'{interface.DEFAULT_NAMESPACE} in the root namespace)'),
    ParameterSpec('params_file', '', 'model parameter YAML for the geometry and, in its spec: '
                  'section, the specification the figures are shown against (empty: shipped '
                  'defaults, no spec: the nominal the monitor reports, if any)'),
    ParameterSpec('motion_scale', 20.0, 'magnification of the frame motion in the 3D view',
                  floating=(0.1, 1000.0)),
    ParameterSpec('trail_length', 60, 'past positions shown per sifting point', integer=(1, 1000)),
    ParameterSpec('spectrum_coordinate', 'auto', 'frame coordinate whose amplitude spectrum is shown '
                  '(auto: the one that moves most at the spring points)',
                  constraints=str(SPECTRUM_COORDINATES)),
    ParameterSpec('spectrum_window', 2.0, 's of simulation time analysed by the spectrum',
                  floating=(0.1, 60.0)),
    ParameterSpec('segment_duration', 0.0, 'wall-clock s per .rrd segment of the file sink (<output '
                  'stem>_0000.rrd ...; 0: one file)', floating=(0.0, 1e6)),
    ParameterSpec('retain_bytes', 0, 'bytes the .rrd segments may hold: the oldest are deleted '
                  'beyond (0: no limit; needs segment_duration)', integer=(0, 2**62)),
    ParameterSpec('retain_duration', 0.0, 's a closed .rrd segment is kept (0: no limit; needs '
                  'segment_duration)', floating=(0.0, 1e9)),
    ParameterSpec('drain_period', 0.1, 'wall-clock s between two takes of the arrived messages',
                  floating=(0.01, 1.0)),
    # Each batch is one chunk per entity in the .rrd: 0.1 s batches made the file 2.5
    # times the size of 0.5 s ones (chunk overhead), 0.25 s is 1.4 times.
    ParameterSpec('batch_period', 0.25, 's of simulation time sent to Rerun in one batch (the '
                  'delay of the live view)', floating=(0.0, 5.0)),
    ParameterSpec('scene_period', 0.02, 's of simulation time between two drawings of the 3D '
                  'scene (the plots keep every sample)', floating=(0.0, 1.0)),
    ParameterSpec('derived_period', 0.1, 's of simulation time between two values of the stroke '
                  'arrow, the phase difference and shaft 2\'s speed (means over it)',
                  floating=(0.01, 10.0)),
    ParameterSpec('diagnostics_period', 1.0, 'wall-clock s between two /diagnostics reports',
                  floating=(0.1, 60.0)),
)
# Parameters read once in __init__ (the on-set callback is added after they are declared).
FIXED_AT_START = ('sink', 'output', 'connect_url', 'grpc_port', 'web_port', 'bind',
                  'record_namespace',
                  'params_file', 'trail_length', 'spectrum_window', 'scene_period',
                  'batch_period', 'derived_period', 'segment_duration', 'retain_bytes',
                  'retain_duration')
#: The 200 Hz streams of the plots, one message in RATE_DIVISORS[PLOTS] kept while their rate is shed.
PLOTTED_STREAMS = (interface.FRAME_POSE, interface.JOINT_STATES, interface.SIFTING_POINTS)
#: The 200 Hz streams read from their bytes (vibsep_ros.common.cdr, .sources), not deserialized.
RAW_STREAMS = (interface.FRAME_POSE, interface.SIFTING_POINTS, interface.JOINT_STATES)
# Relative topic -> (message type, QoS) of what the scene shows.
SHOWN_TOPICS = {
    **{name: profiles.TOPICS[name] for name in (
        interface.FRAME_POSE, interface.JOINT_STATES, interface.SETPOINT,
        interface.SIFTING_POINTS)},
    interface.MONITOR_METRICS: profiles.MONITOR_TOPICS[interface.MONITOR_METRICS],
    interface.MONITOR_HEALTH: (DiagnosticArray, profiles.METRICS_QOS),
}


class Visualizer(Node):
    """Log the twin's state topics to a Rerun recording."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare_parameters(self, PARAMETERS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        namespace = self._value('record_namespace') or (
            self.get_namespace() if self.get_namespace() != '/' else interface.DEFAULT_NAMESPACE)
        self.recording = live_recording(namespace)
        self._segments: RrdSegments | None = None
        self._server = None
        self._open_sink()
        self.scene = self._scene()
        self._intake = Intake(self)
        self._shown_subscriptions: dict[str, LocalReader] = {
            relative: self._intake.subscribe_in_memory(
                msg_type, interface.resolve(namespace, relative), qos, raw=relative in RAW_STREAMS)
            for relative, (msg_type, qos) in SHOWN_TOPICS.items()}
        self._shown_counts = dict.fromkeys(SHOWN_TOPICS, 0)
        # Overload: the 3-D view rate, then the plots' rate shed on the backlog (common/shedding.py).
        self._shedding = shedding.Shedding(shedding.VISUALIZER_SHEDS, shedding.VISUALIZER_SETTINGS,
                                           signal='backlog')
        self._plots = shedding.Decimator(shedding.RATE_DIVISORS[shedding.PLOTS])
        self._scene_period = self._value('scene_period')
        self._drain_timer = self.create_timer(self._value('drain_period'), self._drain)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        self._diagnostics_timer = self.create_timer(self._value('diagnostics_period'),
                                                    self._publish_diagnostics)
        self.get_logger().info(f'showing {namespace} in Rerun: {self.sink_description}')

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _open_sink(self) -> None:
        """Send the recording to its sink: rotating ``.rrd`` segments, or one of :data:`SINKS`."""
        value = self._value
        if not (value('retain_bytes') or value('retain_duration') or value('segment_duration')):
            self.sink_description, self._server = open_sink(
                self.recording, value('sink'), output=str(unused_path(value('output'))),
                connect_url=value('connect_url'), grpc_port=value('grpc_port'),
                web_port=value('web_port'), bind=value('bind'))
            return
        if value('sink') != 'file' or not value('segment_duration'):
            raise ValueError('segment_duration, retain_bytes, retain_duration: need the '
                             'file sink and '
                             'segment_duration > 0 (segments are deleted whole)')
        self._segments = RrdSegments(
            self.recording, value('output'), segment_duration=value('segment_duration'),
            retain_bytes=value('retain_bytes'), retain_duration=value('retain_duration'))
        self.sink_description = f'writing {self._segments.segments[-1][0]} and on, ' \
            f'{value("segment_duration"):g} s each'

    def _scene(self) -> SeparatorScene:
        value = self._value
        params_file = value('params_file') or None
        return SeparatorScene(
            self.recording, load_params(params_file), spec=load_spec(params_file),
            motion_scale=value('motion_scale'), trail_length=value('trail_length'),
            spectrum_coordinate=value('spectrum_coordinate'),
            spectrum_window=value('spectrum_window'), scene_period=value('scene_period'),
            batch_period=value('batch_period'), derived_period=value('derived_period'),
            blueprint_file=None if self._segments is None else self._segments.blueprint_path)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'spectrum_coordinate' and \
                    parameter.value not in SPECTRUM_COORDINATES:
                return SetParametersResult(successful=False, reason=(
                    f'spectrum_coordinate: must be one of {SPECTRUM_COORDINATES} '
                    f'(got {parameter.value!r})'))
            if parameter.name == 'sink' and parameter.value not in SINKS:
                return SetParametersResult(successful=False, reason=(
                    f'sink: must be one of {SINKS} (got {parameter.value!r})'))
            if parameter.name in FIXED_AT_START:
                return SetParametersResult(successful=False, reason=(
                    f'{parameter.name}: fixed at start; restart the visualizer to change it'))
        return SetParametersResult(successful=True)

    def _drain(self) -> None:
        """Show what arrived; send a batch that waits for no more (a paused twin) now."""
        shown = self.scene.shown
        oldest_ns = now_ns = time.time_ns()
        plots_shed = self._shedding.is_shed(shedding.PLOTS)
        for relative, subscription in self._shown_subscriptions.items():
            for message, info in drain(subscription):
                oldest_ns = min(oldest_ns, info['received_timestamp'])
                if plots_shed and relative in PLOTTED_STREAMS and not self._plots.keep(relative):
                    continue
                if relative in RAW_STREAMS:
                    self._show_bytes(relative, message)
                else:
                    log_message(self.scene, relative, message)
                self._shown_counts[relative] += 1
        self._on_backlog((now_ns - oldest_ns) * 1e-9)
        if self.scene.shown == shown:
            self.scene.flush()
        if self._segments is not None and self._segments.due():
            self.scene.flush()
            self._segments.next_segment()
            self.scene.log_static()

    def _show_bytes(self, relative: str, data: bytes) -> None:
        """Show a message of :data:`RAW_STREAMS` from its serialization."""
        if relative == interface.FRAME_POSE:
            stamp_ns, values = cdr.pose_stamped_values(data)
            self.scene.add_pose(stamp_ns, values[:3], values[3:])
        elif relative == interface.SIFTING_POINTS:
            stamp_ns, points = cdr.pose_array_positions(data)
            self.scene.add_sifting_points(stamp_ns, points)
        else:
            self.scene.on_joint_states(read_joint_state(data))
        self.scene.shown += 1

    def _on_backlog(self, backlog_s: float) -> None:
        """Feed the shedding the age of the oldest message taken; apply a step shed or restored."""
        event = self._shedding.update(time.monotonic(), max(0.0, backlog_s))
        if event is None:
            return
        self.get_logger().warning(event.text('backlog', 's'))
        divisor = shedding.RATE_DIVISORS[shedding.THREE_D_VIEW]
        self.scene.scene_period = self._scene_period * (
            divisor if self._shedding.is_shed(shedding.THREE_D_VIEW) else 1)
        # Each step announced when it is taken: a starved node's periodic report can come after
        # the next step, which would hide this one.
        self._diagnostics_pub.publish(status.status_array([self._shedding_status()], self.scene.last_time_ns))

    def _shedding_status(self) -> DiagnosticStatus:
        return self._shedding.status(self.get_fully_qualified_name() + '/shedding')

    def _publish_diagnostics(self) -> None:
        report = status.status(self.get_fully_qualified_name(), status.OK, self.sink_description, {
            'sim_time_s': f'{self.scene.last_time_ns * 1e-9:.3f}',
            **{f'shown/{topic}': str(count) for topic, count in self._shown_counts.items()}})
        self._diagnostics_pub.publish(status.status_array(
            [report, self._shedding_status()],
            self.scene.last_time_ns))

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            if parameter.name == 'drain_period':
                self._drain_timer.timer_period_ns = int(parameter.value * 1e9)
            if parameter.name == 'diagnostics_period':
                self._diagnostics_timer.timer_period_ns = int(parameter.value * 1e9)
            if parameter.name == 'spectrum_coordinate':
                self.scene.set_spectrum_coordinate(parameter.value)
            elif parameter.name == 'motion_scale':
                self.scene.motion_scale = parameter.value

    def destroy_node(self) -> None:
        """Show what is still queued, flush and close the recording, then destroy the nodes."""
        self._drain()
        # _drain sends a partial batch only when nothing arrived: the last one is sent here.
        self.scene.flush()
        self.recording.flush()
        self.recording.disconnect()
        stop_server(self._server)
        self._intake.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the visualizer until interrupted; the process exit code
    (:data:`vibsep_ros.common.runtime.EXIT_BAD_CONFIGURATION` for a bad configuration)."""
    return run(Visualizer, (ParameterError, ValueError, OSError), args)


if __name__ == '__main__':
    sys.exit(main())
