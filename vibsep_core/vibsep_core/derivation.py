"""Symbolic derivation of the separator's equations of motion and generation of their code.

Lagrange's equations (paper Eq. 1) are formed from the kinematics of Eqs. 6-16 — not
transcribed from Eq. 24, whose printed form has typos and lost terms. For every body ``b``
with centre-of-mass position ``r_b(q)`` and body-frame angular velocity
``w_b = W_b(q) q_dot``::

    T  = sum_b 1/2 m_b |d r_b/dt|^2 + 1/2 w_b^T J_b w_b
    M  = sum_b m_b (dr_b/dq)^T (dr_b/dq) + W_b^T J_b W_b
    M q_ddot = Q - h(q, q_dot) - dPi/dq - dPhi/dq_dot

with the velocity-product terms ``h = d/dt(dT/dq_dot) - dT/dq - M q_ddot`` computed per body:
``m J_v^T (dJ_v/dt q_dot) + W^T J (dW/dt q_dot) + (dW/dt - dw/dq)^T J w``.

Energies, read physically (DESIGN.md):

- leaf spring ``i`` sits at frame point ``r_i = (x_1, +-y_1, +-z_1)`` (corners 1-4 in the
  order of :data:`vibsep_core.params.VECTOR_LENGTHS`); its deformation is the displacement of
  that point ``D_i = r_O1 + R r_i - r_i`` and its stiffness ``f_i diag(k_x, k_y, k_z)``
  (``f_i`` its ``spring_stiffness_factors`` entry) acts in a frame rotated by ``beta`` about
  z: ``Pi_i = 1/2 f_i D_i^T R_b K R_b^T D_i``; the dampers alike with ``b`` and
  ``spring_damping_factors`` (Rayleigh function);
- the flexible coupling is the point ``(-r_c cos beta, r_c sin beta, z_5)`` with
  ``diag(k_x5, k_y5, k_z5)`` in the fixed frame;
- shaft ``i`` has eccentricity ``r_di = (0, u_i y_d, 0)`` (``u_i`` its ``unbalance_factors``
  entry; the mass ``M_d`` is the same) and turns at ``phi_d`` (shaft 1) and ``-phi_d + eps``
  (shaft 2, ``eps = gear_phase_error``) about its axis; without the gear (``drive =
  self_synchronised``, eight coordinates) shaft 1 turns at ``phi_1`` and shaft 2 at
  ``-phi_2``, each angle its own coordinate: ``delta = phi_1 - phi_2`` is then free, where
  the gear holds it at ``eps``;
- gravity (+x down) acts through the unbalances only, ``Pi_D = -M_d g (R R_phid r_d)_x`` per
  shaft: the frame's weight and the shafts' weight at their axes are balanced by the static
  spring preload (the axes' rotation terms cancel between the two symmetric shafts);
- material on the deck is a point mass ``material_mass`` rigidly on the frame at
  ``material_position`` (frame coordinates), a body without rotational inertia at
  ``r_O1 + R r_m``; its whole weight acts, ``-m_m g (r_O1 + R r_m)_x`` (loaded onto a machine
  whose springs' preload balanced it empty, it sags them), and the bed's dissipation is an
  isotropic dashpot ``material_damping`` at that point against its absolute velocity
  (Rayleigh function ``1/2 c_m |d(R r_m + r_O1)/dt|^2``);
- the motor torque and the bearings' friction are generalised forces on ``phi_d`` (added at
  run time, see :mod:`vibsep_core.motor` and :func:`vibsep_core.model.dynamics`).

Two kinematic variants come from the same code: ``paper`` (small-angle ``R`` of Eq. 9 and
``w = (psi_dot, theta_dot, phi_dot)`` of Eq. 14) and ``exact`` (``R = Rx(psi) Ry(theta)
Rz(phi)`` and the angular velocity of Eq. 13).

Deriving takes a while, so the numeric code is generated once into
``vibsep_core/_generated.py`` (committed); ``python -m vibsep_core.derivation`` rewrites it
and ``--check`` tells whether the committed file is current.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .names import COORDINATE_NAMES, CORNER_SIGNS, DRIVES, SYNC_COORDINATE_NAMES, VARIANTS
from .params import MODEL_KEYS, VECTOR_KEYS, VECTOR_LENGTHS

GENERATED_PATH = Path(__file__).parent / "_generated.py"


def parameter_symbols() -> dict[str, sp.Symbol | sp.Matrix]:
    """Return the parameter symbols by key; vector keys map to n x 1 matrices of symbols.

    Position vectors' components are ``<key>_x``, ``_y``, ``_z``; the fault factors' are
    ``<key>_1``, ``_2``, ... (corner or shaft number).
    """
    symbols: dict[str, sp.Symbol | sp.Matrix] = {}
    for key in MODEL_KEYS:
        if key in VECTOR_KEYS:
            length = VECTOR_LENGTHS[key]
            suffixes = "x y z".split() if length == 3 else [str(i + 1) for i in range(length)]
            symbols[key] = sp.Matrix(sp.symbols([f"{key}_{suffix}" for suffix in suffixes], real=True))
        else:
            symbols[key] = sp.Symbol(key, real=True)
    return symbols


def flat_parameter_symbols(symbols: dict[str, sp.Symbol | sp.Matrix]) -> list[sp.Symbol]:
    """Return the symbols in the order of :meth:`vibsep_core.params.Params.as_vector`."""
    flat: list[sp.Symbol] = []
    for key in MODEL_KEYS:
        value = symbols[key]
        flat.extend(list(value) if key in VECTOR_KEYS else [value])
    return flat


def _rot_x(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def frame_kinematics(variant: str, angles: Sequence[sp.Expr], rates: Sequence[sp.Expr]) -> tuple[sp.Matrix, sp.Matrix]:
    """Return ``(R, w)``: the frame's rotation matrix and body-frame angular velocity.

    ``paper``: Eq. 9 (with the sign of the (3,1) entry that makes it a rotation to first
    order; the printed ``+theta`` is a typo, Eq. 11 uses ``-theta``) and Eq. 14.
    ``exact``: ``Rx(psi) Ry(theta) Rz(phi)`` (rotations about the moving axes x-y-z) and
    Eq. 13 (whose printed ``psi s(theta)`` is ``psi_dot s(theta)``).
    """
    psi, theta, phi = angles
    psi_dot, theta_dot, phi_dot = rates
    if variant == "paper":
        rotation = sp.Matrix([[1, -phi, theta], [phi, 1, -psi], [-theta, psi, 1]])
        omega = sp.Matrix([psi_dot, theta_dot, phi_dot])
    elif variant == "exact":
        rotation = _rot_x(psi) * _rot_y(theta) * _rot_z(phi)
        omega = sp.Matrix([
            psi_dot * sp.cos(theta) * sp.cos(phi) + theta_dot * sp.sin(phi),
            theta_dot * sp.cos(phi) - psi_dot * sp.cos(theta) * sp.sin(phi),
            phi_dot + psi_dot * sp.sin(theta),
        ])
    else:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    return rotation, omega


@dataclass
class Derivation:
    """Symbolic equations of motion of one kinematic variant.

    Attributes
    ----------
    variant : str
    drive : str
        ``geared`` (7 coordinates) or ``self_synchronised`` (8).
    q, q_dot : list of sympy.Symbol, length n (7 or 8)
    params : list of sympy.Symbol, length 52, in parameter-vector order
    mass : sympy.Matrix, shape (n, n)
        Mass matrix ``M(q)``.
    force : sympy.Matrix, shape (n, 1)
        ``-h(q, q_dot) - dPi/dq - dPhi/dq_dot`` (everything but the motor torques).
    energy : sympy.Expr
        Total mechanical energy ``T + Pi`` in J.
    """

    variant: str
    drive: str
    q: list[sp.Symbol]
    q_dot: list[sp.Symbol]
    params: list[sp.Symbol]
    mass: sp.Matrix
    force: sp.Matrix
    energy: sp.Expr

    @property
    def name(self) -> str:
        """Suffix of the generated functions: the variant, ``_sync`` for the ungeared drive."""
        return self.variant if self.drive == "geared" else f"{self.variant}_sync"


def derive(variant: str, euler_form: bool | None = None, drive: str = "geared") -> Derivation:
    """Form the equations of motion of ``variant`` (``'paper'`` or ``'exact'``).

    ``euler_form`` chooses how the rotational velocity-product terms are written: Euler's
    ``J_w^T (J dw/dt + w x J w)``, valid when ``w`` is the true angular velocity (``exact``,
    the default there), or Lagrange's general form (the only one valid for ``paper``).

    ``drive``: ``geared`` ties shaft 2 to shaft 1 (``phi_d``, shaft 2 at
    ``-phi_d + gear_phase_error``); ``self_synchronised`` gives each shaft its own coordinate,
    ``phi_1`` and ``phi_2`` with shaft 2 at ``-phi_2`` (same kinematics and energies; the
    torsional coupling ``k_t`` and the motors are added at run time).
    """
    if drive not in DRIVES:
        raise ValueError(f"drive must be one of {DRIVES}, got {drive!r}")
    if euler_form is None:
        euler_form = variant == "exact"
    if euler_form and variant != "exact":
        raise ValueError("Euler's form needs the true angular velocity: variant 'exact' only")
    p = parameter_symbols()
    names = COORDINATE_NAMES if drive == "geared" else SYNC_COORDINATE_NAMES
    n = len(names)
    q = list(sp.symbols(" ".join(names), real=True))
    q_dot = list(sp.symbols(" ".join(f"{name}_dot" for name in names), real=True))
    qv, qdv = sp.Matrix(q), sp.Matrix(q_dot)
    x, y, z, psi, theta, phi = q[:6]
    rotation, omega = frame_kinematics(variant, (psi, theta, phi), q_dot[3:6])
    r_o1 = sp.Matrix([x, y, z])
    beta = p["beta"]

    # Bodies: (mass, centre-of-mass position, body-frame angular velocity, inertia diagonal).
    shaft_inertia = sp.diag(p["J_xd"], p["J_yd"], p["J_zd"])
    bodies = [(p["M"], r_o1, omega, sp.diag(p["J_x1"], p["J_y1"], p["J_z1"]))]
    gravity_potential = sp.Integer(0)
    # Rz(beta) Rz(phi_d) and Rz(beta + eps) Rz(-phi_d) rather than Rz(beta + phi_d) and
    # Rz(beta + eps - phi_d): the code then needs the sine and cosine of phi_d only at each
    # evaluation; those of beta and beta + eps are parameter constants, computed once.
    if drive == "geared":
        shafts = ((p["r_O21"], 1, beta, 6), (p["r_O22"], -1, beta + p["gear_phase_error"], 6))
    else:  # shaft 2 at -phi_2: phi_1 - phi_2 is the phase difference the gear fixes
        shafts = ((p["r_O21"], 1, beta, 6), (p["r_O22"], -1, beta, 7))
    for (mount, sign, mount_angle, index), unbalance in zip(
            shafts, p["unbalance_factors"], strict=True):
        shaft_rotation = _rot_z(mount_angle) * _rot_z(sign * q[index])
        offset = rotation * shaft_rotation * sp.Matrix([0, unbalance * p["y_d"], 0])
        position = r_o1 + rotation * mount + offset
        shaft_omega = shaft_rotation.T * omega + sp.Matrix([0, 0, sign * q_dot[index]])
        bodies.append((p["M_d"], position, shaft_omega, shaft_inertia))
        gravity_potential += -p["M_d"] * p["g"] * offset[0]
    # Material on the deck: a point mass moving with the frame at material_position; its whole
    # weight acts (it is loaded after the springs' preload balanced the machine: it sags them).
    material_point = r_o1 + rotation * p["material_position"]
    bodies.append((p["material_mass"], material_point, omega, sp.zeros(3, 3)))
    gravity_potential += -p["material_mass"] * p["g"] * material_point[0]

    mass = sp.zeros(n, n)
    velocity_terms = sp.zeros(n, 1)
    kinetic = sp.Integer(0)
    for body_mass, position, body_omega, inertia in bodies:
        jac_v = position.jacobian(qv)
        velocity = jac_v * qdv
        accel_bias = velocity.jacobian(qv) * qdv
        jac_w = body_omega.jacobian(qdv)
        dw_dq = body_omega.jacobian(qv)
        spin = inertia * body_omega
        mass += body_mass * jac_v.T * jac_v + jac_w.T * inertia * jac_w
        if euler_form:
            # w is the body's true angular velocity, so Lagrange's rotational terms reduce to
            # Euler's equations, J_w^T (J dw/dt + w x J w): the same equations in fewer
            # operations (a test checks the identity against the general form).
            rotational = jac_w.T * (inertia * (dw_dq * qdv) + body_omega.cross(spin))
        else:
            # The paper's w (Eq. 14) is not the angular velocity of its R (Eq. 9): keep
            # Lagrange's general form.
            jac_w_dot = sp.zeros(3, n)
            for k in range(n):
                jac_w_dot += jac_w.diff(q[k]) * q_dot[k]
            rotational = jac_w.T * inertia * (dw_dq * qdv) + (jac_w_dot - dw_dq).T * spin
        velocity_terms += body_mass * jac_v.T * accel_bias + rotational
        kinetic += (body_mass * velocity.dot(velocity) + body_omega.dot(spin)) / 2

    springs = []
    rotation_beta = _rot_z(beta)
    leaf_stiffness = rotation_beta * sp.diag(p["k_x"], p["k_y"], p["k_z"]) * rotation_beta.T
    leaf_damping = rotation_beta * sp.diag(p["b_x"], p["b_y"], p["b_z"]) * rotation_beta.T
    for (sy, sz), stiffness_factor, damping_factor in zip(
            CORNER_SIGNS, p["spring_stiffness_factors"], p["spring_damping_factors"], strict=True):
        point = sp.Matrix([p["x_1"], sy * p["y_1"], sz * p["z_1"]])
        springs.append((point, leaf_stiffness, leaf_damping, stiffness_factor, damping_factor))
    coupling_point = sp.Matrix([-p["r_c"] * sp.cos(beta), p["r_c"] * sp.sin(beta), p["z_5"]])
    springs.append((
        coupling_point,
        sp.diag(p["k_x5"], p["k_y5"], p["k_z5"]),
        sp.diag(p["b_x5"], p["b_y5"], p["b_z5"]),
        sp.Integer(1),
        sp.Integer(1),
    ))
    # The bed's dissipation: an isotropic dashpot at the material's point against its absolute
    # velocity (an element of no stiffness; its Rayleigh function 1/2 c |v|^2).
    springs.append((p["material_position"], sp.zeros(3, 3), p["material_damping"] * sp.eye(3),
                    sp.Integer(1), sp.Integer(1)))

    # Spring and damper forces as J^T (K D) and J^T (B J q_dot), the gradient of the potential
    # and of the Rayleigh function in a factored form that keeps the generated code short (a
    # fault factor scales the element's force vector: three products, not nine).
    potential = gravity_potential
    element_force = sp.zeros(n, 1)
    for point, stiffness, damping, stiffness_factor, damping_factor in springs:
        deformation = r_o1 + rotation * point - point
        jac = deformation.jacobian(qv)
        potential += stiffness_factor * (deformation.T * stiffness * deformation)[0, 0] / 2
        element_force += jac.T * (stiffness_factor * (stiffness * deformation)
                                  + damping_factor * (damping * (jac * qdv)))

    gravity_gradient = sp.Matrix([gravity_potential]).jacobian(qv).T
    force = -velocity_terms - gravity_gradient - element_force
    return Derivation(
        variant=variant,
        drive=drive,
        q=q,
        q_dot=q_dot,
        params=flat_parameter_symbols(p),
        mass=mass,
        force=force,
        energy=kinetic + potential,
    )


_HEADER = '''"""Numeric equations of motion of the separator, generated by vibsep_core.derivation.

