"""Visualizer node in a private context: the .rrd holds the frame coordinates it was sent."""

import ipaddress
import os
import socket
import stat
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped
from node_waits import spin_until
from numpy.testing import assert_allclose
from rclpy.node import Node
from rclpy.parameter import Parameter
from rerun.chunk import RrdReader
from rrd_reading import temporal_rows, view_names
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import vibsep_core
from vibsep_core.figures import MachineFigures, PointFigures
from vibsep_core.model import frame_rotation
from vibsep_core.params import ParameterError, load_params
from vibsep_core.spec import load_spec
from vibsep_ros import interface
from vibsep_ros.analysis.figures import WindowFigures
from vibsep_ros.common import shedding
from vibsep_ros.common.status import WARN
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.diagnosis import health_array
from vibsep_ros.nodes.monitor import metrics_array
from vibsep_ros.nodes.visualizer import Visualizer
from vibsep_ros.viz.scene import (
    FIGURE_ENTITY_PATHS,
    FIGURES,
    FRAME_COORDINATES,
    SPRINGS,
    TIMELINE,
    SeparatorScene,
    spectrum_view_name,
)
from vibsep_ros.viz.sink import RrdSegments, _rerun_executable

# Per process, so that parallel runs of the suite (other checkouts, CI) do not cross-talk.
NAMESPACE = '/vistest'
# Paper-frame coordinates (m, rad) of the frame in the published poses, one row per sample.
COORDINATES = np.array([[1e-3 * k, -2e-3, 0.5e-3 * k, 0.01, -0.02 * k, 0.03] for k in range(5)])
# Sifting-surface points (ROS world frame, m) of the first sample: nine, all different.
FIRST_POINTS = np.array([[0.1 * i, 0.05 - 0.02 * i, 0.3 + 0.01 * i * i] for i in range(9)])


def _pose(k, q):
    message = PoseStamped()
    message.header.frame_id = interface.WORLD_FRAME
    message.header.stamp.nanosec = 5_000_000 * (k + 1)
    x, y, z = conversions.vector_to_ros(q[:3])
    message.pose.position.x, message.pose.position.y, message.pose.position.z = x, y, z
    quaternion = conversions.quaternion_from_rotation(
        conversions.rotation_to_ros(frame_rotation('exact', q[3:6])))
    o = message.pose.orientation
    o.x, o.y, o.z, o.w = quaternion
    return message


def _scalars(path, entity):
    values = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and not chunk.is_static:  # static: the series' style
            batch = chunk.to_record_batch()
            for t, v in zip(batch.column(TIMELINE).cast('int64').to_pylist(),
                            batch.column('Scalars:scalars').to_pylist(), strict=True):
                values[t] = v[0]
    return [values[t] for t in sorted(values)]


