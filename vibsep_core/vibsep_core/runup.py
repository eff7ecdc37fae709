"""The start from rest and the coast-down: run-up time, resonance passage, the Sommerfeld effect.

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

A coast-down (:func:`simulate_coastdown`) runs the machine up, switches the motor off and lets
the bearings' friction and the frame's damping slow the shafts through the resonances:

- coast time: from the switch-off to the first time the speed falls below
  :data:`STOPPED_FRACTION` of its speed at the switch-off (s);
- passage of a natural frequency below the switch-off speed: the time after the switch-off at
  which the shaft frequency falls through it;
- peak of a frame coordinate: its largest ``|q_i(t) - q_i(0)|`` over the coast (``q(0)`` is
  the static equilibrium of the start), with its time after the switch-off and the shaft
  frequency there (Hz; a peak read in a quasi-steady way sits below the natural frequency, the
  transient lags behind the falling speed).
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
STOPPED_FRACTION = 0.01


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


def simulate_runup(params: Params, duration: float, variant: str = "exact",
                   progress: bool = False) -> tuple[integrate.Trajectory, RunUp]:
    """Simulate a start from rest and summarise it (``progress``: a bar over simulated time).

    Returns
    -------
    tuple
        ``(trajectory, RunUp)``.
    """
    trajectory = integrate.simulate(params, duration, variant=variant, progress=progress)
    natural = analysis.modes(params, variant)["natural_frequencies_hz"]
    return trajectory, analyse_runup(trajectory, natural)


@dataclass(frozen=True)
class CoastDown:
    """Summary of a coast-down: the motor switched off at speed.

    Attributes
    ----------
    switch_off_s : float
        Time of the switch-off from the start of the run, s.
    switch_off_speed_rad_s : float
        Shaft speed then, rad/s.
    coast_time_s : float
        From the switch-off to the speed's first fall below :data:`STOPPED_FRACTION` of it, s;
        NaN if the run ends before.
    passages_s : dict
        Natural frequency (Hz, as text with 3 decimals) below the switch-off speed -> time after
        the switch-off at which the shaft frequency falls through it, s (NaN: not reached).
    peak_displacement : dict
        Frame coordinate -> largest displacement from the start's equilibrium in the coast (m or rad).
    peak_time_s : dict
        Frame coordinate -> time of that peak after the switch-off, s.
    peak_shaft_frequency_hz : dict
        Frame coordinate -> shaft frequency at that peak, Hz.
    """

    switch_off_s: float
    switch_off_speed_rad_s: float
    coast_time_s: float
    passages_s: dict[str, float]
    peak_displacement: dict[str, float]
    peak_time_s: dict[str, float]
    peak_shaft_frequency_hz: dict[str, float]

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (NaN as None)."""
        def finite(value: float) -> float | None:
            return value if math.isfinite(value) else None
        return {
            "switch_off_s": self.switch_off_s,
            "switch_off_speed_rad_s": self.switch_off_speed_rad_s,
            "coast_time_s": finite(self.coast_time_s),
            "passages_s": {key: finite(value) for key, value in self.passages_s.items()},
            "peak_displacement": self.peak_displacement,
            "peak_time_s": self.peak_time_s,
            "peak_shaft_frequency_hz": self.peak_shaft_frequency_hz,
        }


def analyse_coastdown(trajectory: integrate.Trajectory, switch_off_s: float,
                      natural_frequencies_hz: ArrayLike) -> CoastDown:
    """Summarise the coast of ``trajectory`` after the motor was switched off at ``switch_off_s``.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
        The whole run: the start from rest, then the coast (:func:`simulate_coastdown`).
    switch_off_s : float
        s from the start of the run, inside it.
    natural_frequencies_hz : array_like
        The frame's natural frequencies, Hz.
    """
    if not trajectory.t[0] <= switch_off_s < trajectory.t[-1]:
        raise ValueError(f"switch_off_s must lie in the run [{trajectory.t[0]}, {trajectory.t[-1]}) s, "
                         f"got {switch_off_s!r}")
    start = int(np.searchsorted(trajectory.t, switch_off_s))
    t = trajectory.t[start:] - trajectory.t[start]
    speed = trajectory.qd[start:, 6]
    initial = float(speed[0])
    stopped = np.flatnonzero(speed < STOPPED_FRACTION * initial)
    coast_time = float(t[stopped[0]]) if stopped.size else float("nan")
    passages = {}
    for frequency in np.sort(np.asarray(natural_frequencies_hz, dtype=float)):
        if 2 * math.pi * frequency < initial:
            below = np.flatnonzero(speed < 2 * math.pi * frequency)
            passages[f"{frequency:.3f}"] = float(t[below[0]]) if below.size else float("nan")
    excursion = np.abs(trajectory.q[start:, :6] - trajectory.q[0, :6])
    peak_index = np.argmax(excursion, axis=0)
    names = model.FRAME_COORDINATES
    return CoastDown(
        switch_off_s=float(trajectory.t[start]),
        switch_off_speed_rad_s=initial,
        coast_time_s=coast_time,
        passages_s=passages,
        peak_displacement={n: float(excursion[peak_index[i], i]) for i, n in enumerate(names)},
        peak_time_s={n: float(t[peak_index[i]]) for i, n in enumerate(names)},
        peak_shaft_frequency_hz={n: float(speed[peak_index[i]] / (2 * math.pi)) for i, n in enumerate(names)},
    )


def simulate_coastdown(params: Params, run_up: float, coast: float, variant: str = "exact",
                       progress: bool = False) -> tuple[integrate.Trajectory, RunUp, CoastDown]:
    """Run up from rest for ``run_up`` s, switch every motor off, coast ``coast`` s.

    ``progress``: a bar over simulated time for each part.

    Returns
    -------
    tuple
        ``(trajectory, RunUp, CoastDown)``: the whole run (motor torque 0 after the switch-off),
        the summary of its run-up and that of its coast.
    """
    if not (math.isfinite(coast) and coast > 0):
        raise ValueError(f"coast must be > 0 s, got {coast!r}")
    running = integrate.simulate(params, run_up, variant=variant, progress=progress)
    coasting = integrate.simulate(params, coast, variant=variant, initial_state=running.states[-1],
                                  progress=progress, motor_enabled=False)
    trajectory = integrate.continue_run(running, coasting)
    natural = analysis.modes(params, variant)["natural_frequencies_hz"]
    return (trajectory, analyse_runup(running, natural),
            analyse_coastdown(trajectory, float(running.t[-1]), natural))