Do not edit: run ``python -m vibsep_core.derivation`` to regenerate; the test suite checks that
this file equals a fresh derivation.
"""
# fmt: off
# ruff: noqa

import math

import numpy as np
from numpy.typing import NDArray

from . import lazy_numba as numba  # numba.njit, with numba imported at the first kernel call

#: The kernels take and give float64 arrays.
Array = NDArray[np.float64]
'''

_KERNEL = "\n\n@numba.njit(cache=True, fastmath=True)"
#: Common subexpressions: ``(symbol, expression)`` pairs, each over the parameters, the state and
#: the symbols before it.
Pairs = list[tuple[sp.Symbol, sp.Expr]]


def _hoist_constants(replacements: Pairs, reduced: list[sp.Expr], parameters: list[sp.Symbol],
                     names: Iterator[sp.Symbol]) -> tuple[Pairs, Pairs, list[sp.Expr]]:
    """Move what depends on the parameters only out of the per-evaluation code.

    Returns ``(constants, replacements, reduced)``: ``constants`` are ``(symbol, expression)``
    pairs over the parameters and earlier constants (common subexpressions such as
    ``sin(beta)``, and the parameter-only factors and terms of the other expressions, named
    from ``names``); the rest refer to them by symbol. The constants are computed once per
    parameter vector (:func:`constants_<variant>`), not at every evaluation.
    """
    known = set(parameters)
    constants: Pairs = []
    remaining: Pairs = []
    for symbol, expression in replacements:
        if expression.free_symbols <= known:
            constants.append((symbol, expression))
            known.add(symbol)
        else:
            remaining.append((symbol, expression))
    named: dict[sp.Expr, sp.Symbol] = {}

    def constant_symbol(expression: sp.Expr) -> sp.Symbol:
        if expression not in named:
            named[expression] = next(names)
            constants.append((named[expression], expression))
            known.add(named[expression])
        return named[expression]

    def hoist(expression: sp.Expr) -> sp.Expr:
        if expression.is_Atom:
            return expression
        if expression.free_symbols <= known:
            return constant_symbol(expression)
        if isinstance(expression, (sp.Add, sp.Mul)):
            fixed = [a for a in expression.args if a.free_symbols <= known]
            varying = [hoist(a) for a in expression.args if not a.free_symbols <= known]
            # A lone symbol or number costs nothing to use: only groups and compound terms move.
            if len(fixed) > 1 or (fixed and not fixed[0].is_Atom):
                fixed = [constant_symbol(expression.func(*fixed))]
            return expression.func(*fixed, *varying)
        return expression.func(*(hoist(a) for a in expression.args))

    remaining = [(symbol, hoist(expression)) for symbol, expression in remaining]
    return constants, remaining, [hoist(expression) for expression in reduced]


def _unpack_parameters(derivation: Derivation, expressions: Iterable[sp.Expr]) -> list[str]:
    """``name = p[i]`` for the parameters that ``expressions`` use."""
    used = set().union(*(expression.free_symbols for expression in expressions))
    return [f"{s} = p[{i}]" for i, s in enumerate(derivation.params) if s in used]


def _dynamics_source(derivation: Derivation, offset: int) -> tuple[str, str, int]:
    """Return the sources of ``constants_<variant>`` and ``dynamics_<variant>`` and the count.

    The constants are stored at ``p[offset:offset + count]`` of the kernel parameter vector.
    """
    n = len(derivation.q)
    upper = [(i, j) for i in range(n) for j in range(i, n)]
    outputs = [derivation.mass[i, j] for i, j in upper] + list(derivation.force)
    replacements, reduced = sp.cse(outputs, symbols=sp.numbered_symbols("t"), optimizations="basic")
    constants, replacements, reduced = _hoist_constants(
        replacements, reduced, derivation.params, sp.numbered_symbols("c"))
    printer = PythonCodePrinter({"standard": "python3", "fully_qualified_modules": True})
    variant = derivation.name
    lines = [_KERNEL, f"def constants_{variant}(p: Array) -> Array:",
             f'    """Parameter-only terms of ``dynamics_{variant}`` ({len(constants)},) for ``p`` '
             f'({len(derivation.params)},)."""',
             f"    out = np.empty({len(constants)})"]
    lines += [f"    {line}" for line in _unpack_parameters(derivation, [e for _, e in constants])]
    for k, (symbol, expression) in enumerate(constants):
        lines.append(f"    {symbol} = {printer.doprint(expression)}")
        lines.append(f"    out[{k}] = {symbol}")
    lines.append("    return out")
    constants_source = "\n".join(lines) + "\n"

    lines = [_KERNEL, f"def dynamics_{variant}(q: Array, q_dot: Array, p: Array, mass: Array, force: Array) -> None:"]
    lines += [f"    {s} = q[{i}]" for i, s in enumerate(derivation.q)]
    lines += [f"    {s} = q_dot[{i}]" for i, s in enumerate(derivation.q_dot)]
    lines += [f"    {line}" for line in _unpack_parameters(
        derivation, [e for _, e in replacements] + list(reduced))]
    lines += [f"    {symbol} = p[{offset + k}]" for k, (symbol, _) in enumerate(constants)]
    for symbol, expression in replacements:
        lines.append(f"    {symbol} = {printer.doprint(expression)}")
    for (i, j), expression in zip(upper, reduced[:len(upper)], strict=True):
        lines.append(f"    mass[{i}, {j}] = {printer.doprint(expression)}")
        if i != j:
            lines.append(f"    mass[{j}, {i}] = mass[{i}, {j}]")
    for i, expression in enumerate(reduced[len(upper):]):
        lines.append(f"    force[{i}] = {printer.doprint(expression)}")
    return constants_source, "\n".join(lines) + "\n", len(constants)


