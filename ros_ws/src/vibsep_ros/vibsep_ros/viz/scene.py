"""The twin's Rerun views, fed with the twin's messages, live or from a bag.

Messages are used by attribute only (``msg.pose.position.x`` ...), so rclpy messages and
``mcap_ros2``-decoded bag messages both work. Everything is logged on one timeline,
:data:`TIMELINE`, the simulation time in integer nanoseconds from the message stamps.

Entities (:data:`ENTITY_PATHS`): the 3D scene under ``world`` (frame box with its pose,
both shafts with their eccentric masses, the resultant unbalance force, the four leaf springs
coloured by their diagnosed stiffness factor, the sifting points and their fading trails), time
series under ``plots`` (six frame coordinates, shaft speed, setpoint, motor torque), and the
amplitude spectrum of one coordinate under ``spectrum``. Displacements in the 3D view are
magnified by ``motion_scale`` (millimetre motion of a half-metre frame); the plots show true
values in SI units.

The stroke direction (:data:`STROKE`): an arrow above the frame's centre along the principal
axis of the frame centre's motion in the deck's vertical plane (paper ``x``-``y``) over the
last whole shaft revolutions (:func:`stroke_direction`), its length proportional to the
stroke, labelled with the working angle. With two independent shafts (a self-synchronised
drive: ``shafts/joint_states`` carries ``[phi_1, -phi_2]``, the phase difference
``position[0] + position[1]`` is not identically 0) the plots add the phase difference
``phi_1 - phi_2`` (degrees, wrapped to (-180, 180]) and shaft 2's speed beside shaft 1's; a
geared machine's layout has neither. These derived series are logged every
``derived_period`` (default 0.1 s) of simulation time, as means over it, not per sample.

The monitor's ``monitor/metrics`` add the operating figures, one time series per figure and
sensor (:data:`FIGURE_ENTITY_PATHS` for the twin's sensors), beside the 3D view; the diagnosis
node's ``monitor/health`` colours the springs (:func:`stiffness_color`) and labels them with
their factor. The spectrum shows, by default (``auto``), the coordinate that moves most at the
spring points (:func:`spectrum_choice`); the view's name says which.

Samples are not logged one ``log`` call each: they are kept and sent per entity as columns
(``send_columns``) once ``batch_period`` of simulation time has gathered, and at
:meth:`SeparatorScene.flush`. The plots keep every sample (200 Hz); the 3D scene (frame
transform, masses, force, sifting points and trails) is drawn at most once per
``scene_period`` (default 20 ms, 50 Hz: more than a screen shows at real time), while the
trails still collect every sample.
"""

import math
import os
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike

from vibsep_core.names import CORNER_SIGNS, FIGURE_KEYS, SPRING_ERROR, SPRING_WARN
from vibsep_core.params import Params
from vibsep_core.sifting import TrajectoryMetrics, trajectory_metrics
from vibsep_core.spec import SPEC_RANGES, Deviation, Level, Spec, deviations
from vibsep_core.spectrum import amplitude_spectrum
from vibsep_core.synchronisation import wrap
from vibsep_ros import interface
from vibsep_ros.bag.writer import open_recording_file
from vibsep_ros.interface import DEFAULT_SENSOR_NAMES
from vibsep_ros.interface.conversions import PAPER_TO_ROS, vector_to_ros

TIMELINE = 'sim_time'
FRAME_COORDINATES = ('x', 'y', 'z', 'psi', 'theta', 'phi')
# ``auto``: the coordinate that moves most at the spring points (spectrum_choice).
SPECTRUM_COORDINATES = ('auto', *FRAME_COORDINATES)
SPRINGS = 'world/frame/springs'
STROKE = 'world/stroke'
ENTITY_PATHS = (
    'world/frame', 'world/frame/box', 'world/frame/shaft_1', 'world/frame/shaft_1/mass',
    'world/frame/shaft_2', 'world/frame/shaft_2/mass', 'world/frame/force', SPRINGS,
    'world/sifting/points', 'world/sifting/trails',
    *(f'plots/coordinates/{c}' for c in FRAME_COORDINATES),
    'plots/shaft/speed', 'plots/shaft/setpoint', 'plots/motor/torque', 'spectrum',
    STROKE,
)
# Present with two independent shafts only (self-synchronised drive).
PHASE_DIFFERENCE = 'plots/phase/difference'
SPEED_2 = 'plots/shaft/speed_2'
SELF_SYNCHRONISED_ENTITY_PATHS = (PHASE_DIFFERENCE, SPEED_2)
# Phase difference (rad) above which the two shafts count as independent: the geared drive
# reports exactly [phi_d, -phi_d] (sum 0.0).
INDEPENDENT_SHAFTS_RAD = 1e-9
# Whole shaft revolutions (at most) the stroke direction is measured over.
STROKE_REVOLUTIONS = 4
# Stroke arrow in the 3D view: m of arrow per m of stroke (2.6 mm: 0.26 m), and its origin,
# m above the frame's centre (over the deck, clear of the solid box).
STROKE_ARROW_SCALE = 100.0
STROKE_ARROW_LIFT = 0.03
STROKE_COLOR = np.array([20, 110, 230])
# Operating figures of monitor/metrics shown per sensor, and the titles of their plots. The keys
# come from vibsep_core.names, not vibsep_core.figures: that module would cost the visualizer
# half a second of start-up (scipy.optimize and numba).
FIGURES = (*FIGURE_KEYS, 'speed_rpm')
FIGURE_TITLES = {'stroke_mm': 'stroke (mm)', 'acceleration_g': 'acceleration (g)',
                 'working_angle_deg': 'working angle (deg)', 'lateral_mm': 'lateral motion (mm)',
                 'rectilinearity': 'rectilinearity', 'speed_rpm': 'speed (rpm)'}
# The monitor's statuses that are not sensors: the spreads across sensors, the exciters' phase.
SPREAD_STATUS = 'spread'
EXCITERS_STATUS = 'exciters'
# The figures against the machine's specification: one text log per figure, spec/<key>, and
# in each figure's plot the nominal and the bands' bounds (spec_entity).
SPEC_TEXT = 'spec'
SPEC_BOUNDS = ('nominal', 'warn_low', 'warn_high', 'error_low', 'error_high')