def test_rrd_holds_the_paper_coordinates_of_the_poses(ros, tmp_path):
    context, executor, add = ros
    output = tmp_path / 'live.rrd'
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('record_namespace', value=NAMESPACE)])
    executor.add_node(visualizer)
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    joints = source.create_publisher(JointState, interface.JOINT_STATES, profiles.STATE_QOS)
    points = source.create_publisher(PoseArray, interface.SIFTING_POINTS, profiles.STATE_QOS)
    setpoint = source.create_publisher(Float64, interface.SETPOINT, profiles.SETPOINT_QOS)
    deadline = time.monotonic() + 10
    while not all(p.get_subscription_count() for p in (poses, joints, points, setpoint)):
        assert time.monotonic() < deadline, 'visualizer did not subscribe'
        executor.spin_once(timeout_sec=0.02)
    for k, q in enumerate(COORDINATES):
        message = _pose(k, q)
        poses.publish(message)
        joints.publish(JointState(header=message.header, name=list(interface.SHAFT_JOINTS),
                                  position=[0.1 * k, -0.1 * k], velocity=[50.0, -50.0],
                                  effort=[1.0, -1.0]))
        points.publish(PoseArray(header=message.header, poses=[
            Pose(position=Point(x=x + 1e-3 * k, y=y, z=z)) for x, y, z in FIRST_POINTS]))
    setpoint.publish(Float64(data=80.0))
    deadline = time.monotonic() + 10
    while visualizer.scene.shown < 3 * len(COORDINATES) + 1:
        assert time.monotonic() < deadline, 'visualizer did not show every message'
        executor.spin_once(timeout_sec=0.02)
    # Its /diagnostics say what it has shown, per topic.
    reports = []
    source.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, reports.append,
                               profiles.DIAGNOSTICS_QOS)
    deadline = time.monotonic() + 10
    while not reports:
        assert time.monotonic() < deadline, 'visualizer published no diagnostics'
        executor.spin_once(timeout_sec=0.02)
    status = next(s for s in reports[-1].status if s.name == visualizer.get_fully_qualified_name())
    assert status.name == visualizer.get_fully_qualified_name()
    shown = {kv.key: kv.value for kv in status.values}
    assert {key: shown[f'shown/{key}'] for key in (
        interface.FRAME_POSE, interface.JOINT_STATES, interface.SIFTING_POINTS,
        interface.SETPOINT, interface.MONITOR_METRICS)} == {
        interface.FRAME_POSE: '5', interface.JOINT_STATES: '5', interface.SIFTING_POINTS: '5',
        interface.SETPOINT: '1', interface.MONITOR_METRICS: '0'}
    assert float(shown['sim_time_s']) == pytest.approx(0.025, abs=1e-9)
    # Destroying the visualizer closes the recording, so the file is complete.
    executor.remove_node(visualizer)
    visualizer.destroy_node()
    for index, name in enumerate(FRAME_COORDINATES):
        assert_allclose(_scalars(output, f'/plots/coordinates/{name}'), COORDINATES[:, index],
                        rtol=0, atol=1e-12, err_msg=name)
    assert _scalars(output, '/plots/shaft/setpoint') == [80.0]
    assert _scalars(output, '/plots/shaft/speed') == [50.0] * len(COORDINATES)
    # The first drawing of the sifting points is where they are (no motion to magnify yet),
    # stored as float32.
    drawn = temporal_rows(output, 'world/sifting/points', 'Points3D:positions')
    assert next(iter(drawn)) == 5_000_000
    assert_allclose(np.array(next(iter(drawn.values()))[0]), FIRST_POINTS, rtol=1e-6, atol=1e-7)


def _figures(k, end_ns):
    """``monitor/metrics`` as the monitor builds it; each sensor's figures distinct per k."""
    sensors = {name: PointFigures(
        speed_rpm=1000.0 + k, stroke_mm=5.0 + 0.1 * i + k, acceleration_g=4.0 + 0.2 * i,
        working_angle_deg=45.0 - i, lateral_mm=0.01 * i, rectilinearity=0.9 + 0.01 * i,
        displacement_harmonics=np.zeros((1, 3), complex), revolutions=30)
        for i, name in enumerate(interface.DEFAULT_SENSOR_NAMES)}
    machine = MachineFigures(speed_rpm=1000.0 + k, sensors=sensors,
                             spread=dict.fromkeys(FIGURES[:-1], 0.1),
                             range=dict.fromkeys(FIGURES[:-1], 1.0))
    return metrics_array(WindowFigures(figures=machine, end_ns=end_ns, samples=1000,
                                       rate=500.0, speed_source='shafts/joint_states'), 'test')


FACTORS = np.array([1.0, 0.9, 0.6, 1.05])
STDS = np.array([0.01, 0.02, 0.03, 0.5])
OBSERVABLE = np.array([True, True, True, False, True, True])


