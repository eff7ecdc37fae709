"""The Bode plot of a speed passage: each channel's first shaft order against speed.

Drawn with the house style of :mod:`vibsep_core.plots` (Agg, PNG); the identified natural
frequencies are marked with their standard deviations, the quasi-steady peaks beside them.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .identify import Identification
from .plots import _save


def plot_bode(result: Identification, path: str | Path) -> Path:
    """Amplitude (log) and phase of every channel's first shaft order against shaft frequency.

    Parameters
    ----------
    result : vibsep_core.identify.Identification
    path : str or Path
        PNG to write.
    """
    track = result.track
    order = np.argsort(track.speed_rad_s)
    frequency_hz = track.speed_rad_s[order] / (2 * math.pi)
    amplitudes = track.amplitudes[order]
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(10, 8.5), sharex=True)
    for index, name in enumerate(track.channels):
        top.semilogy(frequency_hz, np.maximum(np.abs(amplitudes[:, index]), 1e-9), lw=0.8, label=name)
        bottom.plot(frequency_hz, np.degrees(np.angle(amplitudes[:, index])), ".", ms=2.0)
    top.set_ylabel("first shaft order, amplitude (m/s$^2$)")
    bottom.set_ylabel("phase to the shaft angle (deg)")
    bottom.set_xlabel("shaft frequency (Hz)")
    bottom.set_ylim(-180, 180)
    for axis in (top, bottom):
        for mode in result.modes:
            axis.axvline(mode.frequency_hz, color="C3", lw=1.0)
            axis.axvspan(mode.frequency_hz - 2 * mode.frequency_hz_std, mode.frequency_hz + 2 * mode.frequency_hz_std,
                         color="C3", alpha=0.2)
        for peak in track.peaks_hz():
            axis.axvline(peak, color="0.4", ls=":", lw=0.9)
        axis.grid(alpha=0.3, which="both")
    top.legend(fontsize=7, ncol=4, loc="lower right")
    found = ", ".join(f"{mode.frequency_hz:.3f} Hz (zeta {mode.damping_ratio:.3f})" for mode in result.modes)
    figure.suptitle(f"Order tracking of the passage\nred: identified modes {found}, +/- 2 sigma;"
                    " dotted: quasi-steady peaks", fontsize=10)
    figure.tight_layout()
    return _save(figure, path)
