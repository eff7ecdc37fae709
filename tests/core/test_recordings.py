"""A plant's recordings (CSV, WAV) through a channel map give the twin's own sensor arrays.

The recordings are written here from the model (vibsep_core.integrate + the virtual sensors,
default noise), in a data logger's conventions: the axes permuted and signs flipped, units of
m/s^2, g and mV at 100 mV/g, a tachometer pulse of shaft 1, an ignored channel. Read back
through their map they must equal the model's arrays within what the file's number format
keeps, and give the same operating figures and diagnosis.
"""

import json
import math
import re
import subprocess
import sys
import wave

import numpy as np
import pytest
import yaml
from scipy.io import wavfile

from vibsep_core import diagnosis, figures, integrate, sensors
from vibsep_core.channel_map import STANDARD_GRAVITY, RecordingError, channel_map_from_dict, load_channel_map
from vibsep_core.recordings import (
    USABLE_BANDWIDTH,
    check_sample_rate,
    iter_chunks,
    iter_windows,
    read_recording,
)

RATE = 500.0
SETTLE_S = 8.0  # the run-up is over and the slowest mode settled (tests/core/test_diagnosis.py)
RUN_S = diagnosis.MIN_WINDOW_S + SETTLE_S
SENSITIVITY = 100.0  # mV/g
#: (channel, corner, axis, unit) in the file's column (track) order; the first three are the
#: issue's example.
LAYOUT = (
    ("acc01", 1, "X", "m/s2"), ("acc02", 3, "-Z", "g"), ("acc03", 2, "Y", "mV"),
    ("acc04", 1, "-Z", "mV"), ("acc05", 4, "Y", "g"), ("acc06", 2, "-X", "m/s2"),
    ("acc07", 3, "X", "mV"), ("acc08", 1, "Y", "g"), ("acc09", 4, "-Z", "m/s2"),
    ("acc10", 2, "Z", "g"), ("acc11", 3, "-Y", "m/s2"), ("acc12", 4, "X", "mV"),
)
#: Unit -> (value of 1 unit in m/s^2, WAV full scale in the unit: 6 g).
UNITS = {"m/s2": (1.0, 6 * STANDARD_GRAVITY), "g": (STANDARD_GRAVITY, 6.0),
         "mV": (STANDARD_GRAVITY / SENSITIVITY, 6 * SENSITIVITY)}
#: The tachometer: a smooth 5 V pulse per revolution of width PULSE_WIDTH (rad), crossing
#: 2.5 V on its rising flank at phi_d = 0 (mod 2 pi); WAV full scale 8 V.
PULSE_VOLTS, PULSE_WIDTH, TACH_FULL_SCALE = 5.0, 0.5, 8.0
PULSE_CENTRE = PULSE_WIDTH * math.sqrt(2 * math.log(2))  # rad after the crossing
#: CSV numbers are printed with 9 significant digits: relative rounding <= 5e-9.
CSV_DIGITS = 9
CSV_RELATIVE = 0.5 * 10.0 ** (1 - CSV_DIGITS)
INT16_STEP = 2.0 ** -15  # of full scale


class Model:
    """The model's readings at RATE over RUN_S s and shaft 1 at the samples."""

    def __init__(self, params):
        run = integrate.simulate(params, RUN_S)
        samples = sensors.read_trajectory(sensors.SensorSet.corners(params), run)
        on_sample = np.abs(run.t * RATE - np.round(run.t * RATE)) < 1e-6
        self.params = params
        self.acceleration = samples.linear_acceleration  # (n, 4, 3)
        self.stamps_ns = np.round(samples.index * 1e9 / RATE).astype(np.int64)
        self.angle, self.speed = run.q[on_sample, 6], run.qd[on_sample, 6]

    def channel(self, corner, axis, unit):
        """A channel's values in its unit."""
        sign, name = (-1.0, axis[1]) if axis.startswith("-") else (1.0, axis)
        return sign * self.acceleration[:, corner - 1, "XYZ".index(name)] / UNITS[unit][0]

    def tach(self):
        """Volts (n,)."""
        offset = np.angle(np.exp(1j * (self.angle - PULSE_CENTRE)))
        return PULSE_VOLTS * np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2))


@pytest.fixture(scope="module")
def model(paper_params):
    return Model(paper_params)


def map_dict(*, wav=False, rate=True, speed=True, **extra):
    """The channel map of LAYOUT: CSV column names or WAV track numbers."""
    key = (lambda index, name: index) if wav else (lambda index, name: name)
    channels = {}
    for index, (name, corner, axis, unit) in enumerate(LAYOUT):
        entry = {"corner": corner, "axis": axis, "unit": unit}
        if unit == "mV":
            entry["sensitivity_mV_per_g"] = SENSITIVITY
        if wav:
            entry["full_scale"] = UNITS[unit][1]
        channels[key(index, name)] = entry
    data = {"channels": channels, "ignore": [len(LAYOUT) + 1 if wav else "temperature"], **extra}
    if rate:
        data.setdefault("sample_rate_hz", RATE)
    if speed:
        data["speed"] = {"channel": len(LAYOUT) if wav else "tach", "kind": "pulse", "angle_at_pulse_rad": 0.0,
                         **({"full_scale": TACH_FULL_SCALE} if wav else {})}
    return data