def _energy_source(derivation: Derivation) -> str:
    """Return the source of ``energy_<variant>`` (it reads the entries of :meth:`Params.as_vector` only)."""
    replacements, reduced = sp.cse([derivation.energy], symbols=sp.numbered_symbols("t"),
                                   optimizations="basic")
    printer = PythonCodePrinter({"standard": "python3", "fully_qualified_modules": True})
    lines = [_KERNEL, f"def energy_{derivation.name}(q: Array, q_dot: Array, p: Array) -> float:"]
    lines += [f"    {s} = q[{i}]" for i, s in enumerate(derivation.q)]
    lines += [f"    {s} = q_dot[{i}]" for i, s in enumerate(derivation.q_dot)]
    lines += [f"    {s} = p[{i}]" for i, s in enumerate(derivation.params)]
    for symbol, expression in replacements:
        lines.append(f"    {symbol} = {printer.doprint(expression)}")
    lines.append(f"    return {printer.doprint(reduced[0])}")
    return "\n".join(lines) + "\n"


def generate_source(derivations: list[Derivation]) -> str:
    """Return the text of ``_generated.py`` for the given derivations.

    Every geared derivation brings its ``self_synchronised`` sibling (the same variant with
    eight coordinates), derived here unless it is in ``derivations``: the numeric model needs
    both drives of each variant, and the code of the geared ones comes first, unchanged by
    the other drive. The dynamics kernels read a kernel parameter vector: the 52 parameters,
    then each derivation's parameter-only constants at ``CONSTANT_OFFSET[name]``
    (``name`` is the variant, ``<variant>_sync`` for the ungeared drive;
    :func:`vibsep_core.model.kernel_parameters` builds it).
    """
    given = {(d.variant, d.drive) for d in derivations}
    derivations = [*derivations, *(derive(d.variant, drive="self_synchronised") for d in derivations
                                   if d.drive == "geared" and (d.variant, "self_synchronised") not in given)]
    chunks = [_HEADER]
    offset = len(derivations[0].params)
    offsets: dict[str, int] = {}
    for derivation in derivations:
        constants_source, dynamics_source, count = _dynamics_source(derivation, offset)
        offsets[derivation.name] = offset
        offset += count
        chunks += [constants_source, dynamics_source, _energy_source(derivation)]
    chunks.append(f"\n\n#: Where each variant's constants start in the kernel parameter vector.\n"
                  f"CONSTANT_OFFSET = {offsets!r}\n"
                  f"#: Length of the kernel parameter vector.\nKERNEL_PARAMETER_COUNT = {offset}\n")
    return "".join(chunks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the committed code is stale")
    args = parser.parse_args(argv)
    source = generate_source([derive(variant) for variant in VARIANTS])
    if args.check:
        current = GENERATED_PATH.read_text(encoding="utf-8") if GENERATED_PATH.exists() else ""
        if current != source:
            print(f"{GENERATED_PATH} differs from a fresh derivation", file=sys.stderr)
            return 1
        return 0
    GENERATED_PATH.write_text(source, encoding="utf-8")
    clear_compiled_cache()
    return 0


def clear_compiled_cache() -> int:
    """Delete numba's on-disk cache of the package; return the number of files removed.

    Numba checks a cached kernel against its own source file only: the model and integrator
    kernels that call the generated code would keep running the old equations after a
    regeneration. They recompile (a few seconds) at the next start.
    """
    removed = 0
    for cached in (GENERATED_PATH.parent / "__pycache__").glob("*.nb[ic]"):
        cached.unlink(missing_ok=True)
        removed += 1
    return removed


if __name__ == "__main__":
    sys.exit(main())
