"""The frame's linear model built by hand from the spring geometry: a test oracle.

It knows nothing of the derivation or the generated code: springs and dampers are summed
point by point, masses from the bodies, the forcing from the unbalances' centrifugal forces.
It carries the faults the way the parameters document them: the stiffness (damping) of leaf
spring ``i`` times ``spring_stiffness_factors[i]`` (``spring_damping_factors[i]``), corners
1 = ``(x_1, +y_1, +z_1)``, 2 = ``(x_1, +y_1, -z_1)``, 3 = ``(x_1, -y_1, +z_1)``,
4 = ``(x_1, -y_1, -z_1)``; the eccentricity of shaft ``i`` times ``unbalance_factors[i]``;
shaft 2 at ``-phi_d + gear_phase_error``.
"""

import numpy as np

#: Leaf-spring corners in the documented order, as signs of (y_1, z_1).
CORNER_SIGNS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def skew(v):
    """Cross-product matrix: ``skew(v) @ w == cross(v, w)``."""
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def eccentricities(params):
    """Eccentricity (m) of shaft 1 and shaft 2."""
    return [factor * params.y_d for factor in params.unbalance_factors]


def axial_momentum(params, speed):
    """Net angular momentum (N m s) of the two shafts about frame z at shaft speed ``speed``.

    Each shaft spins with its own inertia about its axis, ``J_zd + M_d e_i^2``, shaft 1 at
    ``+speed`` and shaft 2 at ``-speed``: the ``J_zd`` parts always cancel, the eccentric
    masses' parts only when the eccentricities are equal.
    """
    e_1, e_2 = eccentricities(params)
    return params.M_d * (e_1**2 - e_2**2) * speed


def hand_built_matrices(params, speed=0.0):
    """Mass, damping and stiffness (6, 6) of the frame from the geometry, not the generated code.

    Springs and dampers: a point ``r`` of the frame moves by ``u + theta x r = G q`` with
    ``G = [I, -skew(r)]``, so each element adds ``G^T K G``. Mass: frame plus shafts, the
    eccentric masses averaged over a revolution. Damping includes the gyroscopic coupling of
    the shafts' net axial momentum ``h`` at ``speed``: the frame feels ``w x (0, 0, h)``.
    Gravity stiffness (order ``M_d g y_d``, 1e-6 of the spring stiffness) is left out.
    """
    beta, m_d = params.beta, params.M_d
    leaf_axes = rotation_z(beta)
    leaf_stiffness = leaf_axes @ np.diag([params.k_x, params.k_y, params.k_z]) @ leaf_axes.T
    leaf_damping = leaf_axes @ np.diag([params.b_x, params.b_y, params.b_z]) @ leaf_axes.T
    elements = []
    for (sy, sz), k_factor, b_factor in zip(CORNER_SIGNS, params.spring_stiffness_factors,
                                            params.spring_damping_factors, strict=True):
        point = np.array([params.x_1, sy * params.y_1, sz * params.z_1])
        elements.append((point, k_factor * leaf_stiffness, b_factor * leaf_damping))
    coupling = np.array([-params.r_c * np.cos(beta), params.r_c * np.sin(beta), params.z_5])
    elements.append((coupling, np.diag([params.k_x5, params.k_y5, params.k_z5]),
                     np.diag([params.b_x5, params.b_y5, params.b_z5])))
    stiffness, damping = np.zeros((6, 6)), np.zeros((6, 6))
    for point, k, b in elements:
        g = np.hstack([np.eye(3), -skew(point)])
        stiffness += g.T @ k @ g
        damping += g.T @ b @ g
    h = axial_momentum(params, speed)
    damping[3, 4] += h
    damping[4, 3] -= h

    mass = np.zeros((6, 6))
    mass[:3, :3] = (params.M + 2 * m_d) * np.eye(3)
    inertia = np.diag([params.J_x1, params.J_y1, params.J_z1])
    shaft_inertia = np.diag([(params.J_xd + params.J_yd) / 2] * 2 + [params.J_zd])
    for mount, e in zip((np.array(params.r_O21), np.array(params.r_O22)), eccentricities(params), strict=True):
        inertia = inertia + shaft_inertia + m_d * (mount @ mount * np.eye(3) - np.outer(mount, mount))
        inertia = inertia + m_d * e**2 * np.diag([0.5, 0.5, 1.0])
        mass[:3, 3:] += m_d * skew(mount).T
        mass[3:, :3] += m_d * skew(mount)
    mass[3:, 3:] = inertia
    return mass, damping, stiffness


def hand_built_force(params, speed):
    """Complex force amplitude (6,) in N and N m: ``F`` with ``f(t) = Re(F exp(i phi_d))``.

    The unbalances' centrifugal forces ``M_d e_i speed^2`` at the shaft axes and the weight
    moment of the eccentrics about z; shaft 2's eccentric leads by ``gear_phase_error``.
    """
    beta, m_d, e_1, e_2 = params.beta, params.M_d, *eccentricities(params)
    # Eccentric offsets o_i = Re(e^{i phi_d} a_i) in frame coordinates: shaft 1 at angle
    # beta + phi_d, shaft 2 at beta + eps - phi_d.
    lead = beta + params.gear_phase_error
    offsets = [e_1 * np.exp(1j * beta) * np.array([1j, 1, 0]),
               e_2 * np.exp(-1j * lead) * np.array([-1j, 1, 0])]
    force = np.zeros(6, dtype=complex)
    for mount, offset in zip((np.array(params.r_O21), np.array(params.r_O22)), offsets, strict=True):
        centrifugal = m_d * speed**2 * offset
        force[:3] += centrifugal
        force[3:] += np.cross(mount, centrifugal)
        force[5] -= m_d * params.g * offset[1]  # weight (+x) of the eccentric about z
    return force


def hand_built_frequency_response(params, speed, gyroscopic=True):
    """``X`` from ``(K - speed^2 M + i speed C) X = F`` with the hand-built matrices.

    ``gyroscopic=False`` leaves out the shafts' net axial momentum (for tests showing it acts).
    """
    mass, damping, stiffness = hand_built_matrices(params, speed if gyroscopic else 0.0)
    dynamic = stiffness - speed**2 * mass + 1j * speed * damping
    return np.linalg.solve(dynamic, hand_built_force(params, speed))