def columns(model):
    """Column name -> values, in the file's order: LAYOUT, the tach, an ignored channel."""
    table = {name: model.channel(corner, axis, unit) for name, corner, axis, unit in LAYOUT}
    table["tach"] = model.tach()
    table["temperature"] = np.full(model.stamps_ns.size, 41.5)
    return table


def write_csv(path, table, *, delimiter=",", decimal=".", time_s=None, trailing=False):
    """A logger's CSV: a header row, then one row a sample; ``%.9g`` numbers; with
    ``trailing``, each line ends with the delimiter."""
    names, values = list(table), np.column_stack(list(table.values()))
    cells = [[f"{value:.{CSV_DIGITS}g}" for value in row] for row in values]
    if time_s is not None:
        names = ["time_s", *names]
        cells = [[f"{t:.6f}", *row] for t, row in zip(time_s, cells, strict=True)]
    lines = [delimiter.join(names)] + [delimiter.join(row) for row in cells]
    if trailing:
        lines = [line + delimiter for line in lines]
    text = "\n".join(lines) + "\n"
    path.write_text(text.replace(".", ",") if decimal == "," else text)
    return path


def write_wav(path, table, dtype, scales=None):
    """Tracks in LAYOUT order, then the tach and the ignored channel, each divided by its full
    scale (default the map's); int16 rounded to the step and clipped at full scale."""
    scales = scales or [UNITS[unit][1] for _, _, _, unit in LAYOUT] + [TACH_FULL_SCALE, 100.0]
    normalised = np.column_stack(list(table.values())) / np.array(scales)
    if dtype == "int16":
        data = np.clip(np.round(normalised * 2 ** 15), -2 ** 15, 2 ** 15 - 1).astype(np.int16)
    else:
        data = normalised.astype(np.float32)
    wavfile.write(path, int(RATE), data)
    return path


def assert_channels_equal(recording, model, tolerance):
    """Every axis within ``tolerance(value in m/s^2, unit)``: compared per LAYOUT channel."""
    for _, corner, axis, unit in LAYOUT:
        index = "XYZ".index(axis[-1])
        got = recording.acceleration[:, corner - 1, index]
        want = model.acceleration[:, corner - 1, index]
        bound = tolerance(want, unit)
        assert np.all(np.abs(got - want) <= bound), (corner, axis, unit, np.max(np.abs(got - want) - bound))


def csv_tolerance(value, unit):
    # 9 significant digits, then one multiplication by the unit (float64 rounding 1e-16).
    return CSV_RELATIVE * np.abs(value) * (1 + 1e-12) + 1e-15


def int16_tolerance(value, unit):
    # Half a quantisation step of the channel's full scale, in m/s^2.
    return 0.5 * INT16_STEP * UNITS[unit][1] * UNITS[unit][0] * (1 + 1e-9)


def float32_tolerance(value, unit):
    # float32 keeps 24 bits: half a unit in the last place of value / full scale (< 1).
    return 2.0 ** -24 * np.abs(value) * (1 + 1e-6) + 1e-30


# --- the channel map --------------------------------------------------------------------


def test_the_issue_example_map_loads(tmp_path):
    path = tmp_path / "map.yaml"
    path.write_text("""\
sample_rate_hz: 500           # required for WAV; for CSV when there is no time_s column
channels:                     # CSV: column names; WAV: track numbers, 0 = first
  acc01: {corner: 1, axis: X}                  # unit m/s2 by default
  acc02: {corner: 3, axis: -Z, unit: g}
  acc03: {corner: 2, axis: Y, unit: mV, sensitivity_mV_per_g: 100}
  a04: {corner: 1, axis: Y}
  a05: {corner: 1, axis: Z}
  a06: {corner: 2, axis: X}
  a07: {corner: 2, axis: Z}
  a08: {corner: 3, axis: X}
  a09: {corner: 3, axis: Y}
speed: {channel: tach, kind: pulse}            # or kind: rpm
""")
    channel_map = load_channel_map(path)
    assert channel_map.sample_rate_hz == 500.0
    assert channel_map.sensor_names == ("corner_1", "corner_2", "corner_3")
    by_key = {channel.key: channel for channel in channel_map.channels}
    assert (by_key["acc02"].corner, by_key["acc02"].axis, by_key["acc02"].sign) == (3, 2, -1.0)
    assert by_key["acc02"].to_si == -STANDARD_GRAVITY
    assert by_key["acc03"].to_si == pytest.approx(STANDARD_GRAVITY / 100)
    assert by_key["acc01"].unit == "m/s2" and by_key["acc01"].to_si == 1.0
    assert channel_map.speed.kind == "pulse" and channel_map.speed.angle_at_pulse_rad is None
    assert channel_map.keys[-1] == "tach"


def test_positions_default_to_the_spring_points(paper_params):
    channel_map = channel_map_from_dict(map_dict(positions={2: [0.1, 0.2, -0.3]}))
    positions = channel_map.sensor_positions(paper_params)
    corners = sensors.corner_positions(paper_params)
    np.testing.assert_array_equal(positions[[0, 2, 3]], corners[[0, 2, 3]])
    np.testing.assert_array_equal(positions[1], [0.1, 0.2, -0.3])


def _without(data, *path):
    *parents, last = path
    for key in parents:
        data = data[key]
    del data[last]


