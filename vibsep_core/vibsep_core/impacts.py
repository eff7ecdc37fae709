"""Random impacts of the material on the deck: impulses normal to the deck at the material's point.

Material falling onto a screen's deck strikes it in bursts whose sizes are heavy-tailed (Krot
et al., Shock and Vibration 2020, measured on mining screens). The model: impacts arrive as a
Poisson process of rate ``material_impact_rate`` (1/s); each is an impulse ``J`` (N s) drawn
from a Pareto law of shape ``material_impact_shape`` (``a``) and scale
``material_impact_scale`` (``J_m``, the smallest impulse), ``P(J > j) = (J_m / j)^a`` for
``j >= J_m`` (mean ``a J_m / (a - 1)`` for ``a > 1``); the stream is reproducible from
``material_impact_seed``. Each impulse acts at ``material_position`` along the deck's normal,
the frame's ``+x`` axis (down, into the deck), and changes the generalised velocities at once,
``M(q) dq_dot = J (dr_m/dq)^T n``: the springs and dampers give no impulsive force, so the
system's linear momentum jumps by ``J n``.
"""

from __future__ import annotations

import math

import numpy as np

from . import model
from .arrays import FloatArray
from .params import Params

#: Angle step of the central-difference Jacobian of the material's point, rad.
_JACOBIAN_STEP = 1e-7


class ImpactStream:
    """The impacts of ``params``' material, drawn one at a time from its seeded stream.

    Attributes
    ----------
    next_time : float
        Time of the next impact, s (inf without impacts).
    next_size : float
        Its impulse, N s.
    """

    def __init__(self, params: Params, start: float = 0.0) -> None:
        self._rate = params.material_impact_rate
        self._shape = params.material_impact_shape
        self._scale = params.material_impact_scale
        self._rng = np.random.default_rng(int(params.material_impact_seed))
        self.next_time = float(start)
        self.next_size = 0.0
        self.active = self._rate > 0 and self._scale > 0
        self.advance()

    def advance(self) -> None:
        """Draw the impact after the current one."""
        if not self.active:
            self.next_time = math.inf
            return
        self.next_time += float(self._rng.exponential(1.0 / self._rate))
        self.next_size = float(self._scale * (1.0 + self._rng.pareto(self._shape)))


def impact_schedule(params: Params, duration: float) -> tuple[FloatArray, FloatArray]:
    """Times (s, in ``[0, duration)``) and impulses (N s) of the impacts of a run, each (n,)."""
    stream = ImpactStream(params)
    times, sizes = [], []
    while stream.next_time < duration:
        times.append(stream.next_time)
        sizes.append(stream.next_size)
        stream.advance()
    return np.array(times), np.array(sizes)


def material_point_jacobian(variant: str, q: FloatArray, params: Params) -> FloatArray:
    """``d r_m / dq`` (3, n) of the material's point in the fixed frame, m and m/rad."""
    n = q.shape[0]
    jacobian = np.zeros((3, n))
    jacobian[:, :3] = np.eye(3)
    point = np.asarray([params.material_position], dtype=float)
    for k in range(3, 6):
        ahead, behind = q[:6].copy(), q[:6].copy()
        ahead[k] += _JACOBIAN_STEP
        behind[k] -= _JACOBIAN_STEP
        jacobian[:, k] = (model.body_points(variant, ahead, point)[0] - model.body_points(variant, behind, point)[0]
                          ) / (2 * _JACOBIAN_STEP)
    return jacobian


def apply_impulse(variant: str, state: FloatArray, params: Params, size: float) -> None:
    """Change ``state``'s velocities (14,) or (16,) in place by an impulse ``size`` (N s) normal to the deck."""
    n = state.shape[0] // 2
    q = state[:n]
    normal = model.frame_rotation(variant, q[3:6])[:, 0]
    generalised = size * material_point_jacobian(variant, q, params).T @ normal
    state[n:] += np.linalg.solve(model.mass_matrix(variant, q, params), generalised)
