"""Visualizer node: the live twin in Rerun (3D scene, time series, spectrum).

The views are those of :mod:`vibsep_ros.rerun.scene`, the same ones ``vibsep rerun BAG``
writes offline. Sinks (parameter ``sink``, :mod:`vibsep_ros.rerun.sink`): ``file`` (default,
headless: the ``.rrd`` at ``output``), ``spawn`` (start a native viewer), ``connect`` (a
running viewer at ``connect_url``), ``serve`` (gRPC server plus the web viewer on
``web_port``, localhost).
"""

import sys

import rerun as rr
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.node import Node
from vibsep_core.params import ParameterError, load_params

from vibsep_ros import interface
from vibsep_ros.rerun.scene import FRAME_COORDINATES, SeparatorScene, log_message
from vibsep_ros.rerun.sink import SINKS, open_sink
from vibsep_ros.runtime import descriptor, run

NODE_NAME = 'visualizer'
# Parameters read once in __init__ (the on-set callback is added after they are declared).
FIXED_AT_START = ('sink', 'output', 'connect_url', 'grpc_port', 'web_port', 'record_namespace',
                  'params_file', 'trail_length', 'spectrum_window')
SHOWN_TOPICS = (interface.FRAME_POSE, interface.JOINT_STATES, interface.SETPOINT,
                interface.SIFTING_POINTS)


class Visualizer(Node):
    """Log the twin's state topics to a Rerun recording."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        string, integer, double = (ParameterType.PARAMETER_STRING,
                                   ParameterType.PARAMETER_INTEGER,
                                   ParameterType.PARAMETER_DOUBLE)
        self.declare_parameter('sink', 'file', descriptor(
            'where the recording goes: ' + ', '.join(SINKS), string, constraints=str(SINKS)))
        self.declare_parameter('output', 'vibsep.rrd', descriptor(
            '.rrd file written by the file sink', string))
        self.declare_parameter('connect_url', 'rerun+http://127.0.0.1:9876/proxy', descriptor(
            'gRPC URL of a running viewer (connect sink)', string))
        self.declare_parameter('grpc_port', 9876, descriptor(
            'gRPC port of the serve sink', integer, integer=(1024, 65535)))
        self.declare_parameter('web_port', 9090, descriptor(
            'HTTP port of the web viewer (serve sink, localhost)', integer, integer=(1024, 65535)))
        self.declare_parameter('record_namespace', '', descriptor(
            'twin namespace shown (empty: the node\'s own, or '
            f'{interface.DEFAULT_NAMESPACE} in the root namespace)', string))
        self.declare_parameter('params_file', '', descriptor(
            'model parameter YAML for the geometry (empty: shipped defaults)', string))
        self.declare_parameter('motion_scale', 20.0, descriptor(
            'magnification of the frame motion in the 3D view', double, floating=(0.1, 1000.0)))
        self.declare_parameter('trail_length', 60, descriptor(
            'past positions shown per sifting point', integer, integer=(1, 1000)))
        self.declare_parameter('spectrum_coordinate', 'x', descriptor(
            'frame coordinate whose amplitude spectrum is shown', string,
            constraints=str(FRAME_COORDINATES)))
        self.declare_parameter('spectrum_window', 2.0, descriptor(
            's of simulation time analysed by the spectrum', double, floating=(0.1, 60.0)))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        value = lambda name: self.get_parameter(name).value  # noqa: E731
        namespace = value('record_namespace') or (
            self.get_namespace() if self.get_namespace() != '/' else interface.DEFAULT_NAMESPACE)
        self.recording = rr.RecordingStream('vibsep', recording_id=f'live:{namespace}')
        self.sink_description = open_sink(
            self.recording, value('sink'), output=value('output'),
            connect_url=value('connect_url'), grpc_port=value('grpc_port'),
            web_port=value('web_port'))
        self.scene = SeparatorScene(
            self.recording, load_params(value('params_file') or None),
            motion_scale=value('motion_scale'), trail_length=value('trail_length'),
            spectrum_coordinate=value('spectrum_coordinate'),
            spectrum_window=value('spectrum_window'))
        self._handlers = {}
        for relative in SHOWN_TOPICS:
            msg_type, qos = interface.TOPICS[relative]
            self._handlers[relative] = self.create_subscription(
                msg_type, interface.resolve(namespace, relative),
                lambda message, r=relative: log_message(self.scene, r, message), qos)
        self.get_logger().info(f'showing {namespace} in Rerun: {self.sink_description}')

    def _on_set_parameters(self, parameters):
        for parameter in parameters:
            if parameter.name == 'spectrum_coordinate' and \
                    parameter.value not in FRAME_COORDINATES:
                return SetParametersResult(successful=False, reason=(
                    f'spectrum_coordinate: must be one of {FRAME_COORDINATES} '
                    f'(got {parameter.value!r})'))
            if parameter.name == 'sink' and parameter.value not in SINKS:
                return SetParametersResult(successful=False, reason=(
                    f'sink: must be one of {SINKS} (got {parameter.value!r})'))
            if parameter.name in FIXED_AT_START:
                return SetParametersResult(successful=False, reason=(
                    f'{parameter.name}: fixed at start; restart the visualizer to change it'))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        for parameter in parameters:
            if parameter.name == 'spectrum_coordinate':
                self.scene.set_spectrum_coordinate(parameter.value)
            elif parameter.name == 'motion_scale':
                self.scene.motion_scale = parameter.value

    def destroy_node(self):
        """Flush and close the recording, then destroy the node."""
        self.recording.flush()
        self.recording.disconnect()
        super().destroy_node()


def main(args=None):
    """Run the visualizer until interrupted; exit code 2 for a bad configuration."""
    return run(Visualizer, (ParameterError, ValueError, OSError), args)


if __name__ == '__main__':
    sys.exit(main())