def _rgb(packed):
    """``(r, g, b)`` of Rerun's packed RGBA (0xRRGGBBAA)."""
    return [(packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF]


def _springs(path):
    """``{time: (colours, labels)}`` of the springs' temporal rows in a recording."""
    rows = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == '/' + SPRINGS and not chunk.is_static:
            batch = chunk.to_record_batch()
            for t, colors, labels in zip(batch.column(TIMELINE).cast('int64').to_pylist(),
                                         batch.column('LineStrips3D:colors').to_pylist(),
                                         batch.column('LineStrips3D:labels').to_pylist(),
                                         strict=True):
                rows[t] = ([_rgb(c) for c in colors], labels)
    return rows


def test_rrd_holds_the_sensor_figures_and_the_springs_coloured_by_factor(ros, tmp_path):
    context, executor, add = ros
    output = tmp_path / 'live.rrd'
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('record_namespace', value=NAMESPACE)])
    executor.add_node(visualizer)
    source = add(Node('source', namespace=NAMESPACE, context=context))
    metrics = source.create_publisher(DiagnosticArray, interface.MONITOR_METRICS,
                                      profiles.METRICS_QOS)
    health = source.create_publisher(DiagnosticArray, interface.MONITOR_HEALTH,
                                     profiles.METRICS_QOS)
    deadline = time.monotonic() + 10
    while not (metrics.get_subscription_count() and health.get_subscription_count()):
        assert time.monotonic() < deadline, 'visualizer did not subscribe'
        executor.spin_once(timeout_sec=0.02)
    stamps = [1_000_000_000, 2_000_000_000]
    sent = [_figures(k, t) for k, t in enumerate(stamps)]
    for message in sent:
        metrics.publish(message)
    diagnosis = SimpleNamespace(
        spring_stiffness_factors=FACTORS, spring_stiffness_factors_std=STDS,
        unbalance_factors=np.array([1.0, 0.8]), unbalance_factors_std=np.array([0.01, 0.01]),
        observable=OBSERVABLE, speed_rad_s=104.7, residual=0.01, chi_square=1.0, explained=True,
        material_mass_kg=0.0, material_mass_kg_std=0.1, phase_difference_rad=0.0,
        findings=('spring 3 (-y, +z) at 60 % of nominal stiffness (± 3 %)',))
    health_stamp = 2_500_000_000
    health.publish(health_array(diagnosis, health_stamp))
    deadline = time.monotonic() + 10
    while visualizer.scene.shown < len(sent) + 1:
        assert time.monotonic() < deadline, 'visualizer did not show every message'
        executor.spin_once(timeout_sec=0.02)
    executor.remove_node(visualizer)
    visualizer.destroy_node()

    for key in FIGURES:
        for index, name in enumerate(interface.DEFAULT_SENSOR_NAMES):
            entity = f'plots/figures/{key}/{name}'
            assert entity in FIGURE_ENTITY_PATHS
            # One point per message, the value sent (repr of a float: exact).
            expected = [float({i.key: i.value for i in m.status[index].values}[key])
                        for m in sent]
            assert _scalars(output, '/' + entity) == expected, entity
    assert '/plots/figures/stroke_mm/spread' not in {
        chunk.entity_path for chunk in RrdReader(output).stream()}
    springs = _springs(output)
    # Grey "no diagnosis yet" from the first sample, then the diagnosis at its window end.
    assert sorted(springs) == [stamps[0], health_stamp]
    assert springs[stamps[0]][0] == [[150, 150, 150]] * 4
    assert springs[stamps[0]][1] == [f'spring {i}: no diagnosis yet' for i in range(1, 5)]
    colors, labels = springs[health_stamp]
    assert colors == [[40, 170, 60], [173, 170, 20], [210, 30, 30], [150, 150, 150]]
    assert labels == ['spring 1: 1.00 ± 0.01', 'spring 2: 0.90 ± 0.02',
                      'spring 3: 0.60 ± 0.03', 'spring 4: not observable']


def test_an_unknown_sink_is_refused_at_start_by_name(ros, tmp_path):
    context, _, _ = ros
    with pytest.raises(ValueError, match=r"^sink: must be one of \('file', 'spawn', 'connect', "
                                         r"'serve'\) \(got 'printer'\)$"):
        Visualizer(context=context, parameter_overrides=[
            Parameter('sink', value='printer'), Parameter('output', value=str(tmp_path / 'v.rrd'))])
    assert not (tmp_path / 'v.rrd').exists()


@pytest.mark.parametrize('name, value, accepted, reason', [
    ('spectrum_coordinate', 'psi', True, ''),
    ('spectrum_coordinate', 'phi_d', False, "spectrum_coordinate: must be one of"),
    ('sink', 'spawn', False, 'sink: fixed at start'),
])
def test_parameter_changes(ros, tmp_path, name, value, accepted, reason):
    context, _, _ = ros
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'v.rrd'))])
    result = visualizer.set_parameters([Parameter(name, value=value)])[0]
    assert result.successful == accepted
    assert reason in result.reason
    if accepted:
        assert visualizer.scene.spectrum_coordinate == value
    visualizer.destroy_node()


