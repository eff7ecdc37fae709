"""The phase between the two exciters of a self-synchronised machine, over a window (no rclpy).

Without a gear (``drive: self_synchronised``) ``shafts/joint_states`` carries each shaft in its
own sense of rotation, ``position = [phi_1, -phi_2]``, so the phase difference the exciters hold
is ``delta = phi_1 - phi_2 = position[0] + position[1]`` (:class:`vibsep_ros.analysis.figures.ShaftSeries`).
Over the joint states of a window :func:`exciter_phase` gives

- ``phase_difference_rad``: the circular mean of ``delta``, wrapped to (-pi, pi];
- ``phase_drift_rad_s``: the least-squares slope of the unwrapped ``delta`` against time;
- ``phase_slip_turns``: the change of the unwrapped ``delta`` over the window in whole turns
  (signed; 2 pi rad a turn);
- ``shaft_1_speed_rpm``, ``shaft_2_speed_rpm``: the mean speeds, each in its own sense;

and the exciters count as locked while ``|drift| <= drift_limit`` and they slipped less than a
whole turn. :class:`ImpliedStroke` turns a phase difference into the stroke direction it gives the
machine by :mod:`vibsep_core.synchronisation` (the averaged theory's steady response of the frame
to both exciters at that phase), so a plant reads a drifting phase as a turning working angle.

A geared machine publishes ``position[1] = -position[0]``: ``delta`` is 0 throughout and there is
nothing to report (None).
"""

import dataclasses
import math

import numpy as np

from vibsep_core import synchronisation
from vibsep_core.params import Params
from vibsep_ros.analysis.figures import ShaftSeries

#: The monitor's default WARN threshold of the phase drift, rad/s: locked exciters wobble by
#: milliradians within a revolution (``M_d y_d g / (J W^2)``, 2.5 mrad for the paper's machine),
#: so a slope of 0.2 rad/s (0.4 rad over a 2 s window) is the phase walking away.
PHASE_DRIFT_WARN_RAD_S = 0.2
#: Largest ``|delta|`` (rad) over a window that is the gear's constant 0 (a geared machine).
GEARED_DELTA_RAD = 1e-9
#: Fewest joint states in a window that give a phase.
MIN_JOINT_STATES = 8
_RPM = 60.0 / (2.0 * math.pi)


@dataclasses.dataclass(frozen=True)
class ExciterPhase:
    """The exciters' phase over one window.

    Attributes
    ----------
    phase_difference_rad : float
        Circular mean of ``phi_1 - phi_2``, rad, (-pi, pi].
    phase_drift_rad_s : float
        Slope of the unwrapped phase difference, rad/s.
    phase_slip_turns : float
        Change of the unwrapped phase difference from the window's first joint state to its last,
        turns (signed).
    shaft_1_speed_rpm, shaft_2_speed_rpm : float
        Mean speeds, rpm, each shaft in the sense its motor drives it.
    span_s : float
        Time from the window's first joint state to its last, s.
    samples : int
        Joint states in the window.
    """

    phase_difference_rad: float
    phase_drift_rad_s: float
    phase_slip_turns: float
    shaft_1_speed_rpm: float
    shaft_2_speed_rpm: float
    span_s: float
    samples: int

    def locked(self, drift_limit: float = PHASE_DRIFT_WARN_RAD_S) -> bool:
        """Whether the exciters hold their phase: ``|drift| <= drift_limit`` (rad/s) and less than
        a whole turn slipped in the window."""
        return abs(self.phase_drift_rad_s) <= drift_limit and abs(self.phase_slip_turns) < 1.0

    def status(self, drift_limit: float = PHASE_DRIFT_WARN_RAD_S) -> tuple[bool, str]:
        """``(locked, sentence)``: the sentence names the phase, the drift and the threshold."""
        if self.locked(drift_limit):
            return True, (f'exciters locked at a phase difference of {self.phase_difference_rad:+.3f} rad '
                          f'(drift {self.phase_drift_rad_s:+.3f} rad/s, within {drift_limit:g})')
        slipped = (f', {abs(self.phase_slip_turns):.1f} turns slipped in {self.span_s:.1f} s'
                   if abs(self.phase_slip_turns) >= 1.0 else '')
        return False, (f'exciters losing step: phase difference drifting at {self.phase_drift_rad_s:+.3f} rad/s '
                       f'(> {drift_limit:g}){slipped}; shafts at {self.shaft_1_speed_rpm:.1f} and '
                       f'{self.shaft_2_speed_rpm:.1f} rpm')


