"""The exciters in the Rerun scene: the phase difference of independent shafts and the stroke
direction, read back from the ``.rrd`` and compared with the motion that was sent."""


import numpy as np
import pytest
import rerun as rr
from geometry_msgs.msg import PoseStamped
from numpy.testing import assert_allclose
from rerun.chunk import RrdReader
from rrd_reading import close_and_verify, temporal_rows, view_names
from sensor_msgs.msg import JointState

from vibsep_core.integrate import simulate
from vibsep_core.model import frame_rotation
from vibsep_core.params import load_params
from vibsep_core.synchronisation import design_check
from vibsep_ros import interface
from vibsep_ros.interface.conversions import (
    PAPER_TO_ROS,
    quaternion_from_rotation,
    rotation_to_ros,
    vector_to_ros,
)
from vibsep_ros.viz.scene import (
    PHASE_DIFFERENCE,
    SPEED_2,
    STROKE,
    STROKE_ARROW_SCALE,
    SeparatorScene,
    stroke_direction,
)

STEP_NS = 5_000_000  # the twin's 200 Hz state grid
OMEGA = 104.72  # rad/s: one revolution is 12.0 samples of 5 ms (to 1e-4)
AMPLITUDE = 1.3e-3  # m, the paper machine's


def _header(message, nanoseconds):
    message.header.frame_id = interface.WORLD_FRAME
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(nanoseconds, 1_000_000_000)
    return message


def _pose(nanoseconds, paper_xyz, angles=(0.0, 0.0, 0.0)):
    """The frame at paper position ``paper_xyz`` (m), turned by ``(psi, theta, phi)`` (rad)."""
    message = _header(PoseStamped(), nanoseconds)
    position = message.pose.position
    position.x, position.y, position.z = (float(v) for v in vector_to_ros(paper_xyz))
    o = message.pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_rotation(rotation_to_ros(frame_rotation('exact', angles)))
    return message


def _joints(nanoseconds, phi_1, phi_2, speed_1, speed_2):
    """Joint states as the simulator publishes them: each shaft in its own sense."""
    return _header(JointState(name=list(interface.SHAFT_JOINTS), position=[phi_1, -phi_2],
                              velocity=[speed_1, -speed_2], effort=[1.0, -1.0]), nanoseconds)


def _record(path, samples, params=None, **options):
    """Feed ``(ns, paper_xyz, (phi_1, phi_2, speed_1, speed_2)[, angles])`` samples to a scene
    in ``path``."""
    recording = rr.RecordingStream('vibsep', recording_id=path.stem)
    recording.save(path)
    scene = SeparatorScene(recording, params or load_params(), spectrum_coordinate='y', **options)
    for nanoseconds, xyz, shafts, *angles in samples:
        scene.on_pose(_pose(nanoseconds, xyz, *angles))
        scene.on_joint_states(_joints(nanoseconds, *shafts))
    scene.flush()
    close_and_verify(recording, path)
    return scene


_rows = temporal_rows


def _mass_motion(times, delta, beta=0.0):
    """Frame displacement (n, 3), m, of a frame above its resonances (moving against the force)
    driven by two counter-rotating unbalances at ``phi_1 = W t`` and ``phi_2 = W t - delta``:
    the sum of their mass directions ``(-sin a, cos a, 0)``, ``a = beta + phi_1`` and
    ``beta - phi_2``."""
    phi_1, phi_2 = OMEGA * times, OMEGA * times - delta
    directions = sum(np.column_stack([-np.sin(a), np.cos(a), np.zeros_like(a)])
                     for a in (beta + phi_1, beta - phi_2))
    return -0.5 * AMPLITUDE * directions, phi_1, phi_2


def test_independent_shafts_log_their_phase_difference_wrapped_in_degrees(tmp_path):
    """phi_1 - phi_2 of 40 deg for 1 s, then 190 deg: the plot reads 40, then -170 (wrapped),
    one value every derived_period (0.1 s) and shaft 2's mean speed beside shaft 1's."""
    times_ns = STEP_NS * np.arange(1, 401)
    delta = np.where(times_ns <= 1_000_000_000, np.radians(40.0), np.radians(190.0))
    speed_2 = 100.0 + 2.0 * (np.arange(len(times_ns)) % 2)  # alternating 100, 102: mean 101
    times = times_ns * 1e-9
    samples = [(t, [0.0, 1e-3 * np.cos(OMEGA * s), 0.0],
                (OMEGA * s + 3.0, OMEGA * s + 3.0 - d, OMEGA, w))
               for t, s, d, w in zip(times_ns, times, delta, speed_2, strict=True)]
    path = tmp_path / 'phase.rrd'
    scene = _record(path, samples, derived_period=0.1)
    assert scene.independent_shafts
    phase = _rows(path, PHASE_DIFFERENCE, 'Scalars:scalars')
    logged = np.array([v[0][0] for v in phase.values()])
    logged_ns = np.array(list(phase))
    # The first sample alone, then one mean per 0.1 s (20 samples) to the end.
    assert len(logged) == 1 + (len(times_ns) - 1) // 20
    assert_allclose(logged[logged_ns <= 1_000_000_000], 40.0, rtol=0, atol=1e-9)
    assert_allclose(logged[logged_ns > 1_100_000_000], -170.0, rtol=0, atol=1e-9)
    second = _rows(path, SPEED_2, 'Scalars:scalars')
    assert list(second) == list(phase)
    assert_allclose([v[0][0] for v in list(second.values())[1:]], 101.0, rtol=0, atol=1e-12)
    # The layout of the geared machine at the start, then the one with the phase difference
    # (the reader lists the blueprint stores in no fixed order).
    first, then = sorted(view_names(path), key=len)
    assert len(first) == 12 and not any('phase' in name for name in first)
    assert then - first == {'phase difference phi_1 - phi_2 (deg)',
                            'shaft 1, shaft 2 speed, setpoint (rad/s)'}
    assert len(then) == 13


