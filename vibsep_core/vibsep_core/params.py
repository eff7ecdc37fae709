"""Physical parameters of the separator: the paper's symbols, SI units, validated on load.

The shipped default (``data/default_params.yaml``) is the paper's section 5 table with the
section 6 case (``y_d = 5.7 mm``, ``omega = 104.72 rad/s``, ``beta = 0``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from collections.abc import Hashable, Iterable, Mapping, Sized
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from .arrays import FloatArray
from .names import DRIVES, MOTOR_MODELS

DEFAULT_PARAMS_PATH = Path(__file__).parent / "data" / "default_params.yaml"

#: Length of each vector parameter. Leaf springs are numbered by corner (paper frame):
#: 1 = (x_1, +y_1, +z_1), 2 = (x_1, +y_1, -z_1), 3 = (x_1, -y_1, +z_1), 4 = (x_1, -y_1, -z_1);
#: shafts 1 and 2 sit at ``r_O21`` and ``r_O22``.
VECTOR_LENGTHS: dict[str, int] = {
    "r_O21": 3,
    "r_O22": 3,
    "spring_stiffness_factors": 4,
    "spring_damping_factors": 4,
    "unbalance_factors": 2,
    "material_position": 3,
}
VECTOR_KEYS = tuple(VECTOR_LENGTHS)

# key -> (unit, rule). Rules: "positive" (> 0), "nonnegative" (>= 0), "finite", or a closed
# interval (low, high); unit "" is dimensionless. Order is the order of the numeric parameter
# vector of the model (the faults come last, so the older indices stay as they were).
_RULES: dict[str, tuple[str, str | tuple[float, float]]] = {
    "M": ("kg", "positive"),
    "M_d": ("kg", "positive"),
    "J_x1": ("kg m^2", "positive"),
    "J_y1": ("kg m^2", "positive"),
    "J_z1": ("kg m^2", "positive"),
    "J_xd": ("kg m^2", "positive"),
    "J_yd": ("kg m^2", "positive"),
    "J_zd": ("kg m^2", "positive"),
    "y_d": ("m", "nonnegative"),
    "x_1": ("m", "finite"),
    "y_1": ("m", "positive"),
    "z_1": ("m", "positive"),
    "b_x": ("N s/m", "nonnegative"),
    "b_y": ("N s/m", "nonnegative"),
    "b_z": ("N s/m", "nonnegative"),
    "b_x5": ("N s/m", "nonnegative"),
    "b_y5": ("N s/m", "nonnegative"),
    "b_z5": ("N s/m", "nonnegative"),
    "k_x": ("N/m", "nonnegative"),
    "k_y": ("N/m", "nonnegative"),
    "k_z": ("N/m", "nonnegative"),
    "k_x5": ("N/m", "nonnegative"),
    "k_y5": ("N/m", "nonnegative"),
    "k_z5": ("N/m", "nonnegative"),
    "r_c": ("m", "nonnegative"),
    "z_5": ("m", "finite"),
    "beta": ("rad", (-math.pi, math.pi)),
    "r_O21": ("m", "finite"),
    "r_O22": ("m", "finite"),
    "g": ("m/s^2", "nonnegative"),
    "omega": ("rad/s", "positive"),
    "T_s": ("N m", "nonnegative"),
    # Faults of a real machine; the defaults (all factors 1, no phase error) are the paper's.
    # Stiffness (k_x, k_y, k_z) and damping (b_x, b_y, b_z) of leaf spring i are multiplied by
    # factor i (0: a broken spring).
    "spring_stiffness_factors": ("", "nonnegative"),
    "spring_damping_factors": ("", "nonnegative"),
    # Eccentricity of shaft i is factor i times y_d (masses unchanged): unequal exciters.
    "unbalance_factors": ("", "nonnegative"),
    # Shaft 2 turns at -phi_d + gear_phase_error (gears meshed a tooth off). In the
    # self_synchronised drive (no gear) it is the relaxed twist delta_0 of the torsional
    # coupling k_t below.
    "gear_phase_error": ("rad", (-math.pi, math.pi)),
    # The drive's parameters (after the model's 47 numbers, so that those keep their indices):
    # motor 2 of the self_synchronised drive, its straight DC line like motor 1's (T_s, omega).
    "T_s_2": ("N m", "nonnegative"),
    "omega_2": ("rad/s", "positive"),
    # Shaft 2 starts at phi_2 = -initial_phase_difference (phi_1 = 0): delta = phi_1 - phi_2 at t = 0.
    "initial_phase_difference": ("rad", (-math.pi, math.pi)),
    # motor_model 'induction': Kloss curve T = 2 T_k / (s / s_k + s_k / s), s = 1 - speed / omega
    # (omega, omega_2: the synchronous speed), breakdown torque T_k and breakdown slip s_k.
    "T_k": ("N m", "nonnegative"),
    "s_k": ("", (1e-3, 1.0)),
    "T_k_2": ("N m", "nonnegative"),
    "s_k_2": ("", (1e-3, 1.0)),
    # Torsional spring k_t (phi_1 - phi_2 - gear_phase_error) between the shafts of the
    # self_synchronised drive (a belt or cardan shaft; very stiff, it stands in for the gear).
    # 0: none, the shafts are coupled by the frame only.
    "k_t": ("N m/rad", "nonnegative"),
    # Bearing friction of each shaft against the frame: a Coulomb torque, smoothed as
    # T_c tanh(speed / FRICTION_SPEED_SCALE), and a viscous one, c * speed.
    "bearing_friction_torque": ("N m", "nonnegative"),
    "bearing_viscous_friction": ("N m s", "nonnegative"),
    # Material on the deck: a point mass rigidly on the frame at material_position (frame
    # coordinates, like the springs' points) and the bed's dissipation, a dashpot at that point
    # against the deck's absolute velocity. Part of the equations of motion (MODEL_KEYS).
    "material_mass": ("kg", "nonnegative"),
    "material_position": ("m", "finite"),
    "material_damping": ("N s/m", "nonnegative"),
    # Random impacts of the material (vibsep_core.impacts): a Poisson rate, a Pareto law of the
    # impulses (shape a, smallest impulse J_m) normal to the deck at material_position, a seed.
    "material_impact_rate": ("1/s", "nonnegative"),
    "material_impact_shape": ("", (1.01, 20.0)),
    "material_impact_scale": ("N s", "nonnegative"),
    "material_impact_seed": ("", (0.0, 2.0**32 - 1)),
}

#: Keys a parameter file may leave out, with the value they then take: the machine without
#: bearing friction and without material (the shipped default file gives the friction).
OPTIONAL_DEFAULTS: dict[str, float | tuple[float, ...]] = {
    "bearing_friction_torque": 0.0,
    "bearing_viscous_friction": 0.0,
    "material_mass": 0.0,
    "material_position": (0.0, 0.0, 0.0),
    "material_damping": 0.0,
    "material_impact_rate": 0.0,
    "material_impact_shape": 2.5,
    "material_impact_scale": 0.0,
    "material_impact_seed": 0.0,
}
#: The material keys, which enter the derivation after the 47 numbers of the paper's model.
MATERIAL_KEYS: tuple[str, ...] = ("material_mass", "material_position", "material_damping")

PARAM_KEYS: tuple[str, ...] = tuple(_RULES)
#: The keys of the equations of motion, in the order of :meth:`Params.as_vector` (52 numbers):
#: everything up to ``gear_phase_error``, then the material on the deck. The drive's keys are
#: read by the compiled kernels at run time (:data:`DRIVE_KEYS`).
MODEL_KEYS: tuple[str, ...] = PARAM_KEYS[:PARAM_KEYS.index("gear_phase_error") + 1] + MATERIAL_KEYS
#: Numeric keys of the drive that the derivation does not see: motor 2, the induction motors,
#: the torsional coupling, shaft 2's start, the bearings' friction and the material's impacts.
DRIVE_KEYS: tuple[str, ...] = tuple(key for key in PARAM_KEYS if key not in MODEL_KEYS)
#: Keys whose value is one of a few names, with the choices (the first is the default, so a
#: file without them is today's geared DC machine). They are not numbers: the numeric tables
#: (:data:`PARAM_KEYS`, the ROS parameters ``model.<symbol>``) leave them out.
CHOICE_KEYS: dict[str, tuple[str, ...]] = {"drive": DRIVES, "motor_model": MOTOR_MODELS}


def _vector_offsets() -> dict[str, int]:
    offsets, position = {}, 0
    for key in MODEL_KEYS:
        offsets[key] = position
        position += VECTOR_LENGTHS.get(key, 1)
    return offsets


#: Index of each model key in :meth:`Params.as_vector` (first component for vector keys).
PARAM_INDEX: dict[str, int] = _vector_offsets()

_INERTIA_TRIPLES = (("J_x1", "J_y1", "J_z1"), ("J_xd", "J_yd", "J_zd"))


class ParameterError(ValueError):
    """A parameter value or file that breaks a rule; ``field`` names the parameter."""

    def __init__(self, field: str, message: str) -> None:
        # A field from user text (an unknown key) may hold line breaks: the message stays one line.
        super().__init__(f"{field if field.isprintable() else repr(field)}: {message}")
        self.field = field


def unit(key: str) -> str:
    """SI unit of parameter ``key``, e.g. ``'N/m'``; raises ParameterError for an unknown key."""
    _check_known(key)
    return _RULES[key][0] if key in _RULES else ""


def rule_text(key: str) -> str:
    """Return the allowed range of parameter ``key`` in words, e.g. ``'must be > 0 kg'``."""
    if key in CHOICE_KEYS:
        return "must be one of " + ", ".join(CHOICE_KEYS[key])
    unit, rule = _RULES[key]
    if isinstance(rule, tuple):
        low, high = rule
        return f"must be in [{low:.6g}, {high:.6g}] {unit}".rstrip()
    if rule == "positive":
        return f"must be > 0 {unit}".rstrip()
    if rule == "nonnegative":
        return f"must be >= 0 {unit}".rstrip()
    return f"must be a finite number of {unit}" if unit else "must be a finite number"


def _check_scalar(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(key, f"must be a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond any float: out of every range
        number = math.inf if value > 0 else -math.inf
    _, rule = _RULES[key]
    ok = math.isfinite(number)
    if ok and rule == "positive":
        ok = number > 0
    elif ok and rule == "nonnegative":
        ok = number >= 0
    elif ok and isinstance(rule, tuple):
        ok = rule[0] <= number <= rule[1]
    if not ok:
        raise ParameterError(key, f"{rule_text(key)} (got {number!r})")
    return number


def _check_choice(key: str, value: object) -> str:
    if not isinstance(value, str) or value not in CHOICE_KEYS[key]:
        raise ParameterError(key, f"{rule_text(key)} (got {value!r})")
    return value


def _check_vector(key: str, value: object) -> tuple[float, ...]:
    length, unit = VECTOR_LENGTHS[key], _RULES[key][0]
    kind = f"{length} lengths in m" if unit == "m" else f"{length} values"
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sized) or not isinstance(value, Iterable):
        raise ParameterError(key, f"must be a vector of {kind}, got {value!r}")
    if len(value) != length:
        raise ParameterError(key, f"must be a vector of {kind}, got {len(value)} values")
    items: list[float] = []
    for index, item in enumerate(value):
        try:
            items.append(_check_scalar(key, item))
        except ParameterError as error:
            raise ParameterError(key, f"component {index} {str(error).split(': ', 1)[1]}") from None
    return tuple(items)


@dataclasses.dataclass(frozen=True)
class Params:
    """Parameters of the separator in SI units; field names are the paper's symbols.

    Build it with :func:`load_params` or :meth:`replace`, which validate every field.
    """

    M: float
    M_d: float
    J_x1: float
    J_y1: float
    J_z1: float
    J_xd: float
    J_yd: float
    J_zd: float
    y_d: float
    x_1: float
    y_1: float
    z_1: float
    b_x: float
    b_y: float
    b_z: float
    b_x5: float
    b_y5: float
    b_z5: float
    k_x: float
    k_y: float
    k_z: float
    k_x5: float
    k_y5: float
    k_z5: float
    r_c: float
    z_5: float
    beta: float
    r_O21: tuple[float, float, float]
    r_O22: tuple[float, float, float]
    g: float
    omega: float
    T_s: float
    spring_stiffness_factors: tuple[float, float, float, float]
    spring_damping_factors: tuple[float, float, float, float]
    unbalance_factors: tuple[float, float]
    gear_phase_error: float
    T_s_2: float
    omega_2: float
    initial_phase_difference: float
    T_k: float
    s_k: float
    T_k_2: float
    s_k_2: float
    k_t: float
    bearing_friction_torque: float = 0.0
    bearing_viscous_friction: float = 0.0
    material_mass: float = 0.0
    material_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    material_damping: float = 0.0
    material_impact_rate: float = 0.0
    material_impact_shape: float = 2.5
    material_impact_scale: float = 0.0
    material_impact_seed: float = 0.0
    drive: str = DRIVES[0]
    motor_model: str = MOTOR_MODELS[0]

    def replace(self, **changes: object) -> Params:
        """Return a validated copy with ``changes`` applied.

        Raises
        ------
        ParameterError
            If a key is unknown or a value breaks its rule.
        """
        values: dict[str, object] = dict(self.as_dict())
        for key, value in changes.items():
            _check_known(key)
            values[key] = value
        return validate_params(values)

    def as_dict(self) -> dict[str, float | list[float] | str]:
        """Return ``{key: value}`` with vectors as lists (the YAML form; choices as names)."""
        return {
            key: list(value) if key in VECTOR_KEYS else value
            for key, value in dataclasses.asdict(self).items()
        }

    def as_vector(self) -> FloatArray:
        """Return the flat float64 parameter vector of the generated model code.

        Returns
        -------
        numpy.ndarray, shape (52,)
            The model's scalars in :data:`MODEL_KEYS` order with each vector expanded in place
            (:data:`PARAM_INDEX` gives the positions). The drive's keys are not in it.
        """
        flat: list[float] = []
        for key in MODEL_KEYS:
            value = getattr(self, key)
            flat.extend(value if key in VECTOR_KEYS else (value,))
        return np.asarray(flat, dtype=np.float64)


def _check_known(key: str) -> None:
    if not isinstance(key, str):  # YAML keys may be numbers, booleans, null...
        raise ParameterError(repr(key), "unknown parameter (keys are parameter names)")
    if key not in _RULES and key not in CHOICE_KEYS:
        close = difflib.get_close_matches(key, (*PARAM_KEYS, *CHOICE_KEYS), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ParameterError(key, f"unknown parameter{hint}")


def validate_params(values: Mapping[str, object]) -> Params:
    """Check every field of ``values`` and build :class:`Params`.

    Raises
    ------
    ParameterError
        Unknown key (with the closest known key), missing key, non-number, non-finite or
        out-of-range value, vector of wrong length, or inertias that break the triangle
        inequality of a rigid body.
    """
    for key in values:
        _check_known(key)
    missing = [key for key in PARAM_KEYS if key not in values and key not in OPTIONAL_DEFAULTS]
    if missing:
        raise ParameterError(missing[0], "missing (every parameter must be given)")
    given = {key: values[key] if key in values else OPTIONAL_DEFAULTS[key] for key in PARAM_KEYS}
    # Any: each value is a float or a tuple of its field's length, as its rule was just checked.
    checked: dict[str, Any] = {
        key: _check_vector(key, given[key]) if key in VECTOR_KEYS else _check_scalar(key, given[key])
        for key in PARAM_KEYS
    }
    for key, choices in CHOICE_KEYS.items():  # optional: the first choice if not given
        checked[key] = _check_choice(key, values[key]) if key in values else choices[0]
    for triple in _INERTIA_TRIPLES:
        for key in triple:
            others = [checked[other] for other in triple if other != key]
            if checked[key] > sum(others) * (1 + 1e-12):
                raise ParameterError(
                    key,
                    f"must be <= {' + '.join(o for o in triple if o != key)} = {sum(others):.6g} kg m^2"
                    f" for a rigid body (got {checked[key]!r})",
                )
    _check_eccentricity(checked)
    return Params(**checked)


def _check_eccentricity(checked: Mapping[str, Any]) -> None:
    """Each eccentric mass must clear the other shaft: radius below half the shaft spacing.

    The two unbalanced masses turn in one plane about axes ``|r_O22 - r_O21|`` apart; a larger
    radius would make them pass through each other (and an absurd one makes the equations of
    motion too stiff for any time step).
    """
    spacing = math.dist(checked["r_O21"], checked["r_O22"])
    limit = 0.5 * spacing
    largest = checked["y_d"] * max(checked["unbalance_factors"])
    if largest >= limit and largest > 0:
        field = "y_d" if max(checked["unbalance_factors"]) <= 1 else "unbalance_factors"
        raise ParameterError(
            field, f"the eccentricity y_d x unbalance factor ({largest:.6g} m) must be below half the "
                   f"shaft spacing |r_O22 - r_O21| / 2 = {limit:.6g} m, or the eccentric masses collide")


#: Largest parameter file read, bytes (the shipped one is about 2 kB).
MAX_FILE_BYTES = 1_000_000


if TYPE_CHECKING:
    _SafeLoader = yaml.SafeLoader  # the C loader has the same constructor methods
else:
    # libyaml's loader where PyYAML has it: a tenth of the pure-Python loader's time.
    _SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SafeLoader):
    """Safe loader refusing a mapping that gives a key twice (PyYAML keeps the last silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Hashable, Any]:
        seen = set()
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                continue
            if key_node.value in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key_node.value!r} given twice (line "
                    f"{key_node.start_mark.line + 1})", key_node.start_mark)
            seen.add(key_node.value)
        return super().construct_mapping(node, deep=deep)


