"""A plant's accelerometer recordings (CSV, WAV) read through a channel map, streamed.

A recording and its :class:`vibsep_core.channel_map.ChannelMap` become the arrays the bag path
of the monitor and the diagnosis reads (``vibsep_ros.bag.sensor_data``): per sensor
``corner_<i>`` int64 stamps in ns and the specific force (n, 3) in m/s^2 in the twin's sensor
axes ``(X, Y, Z) = (y, -z, -x)``, and shaft 1's angle and speed when the map has a speed
channel. :func:`read_recording` gives one :class:`Recording` (the whole file, or its last
seconds), :func:`iter_windows` the windows of a long one, holding no more than a window and a
block of samples at a time.

Readers:

- CSV: a header row of column names, then one row per sample; fields separated by ``,``, ``;``
  or a tab, the decimal mark ``.`` or ``,`` (with ``;`` or tab fields), both found from the
  header and the first row unless the map says. Sample times from the ``time_s`` column
  (s; checked increasing and uniform) or, without it, from the map's ``sample_rate_hz``.
- WAV: multi-channel PCM int16 / int32 or IEEE float32 / float64, one track per channel; the
  header is parsed by ``scipy.io.wavfile.read(..., mmap=True)`` and the samples are then read in
  blocks with ordinary file reads (mapped pages would count in the process's resident memory,
  page-cache reads do not). The rate is the map's ``sample_rate_hz``.

What the data must be: specific force, what an accelerometer measures (a DC-coupled MEMS
sensor at rest reads +1 g on its upward axis, as the twin's IMUs do on Z). AC-coupled (IEPE)
sensors do not carry the static part; the figures and the diagnosis fit a constant with the
shaft harmonics, so neither changes, but the arrays then lack the twin's +9.81 on Z.

Checks, each a :class:`vibsep_core.channel_map.RecordingError` of one line naming the file and
the line, channel or field: a channel the map names and the file lacks (and a file channel the
map neither maps nor ignores), a value that is not a finite number, a ragged row, a time column
that does not increase or is not uniform, a sample rate too low for the shaft harmonics
(:func:`check_sample_rate`), a pulse train faster than the machine can turn. A clipped channel
is not an error: :attr:`Recording.clipped` lists it; nor is a sensor whose static reading is not
gravity on +Z (:meth:`Recording.orientation_warnings`: a map's axis or sign likely wrong).
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray
from scipy.io import wavfile

from .arrays import BoolArray, FloatArray
from .channel_map import STANDARD_GRAVITY, ChannelKey, ChannelMap, RecordingError, SpeedChannel
from .figures import DEFAULT_HARMONICS
from .params import load_params

#: Samples read per block.
BLOCK_SAMPLES = 4096
#: Highest shaft order a recording must carry, as a fraction of its rate: Nyquist (0.5) less
#: the band a data logger's anti-alias filter rolls off in.
USABLE_BANDWIDTH = 0.4
#: Largest deviation of a time-column interval from the sample interval, as a fraction of it
#: (as :data:`vibsep_ros.analysis.figures.STAMP_JITTER_FRACTION` for bag stamps).
TIME_JITTER_FRACTION = 0.25
#: Longest wait past a window's end for the next shaft pulse before the window is given
#: without it, s (a revolution at 30 rpm).
PULSE_LOOKAHEAD_S = 2.0
#: WAV sample types read.
WAV_TYPES = ("int16", "int32", "float32", "float64")
#: A sensor's mean reading below this fraction of g carries no static part (AC-coupled).
STATIC_G_FRACTION = 0.5
#: Angle between a sensor's mean reading and +Z past which it is reported, deg: a sign flip
#: is 180, swapped axes 90, a screen deck inclined by 15-25 deg passes.
TILT_WARN_DEG = 45.0

Stamps = NDArray[np.int64]


@dataclasses.dataclass(frozen=True)
class ShaftData:
    """Shaft 1 from the speed channel: the phase reference of the figures and the diagnosis.

    Attributes
    ----------
    stamps_ns : numpy.ndarray
        Shape (m,), int64, ns: the pulses' crossings (kind ``pulse``) or the samples (``rpm``).
    angle : numpy.ndarray
        Shape (m,), rad, not wrapped: ``2 pi`` per pulse, linear between them (``pulse``), or
        the integral of the speed from 0 at the first sample (``rpm``).
    speed : numpy.ndarray
        Shape (m,), rad/s: the slope of the angle over the interval ending at each stamp (the
        first: the one starting there) for ``pulse``; the channel for ``rpm``.
    kind : str
        ``'pulse'`` or ``'rpm'``.
    phase_referenced : bool
        True when the angle is the twin's ``phi_d`` (a pulse with ``angle_at_pulse_rad``);
        otherwise its offset is arbitrary and only the speed and the angle's slope are
        measured.
    """

    stamps_ns: Stamps
    angle: FloatArray
    speed: FloatArray
    kind: str
    phase_referenced: bool


@dataclasses.dataclass(frozen=True)
class ClippedChannel:
    """A channel with samples at its full scale (or beyond the map's ``clip_at``).

    Attributes
    ----------
    key : str or int
    samples : int
        Clipped samples.
    first_stamp_ns : int
        Stamp of the first, ns.
    """

    key: ChannelKey
    samples: int
    first_stamp_ns: int

    def describe(self) -> str:
        """One line, e.g. ``channel 'acc01' clipped: 12 samples from t = 3.456 s``."""
        return f"channel {self.key!r} clipped: {self.samples} samples from t = {self.first_stamp_ns * 1e-9:.3f} s"


@dataclasses.dataclass(frozen=True)
class Recording:
    """The sensors of a recording (or of one window of it) as the bag path gives them.

    Attributes
    ----------
    path : str
    names : tuple of str
        Sensors ``corner_<i>`` in corner order.
    stamps_ns : numpy.ndarray
        Shape (n,), int64, ns, increasing; every sensor's.
    acceleration : numpy.ndarray
        Shape (n, n_sensors, 3), m/s^2, specific force in the twin's sensor axes.
    rate : float
        Hz, from the stamps.
    shaft : ShaftData or None
        When the map has a speed channel: the samples of it that cover the stamps (one pulse
        before the first and one after the last where there are).
    clipped : tuple of ClippedChannel
        The channels clipped over what was read (the whole file for :func:`read_recording`,
        up to the window's end for :func:`iter_windows`).
    """

    path: str
    names: tuple[str, ...]
    stamps_ns: Stamps
    acceleration: FloatArray
    rate: float
    shaft: ShaftData | None
    clipped: tuple[ClippedChannel, ...]

    @property
    def stamps(self) -> dict[str, Stamps]:
        """Sensor name -> stamps (n,), ns (the ``stamps`` of ``window_figures``)."""
        return {name: self.stamps_ns for name in self.names}

    @property
    def accelerations(self) -> dict[str, FloatArray]:
        """Sensor name -> specific force (n, 3), m/s^2, sensor axes."""
        return {name: self.acceleration[:, index] for index, name in enumerate(self.names)}

    def orientation_warnings(self) -> tuple[str, ...]:
        """Sensors whose static reading is not gravity on +Z: a channel map's axis or sign is
        likely wrong.

        At rest a DC-coupled sensor in the twin's axes reads ``+g`` on Z (Z up); the frame's
        vibration averages out over the samples. A sensor whose mean reading is at least
        :data:`STATIC_G_FRACTION` g (not AC-coupled) and more than :data:`TILT_WARN_DEG` from
        +Z gets a line naming it, its mean and the angle (180 deg: Z's sign; 90 deg: axes
        swapped). Not an error: a sensor may be mounted tilted.
        """
        lines = []
        for index, name in enumerate(self.names):
            mean = self.acceleration[:, index].mean(axis=0)
            size = float(np.linalg.norm(mean))
            if size < STATIC_G_FRACTION * STANDARD_GRAVITY:
                continue
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(mean[2]) / size))))
            if tilt > TILT_WARN_DEG:
                lines.append(f"{name}: mean reading ({mean[0]:.2f}, {mean[1]:.2f}, {mean[2]:.2f}) m/s^2 is "
                             f"{tilt:.0f} deg from +Z, where gravity reads at rest: check the axes and signs "
                             f"of corner {name.rsplit('_', 1)[-1]} in the channel map")
        return tuple(lines)


def check_sample_rate(rate: float, speed_rad_s: float, harmonics: int, where: str) -> None:
    """Raise unless ``rate`` carries shaft order ``harmonics`` at ``speed_rad_s``.

    The rule: ``harmonics * speed / (2 pi) <= USABLE_BANDWIDTH * rate``, the Nyquist frequency
    less a logger's anti-alias roll-off (3 orders at 1000 rpm need 125 Hz).

    Raises
    ------
    RecordingError
        Naming ``where``, the rate, the order's frequency and the rate needed.
    """
    frequency = harmonics * speed_rad_s / (2 * math.pi)
    if frequency > USABLE_BANDWIDTH * rate:
        raise RecordingError(
            f"{where}: sample_rate_hz: {rate:g} Hz cannot carry shaft order {harmonics} at "
            f"{speed_rad_s * 30 / math.pi:.0f} rpm ({frequency:.4g} Hz > {USABLE_BANDWIDTH:g} x the rate, Nyquist "
            f"less the anti-alias roll-off); needs >= {frequency / USABLE_BANDWIDTH:.4g} Hz")


@dataclasses.dataclass
class _Block:
    """The next samples of a file: stamps (m,) ns, the map's channels in
    :attr:`ChannelMap.keys` order (m, k) in their units, and which are clipped (m, k)."""

    stamps: Stamps
    values: FloatArray
    clipped: BoolArray


class _Source:
    """One file's samples in blocks, and its sample rate (Hz)."""

    path: str
    rate: float

    def blocks(self, size: int) -> Iterator[_Block]:
        raise NotImplementedError


def _check_channels(path: str, channel_map: ChannelMap, keys: list[ChannelKey], ignore: list[ChannelKey],
                    present: list[ChannelKey]) -> None:
    """Every channel the map reads (``keys``, as the file names them) must be ``present``, and
    every one present read, ignored or the time column."""
    for key in keys:
        if key not in present:
            what = "column" if isinstance(key, str) else "track"
            raise RecordingError(f"{path}: no {what} {key!r} for {channel_map.source}'s channel {key!r} "
                                 f"(the file has {', '.join(map(repr, present))})")
    for key in present:
        if key not in keys and key not in ignore and key != channel_map.time_column:
            raise RecordingError(f"{path}: channel {key!r} is neither mapped nor ignored in {channel_map.source} "
                                 "(add it under channels or to ignore)")


class _CsvSource(_Source):
    def __init__(self, path: str, channel_map: ChannelMap) -> None:
        self.path, self.map = path, channel_map
        for key in channel_map.keys:
            if not isinstance(key, str):
                raise RecordingError(f"{channel_map.source}: channels.{key}: a CSV recording's channels are "
                                     f"column names (got track number {key})")
        try:
            with open(path, newline="", encoding="utf-8-sig") as stream:
                header_line, first_row = stream.readline(), stream.readline()
        except OSError as error:
            raise RecordingError(f"{path}: cannot read it ({error.strerror})") from None
        except UnicodeDecodeError as error:
            raise RecordingError(f"{path}: line 1: not UTF-8 text (byte {error.start})") from None
        self.delimiter = channel_map.delimiter or max((";", "\t", ","), key=header_line.count)
        self.header = [name.strip() for name in next(csv.reader([header_line], delimiter=self.delimiter), [])]
        # Some loggers end every line with the delimiter: one more, empty, field a row.
        self.fields = len(self.header)
        if len(self.header) > 1 and not self.header[-1]:
            self.header.pop()
        if not any(self.header):
            raise RecordingError(f"{path}: line 1: no header row of column names")
        for name in self.header:
            if self.header.count(name) > 1:
                raise RecordingError(f"{path}: line 1: column {name!r} appears twice")
        time_column = channel_map.time_column
        self.time_index = self.header.index(time_column) if time_column in self.header else None
        _check_channels(path, channel_map, list(channel_map.keys), list(channel_map.ignore), list(self.header))
        self.columns = [self.header.index(str(key)) for key in channel_map.keys]
        fields = next(csv.reader([first_row], delimiter=self.delimiter), [])
        self.decimal = channel_map.decimal or (
            "," if self.delimiter != "," and any("," in fields[i] for i in self.columns if i < len(fields)) else ".")
        if self.time_index is None:
            if channel_map.sample_rate_hz is None:
                raise RecordingError(f"{channel_map.source}: sample_rate_hz: required for {path}, which has no "
                                     f"{time_column} column")
            self.rate = channel_map.sample_rate_hz
        else:
            self.rate = self._time_rate()

    def _open(self) -> tuple[IO[str], Iterator[list[str]]]:
        stream = open(self.path, newline="", encoding="utf-8-sig")  # closed by the caller
        stream.readline()
        return stream, csv.reader(stream, delimiter=self.delimiter)

    def _time_rate(self) -> float:
        """The rate of the time column's first rows (the map's when it gives one: checked)."""
        index = self.time_index
        assert index is not None
        stream, reader = self._open()
        with stream:
            times = [self._number(row[index], 2 + line, self.map.time_column)
                     for line, row in enumerate(itertools.islice(reader, 64)) if len(row) > index]
        intervals = np.diff(times)
        # The median: a bad line among the first is found, with its number, by blocks().
        if intervals.size == 0 or not np.median(intervals) > 0:
            raise RecordingError(f"{self.path}: {self.map.time_column}: needs increasing times in its first rows")
        rate = 1.0 / float(np.median(intervals))
        given = self.map.sample_rate_hz
        if given is not None and abs(rate - given) > 1e-3 * given:
            raise RecordingError(f"{self.path}: {self.map.time_column} says {rate:.6g} Hz, {self.map.source}'s "
                                 f"sample_rate_hz {given:g} Hz")
        return rate

    def _number(self, text: str, line: int, column: str) -> float:
        try:
            value = float(text.replace(",", ".") if self.decimal == "," else text)
        except ValueError:
            raise RecordingError(f"{self.path}: line {line}: column {column!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise RecordingError(f"{self.path}: line {line}: column {column!r}: {text!r} is not a finite number")
        return value

    def blocks(self, size: int) -> Iterator[_Block]:
        stream, reader = self._open()
        keys = [str(key) for key in self.map.keys]
        wanted = self.columns + ([self.time_index] if self.time_index is not None else [])
        clip = np.array([math.inf if channel.clip_at is None else channel.clip_at for channel in self.map.channels]
                        + ([math.inf] if self.map.speed else []))
        interval, previous_time = 1.0 / self.rate, math.nan
        first, line = 0, 1
        with stream:
            while rows := list(itertools.islice(reader, size)):
                lines = [line + 1 + k for k, row in enumerate(rows) if row]
                line += len(rows)
                rows = [row for row in rows if row]
                if not rows:
                    continue
                for number, row in zip(lines, rows, strict=True):
                    if len(row) != self.fields:
                        raise RecordingError(f"{self.path}: line {number}: {len(row)} fields, the header has "
                                             f"{self.fields}")
                fields = [[row[i] for i in wanted] for row in rows]
                if self.decimal == ",":
                    fields = [[field.replace(",", ".") for field in row] for row in fields]
                try:
                    table = np.array(fields, dtype=float)
                except ValueError:
                    table = np.empty(0)
                if table.shape != (len(rows), len(wanted)) or not np.all(np.isfinite(table)):
                    for number, row in zip(lines, rows, strict=True):  # find the bad field
                        for index, name in zip(wanted, [*keys, self.map.time_column][:len(wanted)], strict=True):
                            self._number(row[index], number, name)
                values = table[:, :len(keys)]
                if self.time_index is None:
                    indices = np.arange(first, first + len(rows))
                    stamps = round(self.map.start_time_s * 1e9) + np.round(indices * (1e9 / self.rate)).astype(np.int64)
                else:
                    times = table[:, -1]
                    steps = np.diff(np.concatenate([[previous_time], times]))
                    if first == 0:
                        steps[0] = interval
                    bad = np.flatnonzero((steps <= 0) | (np.abs(steps - interval) > TIME_JITTER_FRACTION * interval))
                    if bad.size:
                        k = int(bad[0])
                        before = previous_time if k == 0 else times[k - 1]
                        if steps[k] <= 0:
                            raise RecordingError(
                                f"{self.path}: line {lines[k]}: {self.map.time_column} {times[k]:.9g} s is not after "
                                f"{before:.9g} s on the line before (it must increase)")
                        raise RecordingError(
                            f"{self.path}: line {lines[k]}: {self.map.time_column} steps {steps[k]:.6g} s after "
                            f"{before:.9g} s, the sample interval is {interval:.6g} s (a gap or a repeated sample: "
                            "the figures need uniform sampling)")
                    previous_time = float(times[-1])
                    stamps = np.round(times * 1e9).astype(np.int64)
                yield _Block(stamps=stamps, values=values, clipped=np.abs(values) >= clip)
                first += len(rows)


class _WavSource(_Source):
    def __init__(self, path: str, channel_map: ChannelMap) -> None:
        self.path, self.map = path, channel_map
        try:
            _, data = wavfile.read(path, mmap=True)
        except FileNotFoundError:
            raise RecordingError(f"{path}: cannot read it (no such file)") from None
        except (ValueError, OSError, EOFError, struct.error) as error:
            raise RecordingError(f"{path}: not a WAV file of {', '.join(WAV_TYPES)} samples ({error})") from None
        self.dtype = data.dtype
        if self.dtype.name not in WAV_TYPES:
            raise RecordingError(f"{path}: {self.dtype.name} samples; the reader takes {', '.join(WAV_TYPES)}")
        self.offset = int(data.offset)
        self.tracks = 1 if data.ndim == 1 else int(data.shape[1])
        self.samples = int(data.shape[0])
        del data  # the map is only for the layout: blocks are read from the file
        keys: list[int] = []
        for key in channel_map.keys:
            if isinstance(key, str) and not key.isdigit():
                raise RecordingError(f"{channel_map.source}: channels.{key}: a WAV recording's channels are track "
                                     f"numbers 0 .. {self.tracks - 1} (got {key!r})")
            keys.append(int(key))
        ignored: list[ChannelKey] = [int(key) if isinstance(key, int) or key.isdigit() else key
                                     for key in channel_map.ignore]
        _check_channels(path, channel_map, list(keys), ignored, list(range(self.tracks)))
        self.columns = keys
        if channel_map.sample_rate_hz is None:
            raise RecordingError(f"{channel_map.source}: sample_rate_hz: required for a WAV recording ({path}); a "
                                 "logger's WAV header holds an integer, often nominal, rate")
        self.rate = channel_map.sample_rate_hz
        scales = [channel.full_scale for channel in channel_map.channels]
        scales += [channel_map.speed.full_scale] if channel_map.speed else []
        integer = self.dtype.kind == "i"
        self.scale = np.array(scales) / (2.0 ** (8 * self.dtype.itemsize - 1) if integer else 1.0)
        clip = [math.inf if channel.clip_at is None else channel.clip_at for channel in channel_map.channels]
        self.clip_at = np.array(clip + ([math.inf] if channel_map.speed else []))
        self.limits = (np.iinfo(self.dtype).min, np.iinfo(self.dtype).max) if integer else (-1.0, 1.0)

    def blocks(self, size: int) -> Iterator[_Block]:
        with open(self.path, "rb") as stream:
            stream.seek(self.offset)
            for first in range(0, self.samples, size):
                count = min(size, self.samples - first)
                raw = np.fromfile(stream, dtype=self.dtype, count=count * self.tracks).reshape(count, self.tracks)
                raw = raw[:, self.columns]
                values = raw * self.scale
                low, high = self.limits
                clipped = (raw <= low) | (raw >= high) | (np.abs(values) >= self.clip_at)
                indices = np.arange(first, first + count)
                stamps = round(self.map.start_time_s * 1e9) + np.round(indices * (1e9 / self.rate)).astype(np.int64)
                yield _Block(stamps=stamps, values=values, clipped=clipped)


def _source(path: str | Path, channel_map: ChannelMap) -> _Source:
    text = str(path)
    if not Path(path).is_file():
        raise RecordingError(f"{text}: cannot read it (no such file)")
    with open(path, "rb") as stream:
        magic = stream.read(4)
    if magic in (b"RIFF", b"RIFX", b"RF64"):
        return _WavSource(text, channel_map)
    return _CsvSource(text, channel_map)


class _Pulses:
    """Crossings of a pulse channel, carried across blocks: a Schmitt trigger (a crossing counts
    once the channel has fallen below ``threshold - hysteresis`` since the last one) with the
    time interpolated linearly between the samples on either side of the crossing."""

    def __init__(self, speed: SpeedChannel, path: str, max_speed_rad_s: float) -> None:
        self.speed, self.path, self.max_speed = speed, path, max_speed_rad_s
        self.sign = 1.0 if speed.edge == "rising" else -1.0
        self.threshold = None if speed.threshold is None else self.sign * speed.threshold
        self.previous: tuple[int, float] | None = None
        self.armed = True
        self.times: list[int] = []
        self.count = 0  # pulses dropped before times[0]

    def feed(self, stamps: Stamps, values: FloatArray) -> None:
        """Find the crossings in the next samples (stamps (m,) ns, values (m,))."""
        signal = self.sign * values
        if self.threshold is None:
            self.threshold = 0.5 * (float(signal.min()) + float(signal.max()))
        threshold, low = self.threshold, self.threshold - self.speed.hysteresis
        if self.previous is not None:
            stamps = np.concatenate([[self.previous[0]], stamps])
            signal = np.concatenate([[self.previous[1]], signal])
        rising = np.flatnonzero((signal[:-1] < threshold) & (signal[1:] >= threshold)) + 1
        rearm = np.flatnonzero((signal[:-1] >= low) & (signal[1:] < low)) + 1
        # Re-arms and crossings in sample order (no sample is both below low and at threshold).
        events = sorted([(int(i), 0) for i in rearm] + [(int(i), 1) for i in rising])
        for index, is_crossing in events:
            if not is_crossing:
                self.armed = True
                continue
            if not self.armed:
                continue
            fraction = (threshold - signal[index - 1]) / (signal[index] - signal[index - 1])
            time = int(stamps[index - 1]) + round(float(fraction) * int(stamps[index] - stamps[index - 1]))
            if self.times and 2 * math.pi * 1e9 / (time - self.times[-1]) > self.max_speed:
                raise RecordingError(
                    f"{self.path}: speed channel {self.speed.key!r}: pulses {(time - self.times[-1]) * 1e-6:.4g} ms "
                    f"apart at t = {time * 1e-9:.4f} s, faster than {self.max_speed * 30 / math.pi:.0f} rpm "
                    "(a double trigger? set speed.threshold and speed.hysteresis)")
            self.times.append(time)
            self.armed = False
        self.previous = (int(stamps[-1]), float(signal[-1]))

    def drop_before(self, stamp_ns: int) -> None:
        """Forget the pulses before the last one at or before ``stamp_ns``."""
        keep = max(0, int(np.searchsorted(np.asarray(self.times, dtype=np.int64), stamp_ns, side="right")) - 1)
        self.count += keep
        del self.times[:keep]


def _speed_limit(channel_map: ChannelMap, max_speed_rad_s: float | None) -> float:
    """The highest shaft speed the recording is taken to hold, rad/s: the caller's, the map's
    ``max_speed_rpm``, else the shipped nominal machine's no-load speed ``omega``."""
    if max_speed_rad_s is not None:
        return max_speed_rad_s
    if channel_map.max_speed_rpm is not None:
        return channel_map.max_speed_rpm * math.pi / 30
    return load_params().omega


class _Stream:
    """A recording's blocks converted to sensor axes and m/s^2, with the speed channel's shaft
    angle and the clipped channels gathered as they pass."""

    def __init__(self, path: str | Path, channel_map: ChannelMap, max_speed_rad_s: float | None,
                 harmonics: int) -> None:
        self.source = _source(path, channel_map)
        self.path, self.map, self.harmonics = str(path), channel_map, harmonics
        self.rate = self.source.rate
        self.max_speed = _speed_limit(channel_map, max_speed_rad_s)
        check_sample_rate(self.rate, self.max_speed, harmonics, f"{path} ({channel_map.source})")
        self.names = channel_map.sensor_names
        self.to_si = np.array([channel.to_si for channel in channel_map.channels])
        speed = channel_map.speed
        # Pulses past 1.5 times the highest speed are a double trigger, not the machine.
        self.pulses = None if speed is None or speed.kind != "pulse" else \
            _Pulses(speed, self.path, 1.5 * self.max_speed)
        self.rpm = speed is not None and speed.kind == "rpm"
        self.rpm_end: tuple[int, float, float] | None = None  # stamp, angle, speed of the last sample
        self.clip_counts = np.zeros(len(channel_map.keys), dtype=np.int64)
        self.clip_first = np.zeros(len(channel_map.keys), dtype=np.int64)

    def blocks(self) -> Iterator[tuple[Stamps, FloatArray, FloatArray | None]]:
        """Per block: stamps (m,) ns, specific force (m, n_sensors, 3) m/s^2, and for an rpm
        channel the shaft angle (rad) and speed (rad/s) at the samples (m, 2)."""
        width = len(self.map.channels)
        for block in self.source.blocks(BLOCK_SAMPLES):
            counts = block.clipped.sum(axis=0)
            for k in np.flatnonzero(counts):
                if self.clip_counts[k] == 0:
                    self.clip_first[k] = block.stamps[int(np.argmax(block.clipped[:, k]))]
                self.clip_counts[k] += counts[k]
            acceleration = (block.values[:, :width] * self.to_si).reshape(len(block.stamps), len(self.names), 3)
            shaft = None
            if self.pulses is not None:
                self.pulses.feed(block.stamps, block.values[:, width])
                self._check_pulse_speed()
            elif self.rpm:
                shaft = self._integrate(block.stamps, block.values[:, width] * (math.pi / 30))
            yield block.stamps, acceleration, shaft

    def _check_pulse_speed(self) -> None:
        """The rate must carry the harmonics at the speed the pulses show, too."""
        assert self.pulses is not None
        times = self.pulses.times
        if len(times) >= 2:
            speed = 2 * math.pi * 1e9 / (times[-1] - times[-2])
            if speed > self.max_speed:
                check_sample_rate(self.rate, speed, self.harmonics,
                                  f"{self.path}: t = {times[-1] * 1e-9:.3f} s, speed from the pulses")

    def _integrate(self, stamps: Stamps, speed: FloatArray) -> FloatArray:
        """Angle by the trapezoidal rule from 0 at the first sample, carried across blocks."""
        if self.rpm_end is None:
            self.rpm_end = (int(stamps[0]), 0.0, float(speed[0]))
        start, angle0, speed0 = self.rpm_end
        times = np.concatenate([[0.0], (stamps - start) * 1e-9])
        rates = np.concatenate([[speed0], speed])
        angles = angle0 + np.concatenate([[0.0], np.cumsum(0.5 * (rates[1:] + rates[:-1]) * np.diff(times))])
        self.rpm_end = (int(stamps[-1]), float(angles[-1]), float(speed[-1]))
        if speed.max() > self.max_speed:
            at = int(np.argmax(speed))
            check_sample_rate(self.rate, float(speed[at]), self.harmonics,
                              f"{self.path}: t = {stamps[at] * 1e-9:.3f} s, speed from the rpm channel")
        return np.column_stack([angles[1:], speed])

    def clipped(self) -> tuple[ClippedChannel, ...]:
        """The channels clipped so far, in the map's order."""
        return tuple(ClippedChannel(key=key, samples=int(self.clip_counts[k]), first_stamp_ns=int(self.clip_first[k]))
                     for k, key in enumerate(self.map.keys) if self.clip_counts[k])

    def shaft(self, stamps: Stamps, rpm_rows: FloatArray | None) -> ShaftData | None:
        """Shaft 1 over samples ``stamps``: the pulses from the last one at or before the first
        sample to the first one at or after the last (rpm: the rows of those samples)."""
        if rpm_rows is not None:
            return ShaftData(stamps_ns=stamps.copy(), angle=rpm_rows[:, 0].copy(), speed=rpm_rows[:, 1].copy(),
                             kind="rpm", phase_referenced=False)
        if self.pulses is None or stamps.size == 0:
            return None
        times = np.asarray(self.pulses.times, dtype=np.int64)
        first = max(0, int(np.searchsorted(times, stamps[0], side="right")) - 1)
        last = min(times.size, int(np.searchsorted(times, stamps[-1], side="left")) + 1)
        chosen = times[first:last]
        if chosen.size < 2:
            return None
        offset = self.pulses.speed.angle_at_pulse_rad
        angle = (0.0 if offset is None else offset) + 2 * math.pi * np.arange(
            self.pulses.count + first, self.pulses.count + last, dtype=float)
        slopes = 2 * math.pi * 1e9 / np.diff(chosen).astype(float)
        return ShaftData(stamps_ns=chosen, angle=angle, speed=np.concatenate([slopes[:1], slopes]), kind="pulse",
                         phase_referenced=offset is not None)

    def recording(self, stamps: Stamps, acceleration: FloatArray, rpm_rows: FloatArray | None) -> Recording:
        rate = 1e9 * (stamps.size - 1) / float(stamps[-1] - stamps[0]) if stamps.size > 1 else self.rate
        return Recording(path=self.path, names=self.names, stamps_ns=stamps, acceleration=acceleration, rate=rate,
                         shaft=self.shaft(stamps, rpm_rows), clipped=self.clipped())


class _Buffer:
    """The newest samples of a stream by global sample index, in the blocks they came in."""

    def __init__(self) -> None:
        self.parts: list[tuple[Stamps, FloatArray, FloatArray | None]] = []
        self.first = 0  # global index of the first sample held
        self.end = 0  # global index of the next sample to come
        self.skip = 0  # samples before this global index are not kept

    def add(self, part: tuple[Stamps, FloatArray, FloatArray | None]) -> None:
        """Append the next block (stamps, accelerations, rpm rows)."""
        start, size = self.end, part[0].size
        self.end += size
        cut = min(size, max(0, self.skip - start))
        if cut < size:
            if not self.parts:
                self.first = start + cut
            self.parts.append((part[0][cut:], part[1][cut:], None if part[2] is None else part[2][cut:]))
        elif not self.parts:
            self.first = self.end

    def stamp(self, index: int) -> int:
        """Stamp of global sample ``index`` (held), ns."""
        offset = index - self.first
        for stamps, _, _ in self.parts:
            if 0 <= offset < stamps.size:
                return int(stamps[offset])
            offset -= stamps.size
        raise IndexError(index)

    def take(self, start: int, stop: int) -> tuple[Stamps, FloatArray, FloatArray | None]:
        """Samples ``start .. stop - 1`` (global indices, held) as one set of arrays."""
        lo, hi = max(start, self.first) - self.first, stop - self.first
        stamps = np.concatenate([part[0] for part in self.parts])[lo:hi]
        acceleration = np.concatenate([part[1] for part in self.parts])[lo:hi]
        shafts = [part[2] for part in self.parts if part[2] is not None]
        return stamps, acceleration, np.concatenate(shafts)[lo:hi] if shafts else None

    def drop_before(self, index: int) -> None:
        """Keep only samples from global ``index`` on (now and as they come)."""
        self.skip = max(self.skip, index)
        while self.parts and self.first + self.parts[0][0].size <= index:
            self.first += self.parts.pop(0)[0].size
        if self.parts and self.first < index:
            cut = index - self.first
            stamps, acceleration, shaft = self.parts[0]
            self.parts[0] = (stamps[cut:], acceleration[cut:], None if shaft is None else shaft[cut:])
            self.first = index
        if not self.parts:
            self.first = self.end


def read_recording(path: str | Path, channel_map: ChannelMap, *, last_s: float | None = None,
                   end_s: float | None = None, max_speed_rad_s: float | None = None,
                   harmonics: int = DEFAULT_HARMONICS) -> Recording:
    """Read a recording through its channel map.

    Parameters
    ----------
    path : str or Path
        A CSV or WAV file (told apart by the WAV's RIFF header).
    channel_map : ChannelMap
    last_s : float, optional
        Keep only the last ``last_s`` s of samples (ending at ``end_s``): what a window of that
        length needs, read through a buffer of that length. Default: all of it.
    end_s : float, optional
        With ``last_s``: the last sample kept is the last stamped at or before this, s.
    max_speed_rad_s : float, optional
        Highest shaft speed the sample rate is checked against; default the map's
        ``max_speed_rpm``, else the nominal machine's no-load speed.
    harmonics : int
        Shaft orders the rate must carry.

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        Bad file or map (one line; see the module docstring).
    """
    stream = _Stream(path, channel_map, max_speed_rad_s, harmonics)
    buffer = _Buffer()
    end_ns = None if end_s is None else round(end_s * 1e9)
    keep = None if last_s is None else max(1, round(last_s * stream.rate))
    for part in stream.blocks():
        buffer.add(part)
        if keep is not None:
            buffer.drop_before(_last_held(buffer, end_ns) - keep)
            _forget_pulses(stream, buffer, part[0])
        if end_ns is not None and part[0][-1] > end_ns + PULSE_LOOKAHEAD_S * 1e9:
            break
    if not buffer.parts:
        raise RecordingError(f"{stream.path}: no samples")
    stop = _last_held(buffer, end_ns)
    start = buffer.first if keep is None else max(buffer.first, stop - keep)
    stamps, acceleration, rpm_rows = buffer.take(start, stop)
    if stamps.size == 0:
        raise RecordingError(f"{stream.path}: no samples at or before t = {end_s:g} s")
    return stream.recording(stamps, acceleration, rpm_rows)


def _forget_pulses(stream: _Stream, buffer: _Buffer, stamps: Stamps) -> None:
    """Drop the pulses before the last one at or before the first sample held (before the
    newest sample read when none is held): what is not held needs none of them."""
    if stream.pulses is not None:
        stream.pulses.drop_before(buffer.stamp(buffer.first) if buffer.parts else int(stamps[-1]))


def _last_held(buffer: _Buffer, end_ns: int | None) -> int:
    """Global index after the last held sample stamped at or before ``end_ns`` (all: None)."""
    if end_ns is None or not buffer.parts:
        return buffer.end
    stamps = np.concatenate([part[0] for part in buffer.parts])
    return buffer.first + int(np.searchsorted(stamps, end_ns, side="right"))


def iter_windows(path: str | Path, channel_map: ChannelMap, every_s: float, window_s: float, *,
                 max_speed_rad_s: float | None = None, harmonics: int = DEFAULT_HARMONICS) -> Iterator[Recording]:
    """The windows of a long recording, one every ``every_s``, read in one pass.

    Window ``k`` holds samples ``k E .. k E + N - 1`` with ``N = round(window_s * rate)`` and
    ``E = round(every_s * rate)``: the first ends ``window_s`` after the first sample, the
    last is the last whole one. At most ``N`` samples and one block (:data:`BLOCK_SAMPLES`)
    are held, plus up to :data:`PULSE_LOOKAHEAD_S` of samples while the pulse after a window's
    end is awaited (so that its shaft angle covers it).

    Parameters
    ----------
    path : str or Path
    channel_map : ChannelMap
    every_s : float
        Time between window ends, s, > 0.
    window_s : float
        Window length, s, > 0.
    max_speed_rad_s, harmonics
        As :func:`read_recording`.

    Yields
    ------
    Recording
        One per window, with the shaft pulses around it and the channels clipped so far.

    Raises
    ------
    RecordingError
        Bad arguments, file or map.
    """
    for name, value in (("every_s", every_s), ("window_s", window_s)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise RecordingError(f"{name}: must be > 0 s (got {value!r})")
    stream = _Stream(path, channel_map, max_speed_rad_s, harmonics)
    count = max(1, round(window_s * stream.rate))
    windows = _windows(stream, count, max(1, round(every_s * stream.rate)), tail=False)
    first = next(windows, None)
    if first is None:
        raise RecordingError(f"{stream.path}: fewer samples than one window of window_s = {window_s:g} s "
                             f"({count} samples at {stream.rate:g} Hz)")
    yield first
    yield from windows


def iter_chunks(path: str | Path, channel_map: ChannelMap, chunk_s: float = 10.0, *,
                max_speed_rad_s: float | None = None, harmonics: int = DEFAULT_HARMONICS) -> Iterator[Recording]:
    """Every sample of a recording once, in consecutive chunks (for writing it as a bag).

    Chunk ``k`` holds samples ``k C .. k C + C - 1`` with ``C = round(chunk_s * rate)``; the
    last holds what is left. Each chunk's shaft series covers it where the speed channel
    does, so consecutive chunks' series share a pulse or two (or none, for rpm): a writer of
    joint states writes those stamped after the last it wrote. A ``JointState`` per pulse
    reproduces the shaft series exactly when read back, the bag reader interpolating the
    angle linearly between joint states as the pulses' angle is.

    Parameters
    ----------
    path : str or Path
    channel_map : ChannelMap
    chunk_s : float
        s, > 0.
    max_speed_rad_s, harmonics
        As :func:`read_recording`.

    Yields
    ------
    Recording

    Raises
    ------
    RecordingError
        Bad arguments, file or map.
    """
    if not (isinstance(chunk_s, (int, float)) and math.isfinite(chunk_s) and chunk_s > 0):
        raise RecordingError(f"chunk_s: must be > 0 s (got {chunk_s!r})")
    stream = _Stream(path, channel_map, max_speed_rad_s, harmonics)
    count = max(1, round(chunk_s * stream.rate))
    yield from _windows(stream, count, count, tail=True)


def _windows(stream: _Stream, count: int, every: int, *, tail: bool) -> Iterator[Recording]:
    """Windows of ``count`` samples whose ends are ``every`` samples apart, the first ending at
    sample ``count - 1``; with ``tail``, then the samples after the last whole window."""
    lookahead = round(PULSE_LOOKAHEAD_S * 1e9)
    buffer, last = _Buffer(), count - 1  # global index of the next window's last sample

    def ready() -> bool:
        if stream.pulses is None:
            return True
        end = buffer.stamp(last)
        times = stream.pulses.times
        return bool(times and times[-1] >= end) or buffer.stamp(buffer.end - 1) - end >= lookahead

    def emit() -> Recording:
        nonlocal last
        window = stream.recording(*buffer.take(last - count + 1, last + 1))
        last += every
        buffer.drop_before(last - count + 1)
        return window

    for part in stream.blocks():
        buffer.add(part)
        _forget_pulses(stream, buffer, part[0])
        while last < buffer.end and ready():
            yield emit()
    while last < buffer.end:
        yield emit()
    if tail and last - count + 1 < buffer.end:
        yield stream.recording(*buffer.take(last - count + 1, buffer.end))
