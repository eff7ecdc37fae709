"""The channel map of a plant's accelerometer recording: which column is which corner and axis.

A data logger writes a CSV (one column per channel) or a WAV (one track per channel) in its own
axes, units and sensitivities. The channel map, a small YAML file, says for each channel its
corner (1-4, the project's corner order :data:`vibsep_core.names.CORNER_SIGNS`), its axis in the
twin's sensor axes ``(X, Y, Z) = (y, -z, -x)`` of the paper frame with a sign, and its unit;
optionally a speed channel of shaft 1 (a once-per-revolution pulse or an rpm signal), channels to
ignore, and the sensors' positions. :func:`load_channel_map` validates every field and raises
:class:`RecordingError` naming the file, the field and the allowed values. The reference with an
example is ``vibsep_core/doc/recordings.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import yaml

from .arrays import FloatArray
from .names import DEFAULT_SENSOR_NAMES
from .params import Params

#: Standard gravity, m/s^2: the ``g`` of accelerometer calibration sheets (``mV/g``) and of
#: the unit ``g`` (ISO 80000-3). The operating figures quote g-levels with
#: :data:`vibsep_core.figures.G_LEVEL` instead.
STANDARD_GRAVITY = 9.80665
#: Units of an acceleration channel.
UNITS = ("m/s2", "g", "mV")
#: Kinds of speed channel: a once-per-revolution pulse of shaft 1, or its speed in rpm.
SPEED_KINDS = ("pulse", "rpm")
EDGES = ("rising", "falling")
AXES = ("X", "Y", "Z")
DELIMITERS = (",", ";", "\t")
DECIMALS = (".", ",")
#: The keys a channel map may have (top level, acceleration channel, speed channel).
MAP_KEYS = ("sample_rate_hz", "channels", "speed", "ignore", "positions", "time_column", "delimiter",
            "decimal", "max_speed_rpm", "start_time_s")
CHANNEL_KEYS = ("corner", "axis", "unit", "sensitivity_mV_per_g", "full_scale", "clip_at")
SPEED_KEYS = ("channel", "kind", "threshold", "hysteresis", "edge", "angle_at_pulse_rad", "full_scale")
#: Largest channel-map file read, bytes.
MAX_MAP_BYTES = 1_000_000

#: A channel's key: a CSV column name or a WAV track number (0 = first).
ChannelKey = str | int


class RecordingError(ValueError):
    """A channel map or a recording that cannot be read as the map says; one line naming the
    file, the field, line or channel, and what is allowed."""


@dataclasses.dataclass(frozen=True)
class Channel:
    """One acceleration channel of a recording.

    Attributes
    ----------
    key : str or int
        CSV column name or WAV track number.
    corner : int
        1 .. 4 (:data:`vibsep_core.names.CORNER_SIGNS` order); its sensor is ``corner_<corner>``.
    axis : int
        0, 1, 2 for the twin's sensor axis X, Y, Z.
    sign : float
        +1 or -1: the channel reads ``sign`` times the acceleration along ``axis``.
    unit : str
        One of :data:`UNITS`.
    sensitivity_mV_per_g : float or None
        mV per standard g, for unit ``mV``.
    full_scale : float
        WAV: the value (in ``unit``) of a sample at integer full scale (2^(bits-1)) or of a float
        sample 1.0. CSV: 1 (the numbers are in ``unit``).
    clip_at : float or None
        Magnitude (in ``unit``) at or beyond which a sample counts as clipped; WAV samples at
        integer full scale or float magnitude 1 always do.
    """

    key: ChannelKey
    corner: int
    axis: int
    sign: float
    unit: str
    sensitivity_mV_per_g: float | None
    full_scale: float
    clip_at: float | None

    @property
    def sensor(self) -> str:
        """The sensor name, ``corner_<corner>``."""
        return DEFAULT_SENSOR_NAMES[self.corner - 1]

    @property
    def to_si(self) -> float:
        """m/s^2 along +``axis`` per unit of the channel's value (sign included)."""
        if self.unit == "g":
            return self.sign * STANDARD_GRAVITY
        if self.unit == "mV":
            assert self.sensitivity_mV_per_g is not None  # checked on load
            return self.sign * STANDARD_GRAVITY / self.sensitivity_mV_per_g
        return self.sign