def test_a_geared_machine_has_no_phase_panel(tmp_path):
    times_ns = STEP_NS * np.arange(1, 101)
    samples = [(t, [0.0, 1e-3 * np.cos(OMEGA * t * 1e-9), 0.0],
                (OMEGA * t * 1e-9, OMEGA * t * 1e-9, OMEGA, OMEGA)) for t in times_ns]
    path = tmp_path / 'geared.rrd'
    scene = _record(path, samples)
    assert not scene.independent_shafts
    entities = {chunk.entity_path for chunk in RrdReader(path).stream()}
    assert not {'/' + PHASE_DIFFERENCE, '/' + SPEED_2} & entities
    (names,) = view_names(path)
    assert len(names) == 12 and 'shaft speed, setpoint (rad/s)' in names
    assert not any('phase' in name for name in names)


def _arrows(path):
    """``{time ns: (paper direction of the arrow, its length, label)}`` of the stroke arrows."""
    arrows = {}
    for t, (vectors, label) in _rows(path, STROKE, 'Arrows3D:vectors',
                                     'Arrows3D:labels').items():
        (vector,) = vectors
        paper = PAPER_TO_ROS.T @ np.array(vector)
        arrows[t] = (paper / np.linalg.norm(paper), np.linalg.norm(paper), label[0])
    return arrows


def _angle_deg(direction):
    """Working angle of an up-pointing paper direction (x down): its angle above the deck."""
    return np.degrees(np.arctan2(-direction[0], np.hypot(direction[1], direction[2])))


@pytest.mark.parametrize('angle_deg, minor', [(30.0, 0.0), (75.0, 0.0), (0.0, 0.0),
                                              (30.0, 0.4), (60.0, 0.7)])
def test_the_stroke_arrow_follows_a_linear_or_elliptical_motion(tmp_path, angle_deg, minor):
    """Motion ``A cos(W t) u + minor A sin(W t) v`` in the deck's vertical plane, ``u`` at
    ``angle_deg`` above the deck, ``v`` normal to it: the arrow lies along ``u`` (the major
    axis) and is ``STROKE_ARROW_SCALE`` times the stroke ``2 A`` long."""
    alpha = np.radians(angle_deg)
    u = np.array([-np.sin(alpha), np.cos(alpha), 0.0])  # paper x down: up is -x
    v = np.array([np.cos(alpha), np.sin(alpha), 0.0])
    times_ns = STEP_NS * np.arange(1, 201)
    phase = OMEGA * times_ns * 1e-9
    motion = AMPLITUDE * (np.cos(phase)[:, None] * u + minor * np.sin(phase)[:, None] * v)
    samples = [(t, xyz, (p, p, OMEGA, OMEGA)) for t, xyz, p in zip(times_ns, motion, phase,
                                                                   strict=True)]
    path = tmp_path / 'stroke.rrd'
    _record(path, samples)
    arrows = _arrows(path)
    # Every 0.1 s from the first whole revolution on: 0.105, 0.205, ..., 0.905 s.
    assert list(arrows) == [105_000_000 + 100_000_000 * k for k in range(9)]
    for direction, length, label in arrows.values():
        # 12.0 samples per revolution to 1e-4: the covariance is exact to that.
        assert_allclose(_angle_deg(direction), angle_deg, rtol=0, atol=0.02)
        assert_allclose(length, STROKE_ARROW_SCALE * 2 * AMPLITUDE, rtol=1e-3)
        assert label == f'working angle {angle_deg:.1f}°, stroke {2e3 * AMPLITUDE:.2f} mm'


