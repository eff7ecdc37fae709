"""The machine's specification: the operating figures it should run at, with tolerances.

A screen maker states a machine's specification as a nominal figure with a tolerance band:
"stroke 8 mm +-10 %", "working angle 45 deg +-3 deg". The optional ``spec:`` section of the
parameter file (the YAML :func:`vibsep_core.params.load_params` reads, which skips the section)
holds it, one entry per figure, keyed by the figure's name in ``vibsep monitor --json`` and
``monitor/metrics``::

    spec:
      stroke_mm:         {nominal: 8.0, warn_pct: 10, error_pct: 25}
      acceleration_g:    {nominal: 4.5, warn_pct: 10, error_pct: 20}
      working_angle_deg: {nominal: 45.0, warn_abs: 3, error_abs: 6}   # degrees, absolute
      speed_rpm:         {nominal: 960, warn_pct: 2, error_pct: 5}

Every entry has a ``nominal`` (in the figure's unit, :data:`SPEC_RANGES`) and at least one band:
a WARN band (``warn_pct`` percent of the nominal, or ``warn_abs`` in the figure's unit) and/or
an ERROR band (``error_pct`` or ``error_abs``). A figure whose distance from the nominal exceeds
a band is at that level (:class:`Level`); the bands are symmetric about the nominal and the WARN
band may not be wider than the ERROR band. ``lateral_mm`` (nominal usually 0) takes absolute
bands only, as does any nominal of 0: a percentage of nothing is undefined.

:func:`deviations` gives, for one sensor's figures, each specified figure's deviation in the
figure's unit and in percent of the nominal, and its level.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from pathlib import Path

from .params import ParameterError, read_parameter_file

#: The figures a specification may state (the keys of :data:`vibsep_core.names.FIGURE_KEYS` and
#: ``speed_rpm``), with the range of the nominal ``(low, high, unit)``: stroke (mm), acceleration
#: (g), working angle (deg), lateral motion (mm), speed (rpm).
SPEC_RANGES: dict[str, tuple[float, float, str]] = {
    "stroke_mm": (0.0, 100.0, "mm"),
    "acceleration_g": (0.0, 50.0, "g"),
    "working_angle_deg": (0.0, 90.0, "deg"),
    "lateral_mm": (0.0, 100.0, "mm"),
    "speed_rpm": (0.0, 20000.0, "rpm"),
}
#: The spec keys, in report order.
SPEC_KEYS = tuple(SPEC_RANGES)
#: Largest percentage band, %.
MAX_PERCENT = 1000.0
_BANDS = ("warn_pct", "warn_abs", "error_pct", "error_abs")


class Level(enum.IntEnum):
    """A figure against its tolerance; the values are ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """One figure's nominal and tolerance bands.

    Attributes
    ----------
    key : str
        The figure (:data:`SPEC_KEYS`).
    nominal : float
        In the figure's unit.
    warn_pct, error_pct : float or None
        Band half-widths in percent of the nominal, %.
    warn_abs, error_abs : float or None
        Band half-widths in the figure's unit (at most one of ``*_pct`` and ``*_abs`` per level).
    """

    key: str
    nominal: float
    warn_pct: float | None = None
    warn_abs: float | None = None
    error_pct: float | None = None
    error_abs: float | None = None

    @property
    def unit(self) -> str:
        """The figure's unit."""
        return SPEC_RANGES[self.key][2]

    def band(self, level: Level) -> float | None:
        """Half-width of the ``level`` band in the figure's unit (None: no such band)."""
        percent, absolute = ((self.warn_pct, self.warn_abs) if level == Level.WARN
                             else (self.error_pct, self.error_abs))
        return absolute if percent is None else percent / 100.0 * self.nominal

    def band_text(self, level: Level) -> str:
        """The band as the file states it, e.g. ``'10 %'`` or ``'3 deg'``."""
        percent, absolute = ((self.warn_pct, self.warn_abs) if level == Level.WARN
                             else (self.error_pct, self.error_abs))
        return f"{percent:g} %" if percent is not None else f"{absolute:g} {self.unit}"


@dataclasses.dataclass(frozen=True)
class Spec:
    """A machine's specification: the tolerances of the figures it states, in :data:`SPEC_KEYS` order.

    Attributes
    ----------
    tolerances : tuple of Tolerance
    """

    tolerances: tuple[Tolerance, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        """The figures specified."""
        return tuple(tolerance.key for tolerance in self.tolerances)


@dataclasses.dataclass(frozen=True)
class Deviation:
    """One figure against its tolerance.

    Attributes
    ----------
    key : str
    value : float
        Measured, in the figure's unit (NaN: undefined, e.g. the working angle of a sensor that
        does not move).
    nominal : float
    deviation : float
        ``value - nominal``, figure's unit.
    deviation_pct : float
        ``100 (value - nominal) / nominal``, %; NaN for a nominal of 0.
    level : Level
        ERROR / WARN past those bands, WARN for an undefined value, else OK.
    reason : str
        One sentence naming the figure, value, nominal, deviation and the band passed.
    """

    key: str
    value: float
    nominal: float
    deviation: float
    deviation_pct: float
    level: Level
    reason: str


def _number(field: str, value: object, low: float, high: float, unit: str, *, open_low: bool) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float))
    number = float(value) if ok else math.nan  # type: ignore[arg-type]  # checked just above
    if not (ok and math.isfinite(number) and (number > low if open_low else number >= low) and number <= high):
        bracket = "(" if open_low else "["
        raise ParameterError(field, f"must be a number in {bracket}{low:g}, {high:g}] {unit} (got {value!r})")
    return number