@dataclasses.dataclass(frozen=True)
class SpeedChannel:
    """The speed channel of shaft 1.

    Attributes
    ----------
    key : str or int
        CSV column name or WAV track number.
    kind : str
        ``'pulse'``: once per revolution; ``'rpm'``: the shaft speed in rpm.
    threshold : float or None
        Pulse: the level whose crossing (``edge``) is one revolution, in the channel's numbers;
        None: halfway between the channel's least and largest value in the first block read.
    hysteresis : float
        Pulse: after a crossing the channel must fall below ``threshold - hysteresis`` (rise
        above ``threshold + hysteresis`` for a falling edge) before the next counts; >= 0.
    edge : str
        ``'rising'`` or ``'falling'``.
    angle_at_pulse_rad : float or None
        Pulse: shaft 1's angle ``phi_d`` (the twin's phase reference) at the crossing, rad.
        None: not known; the angle is then only a speed reference, its phase arbitrary.
    full_scale : float
        WAV: the channel's value at integer full scale or float 1.0; CSV: 1.
    """

    key: ChannelKey
    kind: str
    threshold: float | None
    hysteresis: float
    edge: str
    angle_at_pulse_rad: float | None
    full_scale: float


@dataclasses.dataclass(frozen=True)
class ChannelMap:
    """A validated channel map (:func:`load_channel_map`).

    Attributes
    ----------
    source : str
        The file it came from (names it in errors).
    sample_rate_hz : float or None
        Hz; required for WAV, and for CSV without a time column.
    channels : tuple of Channel
        Sorted by corner, then axis: three per corner.
    speed : SpeedChannel or None
    ignore : tuple of str or int
        Channels the recording has and the map leaves out on purpose.
    positions : dict of int to tuple of float
        Corner -> sensor position (x, y, z), m, paper body frame, where the map gives one.
    time_column : str
        CSV column of sample times, s (used when present).
    delimiter, decimal : str or None
        CSV field delimiter and decimal mark; None: found from the header and first row.
    max_speed_rpm : float or None
        Highest shaft speed the recording holds, rpm (checks the sample rate); None: the
        nominal machine's no-load speed.
    start_time_s : float
        Time of the first sample when there is no time column, s.
    """

    source: str
    sample_rate_hz: float | None
    channels: tuple[Channel, ...]
    speed: SpeedChannel | None
    ignore: tuple[ChannelKey, ...]
    positions: dict[int, tuple[float, float, float]]
    time_column: str = "time_s"
    delimiter: str | None = None
    decimal: str | None = None
    max_speed_rpm: float | None = None
    start_time_s: float = 0.0

    @property
    def corners(self) -> tuple[int, ...]:
        """The corners with a sensor, increasing."""
        return tuple(sorted({channel.corner for channel in self.channels}))

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """``corner_<i>`` of :attr:`corners`, in corner order."""
        return tuple(DEFAULT_SENSOR_NAMES[corner - 1] for corner in self.corners)

    @property
    def keys(self) -> tuple[ChannelKey, ...]:
        """Every channel the map reads: the accelerations, then the speed channel."""
        return tuple(channel.key for channel in self.channels) + ((self.speed.key,) if self.speed else ())

    def sensor_positions(self, params: Params) -> FloatArray:
        """Positions (n_sensors, 3), m, paper body frame, in corner order: the map's where it
        gives them, else the spring points of ``params``
        (:func:`vibsep_core.sensors.corner_positions`)."""
        from .sensors import corner_positions  # numba's kernels, only for callers that ask

        defaults = corner_positions(params)
        return np.array([self.positions.get(corner, tuple(defaults[corner - 1])) for corner in self.corners],
                        dtype=float)


def _fail(source: str, field: str, message: str) -> RecordingError:
    return RecordingError(f"{source}: {field}: {message}")


def _number(source: str, field: str, value: object, rule: str, unit: str = "") -> float:
    """A finite number obeying ``rule`` ('positive', 'nonnegative' or 'finite')."""
    words = {"positive": "> 0", "nonnegative": ">= 0", "finite": "a finite number"}[rule]
    wanted = f"must be {words}{' ' + unit if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, field, f"{wanted} (got {value!r})")
    number = float(value)
    if not math.isfinite(number) or (rule == "positive" and number <= 0) or (rule == "nonnegative" and number < 0):
        raise _fail(source, field, f"{wanted} (got {value!r})")
    return number


