"""The steady window of a run: whole shaft revolutions at its end, and the speed there.

Both :mod:`vibsep_core.analysis` (amplitudes, phases) and :mod:`vibsep_core.spectrum`
(spectra, harmonics) evaluate a run over this window.
"""

from __future__ import annotations

import numpy as np

from .integrate import Trajectory

STEADY_FRACTION = 0.25  # the steady window is the last quarter of a run ...
MIN_STEADY_S = 1.0  # ... but at least this long


def steady_window(traj: Trajectory) -> slice:
    """Samples of whole shaft revolutions in the last quarter of the run (at least 1 s).

    Raises
    ------
    ValueError
        If the run is shorter than 1 s or the shafts turn less than one revolution in it.
    """
    duration = traj.t[-1] - traj.t[0]
    if duration < MIN_STEADY_S:
        raise ValueError(f"duration must be >= {MIN_STEADY_S} s for a steady state, got {duration:.6g} s")
    start = int(np.searchsorted(traj.t, traj.t[-1] - max(STEADY_FRACTION * duration, MIN_STEADY_S)))
    turns = traj.q[:, 6] / (2 * np.pi)
    first, last = np.ceil(turns[start]), np.floor(turns[-1])
    if last - first < 1:
        raise ValueError("the shafts make less than one revolution in the steady window")
    return slice(int(np.searchsorted(turns, first)), int(np.searchsorted(turns, last)))


def mean_speed(traj: Trajectory) -> float:
    """Mean shaft speed over the steady window, rad/s."""
    window = steady_window(traj)
    return float(np.mean(traj.qd[window, 6]))
