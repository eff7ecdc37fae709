"""Amplitude spectrum against sums of known sinusoids."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import spectrum

DT = 1e-3
SHAFT_HZ = 104.72 / (2 * np.pi)


def _record(n_samples):
    return np.arange(n_samples) * DT


@pytest.mark.parametrize("n_samples", [2000, 2001])
def test_sum_of_sinusoids_returns_their_amplitudes(n_samples):
    t = _record(n_samples)
    resolution = 1.0 / (n_samples * DT)
    # (bin, amplitude, phase): a fundamental, harmonics, a low tone, and the mean.
    tones = [(33, 2.3e-3, 0.4), (66, 4.1e-5, -1.2), (99, 7.0e-7, 2.0), (5, 1.5e-4, 0.0)]
    mean = 3.0e-4
    signal = mean + sum(a * np.cos(2 * np.pi * k * resolution * t + p) for k, a, p in tones)
    result = spectrum.amplitude_spectrum(t, signal)
    assert_allclose(result.resolution_hz, resolution, rtol=1e-12)
    expected = np.zeros_like(result.amplitude)
    expected[0] = mean
    for k, a, _ in tones:
        expected[k] = a
    assert_allclose(result.amplitude, expected, rtol=0, atol=1e-6 * 1e-3)
    assert_allclose(result.amplitude[[k for k, _, _ in tones]], [a for _, a, _ in tones],
                    rtol=1e-6)
    assert result.frequency_hz[-1] <= 0.5 / DT
    assert_allclose(spectrum.dominant_frequency_hz(result), 33 * resolution, rtol=1e-12)


def test_nyquist_bin_is_not_doubled():
    t = _record(64)
    result = spectrum.amplitude_spectrum(t, 0.7 * np.cos(np.pi * t / DT))
    assert_allclose(result.amplitude[-1], 0.7, rtol=1e-12)


def test_several_signals_and_harmonics_of_the_shaft():
    revolutions = 40
    period = 1.0 / SHAFT_HZ
    # Whole revolutions at an exact sample count: 64 samples per revolution.
    t = np.arange(revolutions * 64) * period / 64
    amplitudes = np.array([[1e-3, 2e-3], [3e-5, 0.0], [0.0, 5e-6]])  # (harmonic, signal)
    signal = sum(np.outer(np.sin(2 * np.pi * (k + 1) * SHAFT_HZ * t + 0.3 * k), amplitudes[k])
                 for k in range(3))
    result = spectrum.amplitude_spectrum(t, signal)
    assert_allclose(spectrum.harmonics(result, SHAFT_HZ, 3), amplitudes, atol=1e-12)
    assert_allclose(spectrum.dominant_frequency_hz(result), [SHAFT_HZ, SHAFT_HZ], rtol=1e-12)


@pytest.mark.parametrize("t, signal, message", [
    (np.array([0.0, 1e-3, 3e-3, 4e-3, 5e-3]), np.zeros(5), "t: .*uniformly"),
    (_record(10), np.zeros(9), "signal: .*shape"),
    (_record(2), np.zeros(2), "t: .*4 samples"),
])
def test_bad_input_is_rejected(t, signal, message):
    with pytest.raises(ValueError, match=message):
        spectrum.amplitude_spectrum(t, signal)


def test_harmonics_reject_bad_fundamental():
    result = spectrum.amplitude_spectrum(_record(100), np.zeros(100))
    with pytest.raises(ValueError, match="fundamental_hz"):
        spectrum.harmonics(result, 0.0, 3)


def test_whole_revolution_resampling_removes_leakage():
    """60.1 samples per revolution: the plain record leaks, the resampled one is exact."""
    shaft_hz = 1.0 / (60.1 * DT)
    t = _record(2000)
    angle = 2 * np.pi * shaft_hz * t + 0.3
    amplitudes = [1.3e-3, 2e-5, 3e-4]
    signal = sum(a * np.cos((k + 1) * angle + 0.2 * k) for k, a in enumerate(amplitudes))
    plain = spectrum.amplitude_spectrum(t, signal)
    assert abs(spectrum.harmonics(plain, shaft_hz, 1)[0] - amplitudes[0]) > 1e-3 * amplitudes[0]
    resampled = spectrum.amplitude_spectrum(*spectrum.whole_revolution_samples(t, angle, signal))
    assert_allclose(spectrum.harmonics(resampled, shaft_hz, 3), amplitudes, rtol=1e-6)
    assert_allclose(spectrum.dominant_frequency_hz(resampled), shaft_hz, rtol=1e-3)


def test_whole_revolution_needs_a_revolution():
    t = _record(10)
    with pytest.raises(ValueError, match=r"shaft_angle: .*less than one"):
        spectrum.whole_revolution_samples(t, 0.1 + t, np.zeros(10))


def test_frame_harmonics_agree_with_the_shaft_angle_fit(paper_runs):
    """Two estimators of the first harmonic: the spectrum (time, whole revolutions) and the
    lead's least-squares fit against the shaft angle; they differ only by the 3.2 Hz
    transient still decaying in the window (a few 1e-4)."""
    from vibsep_core import analysis

    run = paper_runs["exact"]
    harmonics = spectrum.frame_harmonics(run, count=3)
    steady = analysis.steady_state(run)
    for name in ("y", "psi", "phi"):
        assert_allclose(harmonics[name][0], steady[name]["amplitude"], rtol=1e-3)
    # The paper's Fig. 5: the shaft frequency dominates; the harmonics are tiny.
    assert max(harmonics["y"][1:]) < 1e-3 * harmonics["y"][0]


@pytest.mark.parametrize("per_revolution", [8, 24])
def test_resampling_at_a_few_samples_per_revolution_keeps_the_low_harmonics(per_revolution):
    shaft_hz = 1.0 / (60.1 * DT)
    t = _record(2000)
    angle = 2 * np.pi * shaft_hz * t
    signal = 1.3e-3 * np.cos(angle + 0.2) + 3e-4 * np.cos(3 * angle)
    times, values = spectrum.whole_revolution_samples(t, angle, signal, per_revolution)
    revolutions = len(times) // per_revolution
    assert len(times) == per_revolution * revolutions
    assert_allclose(times[per_revolution] - times[0], 1.0 / shaft_hz, rtol=1e-9)
    result = spectrum.amplitude_spectrum(times, values)
    assert_allclose(spectrum.harmonics(result, shaft_hz, 3), [1.3e-3, 0.0, 3e-4], rtol=1e-6,
                    atol=1e-12)
    with pytest.raises(ValueError, match="samples_per_revolution: must be >= 4"):
        spectrum.whole_revolution_samples(t, angle, signal, 3)