def _choice(source: str, field: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise _fail(source, field, f"must be one of {', '.join(choices)} (got {value!r})")
    return value


def _unknown_keys(source: str, where: str, data: Mapping[object, object], known: tuple[str, ...]) -> None:
    for key in data:
        if key not in known:
            raise _fail(source, f"{where}{key}", f"unknown key (allowed: {', '.join(known)})")


def _channel_key(source: str, field: str, value: object) -> ChannelKey:
    """A column name (non-empty text) or a track number (integer >= 0)."""
    if isinstance(value, bool) or not isinstance(value, (str, int)) or (isinstance(value, int) and value < 0) \
            or (isinstance(value, str) and not value.strip()):
        raise _fail(source, field, f"must be a CSV column name or a WAV track number >= 0 (got {value!r})")
    return value.strip() if isinstance(value, str) else value


def _axis(source: str, field: str, value: object) -> tuple[int, float]:
    text = value.strip().upper() if isinstance(value, str) else None
    if text is None or text.lstrip("+-") not in AXES or len(text) > 2:
        raise _fail(source, field, f"must be X, Y or Z with an optional sign, e.g. -Z (got {value!r})")
    return AXES.index(text[-1]), -1.0 if text.startswith("-") else 1.0


def _channel(source: str, key: ChannelKey, data: object) -> Channel:
    where = f"channels.{key}"
    if not isinstance(data, Mapping):
        raise _fail(source, where, f"must be a mapping with corner and axis, e.g. {{corner: 1, axis: X}} "
                                   f"(got {data!r})")
    _unknown_keys(source, where + ".", data, CHANNEL_KEYS)
    for needed in ("corner", "axis"):
        if needed not in data:
            raise _fail(source, f"{where}.{needed}", "missing")
    corner = data["corner"]
    if isinstance(corner, bool) or not isinstance(corner, int) or not 1 <= corner <= len(DEFAULT_SENSOR_NAMES):
        raise _fail(source, f"{where}.corner", f"must be 1, 2, 3 or 4 (got {corner!r})")
    axis, sign = _axis(source, f"{where}.axis", data["axis"])
    unit = _choice(source, f"{where}.unit", data.get("unit", "m/s2"), UNITS)
    sensitivity = None
    if unit == "mV":
        if "sensitivity_mV_per_g" not in data:
            raise _fail(source, f"{where}.sensitivity_mV_per_g", "required for unit mV (mV per g, > 0)")
        sensitivity = _number(source, f"{where}.sensitivity_mV_per_g", data["sensitivity_mV_per_g"], "positive",
                              "mV/g")
    elif "sensitivity_mV_per_g" in data:
        raise _fail(source, f"{where}.sensitivity_mV_per_g", f"only for unit mV (the unit is {unit})")
    full_scale = _number(source, f"{where}.full_scale", data.get("full_scale", 1.0), "positive", unit)
    clip_at = data.get("clip_at")
    return Channel(key=key, corner=corner, axis=axis, sign=sign, unit=unit, sensitivity_mV_per_g=sensitivity,
                   full_scale=full_scale,
                   clip_at=None if clip_at is None else _number(source, f"{where}.clip_at", clip_at, "positive", unit))


def _speed(source: str, data: object) -> SpeedChannel:
    if not isinstance(data, Mapping):
        raise _fail(source, "speed", f"must be a mapping, e.g. {{channel: tach, kind: pulse}} (got {data!r})")
    _unknown_keys(source, "speed.", data, SPEED_KEYS)
    for needed in ("channel", "kind"):
        if needed not in data:
            raise _fail(source, f"speed.{needed}", "missing")
    kind = _choice(source, "speed.kind", data["kind"], SPEED_KINDS)
    if kind == "rpm":
        for pulse_only in ("threshold", "hysteresis", "edge", "angle_at_pulse_rad"):
            if pulse_only in data:
                raise _fail(source, f"speed.{pulse_only}", "only for kind pulse")
    threshold, angle = data.get("threshold"), data.get("angle_at_pulse_rad")
    return SpeedChannel(
        key=_channel_key(source, "speed.channel", data["channel"]), kind=kind,
        threshold=None if threshold is None else _number(source, "speed.threshold", threshold, "finite"),
        hysteresis=_number(source, "speed.hysteresis", data.get("hysteresis", 0.0), "nonnegative"),
        edge=_choice(source, "speed.edge", data.get("edge", "rising"), EDGES),
        angle_at_pulse_rad=None if angle is None else _number(source, "speed.angle_at_pulse_rad", angle, "finite",
                                                               "rad"),
        full_scale=_number(source, "speed.full_scale", data.get("full_scale", 1.0), "positive"))


def _positions(source: str, data: object, corners: tuple[int, ...]) -> dict[int, tuple[float, float, float]]:
    if not isinstance(data, Mapping):
        raise _fail(source, "positions", f"must map corners to [x, y, z] in m, paper body frame (got {data!r})")
    positions: dict[int, tuple[float, float, float]] = {}
    for corner, point in data.items():
        if corner not in corners:
            raise _fail(source, f"positions.{corner}",
                        f"must be a corner with channels ({', '.join(map(str, corners))})")
        if isinstance(point, (str, bytes)) or not isinstance(point, (list, tuple)) or len(point) != 3:
            raise _fail(source, f"positions.{corner}", f"must be [x, y, z] in m, paper body frame (got {point!r})")
        x, y, z = (_number(source, f"positions.{corner}", value, "finite", "m") for value in point)
        positions[corner] = (x, y, z)
    return positions


def channel_map_from_dict(data: object, source: str = "<channel map>") -> ChannelMap:
    """Validate a channel map given as a mapping (the parsed YAML).

    Parameters
    ----------
    data : mapping
        The keys of :data:`MAP_KEYS`; ``channels`` is required.
    source : str
        Names the map in errors.

    Returns
    -------
    ChannelMap

    Raises
    ------
    RecordingError
        One line naming ``source``, the field and the allowed values.
    """
    if not isinstance(data, Mapping):
        raise _fail(source, "file", "must be a mapping with at least channels")
    _unknown_keys(source, "", data, MAP_KEYS)
    rate = data.get("sample_rate_hz")
    if rate is not None:
        rate = _number(source, "sample_rate_hz", rate, "positive", "Hz")
    raw_channels = data.get("channels")
    if not isinstance(raw_channels, Mapping) or not raw_channels:
        raise _fail(source, "channels", "must map each channel (CSV column name or WAV track number) to "
                                        "{corner, axis[, unit]}")
    channels = [_channel(source, _channel_key(source, f"channels.{key}", key), value)
                for key, value in raw_channels.items()]
    by_corner: dict[int, dict[int, ChannelKey]] = {}
    for channel in channels:
        axes = by_corner.setdefault(channel.corner, {})
        if channel.axis in axes:
            raise _fail(source, f"channels.{channel.key}", f"corner {channel.corner} axis {AXES[channel.axis]} is "
                                                           f"already channel {axes[channel.axis]!r}")
        axes[channel.axis] = channel.key
    for corner, axes in sorted(by_corner.items()):
        if len(axes) < len(AXES):
            missing = ", ".join(axis for index, axis in enumerate(AXES) if index not in axes)
            raise _fail(source, "channels", f"corner {corner} has no {missing} channel: each sensor needs its three "
                                            "axes X, Y, Z (the figures are of its 3-D motion)")
    channels.sort(key=lambda channel: (channel.corner, channel.axis))
    speed = None if data.get("speed") is None else _speed(source, data["speed"])
    ignore_data = data.get("ignore", [])
    if isinstance(ignore_data, (str, int)):
        ignore_data = [ignore_data]
    if not isinstance(ignore_data, list):
        raise _fail(source, "ignore", f"must be a list of channels (got {ignore_data!r})")
    ignore = tuple(_channel_key(source, "ignore", key) for key in ignore_data)
    used = [channel.key for channel in channels] + ([speed.key] if speed else [])
    for key in used:
        if used.count(key) > 1 or key in ignore:
            raise _fail(source, f"channels.{key}", "named twice (each channel is one axis, the speed channel or "
                                                   "ignored)")
    corners = tuple(sorted(by_corner))
    time_column = data.get("time_column", "time_s")
    if not isinstance(time_column, str) or not time_column.strip():
        raise _fail(source, "time_column", f"must be a column name (got {time_column!r})")
    max_speed = data.get("max_speed_rpm")
    return ChannelMap(
        source=source, sample_rate_hz=rate, channels=tuple(channels), speed=speed, ignore=ignore,
        positions=_positions(source, data.get("positions", {}), corners), time_column=time_column.strip(),
        delimiter=None if data.get("delimiter") is None else _choice(source, "delimiter", data["delimiter"],
                                                                     DELIMITERS),
        decimal=None if data.get("decimal") is None else _choice(source, "decimal", data["decimal"], DECIMALS),
        max_speed_rpm=None if max_speed is None else _number(source, "max_speed_rpm", max_speed, "positive", "rpm"),
        start_time_s=_number(source, "start_time_s", data.get("start_time_s", 0.0), "nonnegative", "s"))


def load_channel_map(path: str | Path) -> ChannelMap:
    """Read and validate a channel map (YAML).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ChannelMap

    Raises
    ------
    RecordingError
        Unreadable or not YAML, or a field that breaks its rule (the message names the file and
        the field, e.g. ``map.yaml: channels.acc02.unit: must be one of m/s2, g, mV (got 'G')``).
    """
    source = str(path)
    try:
        with Path(path).open(encoding="utf-8") as stream:
            text = stream.read(MAX_MAP_BYTES + 1)
    except OSError as error:
        raise _fail(source, "file", f"cannot read it ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise _fail(source, "file", f"is not UTF-8 text (byte {error.start})") from None
    if len(text) > MAX_MAP_BYTES:
        raise _fail(source, "file", f"is larger than {MAX_MAP_BYTES} bytes; a channel map is a few lines")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise _fail(source, "file", f"is not valid YAML: {str(error).splitlines()[0]}") from None
    return channel_map_from_dict(data, source)