def load_params(path: str | Path | None = None, overrides: Mapping[str, object] | None = None) -> Params:
    """Load and validate parameters from a YAML file, then apply ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        YAML mapping of every parameter key to its SI value; the shipped default if omitted.
    overrides : mapping, optional
        ``{key: value}`` applied after loading, validated alike.

    Raises
    ------
    ParameterError
        For an unreadable or malformed file (field ``'file'``) or any invalid value.
    """
    document = read_parameter_file(path)
    # The machine's specification (vibsep_core.spec) shares the file; it is not a parameter.
    values = {key: value for key, value in document.items() if key != "spec"}
    for key, value in (overrides or {}).items():
        _check_known(key)
        values[key] = value
    return validate_params(values)


def read_parameter_file(path: str | Path | None = None) -> dict[Any, Any]:
    """The YAML mapping of a parameter file (the shipped default if ``path`` is None), unvalidated.

    Raises
    ------
    ParameterError
        Field ``'file'``: unreadable, too large, not UTF-8, not YAML, a key given twice, or not a mapping.
    """
    source = Path(path) if path is not None else DEFAULT_PARAMS_PATH
    try:
        with source.open(encoding="utf-8") as stream:
            size = os.fstat(stream.fileno()).st_size
            if size > MAX_FILE_BYTES:
                raise ParameterError("file", f"{source} is {size / 1e6:.1f} MB; a parameter file "
                                     f"is at most {MAX_FILE_BYTES / 1e6:g} MB")
            document = yaml.load(stream, Loader=_UniqueKeyLoader)
    except OSError as error:
        raise ParameterError("file", f"cannot read {source}: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise ParameterError("file", f"{source} is not UTF-8 text (byte {error.start})") from None
    except yaml.YAMLError as error:
        raise ParameterError("file", f"{source} is not valid YAML: {str(error).splitlines()[0]}") from None
    except RecursionError:
        raise ParameterError("file", f"{source} is nested too deeply") from None
    if not isinstance(document, dict):
        raise ParameterError("file", f"{source} must be a mapping of parameter keys to values")
    return document


def parse_assignment(text: str) -> tuple[str, object]:
    """Parse ``'KEY=VALUE'`` (SI value; vectors as ``'a,b,c'`` or ``'a,b,c,d'``; a choice by its
    name, ``drive=self_synchronised``) into ``(key, value)``.

    Raises
    ------
    ParameterError
        If the text has no ``=``, the key is unknown or the value is not a number.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep:
        raise ParameterError(key or text, f"expected KEY=VALUE, got {text!r}")
    _check_known(key)
    if key in CHOICE_KEYS:
        return key, _check_choice(key, raw.strip())
    parts = [part.strip() for part in raw.split(",")]
    try:
        numbers = [float(part) for part in parts]
    except ValueError:
        raise ParameterError(key, f"{rule_text(key)}, got {raw!r} which is not a number") from None
    if key in VECTOR_KEYS:
        return key, numbers
    if len(numbers) != 1:
        raise ParameterError(key, f"takes one number, got {len(numbers)}")
    return key, numbers[0]
