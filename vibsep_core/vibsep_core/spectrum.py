"""Single-sided amplitude spectra (the paper's Fig. 5), dominant frequency and harmonics.

Window: rectangular over a whole number of shaft revolutions (pass the samples of
:func:`vibsep_core.steady.steady_window`). For a periodic steady state this is the exact
choice: every harmonic of the shaft frequency falls on a bin, there is no leakage, and the bin
value is the harmonic's amplitude without any window correction. A Hann window would only
trade this exactness for leakage suppression that a whole-revolution record does not need.

Amplitude scaling: with ``X_k`` the DFT of ``n`` samples, the single-sided amplitude is
``|X_0| / n`` at 0 Hz (the mean), ``2 |X_k| / n`` for ``0 < k < n/2`` and ``|X_{n/2}| / n``
at the Nyquist frequency (even ``n``), so a sinusoid ``A cos(2 pi f t + p)`` on a bin reads
``A``. Bin spacing is ``1 / (n dt)`` Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import FloatArray
from .integrate import Trajectory
from .model import FRAME_COORDINATES
from .steady import mean_speed, steady_window

#: Largest relative deviation of the sample spacing from its mean that still counts as uniform.
UNIFORM_SPACING_RTOL = 1e-6


@dataclass(frozen=True)
class Spectrum:
    """Single-sided amplitude spectrum.

    Attributes
    ----------
    frequency_hz : numpy.ndarray
        Bin frequencies, shape (n_bins,), Hz, from 0 to the Nyquist frequency.
    amplitude : numpy.ndarray
        Amplitudes, shape (n_bins,) or (n_bins, n_signals), in the signal's unit.
    """

    frequency_hz: FloatArray
    amplitude: FloatArray

    @property
    def resolution_hz(self) -> float:
        """Bin spacing, Hz."""
        return float(self.frequency_hz[1] - self.frequency_hz[0])

    def bin_of(self, frequency_hz: float) -> int:
        """Index of the bin nearest to a frequency (Hz); ValueError outside the band."""
        if not 0.0 <= frequency_hz <= self.frequency_hz[-1] + 0.5 * self.resolution_hz:
            raise ValueError(f"frequency_hz: must be in [0, {self.frequency_hz[-1]:.6g}] Hz "
                             f"(got {frequency_hz!r})")
        return round(frequency_hz / self.resolution_hz)


def amplitude_spectrum(t: FloatArray, signal: FloatArray) -> Spectrum:
    """Single-sided amplitude spectrum of uniformly sampled signals, rectangular window.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, shape (n,), s, uniformly spaced, n >= 4. For an exact result the record
        spans a whole number of periods of the motion (whole shaft revolutions).
    signal : numpy.ndarray
        Samples, shape (n,) or (n, n_signals), any unit.

    Returns
    -------
    Spectrum
        Frequencies (Hz) and amplitudes (unit of ``signal``), shape (n // 2 + 1[, n_signals]).
    """
    times = np.asarray(t, dtype=float)
    values = np.asarray(signal, dtype=float)
    if times.ndim != 1 or times.size < 4:
        raise ValueError(f"t: must be one-dimensional with at least 4 samples (got {times.shape})")
    if values.shape[0] != times.size or values.ndim > 2:
        raise ValueError(f"signal: must have shape ({times.size},) or ({times.size}, m) "
                         f"(got {values.shape})")
    spacing = np.diff(times)
    dt = spacing.mean()
    if dt <= 0 or np.max(np.abs(spacing - dt)) > UNIFORM_SPACING_RTOL * dt:
        raise ValueError("t: samples must be uniformly spaced and increasing")
    n = times.size
    amplitude = np.abs(np.fft.rfft(values, axis=0)) / n
    amplitude[1:(n + 1) // 2] *= 2.0  # the Nyquist bin of an even n has no mirror image
    return Spectrum(frequency_hz=np.fft.rfftfreq(n, dt), amplitude=amplitude)


def dominant_frequency_hz(spectrum: Spectrum) -> float | FloatArray:
    """Frequency of the largest non-zero-frequency bin, Hz (one per signal)."""
    index = np.argmax(spectrum.amplitude[1:], axis=0) + 1
    return spectrum.frequency_hz[index] if np.ndim(index) else float(spectrum.frequency_hz[index])


def harmonics(spectrum: Spectrum, fundamental_hz: float, count: int) -> FloatArray:
    """Amplitudes at the first harmonics of a fundamental frequency.

    Parameters
    ----------
    spectrum : Spectrum
        From :func:`amplitude_spectrum` over whole periods of ``fundamental_hz``.
    fundamental_hz : float
        Fundamental frequency (the shaft frequency), Hz, > 0.
    count : int
        Number of harmonics, >= 1; those above the Nyquist frequency are left out.

    Returns
    -------
    numpy.ndarray
        Shape (n_harmonics,) or (n_harmonics, n_signals): amplitude of harmonic
        ``k = 1 .. n_harmonics`` at the bin nearest ``k * fundamental_hz``.
    """
    if not fundamental_hz > 0:
        raise ValueError(f"fundamental_hz: must be > 0 Hz (got {fundamental_hz!r})")
    if count < 1:
        raise ValueError(f"count: must be >= 1 (got {count!r})")
    orders = [k for k in range(1, count + 1)
              if k * fundamental_hz <= spectrum.frequency_hz[-1] + 0.5 * spectrum.resolution_hz]
    return spectrum.amplitude[[spectrum.bin_of(k * fundamental_hz) for k in orders]]


def whole_revolution_samples(t: FloatArray, shaft_angle: FloatArray, signal: FloatArray,
                             samples_per_revolution: int | None = None
                             ) -> tuple[FloatArray, FloatArray]:
    """Resample a record onto exactly the whole shaft revolutions it contains.

    A record sampled at a fixed rate rarely holds an integer number of revolutions (the shaft
    period is not a whole number of samples), and the rectangular window then leaks. This
    finds the times at which the shaft angle passes its first and last whole multiple of
    ``2 pi`` in the record and resamples the signal uniformly between them (quintic spline,
    relative error about 1e-9 at 60 samples per revolution), keeping the sample spacing or
    with a given number of samples per revolution, so that :func:`amplitude_spectrum` of the
    result puts every shaft harmonic on a bin.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, shape (n,), s, increasing.
    shaft_angle : numpy.ndarray
        Shaft angle ``phi_d`` at those times, shape (n,), rad, increasing.
    signal : numpy.ndarray
        Samples, shape (n,) or (n, n_signals).
    samples_per_revolution : int, optional
        Uniform samples per revolution (>= 4); default: about the record's own spacing.

    Returns
    -------
    tuple of numpy.ndarray
        Times (m,) s over the whole revolutions (end excluded: one period of a periodic signal)
        and the resampled signal (m,) or (m, n_signals).
    """
    from scipy.interpolate import make_interp_spline

    times = np.asarray(t, dtype=float)
    angle = np.asarray(shaft_angle, dtype=float)
    if angle.shape != times.shape or np.any(np.diff(angle) <= 0):
        raise ValueError("shaft_angle: must increase strictly, one value per sample of t")
    turns = angle / (2 * np.pi)
    first, last = np.ceil(turns[0]), np.floor(turns[-1])
    if last - first < 1:
        raise ValueError("shaft_angle: the record holds less than one whole revolution")
    start, stop = np.interp([first, last], turns, times)
    if samples_per_revolution is None:
        count = max(4, round((stop - start) / np.mean(np.diff(times))))
    elif samples_per_revolution >= 4:
        count = int(samples_per_revolution) * int(last - first)
    else:
        raise ValueError(f"samples_per_revolution: must be >= 4 (got {samples_per_revolution!r})")
    uniform = start + (stop - start) * np.arange(count) / count
    return uniform, make_interp_spline(times, np.asarray(signal, dtype=float), k=5)(uniform)


def frame_spectrum(trajectory: Trajectory) -> Spectrum:
    """Spectrum of the six frame coordinates over the whole revolutions of the steady window.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory

    Returns
    -------
    Spectrum
        Amplitudes of shape (n_bins, 6): x, y, z in m, psi, theta, phi in rad.
    """
    window = steady_window(trajectory)
    return amplitude_spectrum(*whole_revolution_samples(
        trajectory.t[window], trajectory.q[window, 6], trajectory.q[window, :6]))


def frame_harmonics(trajectory: Trajectory, count: int = 5) -> dict[str, list[float]]:
    """Amplitudes of the first ``count`` shaft harmonics of each frame coordinate.

    Returns
    -------
    dict
        Frame coordinate -> amplitudes of orders ``1 .. count`` of the mean shaft frequency
        (m or rad), from :func:`frame_spectrum`.
    """
    amplitudes = harmonics(frame_spectrum(trajectory), mean_speed(trajectory) / (2 * np.pi), count)
    return {name: amplitudes[:, i].tolist() for i, name in enumerate(FRAME_COORDINATES)}