BAD_MAPS = {
    "corner": (lambda d: d["channels"]["acc01"].update(corner=5), r"channels\.acc01\.corner: must be 1, 2, 3 or 4"),
    "axis": (lambda d: d["channels"]["acc01"].update(axis="W"), r"channels\.acc01\.axis: must be X, Y or Z"),
    "unit": (lambda d: d["channels"]["acc01"].update(unit="G"), r"channels\.acc01\.unit: must be one of m/s2, g, mV"),
    "no sensitivity": (lambda d: _without(d, "channels", "acc03", "sensitivity_mV_per_g"),
                       r"channels\.acc03\.sensitivity_mV_per_g: required for unit mV"),
    "zero sensitivity": (lambda d: d["channels"]["acc03"].update(sensitivity_mV_per_g=0),
                         r"sensitivity_mV_per_g: must be > 0 mV/g \(got 0\)"),
    "partial sensor": (lambda d: _without(d, "channels", "acc01"), r"channels: corner 1 has no X channel"),
    "axis twice": (lambda d: d["channels"]["acc08"].update(axis="X"),
                   r"channels\.acc\d+: corner 1 axis X is already channel"),
    "unknown key": (lambda d: d["channels"]["acc01"].update(gain=2), r"channels\.acc01\.gain: unknown key"),
    "speed kind": (lambda d: d["speed"].update(kind="tacho"), r"speed\.kind: must be one of pulse, rpm"),
    "rpm threshold": (lambda d: d["speed"].update(kind="rpm", threshold=1.0), r"speed\.threshold: only for kind pulse"),
    "rate": (lambda d: d.update(sample_rate_hz=-5), r"sample_rate_hz: must be > 0 Hz"),
    "position": (lambda d: d.update(positions={1: [0, 0]}), r"positions\.1: must be \[x, y, z\] in m"),
    "position corner": (lambda d: d.update(positions={6: [0, 0, 0]}), r"positions\.6: must be a corner with"),
    "twice": (lambda d: d.update(ignore=["acc01"]), r"channels\.acc01: named twice"),
    "top key": (lambda d: d.update(rate=500), r"rate: unknown key"),
}


@pytest.mark.parametrize("case", BAD_MAPS)
def test_a_bad_map_names_the_file_and_the_field(tmp_path, case):
    import yaml

    change, pattern = BAD_MAPS[case]
    data = map_dict()
    change(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RecordingError) as error:
        load_channel_map(path)
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    assert re.search(pattern, message), message


# --- readers: the arrays ------------------------------------------------------------------


CSV_VARIANTS = {
    "comma, rate": {"delimiter": ","},
    "comma, rate, a delimiter ending each line": {"delimiter": ",", "trailing": True},
    "semicolon, decimal comma, rate": {"delimiter": ";", "decimal": ","},
    "comma, time_s": {"delimiter": ",", "time": True},
    "tab, decimal comma, time_s": {"delimiter": "\t", "decimal": ",", "time": True},
}


@pytest.mark.parametrize("variant", CSV_VARIANTS)
def test_csv_recording_gives_the_model_arrays(tmp_path, model, variant):
    options = dict(CSV_VARIANTS[variant])
    time_s = model.stamps_ns * 1e-9 if options.pop("time", False) else None
    path = write_csv(tmp_path / "rec.csv", columns(model), time_s=time_s, **options)
    recording = read_recording(path, channel_map_from_dict(map_dict(rate=time_s is None)))
    assert recording.names == ("corner_1", "corner_2", "corner_3", "corner_4")
    np.testing.assert_array_equal(recording.stamps_ns, model.stamps_ns)
    assert recording.rate == pytest.approx(RATE, rel=1e-12)
    assert_channels_equal(recording, model, csv_tolerance)
    assert recording.clipped == ()
    assert recording.shaft is not None and recording.shaft.phase_referenced


@pytest.mark.parametrize("dtype", ["int16", "float32"])
def test_wav_recording_gives_the_model_arrays(tmp_path, model, dtype):
    path = write_wav(tmp_path / "rec.wav", columns(model), dtype)
    recording = read_recording(path, channel_map_from_dict(map_dict(wav=True)))
    np.testing.assert_array_equal(recording.stamps_ns, model.stamps_ns)
    assert_channels_equal(recording, model, int16_tolerance if dtype == "int16" else float32_tolerance)
    assert recording.clipped == ()


def pulse_angle_bound(model):
    """Largest error of the shaft angle from the tach pulses against the simulated one, rad.

    Two parts, over the steady run: (1) the crossing found by linear interpolation between the
    samples on either side is off by at most ``max|v''| h^2 / (8 min|v'|)`` in angle (``h`` the
    angle per sample, ``v`` the pulse as a function of angle, its derivatives over the samples'
    span around the crossing); (2) between pulses the angle is taken linear while the shaft's
    speed ripples: the largest deviation of the simulated angle from the chord between its own
    crossings.
    """
    h = float(np.max(model.speed)) / RATE
    offset = np.linspace(-PULSE_CENTRE - h, -PULSE_CENTRE + h, 201)  # pulse phase, rad
    pulse = np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2))
    slope = -offset / PULSE_WIDTH ** 2 * pulse
    curvature = (offset ** 2 / PULSE_WIDTH ** 4 - 1 / PULSE_WIDTH ** 2) * pulse
    crossing = float(np.max(np.abs(curvature)) * h ** 2 / (8 * np.min(np.abs(slope))))
    t = model.stamps_ns * 1e-9
    # The crossings after the first sample (one at the first sample has no sample before it).
    turns = np.arange(math.floor(model.angle[0] / (2 * np.pi)) + 1, math.floor(model.angle[-1] / (2 * np.pi)) + 1)
    times = np.interp(2 * np.pi * turns, model.angle, t)
    steady = (t >= SETTLE_S) & (t <= times[-1])
    chord = np.interp(t[steady], times, 2 * np.pi * turns)
    return crossing + float(np.max(np.abs(chord - model.angle[steady]))), times


