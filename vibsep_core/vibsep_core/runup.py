"""The start from rest: run-up time, resonance passage and the Sommerfeld effect.

The motor (Eq. 23) accelerates the shafts from rest at static equilibrium through the frame's
natural frequencies to the steady speed. A strong motor passes the resonances quickly; a weak
one (small stall torque ``T_s``) can be held at a resonance because the vibration there takes
all the power the motor can give (the Sommerfeld effect).

Definitions
-----------
- final speed: mean shaft speed over the steady window (:func:`vibsep_core.steady.mean_speed`);
- time to 99 %: first time the shaft speed reaches 99 % of the final speed (s);
- run-up phase: from 0 to that time (the whole run if the speed never gets there);
- peak displacement: largest ``|q_i(t) - q_i(0)|`` of each frame coordinate in the run-up phase;
- held: the speed changes by less than :data:`HELD_DRIFT` (relative) between the first and
  the last tenth of the steady window;
- captured (Sommerfeld): held, below :data:`CAPTURE_SPEED_FRACTION` of the motor setpoint, and
  within :data:`CAPTURE_TOLERANCE` (relative) of a natural frequency of the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from . import analysis, integrate, model, steady
from .params import Params

REACHED_FRACTION = 0.99
HELD_DRIFT = 0.01
CAPTURE_SPEED_FRACTION = 0.9
CAPTURE_TOLERANCE = 0.15


@dataclass(frozen=True)
class RunUp:
    """Summary of a start from rest.

    Attributes
    ----------
    final_speed_rad_s : float
        Mean shaft speed over the steady window, rad/s.
    time_to_99_percent_s : float
        First time the speed reaches 99 % of the final speed, s; NaN if it never does.
    peak_displacement : dict
        Frame coordinate -> largest displacement from the start during the run-up phase
        (m or rad).
    peak_time_s : dict
        Frame coordinate -> time of that displacement, s.
    steady_amplitude : dict
        Frame coordinate -> steady amplitude at the shaft frequency (m or rad).
    speed_drift : float
        Relative change of the speed across the steady window.
    captured : bool
        Whether the motor is held at a resonance (Sommerfeld effect).
    nearest_natural_frequency_hz : float
        Natural frequency of the frame nearest to the final shaft frequency, Hz.
    """

    final_speed_rad_s: float
    time_to_99_percent_s: float
    peak_displacement: dict[str, float]
    peak_time_s: dict[str, float]
    steady_amplitude: dict[str, float]
    speed_drift: float
    captured: bool
    nearest_natural_frequency_hz: float

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (NaN as None)."""
        time_99 = self.time_to_99_percent_s
        return {
            "final_speed_rad_s": self.final_speed_rad_s,
            "time_to_99_percent_s": time_99 if math.isfinite(time_99) else None,
            "peak_displacement": self.peak_displacement,
            "peak_time_s": self.peak_time_s,
            "steady_amplitude": self.steady_amplitude,
            "speed_drift": self.speed_drift,
            "sommerfeld_captured": self.captured,
            "nearest_natural_frequency_hz": self.nearest_natural_frequency_hz,
        }


def analyse_runup(trajectory: integrate.Trajectory, natural_frequencies_hz: ArrayLike) -> RunUp:
    """Summarise a start from rest.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
        A run from rest, long enough for a steady window.
    natural_frequencies_hz : array_like
        The frame's natural frequencies, Hz (:func:`vibsep_core.analysis.modes`).

    Returns
    -------
    RunUp
    """
    speed = trajectory.qd[:, 6]
    final = steady.mean_speed(trajectory)
    reached = np.flatnonzero(speed >= REACHED_FRACTION * final) if final > 0 else np.array([])
    time_99 = float(trajectory.t[reached[0]]) if reached.size else float("nan")
    end = reached[0] + 1 if reached.size else len(speed)
    excursion = np.abs(trajectory.q[:end, :6] - trajectory.q[0, :6])
    peak_index = np.argmax(excursion, axis=0)
    names = model.FRAME_COORDINATES
    window_speed = speed[steady.steady_window(trajectory)]
    tenth = max(1, len(window_speed) // 10)
    drift = float((window_speed[-tenth:].mean() - window_speed[:tenth].mean()) / final) if final else 0.0
    natural = np.asarray(natural_frequencies_hz, dtype=float)
    final_hz = final / (2 * math.pi)
    nearest = float(natural[np.argmin(np.abs(natural - final_hz))])
    setpoint = float(trajectory.setpoint[-1])
    captured = bool(abs(drift) < HELD_DRIFT and final < CAPTURE_SPEED_FRACTION * setpoint
                    and abs(final_hz - nearest) <= CAPTURE_TOLERANCE * nearest)
    at_shaft_frequency = analysis.steady_state(trajectory)
    return RunUp(
        final_speed_rad_s=final,
        time_to_99_percent_s=time_99,
        peak_displacement={n: float(excursion[peak_index[i], i]) for i, n in enumerate(names)},
        peak_time_s={n: float(trajectory.t[peak_index[i]]) for i, n in enumerate(names)},
        steady_amplitude={n: at_shaft_frequency[n]["amplitude"] for n in names},
        speed_drift=drift,
        captured=captured,
        nearest_natural_frequency_hz=nearest,
    )


def simulate_runup(params: Params, duration: float, variant: str = "exact") -> tuple[integrate.Trajectory, RunUp]:
    """Simulate a start from rest and summarise it.

    Returns
    -------
    tuple
        ``(trajectory, RunUp)``.
    """
    trajectory = integrate.simulate(params, duration, variant=variant)
    natural = analysis.modes(params, variant)["natural_frequencies_hz"]
    return trajectory, analyse_runup(trajectory, natural)