def exciter_phase(shaft: ShaftSeries, window_s: float, end_ns: int | None = None) -> ExciterPhase | None:
    """The exciters' phase over the joint states of the last ``window_s`` up to ``end_ns``.

    Parameters
    ----------
    shaft : ShaftSeries
        Joint states with shaft 2 (``shaft_2_position``, ``shaft_2_velocity``).
    window_s : float
        s, > 0.
    end_ns : int, optional
        Window end, ns (default the newest joint state).

    Returns
    -------
    ExciterPhase or None
        None when shaft 2 is not in the joint states, when the window holds fewer than
        :data:`MIN_JOINT_STATES` of them, or when the phase difference is the gear's 0.
    """
    if shaft.shaft_2_position is None or shaft.shaft_2_velocity is None or len(shaft.stamps_ns) < 2:
        return None
    stamps = np.asarray(shaft.stamps_ns, dtype=np.int64)
    end = int(stamps[-1]) if end_ns is None else int(end_ns)
    inside = slice(int(np.searchsorted(stamps, end - round(window_s * 1e9), side='right')),
                   int(np.searchsorted(stamps, end, side='right')))
    angle_1 = np.asarray(shaft.angle, dtype=float)[inside]
    position_2 = np.asarray(shaft.shaft_2_position, dtype=float)[inside]
    speed_1 = np.asarray(shaft.speed, dtype=float)[inside]
    speed_2 = -np.asarray(shaft.shaft_2_velocity, dtype=float)[inside]
    times = (stamps[inside] - end) * 1e-9
    known = np.isfinite(position_2) & np.isfinite(speed_2)
    if np.count_nonzero(known) < MIN_JOINT_STATES:
        return None
    # Unwrapped: a source that wraps each angle to one turn steps delta by 2 pi, not the shafts.
    delta = np.unwrap(angle_1[known] + position_2[known])
    if np.max(np.abs(delta)) <= GEARED_DELTA_RAD:
        return None
    times = times[known]
    drift = float(np.polyfit(times - times.mean(), delta, 1)[0])
    mean = math.atan2(float(np.mean(np.sin(delta))), float(np.mean(np.cos(delta))))
    return ExciterPhase(phase_difference_rad=synchronisation.wrap(mean), phase_drift_rad_s=drift,
                        phase_slip_turns=float(delta[-1] - delta[0]) / (2.0 * math.pi),
                        shaft_1_speed_rpm=_RPM * float(np.mean(speed_1[known])),
                        shaft_2_speed_rpm=_RPM * float(np.mean(speed_2[known])),
                        span_s=float(times[-1] - times[0]), samples=int(np.count_nonzero(known)))


class ImpliedStroke:
    """The stroke a phase difference gives a machine (:mod:`vibsep_core.synchronisation`).

    The frame's linear model and the exciters' forces (:func:`vibsep_core.synchronisation.exciter_coupling`,
    six linearisations, about half a second) are built at the first call and kept: they hold at
    every speed.

    Parameters
    ----------
    params : vibsep_core.params.Params
        The machine.
    variant : {'exact', 'paper'}
    """

    def __init__(self, params: Params, variant: str = 'exact') -> None:
        self.params = params
        self.variant = variant
        self._coupling: synchronisation.ExciterCoupling | None = None

    def __call__(self, speed_rad_s: float, phase_difference_rad: float) -> tuple[float, float]:
        """``(working_angle_deg, stroke_mm)`` of the sifting surface's centre with both shafts at
        ``speed_rad_s`` and the phase difference ``phase_difference_rad``."""
        if self._coupling is None:
            self._coupling = synchronisation.exciter_coupling(self.params, self.variant)
        response = self._coupling.response(speed_rad_s, phase_difference_rad)
        result = synchronisation.stroke(self.params, response, self.variant)
        return float(result['working_angle_deg']), float(result['stroke_mm'])  # type: ignore[arg-type]


#: The keys of the exciters' phase in ``monitor/metrics`` (status ``exciters``) and in
#: ``vibsep monitor --json`` (object ``exciters``), besides ``locked``.
PHASE_KEYS = ('phase_difference_rad', 'phase_drift_rad_s', 'phase_slip_turns', 'shaft_1_speed_rpm',
              'shaft_2_speed_rpm', 'implied_working_angle_deg', 'implied_stroke_mm')


def phase_values(phase: ExciterPhase, implied: ImpliedStroke | None,
                 drift_limit: float = PHASE_DRIFT_WARN_RAD_S) -> dict[str, float | bool]:
    """The :data:`PHASE_KEYS` of a window and ``locked``.

    ``implied_working_angle_deg`` and ``implied_stroke_mm`` (the stroke the mean phase difference
    gives at shaft 1's speed) are NaN without ``implied`` or while the exciters are not locked (a
    drifting phase has no stroke direction).
    """
    locked = phase.locked(drift_limit)
    angle = stroke = math.nan
    speed = phase.shaft_1_speed_rpm / _RPM
    if implied is not None and locked and speed > 0:
        angle, stroke = implied(speed, phase.phase_difference_rad)
    return {'phase_difference_rad': phase.phase_difference_rad, 'phase_drift_rad_s': phase.phase_drift_rad_s,
            'phase_slip_turns': phase.phase_slip_turns, 'shaft_1_speed_rpm': phase.shaft_1_speed_rpm,
            'shaft_2_speed_rpm': phase.shaft_2_speed_rpm, 'implied_working_angle_deg': angle,
            'implied_stroke_mm': stroke, 'locked': locked}