@pytest.mark.parametrize("form", ["csv", "wav int16"])
def test_the_tach_pulse_gives_the_shaft_angle_and_speed(tmp_path, model, form):
    table = columns(model)
    if form == "csv":
        recording = read_recording(write_csv(tmp_path / "rec.csv", table), channel_map_from_dict(map_dict()))
    else:
        recording = read_recording(write_wav(tmp_path / "rec.wav", table, "int16"),
                                   channel_map_from_dict(map_dict(wav=True)))
    bound, true_times = pulse_angle_bound(model)
    shaft = recording.shaft
    assert shaft.kind == "pulse" and shaft.stamps_ns.size == true_times.size
    # At the steady samples the pulses cover: the angle interpolated as the figures do (2 pi k
    # apart). In the run-up the speed changes within a revolution: the chord is off by 0.2 rad.
    t = model.stamps_ns
    inside = (t >= SETTLE_S * 1e9) & (t <= shaft.stamps_ns[-1])
    angle = np.interp(t[inside], shaft.stamps_ns, shaft.angle)
    error = model.angle[inside] - angle
    error -= 2 * np.pi * np.round(error.mean() / (2 * np.pi))
    print(f"{form}: shaft angle from the pulses within {np.abs(error).max():.2e} rad (bound {bound:.2e})")
    assert np.abs(error).max() <= bound
    # The speed over each steady revolution: the simulated mean speed over it, within 2 bounds
    # a turn.
    intervals = np.diff(shaft.stamps_ns) * 1e-9
    true_mean = 2 * np.pi / np.diff(true_times)
    steady = shaft.stamps_ns[1:] >= SETTLE_S * 1e9
    assert np.all(np.abs(shaft.speed[1:] - true_mean)[steady] <= 2 * bound / intervals[steady] * (1 + 1e-6))


def test_an_rpm_channel_integrates_to_the_shaft_angle(tmp_path, model):
    table = columns(model)
    table["tach"] = model.speed * 30 / math.pi
    data = map_dict(speed=False)
    data["speed"] = {"channel": "tach", "kind": "rpm"}
    shaft = read_recording(write_csv(tmp_path / "rpm.csv", table), channel_map_from_dict(data)).shaft
    assert shaft.kind == "rpm" and not shaft.phase_referenced
    # Trapezoidal rule: |error| <= t h^2 / 12 max|speed''|, plus the 9 printed digits of rpm.
    h, t = 1 / RATE, (model.stamps_ns - model.stamps_ns[0]) * 1e-9
    second = np.max(np.abs(np.diff(model.speed, 2))) / h ** 2
    bound = t * h ** 2 / 12 * second + t * CSV_RELATIVE * np.max(np.abs(model.speed)) + 1e-12
    error = np.abs((shaft.angle - shaft.angle[0]) - (model.angle - model.angle[0]))
    assert np.all(error <= bound * 1.01)
    np.testing.assert_allclose(shaft.speed, model.speed, rtol=CSV_RELATIVE * 1.01)


# --- the figures and the diagnosis -------------------------------------------------------


def _shaft_angle_at(recording, chosen=slice(None)):
    """Shaft angle at samples ``chosen`` interpolated as the bag path does (None where the
    pulses do not cover them: the figures then take the speed from the signals)."""
    shaft, stamps = recording.shaft, recording.stamps_ns[chosen]
    if shaft is None or not shaft.stamps_ns[0] <= stamps[0] <= stamps[-1] <= shaft.stamps_ns[-1]:
        return None
    return np.interp((stamps - shaft.stamps_ns[0]).astype(float),
                     (shaft.stamps_ns - shaft.stamps_ns[0]).astype(float), shaft.angle)


def _figures(acceleration, angle, window_s=figures.DEFAULT_WINDOW_S):
    """The figures of the last window of the samples given."""
    count = round(window_s * RATE)
    names = ("corner_1", "corner_2", "corner_3", "corner_4")
    return figures.machine_figures({name: acceleration[-count:, i] for i, name in enumerate(names)}, RATE,
                                   shaft_angles=None if angle is None else {name: angle[-count:] for name in names},
                                   window_s=window_s)


def _assert_figures_close(got, want, relative):
    """Every figure within ``relative`` of its scale: the stroke for lengths, the g-level for
    accelerations, a radian for the angle, 1 for the rectilinearity."""
    for name, point in want.sensors.items():
        other = got.sensors[name]
        assert other.stroke_mm == pytest.approx(point.stroke_mm, rel=relative), name
        assert other.acceleration_g == pytest.approx(point.acceleration_g, rel=relative), name
        assert other.lateral_mm == pytest.approx(point.lateral_mm, abs=relative * point.stroke_mm), name
        assert other.working_angle_deg == pytest.approx(point.working_angle_deg, abs=math.degrees(relative)), name
        assert other.rectilinearity == pytest.approx(point.rectilinearity, abs=relative), name