def test_the_arrow_turns_with_the_phase_between_the_exciters(tmp_path):
    """Two counter-rotating unbalances, beta = 0: their resultant lies at ``beta + delta / 2``
    above the deck. delta = 0 then 40 deg: the working angle goes from 0 to 20 deg."""
    times_ns = STEP_NS * np.arange(1, 401)
    times = times_ns * 1e-9
    delta = np.where(times < 1.0, 0.0, np.radians(40.0))
    motion, phi_1, phi_2 = _mass_motion(times, delta)
    samples = [(t, xyz, (a, b, OMEGA, OMEGA))
               for t, xyz, a, b in zip(times_ns, motion, phi_1, phi_2, strict=True)]
    path = tmp_path / 'turn.rrd'
    _record(path, samples, params=load_params().replace(beta=0.0))
    arrows = _arrows(path)
    before = [_angle_deg(d) for t, (d, _, _) in arrows.items() if t < 1_000_000_000]
    after = [_angle_deg(d) for t, (d, _, _) in arrows.items() if t > 1_300_000_000]
    assert before and after
    assert_allclose(before, 0.0, rtol=0, atol=0.02)
    assert_allclose(after, 20.0, rtol=0, atol=0.02)
    phase = _rows(path, PHASE_DIFFERENCE, 'Scalars:scalars')
    assert_allclose([v[0][0] for t, v in phase.items() if t > 1_100_000_000], 40.0,
                    rtol=0, atol=1e-9)


@pytest.mark.parametrize('speed, span_s', [(0.0, 1.0), (OMEGA, 0.05)])
def test_no_stroke_without_a_whole_revolution(speed, span_s):
    """Standing shafts, or samples spanning less than one revolution (60 ms): no stroke."""
    times_ns = np.arange(0, int(span_s * 1e9), STEP_NS)
    positions = np.column_stack([np.zeros(len(times_ns)), np.cos(OMEGA * times_ns * 1e-9)])
    assert stroke_direction(times_ns, positions, speed) is None


def test_the_stroke_is_measured_over_the_last_revolutions_only():
    """A motion along y that turns to x after 1 s: four revolutions after the turn see x only."""
    times_ns = STEP_NS * np.arange(400)
    phase = OMEGA * times_ns * 1e-9
    along_x = times_ns >= 1_000_000_000
    positions = np.column_stack([np.where(along_x, np.cos(phase), 0.0),
                                 np.where(along_x, 0.0, np.cos(phase))]) * AMPLITUDE
    metrics = stroke_direction(times_ns, positions, OMEGA)
    assert_allclose(metrics.direction_deg, 90.0, rtol=0, atol=1e-6)
    assert_allclose(2 * metrics.amplitude_m, 2 * AMPLITUDE, rtol=1e-3)


def test_the_paper_machine_without_its_gear_shown_as_the_averaged_theory_predicts(tmp_path):
    """The 8-DOF model of the paper's machine, self-synchronised, from a phase difference of
    0.3 rad: once locked (by 5 s), the arrow, its label and the phase plot agree with the
    averaged (Blekhman) theory of ``vibsep sync``: the exciters in antiphase, a vertical stroke."""
    params = load_params().replace(drive='self_synchronised', initial_phase_difference=0.3)
    run = simulate(params, 8.0, sample_dt=STEP_NS * 1e-9)
    samples = [(STEP_NS * (k + 1), q[:3], (q[6], q[7], qd[6], qd[7]), q[3:6])
               for k, (q, qd) in enumerate(zip(run.q, run.qd, strict=True))]
    path = tmp_path / 'ungeared.rrd'
    _record(path, samples, params=params)
    theory = design_check(params)
    expected = theory['self_synchronised']
    arrows = [value for t, value in _arrows(path).items() if t > 6_000_000_000]
    phase = [v[0][0] for t, v in _rows(path, PHASE_DIFFERENCE, 'Scalars:scalars').items()
             if t > 6_000_000_000]
    assert len(arrows) >= 19 and len(phase) >= 19  # every 0.1 s
    print(f"theory: working angle {expected['working_angle_deg']:.3f} deg, stroke "
          f"{expected['stroke_mm']:.4f} mm, phase {np.degrees(theory['stable_phase_difference_rad']):.3f}"
          f" deg; shown: {arrows[-1][2]} ({1e3 * arrows[-1][1] / STROKE_ARROW_SCALE:.4f} mm), "
          f"phase {phase[-1]:.3f} deg")
    # Averaged theory (first approximation, linear frame) against the nonlinear simulation.
    assert_allclose([_angle_deg(d) for d, _, _ in arrows], expected['working_angle_deg'],
                    rtol=0, atol=0.1)
    assert_allclose([length / STROKE_ARROW_SCALE for _, length, _ in arrows],
                    1e-3 * expected['stroke_mm'], rtol=0.02)
    assert_allclose(np.abs(phase), abs(np.degrees(theory['stable_phase_difference_rad'])),
                    rtol=0, atol=0.1)