def figure_entity(key: str, sensor: str) -> str:
    """Entity of one operating figure of one sensor: ``plots/figures/<key>/<sensor>``."""
    return f'plots/figures/{key}/{rr.escape_entity_path_part(sensor)}'


def spec_entity(key: str, bound: str) -> str:
    """Entity of one bound of :data:`SPEC_BOUNDS` of figure ``key``: ``plots/figures/<key>/spec/<bound>``."""
    return f'plots/figures/{key}/spec/{bound}'


# Present once the monitor has published (the twin's own sensors); the springs always are.
FIGURE_ENTITY_PATHS = tuple(figure_entity(key, name)
                            for key in FIGURES for name in DEFAULT_SENSOR_NAMES)
# Shaft marker radius in the 3D view, m: the true eccentricity y_d (mm) would be invisible.
MASS_MARKER_RADIUS = 0.06
FRAME_HALF_HEIGHT = 0.04
TRAIL_COLOR = np.array([230, 120, 0])
TRAIL_BACKGROUND = np.array([235, 235, 235])
# Leaf springs in the 3D view: from the spring point down (+x paper), m.
SPRING_LENGTH = 0.2
SPRING_RADIUS = 0.012
# Stiffness factor colours: nominal and above, the diagnosis' WARN and ERROR limits.
HEALTHY_COLOR = np.array([40, 170, 60])
WARN_COLOR = np.array([240, 170, 0])
ERROR_COLOR = np.array([210, 30, 30])
UNKNOWN_COLOR = np.array([150, 150, 150])
# A figure against its specification: the text log's level and colour, the bounds' colours.
TEXT_LEVELS = {Level.OK: 'INFO', Level.WARN: 'WARN', Level.ERROR: 'ERROR'}
LEVEL_COLORS = {Level.OK: HEALTHY_COLOR, Level.WARN: WARN_COLOR, Level.ERROR: ERROR_COLOR}
# auto spectrum: another coordinate is chosen once it moves this much more than the shown one
# (two that move alike, as x and y at beta = 45 deg, would swap at every update otherwise).
SPECTRUM_SWITCH_MARGIN = 0.1


def stiffness_color(factor: float, warn: float = SPRING_WARN,
                    error: float = SPRING_ERROR) -> np.ndarray:
    """Colour of a spring with stiffness ``factor``: green 1.0, amber at WARN, red at ERROR.

    Linear in RGB between green at 1.0, amber at ``warn`` (0.85) and red at ``error`` (0.7);
    green above 1.0, red below ``error``, grey for NaN (unknown).

    Returns
    -------
    numpy.ndarray, shape (3,), uint8
    """
    if not np.isfinite(factor):
        return UNKNOWN_COLOR.astype(np.uint8)
    anchors = (error, warn, 1.0)
    color = [np.interp(factor, anchors, channel)
             for channel in zip(ERROR_COLOR, WARN_COLOR, HEALTHY_COLOR, strict=True)]
    return np.round(color).astype(np.uint8)


def spring_points(params: Params) -> np.ndarray:
    """The four leaf-spring points (4, 3), m, paper body frame, in corner order.

    As :func:`vibsep_core.sensors.corner_positions` (a test checks), which would bring numba
    and the model into the visualizer's start-up.
    """
    return np.array([[params.x_1, y * params.y_1, z * params.z_1] for y, z in CORNER_SIGNS],
                    dtype=float)


def spring_lever_arms(params: Params) -> np.ndarray:
    """Distance of the spring points from the paper x, y and z axes (3,), m.

    A rotation ``psi``, ``theta`` or ``phi`` (rad) moves a spring point by about this times the
    angle; the four points are symmetric, so one distance per axis.
    """
    point = np.abs(spring_points(params)[0])
    return np.array([np.hypot(point[1], point[2]), np.hypot(point[0], point[2]),
                     np.hypot(point[0], point[1])])


def spectrum_choice(coordinates: ArrayLike, lever_arms: ArrayLike, current: int | None = None,
                    margin: float = SPECTRUM_SWITCH_MARGIN) -> int:
    """Index into :data:`FRAME_COORDINATES` of the coordinate that moves most.

    Motion is the standard deviation over the window: translations in m directly, rotations
    times their spring-point lever arm (:func:`spring_lever_arms`), so both compare as metres
    of spring-point motion.

    Parameters
    ----------
    coordinates : array_like, shape (n, 6)
        Samples of ``(x, y, z, psi, theta, phi)``, m and rad.
    lever_arms : array_like, shape (3,)
        m, for ``psi``, ``theta``, ``phi``.
    current : int, optional
        The coordinate shown now: kept unless another moves ``margin`` more.
    margin : float
        Relative margin (>= 0).

    Returns
    -------
    int
    """
    motion = np.std(np.asarray(coordinates, dtype=float), axis=0) * np.concatenate(
        [np.ones(3), np.asarray(lever_arms, dtype=float)])
    best = int(np.argmax(motion))
    if current is not None and not motion[best] > (1.0 + margin) * motion[current]:
        return current
    return best