@pytest.mark.parametrize("form", ["csv", "wav int16"])
def test_figures_and_diagnosis_are_those_of_the_model_arrays(tmp_path, model, form):
    """The figures and the diagnosis of the recording against those of the model's arrays.

    Two things differ, each with its bound. The file's rounding ``q`` per sample (CSV 9 digits,
    int16 half a step of 6 g: 9e-4 m/s^2) moves a harmonic fitted over whole revolutions by at
    most ``2 q`` per cosine and sine coefficient, ``2 sqrt(2) q`` in amplitude, for each of
    the 3 orders: relative ``3 * 2 sqrt(2) q / A`` of the smallest acceleration amplitude ``A``.
    The shaft angle from the pulses is off the simulated one by at most ``E`` rad
    (:func:`pulse_angle_bound`), which moves an order-k harmonic by ``k E`` of itself.
    """
    table = columns(model)
    if form == "csv":
        recording = read_recording(write_csv(tmp_path / "rec.csv", table), channel_map_from_dict(map_dict()))
        rounding = CSV_RELATIVE * float(np.abs(model.acceleration).max())
    else:
        recording = read_recording(write_wav(tmp_path / "rec.wav", table, "int16"),
                                   channel_map_from_dict(map_dict(wav=True)))
        rounding = 0.5 * INT16_STEP * UNITS["g"][1] * STANDARD_GRAVITY
    # The window ends at the last pulse, as vibsep_ros.analysis.figures.window_figures ends it at
    # the newest joint state, so that the pulses cover it.
    pulses = recording.shaft.stamps_ns
    covered = slice(int(np.searchsorted(recording.stamps_ns, pulses[0])),
                    int(np.searchsorted(recording.stamps_ns, pulses[-1], side="right")))
    stop = covered.stop
    angle = _shaft_angle_at(recording, covered)
    want = _figures(model.acceleration[:stop], model.angle[:stop])
    smallest = min(point.acceleration_g for point in want.sensors.values()) * figures.G_LEVEL
    format_bound = figures.DEFAULT_HARMONICS * 2 * math.sqrt(2) * rounding / smallest
    pulse_bound = figures.DEFAULT_HARMONICS * pulse_angle_bound(model)[0]
    same_reference = _figures(recording.acceleration[:stop], model.angle[:stop])
    from_pulses = _figures(recording.acceleration[:stop], angle)
    worst = {label: max(abs(result.sensors[name].stroke_mm / point.stroke_mm - 1)
                        for name, point in want.sensors.items())
             for label, result in (("file", same_reference), ("pulses", from_pulses))}
    print(f"{form}: stroke off by {worst['file']:.1e} (bound {format_bound:.1e}) with the simulated angle, "
          f"{worst['pulses']:.1e} (bound {format_bound + pulse_bound:.1e}) with the pulses'")
    _assert_figures_close(same_reference, want, format_bound)
    _assert_figures_close(from_pulses, want, format_bound + pulse_bound)
    assert from_pulses.speed_rpm == pytest.approx(want.speed_rpm, rel=pulse_bound)
    # The diagnosis, its phase from the signals (as for a bag without joint states): only the
    # file's rounding differs, within a tenth of the estimates' stds. (The pulses' angle is
    # not a phase reference for it: its mean offset, the linear interpolation's bias on the
    # pulse's curved flank, -3 mrad here, leaves a phase-referenced fit a misfit that scales
    # its stds by 20; doc/recordings.md.)
    count = round(diagnosis.MIN_WINDOW_S * RATE)
    chosen = slice(stop - count, stop)
    want = diagnosis.diagnose(model.acceleration[chosen], RATE, model.params)
    got = diagnosis.diagnose(recording.acceleration[chosen], RATE, model.params)
    for field in ("spring_stiffness_factors", "unbalance_factors"):
        stds = getattr(want, field + "_std")
        change = np.abs(getattr(got, field) - getattr(want, field))
        print(f"{form}: {field} moved by at most {np.max(change):.1e} ({np.max(change / stds):.3f} std)")
        assert np.all(change <= 0.1 * stds), field
    assert got.findings == want.findings


# --- windows of long recordings ---------------------------------------------------------


@pytest.mark.parametrize("every_s, window_s", [(5.0, 2.0), (1.0, 10.0)], ids=["apart", "overlapping"])
def test_windows_are_slices_of_the_whole_recording(tmp_path, model, every_s, window_s):
    path = write_wav(tmp_path / "rec.wav", columns(model), "int16")
    channel_map = channel_map_from_dict(map_dict(wav=True))
    whole = read_recording(path, channel_map)
    count, every = round(window_s * RATE), round(every_s * RATE)
    windows = list(iter_windows(path, channel_map, every_s=every_s, window_s=window_s))
    assert len(windows) == (whole.stamps_ns.size - count) // every + 1
    for k, window in enumerate(windows):
        chosen = slice(k * every, k * every + count)
        np.testing.assert_array_equal(window.stamps_ns, whole.stamps_ns[chosen])
        np.testing.assert_array_equal(window.acceleration, whole.acceleration[chosen])
        # Its pulses are the whole recording's, angles included, and cover it where those do.
        shaft = window.shaft
        covered = whole.shaft.stamps_ns[0] <= window.stamps_ns[0] and \
            window.stamps_ns[-1] <= whole.shaft.stamps_ns[-1]
        assert not covered or shaft.stamps_ns[0] <= window.stamps_ns[0] <= window.stamps_ns[-1] <= shaft.stamps_ns[-1]
        first = int(np.searchsorted(whole.shaft.stamps_ns, shaft.stamps_ns[0]))
        np.testing.assert_array_equal(shaft.angle, whole.shaft.angle[first:first + shaft.angle.size])
    tail = read_recording(path, channel_map, last_s=3.0, end_s=20.0)
    np.testing.assert_array_equal(tail.stamps_ns, whole.stamps_ns[round(17 * RATE) + 1:round(20 * RATE) + 1])