def test_rrd_segments_beyond_the_retained_bytes_are_deleted(ros, tmp_path):
    """Segments of 0.3 s with room for almost nothing: only the newest segments are left,
    each a whole recording (static geometry and samples)."""
    context, executor, add = ros
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'live.rrd')),
        Parameter('record_namespace', value=NAMESPACE),
        Parameter('segment_duration', value=0.3), Parameter('retain_bytes', value=1)])
    executor.add_node(visualizer)
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    deadline = time.monotonic() + 20
    k = 0
    while not (tmp_path / 'live_0004.rrd').exists():
        assert time.monotonic() < deadline, 'no fifth segment'
        poses.publish(_pose(k, COORDINATES[k % len(COORDINATES)]))
        k += 1
        executor.spin_once(timeout_sec=0.01)
    executor.remove_node(visualizer)
    visualizer.destroy_node()
    left = sorted(p.name for p in tmp_path.glob('*.rrd'))
    # The newest one only (a rotation may have happened after the loop saw the fifth).
    assert len(left) == 1 and left[0] >= 'live_0004.rrd'
    entities = {chunk.entity_path for chunk in RrdReader(tmp_path / left[0]).stream()}
    assert '/world/frame/box' in entities
    # The layout: in live.rbl, as the first segment that held it too is deleted.
    assert _view_names(tmp_path / left[0]) == []
    assert len(_view_names(tmp_path / 'live.rbl')) == 1


@pytest.mark.parametrize('retain, left', [
    ({'retain_bytes': 1}, ['s_0003.rrd']),
    ({}, ['s_0000.rrd', 's_0001.rrd', 's_0002.rrd', 's_0003.rrd']),
])
def test_rrd_segments_each_hold_their_samples(tmp_path, retain, left):
    """Segments cut by hand: each is a recording of its own samples; the oldest go first."""
    recording = rr.RecordingStream('vibsep', recording_id='segments')
    segments = RrdSegments(recording, tmp_path / 's.rrd', segment_duration=1e6, **retain)
    for index in range(4):
        if index:
            segments.next_segment()
        _log_segment_samples(recording, index)
    recording.flush()
    recording.disconnect()
    _assert_segments_hold_their_samples(tmp_path, left)


def _log_segment_samples(recording, index):
    """The static geometry and two samples of segment ``index``: ``index`` and ``index + 0.5``."""
    recording.log('world/frame/box', rr.Boxes3D(half_sizes=[[1, 1, 1]]), static=True)
    recording.send_columns('plots/coordinates/x', indexes=[rr.TimeColumn(
        TIMELINE, duration=np.array([index, index + 1], dtype='timedelta64[s]'))],
        columns=rr.Scalars.columns(scalars=[float(index), index + 0.5]))


def _assert_segments_hold_their_samples(folder, names):
    assert sorted(p.name for p in folder.glob('*.rrd')) == names
    for name in names:
        index = int(name[2:6])
        assert _scalars(folder / name, '/plots/coordinates/x') == [index, index + 0.5]


@pytest.mark.parametrize('retain, aged_s, left', [
    ({}, 0.0, ['s_0000.rrd', 's_0001.rrd', 's_0002.rrd']),
    ({'retain_bytes': 1}, 0.0, ['s_0002.rrd']),
    # The first segment was last written two hours ago, the second just now.
    ({'retain_duration': 3600.0}, 7200.0, ['s_0001.rrd', 's_0002.rrd']),
])
def test_segments_already_there_are_kept_numbered_after_and_counted(tmp_path, retain, aged_s,
                                                                     left):
    """A restarted visualizer (same output) continues the numbering instead of overwriting
    ``s_0000.rrd``; the segments it finds count toward the limits, aged by their file times."""
    before = rr.RecordingStream('vibsep', recording_id='before')
    segments = RrdSegments(before, tmp_path / 's.rrd', segment_duration=1e6)
    _log_segment_samples(before, 0)
    segments.next_segment()
    _log_segment_samples(before, 1)
    before.flush()
    before.disconnect()
    if aged_s:
        written = (tmp_path / 's_0000.rrd').stat().st_mtime - aged_s
        os.utime(tmp_path / 's_0000.rrd', (written, written))

    after = rr.RecordingStream('vibsep', recording_id='after')
    again = RrdSegments(after, tmp_path / 's.rrd', segment_duration=1e6, **retain)
    assert again.segments[-1][0].name == 's_0002.rrd'
    _log_segment_samples(after, 2)
    after.flush()
    after.disconnect()
    _assert_segments_hold_their_samples(tmp_path, left)


