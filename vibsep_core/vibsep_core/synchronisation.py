"""Self-synchronisation of the two exciters: the averaged (Blekhman) theory from the receptances.

Without the gear (``drive = self_synchronised``) each shaft has its own motor, and the two lock
into step, or do not, through the frame's vibration. The first approximation of the method of
averaging (Blekhman, *Vibrational Mechanics*, 2000; Zhao, Wen et al., Shock and Vibration 16,
2009) answers which phase difference ``delta = phi_1 - phi_2`` they hold, whether they hold one,
and at which speed, from the frame's linear model alone:

1. The frame's linear model at shaft speed ``W`` (:func:`vibsep_core.analysis.linearize`, the
   one :mod:`vibsep_core.frf` uses): ``M``, ``C(W)``, ``K`` and the force phasor of each
   exciter alone, ``f_1`` and ``f_2(delta) = f_2(0) exp(-i delta)`` (shaft 2 at ``-phi_2`` is
   the geared shaft at ``gear_phase_error = delta``; ``f`` includes the eccentrics' weight
   moment). ``f(W) = f_g + W^2 f_c`` and ``C(W) = C_0 + W C_1`` exactly, so the model is built
   from two linearisations and evaluated at any speed.
2. Steady response ``X = G(W) (f_1 + f_2)``, ``G = (K - W^2 M + i W C)^-1`` (the receptances),
   both shafts at the common speed ``W``.
3. The torque each motor must give to keep its shaft turning, averaged over a revolution, is the
   power its exciter feeds into the frame divided by ``W``:
   ``P_j = <F_j . q_dot> / W = 1/2 Im(f_j . conj(X))``. (Exact for every coupling that is linear
   in the frame's coordinates: the shaft's torque from the frame and the frame's force from the
   shaft come from the same term of the Lagrangian, and a total derivative averages to zero over
   a period.)
4. ``P_j`` is quadratic in the forces: the difference is
   ``D(delta) = P_1 - P_2 = D_0 + T_c sin(delta + theta)``, with the **capture torque** ``T_c``
   (the amplitude of the exciters' interaction) and the offset ``D_0`` (unequal exciters,
   gravity); the sum ``S(delta) = P_1 + P_2`` is the load of the two motors together.
5. Averaged shaft equations ``J phi_j_ddot = L_j(phi_j_dot) - P_j(delta)``: a steady lock has
   ``L_1(W) - L_2(W) = D(delta)`` and ``L_1(W) + L_2(W) = S(delta)``, and the phase equation
   ``J delta_ddot = L_1 - L_2 - D(delta)`` makes it stable where ``dD/d delta > 0``:
   ``sin(delta + theta) = (dL - D_0) / T_c`` on the branch ``cos(delta + theta) > 0``. With
   ``dL = 0`` and ``D_0 = 0`` that is the stable phase ``delta_0 = -theta``, and a torque
   mismatch ``dL`` shifts it by ``asin(dL / T_c)``: ``sin(delta - delta_0) = dL / T_c``. No lock
   exists for ``|dL - D_0| > T_c``.

The approximation leaves out what is of higher order in the vibration: chiefly the shafts' speed
ripple (the eccentrics' weight, ``M_d g y_d``, and the frame's acceleration torque them once and
twice a revolution), whose phase wobble ``M_d y_d g / (J W^2)`` with ``J = J_zd + M_d y_d^2`` is
the scale of its error in ``delta`` (tests/core/test_synchronisation.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
from numpy.typing import ArrayLike

from . import analysis, frf, model, sifting, steady
from .arrays import ComplexArray, FloatArray
from .params import Params

if TYPE_CHECKING:
    from .integrate import Trajectory

#: Samples per revolution of the synthesised sifting trajectory (whole period: the PCA is exact).
_ELLIPSE_SAMPLES = 32


def _geared(params: Params, **changes: object) -> Params:
    """The geared machine with the same frame and exciters (the linear model's input)."""
    return params.replace(drive="geared", **changes)


@dataclass(frozen=True)
class ExciterCoupling:
    """The frame's linear model and the two exciters' forces at any shaft speed.

    Attributes
    ----------
    mass, stiffness, damping_rest, damping_per_speed : numpy.ndarray
        ``M``, ``K``, ``C_0``, ``C_1`` (6, 6) of the frame: ``C(W) = C_0 + W C_1``.
    force_weight, force_centrifugal : numpy.ndarray
        (2, 6) complex: exciter ``j``'s force phasor is ``f_g[j] + W^2 f_c[j]`` (N, N m) with
        shaft 2 at phase difference 0; at ``delta`` it is times ``exp(-i delta)``.
    """

    mass: FloatArray
    stiffness: FloatArray
    damping_rest: FloatArray
    damping_per_speed: FloatArray
    force_weight: ComplexArray
    force_centrifugal: ComplexArray

    def forces(self, speed: float, delta: float) -> tuple[ComplexArray, ComplexArray]:
        """Force phasors ``(f_1, f_2)`` (6,) of the exciters at ``speed`` (rad/s) and ``delta`` (rad)."""
        both = self.force_weight + speed**2 * self.force_centrifugal
        return both[0], both[1] * np.exp(-1j * delta)

    def dynamic_stiffness(self, speed: float) -> ComplexArray:
        """``K - W^2 M + i W C(W)`` (6, 6); its inverse is the receptance matrix."""
        damping = self.damping_rest + speed * self.damping_per_speed
        matrix: ComplexArray = self.stiffness - speed**2 * self.mass + 1j * speed * damping
        return matrix

    def response(self, speed: float, delta: float) -> ComplexArray:
        """Frame amplitudes ``X`` (6,), m and rad, ``q = Re(X exp(i phi_1))``."""
        f_1, f_2 = self.forces(speed, delta)
        return np.linalg.solve(self.dynamic_stiffness(speed), f_1 + f_2)

    def loads(self, speed: float, delta: float) -> tuple[float, float]:
        """Averaged torques ``(P_1, P_2)`` (N m) the motors must give to hold ``speed`` at ``delta``."""
        f_1, f_2 = self.forces(speed, delta)
        response = np.linalg.solve(self.dynamic_stiffness(speed), f_1 + f_2)
        return (0.5 * float(np.imag(f_1 @ np.conj(response))),
                0.5 * float(np.imag(f_2 @ np.conj(response))))

    def interaction(self, speed: float) -> Interaction:
        """The averaged interaction of the exciters at ``speed``: ``D_0``, ``T_c``, ``theta``, ``S``."""
        values = {}
        for delta in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
            load_1, load_2 = self.loads(speed, delta)
            values[delta] = (load_1 - load_2, load_1 + load_2)
        d = {key: value[0] for key, value in values.items()}
        s = {key: value[1] for key, value in values.items()}
        offset = 0.25 * sum(d.values())
        cosine, sine = 0.5 * (d[0.0] - d[math.pi]), 0.5 * (d[0.5 * math.pi] - d[1.5 * math.pi])
        return Interaction(
            speed=float(speed), offset=offset, capture_torque=math.hypot(cosine, sine),
            angle=math.atan2(cosine, sine), load_mean=0.25 * sum(s.values()),
            load_cosine=0.5 * (s[0.0] - s[math.pi]), load_sine=0.5 * (s[0.5 * math.pi] - s[1.5 * math.pi]))


@dataclass(frozen=True)
class Interaction:
    """The exciters' averaged torques against the phase difference at one speed.

    ``D(delta) = P_1 - P_2 = offset + capture_torque sin(delta + angle)`` and
    ``S(delta) = P_1 + P_2 = load_mean + load_cosine cos(delta) + load_sine sin(delta)``, N m.
    """

    speed: float
    offset: float
    capture_torque: float
    angle: float
    load_mean: float
    load_cosine: float
    load_sine: float

    def difference(self, delta: ArrayLike) -> FloatArray:
        """``D(delta) = P_1 - P_2``, N m."""
        values: FloatArray = self.offset + self.capture_torque * np.sin(np.asarray(delta, dtype=float) + self.angle)
        return values

    def load(self, delta: float) -> float:
        """``S(delta) = P_1 + P_2``, N m."""
        return self.load_mean + self.load_cosine * math.cos(delta) + self.load_sine * math.sin(delta)

    def locked_phase(self, mismatch: float = 0.0) -> float | None:
        """The stable phase difference (rad, wrapped to (-pi, pi]) for a motor torque mismatch
        ``mismatch = L_1 - L_2`` (N m): ``sin(delta + angle) = (mismatch - offset) / T_c`` with
        ``dD/d delta > 0``; None if no lock exists (``|mismatch - offset| > T_c``)."""
        if self.capture_torque <= 0.0:
            return None
        ratio = (mismatch - self.offset) / self.capture_torque
        if abs(ratio) > 1.0:
            return None
        return wrap(math.asin(ratio) - self.angle)

    @property
    def stable_phase(self) -> float | None:
        """The stable phase difference of two equal motors (no mismatch), rad."""
        return self.locked_phase(0.0)

    @property
    def mismatch_range(self) -> tuple[float, float]:
        """The motor torque mismatches ``L_1 - L_2`` (N m) that still lock: ``offset -+ T_c``."""
        return self.offset - self.capture_torque, self.offset + self.capture_torque


def wrap(angle: float) -> float:
    """``angle`` (rad) wrapped to (-pi, pi]."""
    wrapped = math.remainder(angle, 2 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def exciter_coupling(params: Params, variant: str = "exact", reference_speed: float | None = None) -> ExciterCoupling:
    """Build :class:`ExciterCoupling` from six linearisations of the geared machine.

    The frame's matrices come from ``params`` (both exciters on); each exciter's force from the
    machine with the other's unbalance factor 0; each at rest and at ``reference_speed``
    (default ``params.omega``), which fixes the speed-independent and the speed-proportional
    parts exactly.
    """
    speed = params.omega if reference_speed is None else float(reference_speed)
    machine = _geared(params, gear_phase_error=0.0)
    at_rest = analysis.linearize(machine, 0.0, variant)
    spinning = analysis.linearize(machine, speed, variant)
    u_1, u_2 = machine.unbalance_factors
    weight, centrifugal = [], []
    for factors in ((u_1, 0.0), (0.0, u_2)):
        alone = machine.replace(unbalance_factors=list(factors))
        force_rest = analysis.linearize(alone, 0.0, variant).force
        force_speed = analysis.linearize(alone, speed, variant).force
        weight.append(force_rest)
        centrifugal.append((force_speed - force_rest) / speed**2)
    return ExciterCoupling(mass=spinning.mass, stiffness=spinning.stiffness, damping_rest=at_rest.damping,
                           damping_per_speed=(spinning.damping - at_rest.damping) / speed,
                           force_weight=np.array(weight), force_centrifugal=np.array(centrifugal))


@dataclass(frozen=True)
class Lock:
    """The steady synchronous state the averaged theory predicts for two motors.

    Attributes
    ----------
    locked : bool
        Whether the motors hold a common speed (a stable phase exists).
    speed_rad_s : float
        The common speed, rad/s (where the motors' total torque meets the load).
    phase_difference_rad : float or None
        The stable ``delta = phi_1 - phi_2``, rad, (-pi, pi]; None without a lock.
    torque_mismatch_nm : float
        ``L_1 - L_2`` of the motors at that speed, N m.
    motor_torques_nm : tuple of float
        ``(L_1, L_2)`` at that speed, N m.
    interaction : Interaction
        ``D_0``, ``T_c``, ... at that speed.
    """

    locked: bool
    speed_rad_s: float
    phase_difference_rad: float | None
    torque_mismatch_nm: float
    motor_torques_nm: tuple[float, float]
    interaction: Interaction


def motor_torque_pair(params: Params, speed: float, setpoint: float, setpoint_2: float) -> tuple[float, float]:
    """``(L_1, L_2)``, N m, of the two motors at a common shaft speed (rad/s)."""
    return (float(model.motor_torques(params, speed, setpoint, 1)),
            float(model.motor_torques(params, speed, setpoint_2, 2)))


def steady_lock(params: Params, variant: str = "exact", setpoint: float | None = None,
                setpoint_2: float | None = None, coupling: ExciterCoupling | None = None) -> Lock:
    """Solve the averaged equations for the synchronous state of the two motors.

    The motors at no-load speeds ``setpoint`` and ``setpoint_2`` (rad/s; default ``omega`` and
    ``omega_2``); the speed is the highest at which the two motors' torques meet the load
    ``S(delta)`` and the bearings' friction with ``delta`` the locked phase (a run-up that passes
    the resonances ends there). Without a lock the speed is where they would meet it at the
    nearest phase.
    """
    coupling = exciter_coupling(params, variant) if coupling is None else coupling
    first = params.omega if setpoint is None else float(setpoint)
    second = params.omega_2 if setpoint_2 is None else float(setpoint_2)

    def balance(speed: float) -> tuple[float, float, Interaction, float | None]:
        torques = motor_torque_pair(params, speed, first, second)
        mismatch = torques[0] - torques[1]
        interaction = coupling.interaction(speed)
        delta = interaction.locked_phase(mismatch)
        if delta is None:  # the nearest phase: the end of the stable branch
            ratio = math.copysign(1.0, mismatch - interaction.offset)
            at = wrap(math.asin(ratio) - interaction.angle)
        else:
            at = delta
        # Both shafts turn at the speed: their bearings take 2 T_f from the total, not the mismatch.
        friction = 2.0 * model.bearing_friction(params.bearing_friction_torque, params.bearing_viscous_friction,
                                                speed)
        return sum(torques) - friction - interaction.load(at), mismatch, interaction, delta

    high = max(first, second)
    speeds = np.linspace(high, 0.02 * high, 99)
    previous = high
    found = None
    for speed in speeds[1:]:
        if balance(float(speed))[0] > 0:
            found = (float(speed), previous)
            break
        previous = float(speed)
    if found is None:
        raise ValueError("the motors cannot drive the exciters at any speed: no steady state")
    low, high_bracket = found
    for _ in range(60):  # bisection: the balance changes sign once in the bracket
        middle = 0.5 * (low + high_bracket)
        if balance(middle)[0] > 0:
            low = middle
        else:
            high_bracket = middle
    speed = 0.5 * (low + high_bracket)
    _, mismatch, interaction, delta = balance(speed)
    return Lock(locked=delta is not None, speed_rad_s=speed, phase_difference_rad=delta,
                torque_mismatch_nm=mismatch, motor_torques_nm=motor_torque_pair(params, speed, first, second),
                interaction=interaction)


def stroke(params: Params, response: ComplexArray, variant: str = "exact") -> dict[str, object]:
    """The sifting surface's centre point for frame amplitudes ``response`` (6,).

    Returns ``stroke_mm`` (peak-to-peak along the principal direction, mm), ``working_angle_deg``
    (angle of the stroke to the sifting surface, deg) and ``direction`` (unit vector, paper frame,
    :mod:`vibsep_core.sifting`'s orientation), and the frame amplitudes by coordinate.
    """
    centre = np.array([[params.x_1, 0.0, 0.0]])
    jacobian = frf.point_jacobian(_geared(params), centre, variant)[0]
    phases = np.exp(1j * 2 * np.pi * np.arange(_ELLIPSE_SAMPLES) / _ELLIPSE_SAMPLES)
    metrics = sifting.trajectory_metrics(np.real(np.outer(phases, jacobian @ response)))
    return {
        "stroke_mm": 1e3 * metrics.peak_to_peak_m,
        "working_angle_deg": metrics.direction_deg,
        "direction": [float(v) for v in metrics.direction],
        "rectilinearity": metrics.rectilinearity,
        "amplitudes": {name: float(abs(value)) for name, value in zip(model.FRAME_COORDINATES, response, strict=True)},
    }


def capture_torque_curve(coupling: ExciterCoupling,
                         speeds_rad_s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(T_c, D_0, stable phase)`` against shaft speed (N m, N m, rad; NaN where none)."""
    interactions = [coupling.interaction(float(speed)) for speed in np.asarray(speeds_rad_s, dtype=float)]
    phases = [interaction.stable_phase for interaction in interactions]
    return (np.array([i.capture_torque for i in interactions]), np.array([i.offset for i in interactions]),
            np.array([math.nan if phase is None else phase for phase in phases]))


def motor_slope(params: Params, speed: float, setpoint: float, motor: int = 2) -> float:
    """``-dL/dW`` of a motor at ``speed`` (N m s): how much torque a no-load speed difference gives."""
    step = 1e-4 * max(abs(speed), 1.0)
    ahead = float(model.motor_torques(params, speed + step, setpoint, motor))
    behind = float(model.motor_torques(params, speed - step, setpoint, motor))
    return (behind - ahead) / (2 * step)


def design_check(params: Params, variant: str = "exact", speeds_rad_s: ArrayLike | None = None) -> dict[str, Any]:
    """Everything ``vibsep sync`` reports: the lock, its phase and stroke against the geared
    machine's, the largest mismatch that locks, a tripped motor 2, and ``T_c`` against speed."""
    coupling = exciter_coupling(params, variant)
    lock = steady_lock(params, variant, coupling=coupling)
    interaction = lock.interaction
    speed = lock.speed_rad_s
    equal = interaction.stable_phase
    phase = lock.phase_difference_rad
    low, high = interaction.mismatch_range
    slope = motor_slope(params, speed, params.omega_2)
    tripped = steady_lock(params.replace(T_s_2=0.0, T_k_2=0.0), variant, coupling=coupling)
    natural = analysis.modes(_geared(params), variant)["natural_frequencies_hz"]
    speeds = (frf.default_speeds(params, natural, 200) if speeds_rad_s is None
              else np.asarray(speeds_rad_s, dtype=float))
    capture, offset, stable = capture_torque_curve(coupling, speeds)
    geared_phase = params.gear_phase_error
    return {
        "model": variant,
        "speed_rad_s": speed,
        "frequency_hz": speed / (2 * math.pi),
        "synchronised": lock.locked,
        "capture_torque_nm": interaction.capture_torque,
        "interaction_offset_nm": interaction.offset,
        "stable_phase_difference_rad": phase,
        "stable_phase_equal_motors_rad": equal,
        "torque_mismatch_nm": lock.torque_mismatch_nm,
        "motor_torques_nm": list(lock.motor_torques_nm),
        "mismatch_range_nm": [low, high],
        "max_torque_mismatch_nm": max(0.0, interaction.capture_torque - abs(interaction.offset)),
        "max_speed_mismatch_rad_s": (max(0.0, interaction.capture_torque - abs(interaction.offset)) / slope
                                     if slope > 0 else None),
        "self_synchronised": (stroke(params, coupling.response(speed, phase), variant) if phase is not None
                              else None),
        "geared": {"phase_difference_rad": geared_phase,
                   **stroke(params, coupling.response(speed, geared_phase), variant)},
        "motor_2_tripped": {"synchronised": tripped.locked, "speed_rad_s": tripped.speed_rad_s,
                            "phase_difference_rad": tripped.phase_difference_rad},
        "interaction": dataclasses.asdict(interaction),
        "natural_frequencies_hz": list(natural),
        "curve": {"speed_rad_s": speeds.tolist(), "capture_torque_nm": capture.tolist(),
                  "interaction_offset_nm": offset.tolist(),
                  "stable_phase_difference_rad": [None if math.isnan(v) else float(v) for v in stable]},
    }


#: A run is synchronised when its phase difference stays within this range (rad) over the
#: steady window ...
LOCKED_SPREAD = 0.5 * math.pi
#: ... and drifts by less than this (rad) between the window's first and last tenth (a slow
#: creep just past the capture torque would slip later).
LOCKED_DRIFT = 0.1


class RunSynchronisation(TypedDict):
    """What :func:`run_synchronisation` returns (as ``vibsep simulate --json`` prints it)."""

    #: Mean ``phi_1 - phi_2`` over the steady window, rad, (-pi, pi].
    phase_difference_rad: float
    #: Mean speed of shaft 1 and shaft 2 there, rad/s.
    shaft_speeds_rad_s: list[float]
    #: Whether the phase stays bounded there (a lock).
    synchronised: bool
    #: Range of the phase difference there, rad.
    phase_spread_rad: float
    #: Change of the phase difference from the window's first to its last tenth, rad.
    phase_drift_rad: float


def run_synchronisation(trajectory: Trajectory) -> RunSynchronisation:
    """The phase difference of a self-synchronised run over its steady window (last quarter).

    Returns ``phase_difference_rad`` (mean of ``phi_1 - phi_2``, wrapped to (-pi, pi]),
    ``shaft_speeds_rad_s`` (the two mean speeds), ``synchronised`` (the phase stays within
    :data:`LOCKED_SPREAD` and drifts by less than :data:`LOCKED_DRIFT`), and the phase's
    ``phase_spread_rad`` and ``phase_drift_rad`` there.
    """
    window = steady.steady_window(trajectory)
    delta = trajectory.phase_difference[window]
    tenth = max(1, delta.size // 10)
    drift = float(delta[-tenth:].mean() - delta[:tenth].mean())
    spread = float(np.ptp(delta))
    return {
        "phase_difference_rad": wrap(float(delta.mean())),
        "shaft_speeds_rad_s": [float(trajectory.qd[window, 6].mean()), float(trajectory.qd[window, 7].mean())],
        "synchronised": bool(spread < LOCKED_SPREAD and abs(drift) < LOCKED_DRIFT),
        "phase_spread_rad": spread,
        "phase_drift_rad": drift,
    }