def write_long_wav(path, model, duration_s):
    """An int16 WAV of ``duration_s`` at RATE: the model's steady harmonics (orders 0-3 fitted
    to its last 4 s) at its steady speed, the tach pulse, one ignored track; written a minute
    at a time, so never held whole."""
    count = round(4 * RATE)
    speed = float(np.polyfit(model.stamps_ns[-count:] * 1e-9, model.angle[-count:], 1)[0])
    angle = model.angle[-count:] - model.angle[-count]
    orders = np.arange(1, 4)
    design = np.column_stack([np.ones(count), np.cos(np.outer(angle, orders)), np.sin(np.outer(angle, orders))])
    flat = model.acceleration[-count:].reshape(count, -1)
    coefficients = np.linalg.lstsq(design, flat, rcond=None)[0]
    channels = [((corner - 1) * 3 + "XYZ".index(axis[-1]), -1.0 if axis.startswith("-") else 1.0, unit)
                for _, corner, axis, unit in LAYOUT]
    with wave.open(str(path), "wb") as stream:
        stream.setnchannels(len(LAYOUT) + 2)
        stream.setsampwidth(2)
        stream.setframerate(int(RATE))
        block = round(60 * RATE)
        for first in range(0, round(duration_s * RATE), block):
            phi = speed * np.arange(first, first + block) / RATE
            basis = np.column_stack([np.ones(block), np.cos(np.outer(phi, orders)), np.sin(np.outer(phi, orders))])
            values = basis @ coefficients
            tracks = [sign * values[:, index] / UNITS[unit][0] / UNITS[unit][1] for index, sign, unit in channels]
            offset = np.angle(np.exp(1j * (phi - PULSE_CENTRE)))
            tracks.append(PULSE_VOLTS * np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2)) / TACH_FULL_SCALE)
            tracks.append(np.zeros(block))
            data = np.clip(np.round(np.column_stack(tracks) * 2 ** 15), -2 ** 15, 2 ** 15 - 1).astype("<i2")
            stream.writeframes(data.tobytes())


#: Summarises a recording window by window in a fresh interpreter and prints, as JSON, the
#: strokes of every window and the process's peak resident memory (VmHWM, bytes) at the end.
SUMMARY_SCRIPT = """
import json, sys
from pathlib import Path
from vibsep_core import figures
from vibsep_core.channel_map import load_channel_map
from vibsep_core.recordings import iter_windows
recording_path, map_path, every, window = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
strokes = []
for recording in iter_windows(Path(recording_path), load_channel_map(Path(map_path)), every, window):
    result = figures.machine_figures(recording.accelerations, recording.rate, window_s=window)
    strokes.append([point.stroke_mm for point in result.sensors.values()])
peak = next(int(line.split()[1]) * 1024 for line in Path("/proc/self/status").read_text().splitlines()
            if line.startswith("VmHWM:"))
print(json.dumps({"strokes": strokes, "peak_rss": peak}))
"""