def _view_names(path):
    """:func:`rrd_reading.view_names`, each blueprint checked to be the twin's application's."""
    assert all(store.application_id == 'vibsep' for store in RrdReader(path).blueprints())
    return view_names(path)


def test_segments_after_the_first_hold_no_blueprint_and_the_rbl_follows_the_layout(
        tmp_path, monkeypatch):
    """The blueprint is built once per layout, whatever the segments: into the first segment
    and s.rbl; later segments hold their static geometry and samples, and s.rbl the layout
    of the spectrum coordinate chosen last."""
    builds = []
    save = rrb.Blueprint.save
    monkeypatch.setattr(rrb.Blueprint, 'save',
                        lambda self, *args: builds.append('save') or save(self, *args))
    recording = rr.RecordingStream('vibsep', recording_id='layout')
    send = recording.send_blueprint
    recording.send_blueprint = lambda *args: builds.append('send') or send(*args)
    segments = RrdSegments(recording, tmp_path / 's.rrd', segment_duration=1e6)
    assert segments.blueprint_path == tmp_path / 's.rbl'
    scene = SeparatorScene(recording, load_params(), spectrum_coordinate='x', batch_period=0.0,
                           blueprint_file=segments.blueprint_path)
    shown = []
    for index in range(8):
        if index:
            scene.flush()
            segments.next_segment()
            scene.log_static()
        scene.on_pose(_pose(index, COORDINATES[index % len(COORDINATES)]))
        scene.set_spectrum_coordinate('xy'[index % 2 if index < 6 else 0])
        shown.append(_view_names(tmp_path / 's.rbl'))
    scene.flush()
    recording.flush()
    recording.disconnect()
    x_name, y_name = spectrum_view_name('x', False), spectrum_view_name('y', False)
    # Six changes of layout, two layouts: two built for the .rbl, one sent, none per segment.
    assert sorted(builds) == ['save', 'save', 'send']
    assert [x_name in views[0] and y_name not in views[0] for views in shown] == \
        [True, False, True, False, True, False, True, True]
    assert [y_name in views[0] for views in shown] == \
        [False, True, False, True, False, True, False, False]
    rbl = tmp_path / 's.rbl'
    assert RrdReader(rbl).recordings() == [] and len(_view_names(rbl)) == 1
    assert stat.S_IMODE(rbl.stat().st_mode) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        's.rbl', *(f's_{index:04d}.rrd' for index in range(8))]
    first = _view_names(tmp_path / 's_0000.rrd')
    # Every view: the 3D scene, the six figures, the five plots.
    assert len(first) == 1 and x_name in first[0] and len(first[0]) == 12
    for index in range(8):
        path = tmp_path / f's_{index:04d}.rrd'
        if index:
            assert _view_names(path) == []
        entities = {chunk.entity_path for chunk in RrdReader(path).stream() if chunk.is_static}
        assert {'/world/frame/box', '/' + SPRINGS} <= entities
        assert len(_scalars(path, '/plots/coordinates/x')) == 1
    for path in sorted(tmp_path.iterdir()):
        result = subprocess.run([_rerun_executable(), 'rrd', 'verify', str(path)],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, f'{path}: {result.stdout}{result.stderr}'


def test_retention_without_segments_is_refused(ros, tmp_path):
    context, _, _ = ros
    with pytest.raises(ValueError, match='need the file sink and segment_duration > 0'):
        Visualizer(context=context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'v.rrd')),
            Parameter('retain_bytes', value=1000)])


def _free_port():
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def _listening(ports):
    """``{port: {local address}}`` of the TCP sockets listening on ``ports`` (/proc/net/tcp*)."""
    found = {}
    for table, width in (('/proc/net/tcp', 8), ('/proc/net/tcp6', 32)):
        for line in Path(table).read_text().splitlines()[1:]:
            local, _, state = line.split()[1:4]
            address, port = local.split(':')
            if state == '0A' and int(port, 16) in ports:  # TCP_LISTEN
                assert len(address) == width
                raw = bytes.fromhex(address)
                # The kernel prints each 32-bit word in host (little-endian) order.
                words = b''.join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
                found.setdefault(int(port, 16), set()).add(str(ipaddress.ip_address(words)))
    return found