def stroke_direction(times_ns: ArrayLike, positions: ArrayLike, speed: float,
                     revolutions: int = STROKE_REVOLUTIONS) -> TrajectoryMetrics | None:
    """The frame centre's stroke over the last whole shaft revolutions, in the deck's vertical plane.

    The samples after ``t_last - k T`` (``T = 2 pi / |speed|``, ``k`` the most whole
    revolutions, at most ``revolutions``, that the samples span) are measured by
    :func:`vibsep_core.sifting.trajectory_metrics` in the paper ``x``-``y`` plane (``z`` left
    out): ``direction`` is the principal axis (oriented up), ``direction_deg`` the working
    angle, ``2 amplitude_m`` the stroke of a harmonic motion (the ellipse's major axis).

    Parameters
    ----------
    times_ns : array_like, shape (n,)
        Sample times, ns, increasing.
    positions : array_like, shape (n, 2)
        Paper ``x`` (down) and ``y`` of the frame's centre, m.
    speed : float
        Shaft speed, rad/s.
    revolutions : int
        Most revolutions measured (>= 1).

    Returns
    -------
    vibsep_core.sifting.TrajectoryMetrics or None
        None when the shafts stand still, the samples span less than one revolution or hold
        fewer than three samples in it.
    """
    times = np.asarray(times_ns, dtype=np.int64)
    if not abs(speed) > 0 or times.size < 3:
        return None
    period_ns = 2e9 * np.pi / abs(speed)
    whole = min(int(revolutions), int((times[-1] - times[0]) // period_ns))
    if whole < 1:
        return None
    kept = times > times[-1] - whole * period_ns
    if np.count_nonzero(kept) < 3:
        return None
    plane = np.asarray(positions, dtype=float)[kept]
    return trajectory_metrics(np.column_stack([plane, np.zeros(len(plane))]))


def stamp_ns(header: Any) -> int:
    """Integer nanoseconds of a ``std_msgs/Header`` stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def paper_angles(quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """``(psi, theta, phi)`` of a world-frame orientation, ``R = Rx(psi) Ry(theta) Rz(phi)``.

    Parameters
    ----------
    quaternion_xyzw : array_like, shape (4,)
        Orientation of the frame in ``vibsep/world``.

    Returns
    -------
    numpy.ndarray, shape (3,)
        Angles in rad about the paper frame's axes.
    """
    x, y, z, w = quaternion_xyzw
    ros = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    r = PAPER_TO_ROS.T @ ros @ PAPER_TO_ROS
    return np.array([np.arctan2(-r[1, 2], r[2, 2]), np.arcsin(np.clip(r[0, 2], -1.0, 1.0)),
                     np.arctan2(-r[0, 1], r[0, 0])])


def _scaled_axis_angle(quaternion_xyzw: Sequence[float], scale: float) -> rr.RotationAxisAngle:
    xyz = np.asarray(quaternion_xyzw[:3], dtype=float)
    w = float(quaternion_xyzw[3])
    norm = np.linalg.norm(xyz)
    if norm < 1e-15:
        return rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], radians=0.0)
    return rr.RotationAxisAngle(axis=xyz / norm, radians=scale * 2.0 * np.arctan2(norm, w))


def spectrum_view_name(coordinate: str | None, chosen: bool) -> str:
    """Name of the spectrum view: which coordinate, and whether it was chosen as moving most."""
    if coordinate is None:
        return 'amplitude spectrum of the coordinate that moves most'
    unit = 'm' if coordinate in 'xyz' else 'rad'
    return f'amplitude spectrum of {coordinate} ({unit}{", moves most" if chosen else ""})'


def blueprint(spectrum_name: str, independent_shafts: bool = False,
              spec: bool = False) -> rrb.Blueprint:
    """Layout on first open: 3D scene, the sensors' figures beside it, then the twin's plots.

    With ``independent_shafts`` (a self-synchronised drive) the shaft view holds both shafts'
    speeds and a view of the phase difference follows it; with ``spec`` a text log of the
    figures against the specification follows the figures.
    """
    against = [rrb.TextLogView(origin=SPEC_TEXT, name='figures against the specification')
               ] if spec else []
    if independent_shafts:
        shafts = [rrb.TimeSeriesView(origin='plots/shaft',
                                     name='shaft 1, shaft 2 speed, setpoint (rad/s)'),
                  rrb.TimeSeriesView(origin='plots/phase',
                                     name='phase difference phi_1 - phi_2 (deg)')]
    else:
        shafts = [rrb.TimeSeriesView(origin='plots/shaft', name='shaft speed, setpoint (rad/s)')]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin='world', name='separator (motion magnified)'),
            rrb.Vertical(*(rrb.TimeSeriesView(origin=f'plots/figures/{key}',
                                              name=f'{FIGURE_TITLES[key]} per sensor')
                           for key in FIGURES), *against),
            rrb.Vertical(
                rrb.TimeSeriesView(origin='plots/coordinates', name='frame x, y, z (m)',
                                   contents=[f'plots/coordinates/{c}' for c in 'xyz']),
                rrb.TimeSeriesView(
                    origin='plots/coordinates', name='frame psi, theta, phi (rad)',
                    contents=[f'plots/coordinates/{c}' for c in ('psi', 'theta', 'phi')]),
                *shafts,
                rrb.TimeSeriesView(origin='plots/motor', name='motor torque (N m)'),
                rrb.BarChartView(origin='spectrum', name=spectrum_name),
            ),
            column_shares=[3, 2, 2],
        ),
        collapse_panels=True,
    )


class SeparatorScene:
    """Log the twin's messages to a Rerun recording.

    Parameters
    ----------
    recording : rerun.RecordingStream
        Where to log (already connected to its sink).
    params : vibsep_core.params.Params
        Machine geometry: spring points (box size), shaft mounts, force angle.
    motion_scale : float
        Magnification of frame displacement and rotation in the 3D view (> 0).
    trail_length : int
        Past positions kept per sifting point (>= 1).
    spectrum_coordinate : str
        One of :data:`SPECTRUM_COORDINATES`: ``auto`` (the one that moves most) or a frame
        coordinate.
    spectrum_window : float
        Seconds of the coordinate analysed (> 0).
    spectrum_period : float
        Seconds of simulation time between spectrum updates (> 0).
    batch_period : float
        Seconds of simulation time gathered before the samples are sent (>= 0).
    scene_period : float
        Seconds of simulation time between two drawings of the 3D scene (>= 0; 0 draws
        every sample).
    derived_period : float
        Seconds of simulation time between two values of the derived series: the stroke
        arrow, the phase difference and shaft 2's speed (> 0).
    spec : vibsep_core.spec.Spec, optional
        The machine's specification: each figure of ``monitor/metrics`` against it, with its
        nominal and bands. None (default): the nominal and levels the monitor adds to its
        metrics (``nominal/<figure>``, ``level/<figure>`` ...), if it does.
    blueprint_file : str or Path, optional
        Blueprint file (``.rbl``) kept up to date with the layout, for a recording cut into
        segments: the recording then gets the blueprint once, at the start, and
        :meth:`log_static` does not send it again. None (default): every change of the
        layout is sent to the recording.

    Notes
    -----
    rerun-sdk 0.41 keeps about 600 KiB and two threads of every blueprint it builds
    (``send_blueprint``, ``Blueprint.save``: each a new blueprint stream that is never
    freed). The scene builds one only when the layout changes (the spectrum view's name, the
    shafts found independent, a specification seen); with ``blueprint_file``, one per
    distinct layout (at most four per name of :func:`spectrum_view_name`, 52), however long
    it runs.
    """

    def __init__(self, recording: rr.RecordingStream, params: Params, *, motion_scale: float = 20.0,
                 trail_length: int = 60, spectrum_coordinate: str = 'auto',
                 spectrum_window: float = 2.0, spectrum_period: float = 0.5,
                 batch_period: float = 0.25, scene_period: float = 0.02,
                 derived_period: float = 0.1, spec: Spec | None = None,
                 blueprint_file: str | os.PathLike[str] | None = None) -> None:
        if not motion_scale > 0:
            raise ValueError(f'motion_scale: must be > 0 (got {motion_scale})')
        if not trail_length >= 1:
            raise ValueError(f'trail_length: must be >= 1 (got {trail_length})')
        if not (spectrum_window > 0 and spectrum_period > 0):
            raise ValueError('spectrum_window, spectrum_period: must be > 0 s '
                             f'(got {spectrum_window}, {spectrum_period})')
        if not (batch_period >= 0 and scene_period >= 0):
            raise ValueError('batch_period, scene_period: must be >= 0 s '
                             f'(got {batch_period}, {scene_period})')
        if not derived_period > 0:
            raise ValueError(f'derived_period: must be > 0 s (got {derived_period})')
        self.recording = recording
        self.params = params
        self.motion_scale = float(motion_scale)
        self._spectrum_window_ns = int(spectrum_window * 1e9)
        self._spectrum_period_ns = int(spectrum_period * 1e9)
        self._next_spectrum_ns: int | None = None
        # (ns, the six frame coordinates) of the last spectrum_window.
        self._history: deque[tuple[int, np.ndarray]] = deque()
        self._lever_arms = spring_lever_arms(params)
        # The coordinate the spectrum shows (index; None until auto has chosen one).
        self.shown_index: int | None = None
        # Latest spring colours and labels logged (None: none yet), and sensors seen.
        self._springs: tuple[np.ndarray, list[str]] | None = None
        self._figure_series: dict[str, str] = {}  # entity -> sensor name
        self._trails: deque[np.ndarray] = deque(maxlen=int(trail_length))
        self._rest_points: np.ndarray | None = None
        self._batch_period_ns = int(batch_period * 1e9)
        self._scene_period_ns = int(scene_period * 1e9)
        self._derived_period_ns = int(derived_period * 1e9)
        # Whether the shafts turn independently (a phase difference seen), the latest shaft 1
        # speed (rad/s; None: none yet), and the sums over the derived period of the phase
        # difference's cosine and sine and of shaft 2's speed, and their count.
        self.independent_shafts = False
        self._speed: float | None = None
        self._phase_sums = [0.0, 0.0, 0.0]
        self._phase_count = 0
        # The specification, whether figures against one are shown, and the styles of the
        # bounds' series logged (entity -> (name, colour)).
        self.spec = spec
        self._tolerances = {} if spec is None else {t.key: t for t in spec.tolerances}
        self.spec_shown = spec is not None
        self._spec_series: dict[str, tuple[str, np.ndarray]] = {}
        # Entity -> (times in ns, rows) not sent yet; the oldest time buffered (None: empty).
        self._pending: dict[str, tuple[list[int], list[Any]]] = {}
        self._batch_start_ns: int | None = None
        # Next simulation time the 3D scene is drawn, per message kind.
        self._next_draw_ns: dict[str, int] = {}
        # Simulation time of the latest message shown, ns, and how many were shown.
        self.last_time_ns = 0
        self.shown = 0
        self.blueprint_file = None if blueprint_file is None else Path(blueprint_file)
        # The layout sent last, blueprint()'s arguments (None: none sent yet), and the .rbl
        # contents of each layout built.
        self._layout: tuple[str, bool, bool] | None = None
        self._saved_layouts: dict[tuple[str, bool, bool], bytes] = {}
        recording.set_log_time_enabled(False)
        recording.set_log_tick_enabled(False)
        self.set_spectrum_coordinate(spectrum_coordinate)
        self._log_static_geometry()

    @property
    def scene_period(self) -> float:
        """s of simulation time between two drawings of the 3D scene; set by the visualizer
        when it sheds the 3-D view rate (:mod:`vibsep_ros.common.shedding`)."""
        return self._scene_period_ns * 1e-9

    @scene_period.setter
    def scene_period(self, seconds: float) -> None:
        if not seconds >= 0:
            raise ValueError(f'scene_period: must be >= 0 s (got {seconds!r})')
        self._scene_period_ns = int(seconds * 1e9)

    def set_spectrum_coordinate(self, coordinate: str) -> None:
        """Analyse another coordinate from now on (one of :data:`SPECTRUM_COORDINATES`)."""
        if coordinate not in SPECTRUM_COORDINATES:
            raise ValueError(f'spectrum_coordinate: must be one of {SPECTRUM_COORDINATES} '
                             f'(got {coordinate!r})')
        self.spectrum_coordinate = coordinate
        self.shown_index = None if coordinate == 'auto' else FRAME_COORDINATES.index(coordinate)
        self._send_blueprint()

    @property
    def shown_coordinate(self) -> str | None:
        """The coordinate the spectrum shows (None until ``auto`` has chosen one)."""
        return None if self.shown_index is None else FRAME_COORDINATES[self.shown_index]

    def _send_blueprint(self) -> None:
        """Lay the views out again if the layout changed (see the Notes)."""
        layout = (spectrum_view_name(self.shown_coordinate, self.spectrum_coordinate == 'auto'),
                  self.independent_shafts, self.spec_shown)
        if layout == self._layout:
            return
        first = self._layout is None
        self._layout = layout
        if first or self.blueprint_file is None:
            self.recording.send_blueprint(blueprint(*layout))
        if self.blueprint_file is not None:
            self._save_blueprint(layout, self.blueprint_file)

    def _save_blueprint(self, layout: tuple[str, bool, bool], path: Path) -> None:
        """Replace the ``.rbl`` at ``path`` (:attr:`blueprint_file`) with ``layout``
        (:func:`blueprint`'s arguments)."""
        partial = path.with_name(path.name + '.partial')
        contents = self._saved_layouts.get(layout)
        if contents is None:
            open_recording_file(partial, 'wb').close()  # 0644, as the .rrd files
            # A RecordingStream always has an application id (its constructor requires one).
            blueprint(*layout).save(
                rr.get_application_id(recording=self.recording),  # type: ignore[arg-type]
                partial)
            self._saved_layouts[layout] = partial.read_bytes()
        else:
            with open_recording_file(partial, 'wb') as stream:
                stream.write(contents)
        # Renamed into place: a viewer opening the .rbl never reads half of it.
        os.replace(partial, path)

    def log_static(self) -> None:
        """Log the static data again (into a new ``.rrd`` segment), not the blueprint.

        The blueprint is in the first segment and, up to date, in :attr:`blueprint_file`.
        The springs' latest colours are logged again at the latest time, so the new segment
        shows them before the next diagnosis.
        """
        self._log_static_geometry()
        for entity, sensor in self._figure_series.items():
            self._log_series_name(entity, sensor)
        if self.independent_shafts:
            self._log_shaft_series_names()
        for entity, (name, color) in self._spec_series.items():
            self._log_spec_style(entity, name, color)
        if self._springs is not None:
            self._add(SPRINGS, self.last_time_ns, self._springs)

    def _set_time(self, nanoseconds: int) -> None:
        self.last_time_ns = nanoseconds
        self.recording.set_time(TIMELINE, duration=np.timedelta64(nanoseconds, 'ns'))

    def _log_static_geometry(self) -> None:
        p = self.params
        half = vector_to_ros([FRAME_HALF_HEIGHT, p.y_1, p.z_1])
        # Styles, static, so each sample carries only its positions.
        for index in (1, 2):
            self.recording.log(f'world/frame/shaft_{index}/mass', rr.Points3D.from_fields(
                radii=[0.025], colors=[[200, 40, 40]]), static=True)
        self.recording.log('world/frame/force', rr.Arrows3D.from_fields(
            origins=[[0.0, 0.0, 0.0]], colors=[[220, 30, 160]]), static=True)
        self.recording.log(STROKE, rr.Arrows3D.from_fields(
            colors=[STROKE_COLOR], radii=[0.006], show_labels=True), static=True)
        self.recording.log('world/sifting/points', rr.Points3D.from_fields(
            radii=[0.012], colors=[[250, 220, 40]]), static=True)
        self.recording.log('world/sifting/trails', rr.Points3D.from_fields(radii=[0.004]),
                           static=True)
        self.recording.log('world/frame/box', rr.Boxes3D(
            half_sizes=[np.abs(half)], colors=[[90, 140, 200]], fill_mode='solid'), static=True)
        springs = [vector_to_ros([point, np.add(point, [SPRING_LENGTH, 0.0, 0.0])])
                   for point in spring_points(p)]
        self.recording.log(SPRINGS, rr.LineStrips3D.from_fields(
            strips=springs, radii=[SPRING_RADIUS], show_labels=True), static=True)
        for index, mount in enumerate((p.r_O21, p.r_O22), 1):
            # Each shaft turns about the frame's z axis (paper frame) at its mount.
            ends = vector_to_ros([np.add(mount, [0, 0, -p.z_1]), np.add(mount, [0, 0, p.z_1])])
            self.recording.log(f'world/frame/shaft_{index}', rr.LineStrips3D(
                [ends], colors=[[60, 60, 60]], radii=[0.008]), static=True)

    # -- batching ----------------------------------------------------------------------------

    def _add(self, entity: str, nanoseconds: int, row: Any) -> None:
        times, rows = self._pending.setdefault(entity, ([], []))
        times.append(nanoseconds)
        rows.append(row)

    def _draw_due(self, kind: str, nanoseconds: int, period_ns: int | None = None) -> bool:
        """Whether ``kind`` is drawn at this sample: every ``period_ns`` (default
        ``scene_period``; a time that went back starts again)."""
        period_ns = self._scene_period_ns if period_ns is None else period_ns
        due = self._next_draw_ns.get(kind)
        if due is not None and due - period_ns <= nanoseconds < due:
            return False
        self._next_draw_ns[kind] = nanoseconds + period_ns
        return True

    def _sample_done(self, nanoseconds: int) -> None:
        if self._springs is None:
            # Grey and labelled from the first sample on, until a diagnosis arrives.
            self._set_springs(nanoseconds, [np.nan] * 4, [np.nan] * 4, [False] * 4)
        if self._batch_start_ns is None:
            self._batch_start_ns = nanoseconds
        elif abs(nanoseconds - self._batch_start_ns) >= self._batch_period_ns:
            self.flush()

    def flush(self) -> None:
        """Send every buffered sample to the recording, one ``send_columns`` per entity."""
        for entity, (times, rows) in self._pending.items():
            if times:
                self.recording.send_columns(
                    entity, indexes=[rr.TimeColumn(
                        TIMELINE, duration=np.array(times, dtype='timedelta64[ns]'))],
                    columns=_columns(entity, rows))
        self._pending.clear()
        self._batch_start_ns = None

    # -- message handlers (one per topic) ----------------------------------------------------

    def on_pose(self, message: Any) -> None:
        """``frame/pose`` (geometry_msgs/PoseStamped): frame transform and six coordinates."""
        position = message.pose.position
        orientation = message.pose.orientation
        self.add_pose(stamp_ns(message.header), (position.x, position.y, position.z),
                      (orientation.x, orientation.y, orientation.z, orientation.w))

    def add_pose(self, nanoseconds: int, position: Sequence[float], quaternion: Sequence[float]) -> None:
        """The frame's pose at ``nanoseconds`` of simulation time: ``position`` (3,) m and
        ``quaternion`` (x, y, z, w), ROS world frame."""
        self.last_time_ns = nanoseconds
        translation = np.array(position)
        if self._draw_due('pose', nanoseconds):
            self._add('world/frame', nanoseconds, (
                self.motion_scale * translation,
                _scaled_axis_angle(quaternion, self.motion_scale)))
        coordinates = np.concatenate([PAPER_TO_ROS.T @ translation, paper_angles(quaternion)])
        for name, value in zip(FRAME_COORDINATES, coordinates.tolist(), strict=True):
            self._add(f'plots/coordinates/{name}', nanoseconds, value)
        self._add_spectrum_sample(nanoseconds, coordinates)
        if self._draw_due('stroke', nanoseconds, self._derived_period_ns):
            self._add_stroke(nanoseconds)
        self._sample_done(nanoseconds)

    def _add_stroke(self, nanoseconds: int) -> None:
        """The stroke arrow from the frame centre's last revolutions (the spectrum's history)."""
        if self._speed is None or not abs(self._speed) > 0:
            return
        start = nanoseconds - STROKE_REVOLUTIONS * 2e9 * np.pi / abs(self._speed)
        tail = []
        for sample in reversed(self._history):
            tail.append(sample)
            if sample[0] <= start:
                break
        tail.reverse()
        coordinates = np.array([c for _, c in tail])
        metrics = stroke_direction([t for t, _ in tail], coordinates[:, :2], self._speed)
        if metrics is None or not np.isfinite(metrics.direction_deg):
            return
        stroke = 2.0 * metrics.amplitude_m
        centre = self.motion_scale * vector_to_ros(coordinates[:, :3].mean(axis=0))
        self._add(STROKE, nanoseconds, (
            centre + vector_to_ros([-(FRAME_HALF_HEIGHT + STROKE_ARROW_LIFT), 0.0, 0.0]),
            STROKE_ARROW_SCALE * stroke * vector_to_ros(metrics.direction),
            # abs: round-off puts an angle of 0 at -1e-17 (its range is [0, 90]).
            f'working angle {abs(metrics.direction_deg):.1f}°, stroke {1e3 * stroke:.2f} mm'))

    def on_joint_states(self, message: Any) -> None:
        """``shafts/joint_states``: eccentric masses, force direction, speed and torque.

        Each shaft in its own sense (:func:`vibsep_ros.interface.conversions.shaft_joint_values`):
        ``position = [phi_1, -phi_2]``, so ``phi_1 - phi_2 = position[0] + position[1]``
        (exactly 0 for the geared drive, or with one shaft only).
        """
        nanoseconds = stamp_ns(message.header)
        self.last_time_ns = nanoseconds
        angle, speed = float(message.position[0]), float(message.velocity[0])
        both = len(message.position) > 1 and len(message.velocity) > 1
        # phi_2 and its rate: shaft 2 turns at -phi_2.
        angle_2 = -float(message.position[1]) if both else angle
        speed_2 = -float(message.velocity[1]) if both else speed
        self._speed = speed
        delta = wrap(angle - angle_2)
        if not self.independent_shafts and abs(delta) > INDEPENDENT_SHAFTS_RAD:
            self.independent_shafts = True
            self._log_shaft_series_names()
            self._send_blueprint()
        if self._draw_due('joints', nanoseconds):
            p = self.params
            force = np.zeros(3)
            for index, (mount, phase, rate) in enumerate(
                    ((p.r_O21, p.beta + angle, speed), (p.r_O22, p.beta - angle_2, speed_2)), 1):
                # Rz(beta) Rz(phi_1) (0, y_d, 0), Rz(beta) Rz(-phi_2) (0, y_d, 0): the mass
                # direction in the frame (paper axes).
                direction = np.array([-np.sin(phase), np.cos(phase), 0.0])
                force += p.M_d * p.y_d * rate ** 2 * direction
                self._add(f'world/frame/shaft_{index}/mass', nanoseconds, vector_to_ros(
                    np.asarray(mount) + MASS_MARKER_RADIUS * direction))
            peak = p.M_d * p.y_d * max(speed ** 2 + speed_2 ** 2, 1e-12)
            self._add('world/frame/force', nanoseconds, 0.3 * vector_to_ros(force) / peak)
        self._add('plots/shaft/speed', nanoseconds, speed)
        if len(message.effort):
            self._add('plots/motor/torque', nanoseconds, float(message.effort[0]))
        if self.independent_shafts:
            self._add_phase_sample(nanoseconds, delta, speed_2)
        self._sample_done(nanoseconds)

    def _add_phase_sample(self, nanoseconds: int, delta: float, speed_2: float) -> None:
        """Gather the phase difference (rad) and shaft 2's speed; log their means every
        ``derived_period`` (the circular mean of the phase, in degrees)."""
        sums = self._phase_sums
        sums[0] += math.cos(delta)
        sums[1] += math.sin(delta)
        sums[2] += speed_2
        self._phase_count += 1
        if self._draw_due('phase', nanoseconds, self._derived_period_ns):
            self._add(PHASE_DIFFERENCE, nanoseconds,
                      math.degrees(wrap(math.atan2(sums[1], sums[0]))))
            self._add(SPEED_2, nanoseconds, sums[2] / self._phase_count)
            self._phase_sums = [0.0, 0.0, 0.0]
            self._phase_count = 0

    def _log_shaft_series_names(self) -> None:
        for entity, name in (('plots/shaft/speed', 'shaft 1'), (SPEED_2, 'shaft 2'),
                             (PHASE_DIFFERENCE, 'phi_1 - phi_2 (deg)')):
            self.recording.log(entity, rr.SeriesLines(names=name), static=True)

    def on_setpoint(self, message: Any) -> None:
        """``motor/setpoint`` (std_msgs/Float64, no stamp): logged at the latest sim time."""
        self._add('plots/shaft/setpoint', self.last_time_ns, float(message.data))
        self._sample_done(self.last_time_ns)

    def on_sifting_points(self, message: Any) -> None:
        """``sifting/points`` (geometry_msgs/PoseArray): points and fading trails, magnified."""
        self.add_sifting_points(stamp_ns(message.header), np.array(
            [[p.position.x, p.position.y, p.position.z] for p in message.poses]))

    def add_sifting_points(self, nanoseconds: int, points: np.ndarray) -> None:
        """The sifting-surface points at ``nanoseconds``: ``points`` (n, 3) m, ROS world frame."""
        self.last_time_ns = nanoseconds
        if points.size == 0:
            return
        if self._rest_points is None or self._rest_points.shape != points.shape:
            self._rest_points = points.copy()
        # Slow running mean as the rest position, so a recording that starts mid-motion
        # settles; the magnified display is rest + scale * (point - rest).
        self._rest_points += 0.01 * (points - self._rest_points)
        shown = self._rest_points + self.motion_scale * (points - self._rest_points)
        self._trails.append(shown)
        if self._draw_due('points', nanoseconds):
            trail = np.concatenate(list(self._trails))
            # Older positions fade into the viewer's light background (1 = newest).
            freshness = np.repeat(np.linspace(0.0, 1.0, len(self._trails)), len(points))[:, None]
            colors = TRAIL_BACKGROUND + freshness * (TRAIL_COLOR - TRAIL_BACKGROUND)
            self._add('world/sifting/points', nanoseconds, shown)
            self._add('world/sifting/trails', nanoseconds, (trail, colors.astype(np.uint8)))
        self._sample_done(nanoseconds)

    def on_metrics(self, message: Any) -> None:
        """``monitor/metrics`` (DiagnosticArray): each sensor's operating figures, one series each.

        The spreads' and the exciters' statuses are not sensors and not shown; a value that is
        not a number is left out (``nan`` is kept: a gap in the plot). Against a specification
        (:attr:`spec`, else the monitor's ``nominal/<figure>`` and ``level/<figure>`` keys), each
        specified figure's plot adds its nominal and bands, and its text log one line of every
        sensor's deviation, at the worst sensor's level.
        """
        nanoseconds = stamp_ns(message.header)
        found: dict[str, dict[str, Deviation]] = {}  # figure -> sensor -> deviation
        for status in message.status:
            if status.name in (SPREAD_STATUS, EXCITERS_STATUS):
                continue
            values = {item.key: item.value for item in status.values}
            figures = {}
            for key in FIGURES:
                value = _number(values.get(key))
                if value is not None:
                    entity = figure_entity(key, status.name)
                    if entity not in self._figure_series:
                        self._figure_series[entity] = status.name
                        self._log_series_name(entity, status.name)
                    self._add(entity, nanoseconds, value)
                    figures[key] = value
            for key, item in self._deviations(values, figures).items():
                found.setdefault(key, {})[status.name] = item
        if found:
            self._add_spec(nanoseconds, found)
        self._sample_done(nanoseconds)

    def _deviations(self, values: dict[str, str], figures: dict[str, float]) -> dict[str, Deviation]:
        """One sensor's figures against :attr:`spec`, or as the monitor's keys state them."""
        if self.spec is not None:
            return deviations(self.spec, figures)
        found = {}
        for key in FIGURES:
            nominal, level = _number(values.get(f'nominal/{key}')), values.get(f'level/{key}')
            if nominal is None or level is None or level not in Level.__members__:
                continue
            offset, percent = (_number(values.get(f'{kind}/{key}'))
                               for kind in ('deviation', 'deviation_pct'))
            found[key] = Deviation(key, figures.get(key, math.nan), nominal,
                                   math.nan if offset is None else offset,
                                   math.nan if percent is None else percent, Level[level], '')
        return found

    def _add_spec(self, nanoseconds: int, found: dict[str, dict[str, Deviation]]) -> None:
        """Each figure's nominal and bounds (constant series) and its line of deviations."""
        if not self.spec_shown:
            self.spec_shown = True
            self._send_blueprint()
        for key, sensors in found.items():
            unit = SPEC_RANGES[key][2] if key in SPEC_RANGES else ''
            nominal = next(iter(sensors.values())).nominal
            bounds = {'nominal': (nominal, f'nominal {nominal:g} {unit}', HEALTHY_COLOR)}
            bands = []
            tolerance = self._tolerances.get(key)
            for level in (Level.WARN, Level.ERROR):
                band = None if tolerance is None else tolerance.band(level)
                if tolerance is not None and band is not None:
                    text = f'{level.name} ±{tolerance.band_text(level)}'
                    bands.append(text)
                    low, high = level.name.lower() + '_low', level.name.lower() + '_high'
                    bounds[low] = (nominal - band, text, LEVEL_COLORS[level])
                    bounds[high] = (nominal + band, text, LEVEL_COLORS[level])
            for bound, (value, name, color) in bounds.items():
                entity = spec_entity(key, bound)
                if entity not in self._spec_series:
                    self._spec_series[entity] = (name, color)
                    self._log_spec_style(entity, name, color)
                self._add(entity, nanoseconds, value)
            worst = max(item.level for item in sensors.values())
            stated = f'nominal {nominal:g} {unit}' + (f' ({", ".join(bands)})' if bands else '')
            self._add(f'{SPEC_TEXT}/{key}', nanoseconds, (
                f'{FIGURE_TITLES[key]} against {stated}: ' + ', '.join(
                    f'{sensor} {_deviation_text(item, unit)} {item.level.name}'
                    for sensor, item in sensors.items()), worst))

    def _log_spec_style(self, entity: str, name: str, color: np.ndarray) -> None:
        self.recording.log(entity, rr.SeriesLines(names=name, colors=[color], widths=[1.0]),
                           static=True)

    def _log_series_name(self, entity: str, sensor: str) -> None:
        self.recording.log(entity, rr.SeriesLines(names=sensor), static=True)

    def on_health(self, message: Any) -> None:
        """``monitor/health`` (DiagnosticArray): the springs coloured and labelled by factor."""
        statuses = {status.name: {item.key: item.value for item in status.values}
                    for status in message.status}
        factors: list[float] = []
        stds: list[float] = []
        observable: list[bool] = []
        for index in range(1, 5):
            values = statuses.get(f'spring_{index}', {})
            factor, std = _number(values.get('factor')), _number(values.get('std'))
            factors.append(np.nan if factor is None else factor)
            stds.append(np.nan if std is None else std)
            observable.append(values.get('observable') == 'true')
        nanoseconds = stamp_ns(message.header)
        self._set_springs(nanoseconds, factors, stds, observable)
        self._sample_done(nanoseconds)

    def _set_springs(self, nanoseconds: int, factors: Sequence[float], stds: Sequence[float],
                     observable: Sequence[bool]) -> None:
        colors, labels = [], []
        for index, (factor, std, seen) in enumerate(zip(factors, stds, observable, strict=True),
                                                    1):
            if not np.isfinite(factor):
                colors.append(UNKNOWN_COLOR.astype(np.uint8))
                labels.append(f'spring {index}: no diagnosis yet')
            elif not seen:
                colors.append(UNKNOWN_COLOR.astype(np.uint8))
                labels.append(f'spring {index}: not observable')
            else:
                colors.append(stiffness_color(factor))
                labels.append(f'spring {index}: {factor:.2f} ± {std:.2f}' if np.isfinite(std)
                              else f'spring {index}: {factor:.2f}')
        self._springs = (np.array(colors, dtype=np.uint8), labels)
        self._add(SPRINGS, nanoseconds, self._springs)

    # -- spectrum ------------------------------------------------------------------------------

    def _add_spectrum_sample(self, nanoseconds: int, coordinates: np.ndarray) -> None:
        if self._history and nanoseconds <= self._history[-1][0]:
            # Time went back (reset, or a replay loop): start a new window.
            self._history.clear()
            self._next_spectrum_ns = None
        self._history.append((nanoseconds, coordinates))
        while nanoseconds - self._history[0][0] > self._spectrum_window_ns:
            self._history.popleft()
        if self._next_spectrum_ns is None:
            self._next_spectrum_ns = nanoseconds + self._spectrum_period_ns
        if nanoseconds >= self._next_spectrum_ns and len(self._history) >= 16:
            self._next_spectrum_ns = nanoseconds + self._spectrum_period_ns
            self._log_spectrum()

    def _log_spectrum(self) -> None:
        times = np.array([t for t, _ in self._history], dtype=float) * 1e-9
        coordinates = np.array([c for _, c in self._history])
        if self.spectrum_coordinate == 'auto':
            chosen = spectrum_choice(coordinates, self._lever_arms, self.shown_index)
            if chosen != self.shown_index:
                self.shown_index = chosen
                self._send_blueprint()
        values = coordinates[:, self.shown_index]
        # Stamps can skip (pause, a lost message): resample onto a uniform grid at the median
        # spacing, as the spectrum needs uniform samples.
        dt = float(np.median(np.diff(times)))
        grid = np.arange(times[0], times[-1] + 0.5 * dt, dt)
        result = amplitude_spectrum(grid, np.interp(grid, times, values - values.mean()))
        self._set_time(self._history[-1][0])
        self.recording.log('spectrum', rr.BarChart(
            result.amplitude, abscissa=result.frequency_hz))


def _number(text: str | None) -> float | None:
    """A message's number (``repr`` of a float, or ``nan``); None when absent or not a number."""
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        return None


def _deviation_text(item: Deviation, unit: str) -> str:
    """A figure's value and deviation, e.g. ``8.3 (+3.8 %)``; in its unit for a nominal of 0."""
    if not math.isfinite(item.value):
        return 'undefined'
    if math.isfinite(item.deviation_pct):
        return f'{item.value:.4g} ({item.deviation_pct:+.1f} %)'
    return f'{item.value:.4g} ({item.deviation:+.3g} {unit})'


def _columns(entity: str, rows: list[Any]) -> Any:
    """The component columns of one entity's buffered rows (see the handlers)."""
    if entity == 'world/frame':
        return rr.Transform3D.columns(translation=np.array([r[0] for r in rows]),
                                      rotation_axis_angle=[r[1] for r in rows])
    if entity == 'world/frame/force':
        return rr.Arrows3D.columns(vectors=np.array(rows))
    if entity == STROKE:
        return rr.Arrows3D.columns(origins=np.array([r[0] for r in rows]),
                                   vectors=np.array([r[1] for r in rows]),
                                   labels=[r[2] for r in rows])
    if entity == 'world/sifting/points':
        return rr.Points3D.columns(positions=np.concatenate(rows)).partition(
            [len(r) for r in rows])
    if entity == 'world/sifting/trails':
        return rr.Points3D.columns(
            positions=np.concatenate([r[0] for r in rows]),
            colors=np.concatenate([r[1] for r in rows])).partition([len(r[0]) for r in rows])
    if entity == SPRINGS:
        return rr.LineStrips3D.columns(
            colors=np.concatenate([r[0] for r in rows]),
            labels=[label for r in rows for label in r[1]]).partition([len(r[1]) for r in rows])
    if entity.startswith(SPEC_TEXT + '/'):
        return rr.TextLog.columns(text=[r[0] for r in rows],
                                  level=[TEXT_LEVELS[r[1]] for r in rows],
                                  color=np.array([LEVEL_COLORS[r[1]] for r in rows]))
    if entity.startswith('world/'):
        return rr.Points3D.columns(positions=np.array(rows))
    return rr.Scalars.columns(scalars=np.array(rows, dtype=float))


def log_message(scene: SeparatorScene, relative_topic: str, message: Any) -> bool:
    """Dispatch a message by its topic relative to the twin's namespace; False if not shown."""
    handler = {
        interface.FRAME_POSE: scene.on_pose,
        interface.JOINT_STATES: scene.on_joint_states,
        interface.SETPOINT: scene.on_setpoint,
        interface.SIFTING_POINTS: scene.on_sifting_points,
        interface.MONITOR_METRICS: scene.on_metrics,
        interface.MONITOR_HEALTH: scene.on_health,
    }.get(relative_topic)
    if handler is None:
        return False
    handler(message)
    scene.shown += 1
    return True