def parse_spec(section: object, where: str = "spec") -> Spec:
    """Validate a ``spec:`` mapping (see the module docstring) into a :class:`Spec`.

    Parameters
    ----------
    section : object
        The YAML value of ``spec:``.
    where : str
        Names the section in error messages.

    Raises
    ------
    vibsep_core.params.ParameterError
        Field ``spec.<figure>[.<key>]``: an unknown figure or key, a nominal outside
        :data:`SPEC_RANGES`, a band that is not > 0, none or two bands for a level, a percentage
        band of a nominal of 0, a WARN band wider than the ERROR band.
    """
    if not isinstance(section, Mapping) or not section:
        raise ParameterError(where, f"must be a mapping of figures ({', '.join(SPEC_KEYS)}) to "
                             f"{{nominal, warn_pct|warn_abs, error_pct|error_abs}} (got {section!r})")
    tolerances = {}
    for key, entry in section.items():
        field = f"{where}.{key}"
        if key not in SPEC_RANGES:
            raise ParameterError(field, f"unknown figure (allowed: {', '.join(SPEC_KEYS)})")
        if not isinstance(entry, Mapping):
            raise ParameterError(field, f"must be a mapping such as {{nominal: 8, warn_pct: 10, error_pct: 25}} "
                                 f"(got {entry!r})")
        unknown = [name for name in entry if name not in ("nominal", *_BANDS)]
        if unknown:
            raise ParameterError(f"{field}.{unknown[0]}", f"unknown key (allowed: nominal, {', '.join(_BANDS)})")
        low, high, unit = SPEC_RANGES[key]
        if "nominal" not in entry:
            raise ParameterError(f"{field}.nominal", f"missing: the figure's nominal value in {unit}")
        nominal = _number(f"{field}.nominal", entry["nominal"], low, high, unit, open_low=False)
        bands: dict[str, float] = {}
        for name in _BANDS:
            if name in entry:
                is_pct = name.endswith("_pct")
                bands[name] = _number(f"{field}.{name}", entry[name], 0.0, MAX_PERCENT if is_pct else high,
                                      "%" if is_pct else unit, open_low=True)
                if is_pct and nominal == 0.0:
                    raise ParameterError(f"{field}.{name}", f"a percentage of a nominal of 0 is undefined: "
                                         f"give {name[:-4]}_abs in {unit}")
        for level in ("warn", "error"):
            if f"{level}_pct" in bands and f"{level}_abs" in bands:
                raise ParameterError(f"{field}.{level}_pct", f"give {level}_pct or {level}_abs, not both")
        if not bands:
            raise ParameterError(field, "needs a tolerance: warn_pct or warn_abs, and/or error_pct or error_abs")
        tolerance = Tolerance(key=str(key), nominal=nominal, **bands)
        warn, error = tolerance.band(Level.WARN), tolerance.band(Level.ERROR)
        if warn is not None and error is not None and warn > error:
            raise ParameterError(field, f"the WARN band ({tolerance.band_text(Level.WARN)}) must not be wider "
                                 f"than the ERROR band ({tolerance.band_text(Level.ERROR)})")
        tolerances[key] = tolerance
    return Spec(tolerances=tuple(tolerances[key] for key in SPEC_KEYS if key in tolerances))


def load_spec(path: str | Path | None) -> Spec | None:
    """The ``spec:`` section of a parameter file, or None when it has none.

    Parameters
    ----------
    path : str or Path or None
        The parameter YAML; None is the shipped default (which states no specification).

    Raises
    ------
    vibsep_core.params.ParameterError
        An unreadable file (field ``file``) or a bad entry (:func:`parse_spec`).
    """
    document = read_parameter_file(path)
    if "spec" not in document:
        return None
    return parse_spec(document["spec"])


def deviation(tolerance: Tolerance, value: float, name: str = "") -> Deviation:
    """One figure's :class:`Deviation` from its tolerance (``name``: the sensor, for the reason)."""
    value = float(value)
    nominal = tolerance.nominal
    offset = value - nominal
    percent = 100.0 * offset / nominal if nominal != 0.0 else math.nan
    prefix = f"{name} " if name else ""
    if not math.isfinite(value):
        return Deviation(tolerance.key, value, nominal, math.nan, math.nan, Level.WARN,
                         f"{prefix}{tolerance.key} undefined (nominal {nominal:g} {tolerance.unit})")
    stated = (f"{percent:+.1f} %" if math.isfinite(percent) else f"{offset:+.3g} {tolerance.unit}")
    text = f"{prefix}{tolerance.key} {value:.4g} against nominal {nominal:g} {tolerance.unit} ({stated}"
    for level in (Level.ERROR, Level.WARN):
        band = tolerance.band(level)
        if band is not None and abs(offset) > band:
            return Deviation(tolerance.key, value, nominal, offset, percent, level,
                             f"{text}, past {level.name} at \u00b1{tolerance.band_text(level)})")
    return Deviation(tolerance.key, value, nominal, offset, percent, Level.OK, f"{text}, within tolerance)")


def deviations(spec: Spec, figures: Mapping[str, float], name: str = "") -> dict[str, Deviation]:
    """Each specified figure of one sensor against its tolerance.

    Parameters
    ----------
    spec : Spec
    figures : mapping of str to float
        Figure key -> value in its unit (e.g. one sensor's figures and the machine's
        ``speed_rpm``); specified figures missing from it are left out of the result.
    name : str
        The sensor, named in the reasons.

    Returns
    -------
    dict of str to Deviation
        In :data:`SPEC_KEYS` order.
    """
    return {tolerance.key: deviation(tolerance, figures[tolerance.key], name)
            for tolerance in spec.tolerances if tolerance.key in figures}


def worst(found: Mapping[str, Deviation]) -> Deviation | None:
    """The deviation of the highest level (the first of them in order), None for none."""
    return max(found.values(), key=lambda item: item.level, default=None)