def test_serve_sink_listens_on_localhost_only(ros, tmp_path):
    context, _, _ = ros
    grpc_port, web_port = _free_port(), _free_port()
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('sink', value='serve'), Parameter('grpc_port', value=grpc_port),
        Parameter('web_port', value=web_port)])
    try:
        listening = _listening({grpc_port, web_port})
    finally:
        visualizer.destroy_node()
    assert listening == {grpc_port: {'127.0.0.1'}, web_port: {'127.0.0.1'}}
    assert _listening({grpc_port, web_port}) == {}


def test_a_recording_already_there_is_kept_and_the_next_goes_beside_it(ros, tmp_path):
    """A visualizer started again with the same output (restarted by ``--respawn``) writes
    ``v.1.rrd``, then ``v.2.rrd``, and leaves the earlier recordings as they were."""
    context, _, _ = ros
    contents = []
    for _ in range(3):
        visualizer = Visualizer(context=context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'v.rrd'))])
        visualizer.destroy_node()
        contents.append({p.name: p.read_bytes() for p in tmp_path.glob('*.rrd')})
    assert sorted(contents[-1]) == ['v.1.rrd', 'v.2.rrd', 'v.rrd']
    assert contents[-1]['v.rrd'] == contents[0]['v.rrd'] != b''
    assert contents[-1]['v.1.rrd'] == contents[1]['v.1.rrd'] != b''


def test_rrd_file_is_0644_whatever_the_umask(ros, tmp_path):
    context, _, _ = ros
    previous = os.umask(0)
    try:
        visualizer = Visualizer(context=context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'v.rrd'))])
        visualizer.destroy_node()
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / 'v.rrd').stat().st_mode) == 0o644


def test_the_spec_in_params_file_is_the_scenes_and_a_bad_one_is_refused_by_name(ros, tmp_path):
    """The visualizer's ``params_file`` holds the geometry and, in ``spec:``, the specification
    its figures are shown against (vibsep_core.spec); a bad entry stops it, naming the field."""
    context, _, _ = ros
    shipped = Path(vibsep_core.__file__).with_name('data') / 'default_params.yaml'
    good, bad = tmp_path / 'good.yaml', tmp_path / 'bad.yaml'
    good.write_text(shipped.read_text() + '\nspec:\n  stroke_mm: {nominal: 2.6, warn_pct: 10}\n')
    bad.write_text(shipped.read_text() + '\nspec:\n  stroke_mm: {nominal: -1, warn_pct: 10}\n')
    visualizer = Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'v.rrd')),
        Parameter('params_file', value=str(good))])
    try:
        assert visualizer.scene.spec == load_spec(good)
        assert visualizer.scene.spec.keys == ('stroke_mm',)
    finally:
        visualizer.destroy_node()
    with pytest.raises(ParameterError, match=r'^spec\.stroke_mm\.nominal: must be a number in '
                                              r'\[0, 100\] mm'):
        Visualizer(context=context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'w.rrd')),
            Parameter('params_file', value=str(bad))])


def test_each_shed_step_is_announced_on_diagnostics_when_it_is_taken(ros, tmp_path):
    """A starved visualizer's periodic report can come after its next step, which would hide
    this one: each step is published at once, the shedding's status alone, well before the
    report (60 s away here)."""
    context, executor, add = ros
    visualizer = add(Visualizer(context=context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'v.rrd')), Parameter('diagnostics_period', value=60.0)]))
    listener = add(Node('listener', context=context))
    arrays = []
    listener.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, arrays.append,
                                 profiles.DIAGNOSTICS_QOS)
    name = visualizer.get_fully_qualified_name()

    def announced():
        return [{kv.key: kv.value for kv in status.values} | {'level': status.level}
                for array in arrays for status in array.status if status.name == name + '/shedding']

    def backlogged():
        visualizer._on_backlog(10.0)  # s: far above the visualizer's 0.5 s
        return announced()
    # The first step waits for the backlog to stay high for the settings' hold (2 s).
    spin_until(executor, backlogged, 20.0, 'the first shed announced')
    assert [status['shed'] for status in announced()] == [shedding.VISUALIZER_SHEDS[0]]
    assert announced()[0]['level'] == WARN
    assert all(len(array.status) == 1 for array in arrays)  # no periodic report among them