def test_a_two_hour_recording_is_summarised_in_bounded_memory(tmp_path, model):
    duration, short, every, window = 7200.0, 600.0, 60.0, 2.0
    map_path = tmp_path / "map.yaml"
    map_path.write_text(yaml.safe_dump(map_dict(wav=True)))
    tracks = len(LAYOUT) + 2

    def summarise(seconds):
        path = tmp_path / f"recording_{seconds:g}s.wav"
        write_long_wav(path, model, seconds)
        done = subprocess.run([sys.executable, "-c", SUMMARY_SCRIPT, str(path), str(map_path), str(every),
                               str(window)], capture_output=True, text=True, timeout=300, check=False)
        assert done.returncode == 0, done.stderr
        result = json.loads(done.stdout)
        return path.stat().st_size, np.array(result["strokes"]), result["peak_rss"]

    # Not held in memory means: a pass over the recording needs no more memory for 2 hours than
    # for 10 minutes. Each runs in a fresh interpreter (whose peak no earlier test has raised):
    # the difference of the peaks is what the 110 more minutes cost, where a reader that kept
    # its samples would need them as float64 (370 MB), and a hundredth of that is allowed (the
    # heap's fragmentation: measured 0.4 MB in a run of the command line).
    _, short_strokes, short_peak = summarise(short)
    size, strokes, long_peak = summarise(duration)
    extra_samples = (duration - short) * RATE * tracks * 8
    print(f"2-hour int16 WAV of {size / 1e6:.1f} MB: {strokes.shape[0]} windows; peak RSS "
          f"{long_peak / 1e6:.1f} MB against {short_peak / 1e6:.1f} MB for 10 minutes "
          f"({(long_peak - short_peak) / 1e6:+.2f} MB; its extra samples as float64: {extra_samples / 1e6:.0f} MB)")
    assert strokes.shape == (int((duration - window) // every) + 1, 4)
    assert short_strokes.shape == (int((short - window) // every) + 1, 4)
    assert long_peak - short_peak < extra_samples / 100
    # Every window: the same steady machine, within the int16 rounding (the first, before the
    # first pulse, from the signals' fundamental).
    np.testing.assert_allclose(strokes, np.broadcast_to(strokes[1], strokes.shape), rtol=1e-4)


# --- bad files: one line each ---------------------------------------------------------------


@pytest.fixture()
def short_table():
    """3 s of a 16 Hz machine in LAYOUT's channels, a tach, an ignored column."""
    t = np.arange(round(3 * RATE)) / RATE
    phi = 2 * np.pi * 16 * t
    table = {name: np.cos(phi + index) for index, (name, *_) in enumerate(LAYOUT)}
    offset = np.angle(np.exp(1j * (phi - PULSE_CENTRE)))
    table["tach"] = PULSE_VOLTS * np.exp(-offset ** 2 / (2 * PULSE_WIDTH ** 2))
    table["temperature"] = np.full(t.size, 40.0)
    return t, table


def _csv_lines(tmp_path, short_table, change, **options):
    t, table = short_table
    path = write_csv(tmp_path / "bad.csv", table, time_s=t if options.pop("time", False) else None)
    lines = path.read_text().splitlines()
    change(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def _replace_field(lines, line, column, text):
    fields = lines[line - 1].split(",")
    fields[column] = text
    lines[line - 1] = ",".join(fields)


def _bad_wav(tmp_path, short_table, dtype="int16", tracks=None):
    _, table = short_table
    data = np.column_stack(list(table.values()))[:, :tracks] / 10
    path = tmp_path / "bad.wav"
    wavfile.write(path, int(RATE), (data * 100 + 128).astype(np.uint8) if dtype == "uint8" else data.astype(dtype))
    return path


def _written(path, content):
    path.write_bytes(content)
    return path


def _chattering_tach(tmp_path, short_table):
    """A tach that chatters about its threshold: a crossing every other sample."""
    t, table = short_table
    table = dict(table, tach=2.5 + 0.1 * (-1.0) ** np.arange(t.size))
    return write_csv(tmp_path / "bad.csv", table)


BAD_FILES = {
    "missing column": (lambda p, s: _csv_lines(p, s, lambda lines: lines.__setitem__(
        0, lines[0].replace("acc07", "acc7"))), {}, r"bad\.csv: no column 'acc07' for .*'s channel 'acc07'"),
    "unmapped column": (lambda p, s: _csv_lines(p, s, lambda lines: lines.__setitem__(
        0, lines[0].replace("temperature", "temp"))), {}, r"channel 'temp' is neither mapped nor ignored"),
    "not a number": (lambda p, s: _csv_lines(p, s, lambda lines: _replace_field(lines, 30, 2, "1.2.3")), {},
                     r"bad\.csv: line 30: column 'acc03': '1\.2\.3' is not a number"),
    "not finite": (lambda p, s: _csv_lines(p, s, lambda lines: _replace_field(lines, 31, 0, "nan")), {},
                   r"bad\.csv: line 31: column 'acc01': 'nan' is not a finite number"),
    "ragged row": (lambda p, s: _csv_lines(p, s, lambda lines: lines.__setitem__(40, lines[40].rsplit(",", 1)[0])),
                   {}, r"bad\.csv: line 41: 13 fields, the header has 14"),
    "time back": (lambda p, s: _csv_lines(p, s, lambda lines: _replace_field(lines, 50, 0, "0.090000"), time=True),
                  {"rate": False}, r"bad\.csv: line 50: time_s 0\.09 s is not after 0\.094 s on the line before"),
    "time gap": (lambda p, s: _csv_lines(p, s, lambda lines: lines.__delitem__(1000), time=True),
                 {"rate": False}, r"bad\.csv: line 1001: time_s steps 0\.004 s after 1\.996 s, the sample interval "
                                  r"is 0\.002 s \(a gap or a repeated sample"),
    "no rate": (lambda p, s: _csv_lines(p, s, lambda lines: None), {"rate": False},
                r"sample_rate_hz: required for .*bad\.csv, which has no time_s column"),
    "rate too low": (lambda p, s: _csv_lines(p, s, lambda lines: None), {"sample_rate_hz": 100.0},
                     r"bad\.csv .*: sample_rate_hz: 100 Hz cannot carry shaft order 3 at 1000 rpm .*needs >= 125 Hz"),
    "double trigger": (lambda p, s: _chattering_tach(p, s), {"speed_threshold": 2.5},
                       r"speed channel 'tach': pulses .* ms apart at t = .* s, faster than 1500 rpm"),
    "wav track missing": (lambda p, s: _bad_wav(p, s, tracks=len(LAYOUT)), {"wav": True},
                          r"bad\.wav: no track 12 for .*'s channel 12 \(the file has 0, 1, "),
    "wav names": (lambda p, s: _bad_wav(p, s), {"speed": False},
                  r"channels\.acc01: a WAV recording's channels are track numbers 0 \.\. 13"),
    "wav no rate": (lambda p, s: _bad_wav(p, s), {"wav": True, "rate": False},
                    r"sample_rate_hz: required for a WAV recording"),
    "wav 8-bit": (lambda p, s: _bad_wav(p, s, "uint8"), {"wav": True}, r"bad\.wav: uint8 samples; the reader takes"),
    "wav cut header": (lambda p, s: _written(p / "bad.wav", b"RIFF\x10\x00\x00\x00WAVEfmt "), {"wav": True},
                       r"bad\.wav: not a WAV file of int16, int32, float32, float64 samples"),
    "no file": (lambda p, s: p / "missing.csv", {}, r"missing\.csv: cannot read it \(no such file\)"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_file_gets_one_line_naming_it(tmp_path, short_table, case):
    make, options, pattern = BAD_FILES[case]
    options = dict(options)
    threshold = options.pop("speed_threshold", None)
    data = map_dict(**{key: options.pop(key) for key in ("wav", "rate", "speed") if key in options}, **options)
    if threshold is not None:
        data["speed"]["threshold"] = threshold
    path = make(tmp_path, short_table)
    with pytest.raises(RecordingError) as error:
        read_recording(path, channel_map_from_dict(data, source="map.yaml"))
    message = str(error.value)
    assert "\n" not in message, message
    assert re.search(pattern, message), message


def test_a_clipped_channel_is_flagged_not_refused(tmp_path, model):
    table = columns(model)
    data = map_dict(wav=True)
    data["channels"][1]["full_scale"] = 0.95  # acc02 reads -Z at corner 3 in g: about -1 g
    scales = [UNITS[unit][1] for _, _, _, unit in LAYOUT] + [TACH_FULL_SCALE, 100.0]
    scales[1] = 0.95
    write_wav(tmp_path / "rec.wav", table, "int16", scales)
    recording = read_recording(tmp_path / "rec.wav", channel_map_from_dict(data))
    assert [flag.key for flag in recording.clipped] == [1]
    assert recording.clipped[0].samples > 0
    assert recording.clipped[0].describe().startswith("channel 1 clipped: ")
    assert np.abs(recording.acceleration[:, 2, 2]).max() <= 0.95 * STANDARD_GRAVITY * 1.0001


def test_the_rate_rule(paper_params):
    speed = paper_params.omega
    check_sample_rate(3 * speed / (2 * np.pi) / USABLE_BANDWIDTH, speed, 3, "here")
    with pytest.raises(RecordingError, match=r"^here: sample_rate_hz: 124 Hz cannot carry shaft order 3"):
        check_sample_rate(124.0, speed, 3, "here")


def test_a_csv_channel_past_its_clip_level_is_flagged(tmp_path, model):
    data = map_dict()
    data["channels"]["acc01"]["clip_at"] = 10.0  # m/s^2; corner 1 X swings by about 14
    recording = read_recording(write_csv(tmp_path / "rec.csv", columns(model)), channel_map_from_dict(data))
    assert [flag.key for flag in recording.clipped] == ["acc01"]
    first = int(np.argmax(np.abs(model.acceleration[:, 0, 0]) >= 10.0))
    assert recording.clipped[0].first_stamp_ns == model.stamps_ns[first]


def test_chunks_hold_every_sample_once_with_the_pulses_around_them(tmp_path, model):
    path = write_csv(tmp_path / "rec.csv", columns(model))
    channel_map = channel_map_from_dict(map_dict())
    whole = read_recording(path, channel_map)
    chunks = list(iter_chunks(path, channel_map, chunk_s=3.0))
    assert len(chunks) == math.ceil(whole.stamps_ns.size / round(3.0 * RATE))
    np.testing.assert_array_equal(np.concatenate([chunk.stamps_ns for chunk in chunks]), whole.stamps_ns)
    np.testing.assert_array_equal(np.concatenate([chunk.acceleration for chunk in chunks]), whole.acceleration)
    # The pulses stamped after the last one written, chunk by chunk: the whole series once.
    written = []
    for chunk in chunks:
        shaft = chunk.shaft
        new = shaft.stamps_ns > (written[-1] if written else -1)
        written.extend(shaft.stamps_ns[new].tolist())
    np.testing.assert_array_equal(written, whole.shaft.stamps_ns)


def test_a_recording_shorter_than_a_window_is_refused(tmp_path, short_table):
    _, table = short_table
    path = write_csv(tmp_path / "short.csv", table)
    with pytest.raises(RecordingError, match=r"short\.csv: fewer samples than one window of window_s = 5 s"):
        next(iter_windows(path, channel_map_from_dict(map_dict()), every_s=1.0, window_s=5.0))


@pytest.mark.parametrize("change, angle", [(None, None), (("acc10", "-Z"), 180), (("acc05", "Z"), 90)],
                         ids=["as mounted", "corner 2 Z flipped", "corner 4 Y and Z swapped"])
def test_a_map_whose_axes_put_gravity_off_z_is_warned_of(tmp_path, model, change, angle):
    data = map_dict()
    if change is not None:
        key, axis = change
        corner = data["channels"][key]["corner"]
        if axis == "Z":  # the sensor's Z channel becomes its Y: the two swap
            other = next(k for k, v in data["channels"].items() if v["corner"] == corner and v["axis"][-1] == "Z")
            data["channels"][other]["axis"] = data["channels"][other]["axis"].replace("Z", "Y")
        data["channels"][key]["axis"] = axis
    recording = read_recording(write_csv(tmp_path / "rec.csv", columns(model)), channel_map_from_dict(data))
    warnings = recording.orientation_warnings()
    if change is None:
        assert warnings == ()
    else:
        assert len(warnings) == 1, warnings
        assert warnings[0].startswith(f"corner_{corner}: mean reading (")
        assert f" is {angle} deg from +Z" in warnings[0] and f"of corner {corner} in the channel map" in warnings[0]
