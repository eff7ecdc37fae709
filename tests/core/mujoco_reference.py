"""The same three bodies in MuJoCo: an independent engine to check the derived model against.

MuJoCo (``pip install mujoco``, the ``reference`` extra of vibsep_core; a test and benchmark
dependency, imported lazily) builds its own equations from the bodies' inertias and joints. The
machine is modelled as

- the frame: a free body with its principal inertia, weight cancelled by gravity
  compensation (its static spring preload);
- each shaft: a hinge about frame z at ``r_O2i``, its eccentric mass an offset inertial at
  its own eccentricity ``unbalance_factors[i] y_d``; the spur gearing is a joint equality
  ``phi_d2 = -phi_d1``, shaft 2's body turned by ``gear_phase_error`` at assembly;
- the leaf springs' stiffness and damping scaled per corner by ``spring_stiffness_factors``
  and ``spring_damping_factors`` (corners 1-4 = ``(x_1, +y_1, +z_1)``, ``(x_1, +y_1, -z_1)``,
  ``(x_1, -y_1, +z_1)``, ``(x_1, -y_1, -z_1)``);
- the shafts' weight at their axes is cancelled by a constant force on the frame (preload),
  so only the unbalance's weight acts, as in the derived model;
- every directional spring and damper at a point is a long spatial tendon to an anchor 100 m
  away along its direction, with ``stiffness``, ``damping`` and ``springlength`` equal to its
  length: to first order a linear spring along a fixed direction;
- the motor is a ``general`` actuator with affine bias: ``T = T_s ctrl - T_s/omega * speed``
  with ``ctrl = setpoint / omega``; the bearings' Coulomb friction of both shafts is a constant
  ``-2 bearing_friction_torque`` in that bias (the derived model's ``tanh`` is 1 at a forward
  running speed), their viscous friction each hinge's joint damping;
- material on the deck is a body of mass ``material_mass`` (a point: inertia 1e-9 kg m^2) at
  ``material_position`` in the frame, its weight not compensated, and ``material_damping`` three
  dampers (tendons without stiffness) at that point along x, y and z.

The paper frame is MuJoCo's world frame (gravity along +x).
"""

from __future__ import annotations

import math

import numpy as np

from vibsep_core.params import Params

ANCHOR_DISTANCE = 100.0  # m: long tendons keep their direction to about 1e-5 rad


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _vec(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def spring_elements(params: Params) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """``(point, direction, stiffness, damping)`` of every directional spring, frame coordinates."""
    elements = []
    leaf_axes = _rotation_z(params.beta)
    corners = [(sy, sz) for sy in (1.0, -1.0) for sz in (1.0, -1.0)]
    for (sy, sz), k_factor, b_factor in zip(corners, params.spring_stiffness_factors,
                                            params.spring_damping_factors, strict=True):
        point = np.array([params.x_1, sy * params.y_1, sz * params.z_1])
        for axis, (k, b) in enumerate(((params.k_x, params.b_x), (params.k_y, params.b_y),
                                       (params.k_z, params.b_z))):
            elements.append((point, leaf_axes[:, axis], k_factor * k, b_factor * b))
    coupling = np.array([-params.r_c * math.cos(params.beta), params.r_c * math.sin(params.beta), params.z_5])
    for axis, (k, b) in enumerate(((params.k_x5, params.b_x5), (params.k_y5, params.b_y5),
                                   (params.k_z5, params.b_z5))):
        elements.append((coupling, np.eye(3)[axis], k, b))
    if params.material_damping > 0:
        material = np.asarray(params.material_position, dtype=float)
        elements.extend((material, np.eye(3)[axis], 0.0, params.material_damping) for axis in range(3))
    return elements


def model_xml(params: Params, timestep: float = 2e-4) -> str:
    """MJCF text of the separator with ``params``; integrator RK4 at ``timestep`` s."""
    def about_z(angle):
        return _vec((math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)))

    eccentricities = [factor * params.y_d for factor in params.unbalance_factors]
    assembly = [params.beta, params.beta + params.gear_phase_error]
    shafts = "".join(f"""
      <body name="shaft{i}" pos="{_vec(mount)}" quat="{about_z(angle)}">
        <joint name="phi_d{i}" type="hinge" axis="0 0 1" armature="0" damping="{params.bearing_viscous_friction!r}"/>
        <inertial pos="0 {eccentricity!r} 0" mass="{params.M_d!r}"
                  diaginertia="{params.J_xd!r} {params.J_yd!r} {params.J_zd!r}"/>
      </body>""" for i, mount, eccentricity, angle in zip(
        (1, 2), (params.r_O21, params.r_O22), eccentricities, assembly, strict=True))
    sites, anchors, tendons = [], [], []
    for index, (point, direction, k, b) in enumerate(spring_elements(params)):
        sites.append(f'<site name="point{index}" pos="{_vec(point)}"/>')
        anchors.append(f'<site name="anchor{index}" pos="{_vec(point + ANCHOR_DISTANCE * direction)}"/>')
        tendons.append(
            f'<spatial name="spring{index}" stiffness="{k!r}" damping="{b!r}" '
            f'springlength="{ANCHOR_DISTANCE!r}"><site site="point{index}"/>'
            f'<site site="anchor{index}"/></spatial>')
    slope = params.T_s / params.omega
    material = (f"""
      <body name="material" pos="{_vec(params.material_position)}">
        <inertial pos="0 0 0" mass="{params.material_mass!r}" diaginertia="1e-9 1e-9 1e-9"/>
      </body>""" if params.material_mass > 0 else "")
    return f"""<mujoco model="vibsep">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="{params.g!r} 0 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    {''.join(anchors)}
    <body name="frame" gravcomp="1">
      <freejoint name="frame"/>
      <inertial pos="0 0 0" mass="{params.M!r}" diaginertia="{params.J_x1!r} {params.J_y1!r} {params.J_z1!r}"/>
      {''.join(sites)}{shafts}{material}
    </body>
  </worldbody>
  <equality>
    <joint joint1="phi_d2" joint2="phi_d1" polycoef="0 -1 0 0 0" solref="{2 * timestep!r} 1"/>
  </equality>
  <tendon>
    {''.join(tendons)}
  </tendon>
  <actuator>
    <general name="motor" joint="phi_d1" ctrllimited="false" gainprm="{params.T_s!r}"
             biastype="affine" biasprm="{-2 * params.bearing_friction_torque!r} 0 {-slope!r}"/>
  </actuator>
</mujoco>
"""


def euler_xyz(rotation: np.ndarray) -> tuple[float, float, float]:
    """``(psi, theta, phi)`` of ``rotation = Rx(psi) Ry(theta) Rz(phi)``, rad."""
    return (math.atan2(-rotation[1, 2], rotation[2, 2]), math.asin(np.clip(rotation[0, 2], -1, 1)),
            math.atan2(-rotation[0, 1], rotation[0, 0]))


def simulate_mujoco(params: Params, duration: float, initial_state, *, timestep: float = 2e-4,
                    sample_dt: float = 1e-3, setpoint: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run the MuJoCo model from a derived-model state; return ``(t, q)``.

    Parameters
    ----------
    initial_state : array_like, shape (14,)
        Derived-model state ``(q, q_dot)`` (``exact`` kinematics) to start from.

    Returns
    -------
    t : ndarray, shape (n,)
        s, every ``sample_dt`` from 0 to ``duration``.
    q : ndarray, shape (n, 7)
        ``(x, y, z, psi, theta, phi, phi_d)`` read back from MuJoCo's state.
    """
    import mujoco

    from vibsep_core.model import frame_rotation

    model = mujoco.MjModel.from_xml_string(model_xml(params, timestep))
    data = mujoco.MjData(model)
    state = np.asarray(initial_state, dtype=float)
    rotation = frame_rotation("exact", state[3:6])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rotation.flatten())
    data.qpos[:3] = state[:3]
    data.qpos[3:7] = quat
    data.qpos[7], data.qpos[8] = state[6], -state[6]
    # Free-joint velocity: linear in the world frame, angular in the body frame.
    _psi, theta, phi = state[3:6]
    rates = state[10:13]
    data.qvel[:3] = state[7:10]
    data.qvel[3:6] = [rates[0] * math.cos(theta) * math.cos(phi) + rates[1] * math.sin(phi),
                      rates[1] * math.cos(phi) - rates[0] * math.cos(theta) * math.sin(phi),
                      rates[2] + rates[0] * math.sin(theta)]
    data.qvel[6], data.qvel[7] = state[13], -state[13]
    data.ctrl[0] = (params.omega if setpoint is None else setpoint) / params.omega
    frame_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "frame")
    data.xfrc_applied[frame_id, :3] = [-2 * params.M_d * params.g, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    steps_per_sample = round(sample_dt / timestep)
    n_samples = round(duration / sample_dt)
    q = np.empty((n_samples + 1, 7))
    for sample in range(n_samples + 1):
        if sample:
            mujoco.mj_step(model, data, nstep=steps_per_sample)
        q[sample, :3] = data.qpos[:3]
        q[sample, 3:6] = euler_xyz(data.xmat[frame_id].reshape(3, 3))
        q[sample, 6] = data.qpos[7]
    return np.arange(n_samples + 1) * sample_dt, q


def assert_agrees_with_mujoco(ours: np.ndarray, theirs: np.ndarray, window: np.ndarray,
                              about=None) -> None:
    """Assert that MuJoCo's ``theirs`` follows the derived model's ``ours`` over ``window``.

    Each frame coordinate that moves by more than 1 % of the largest of its kind (x, y, z in m;
    psi, theta, phi in rad) agrees within 1 % of its own peak, at least three are checked, and
    the shaft angle ``phi_d`` agrees within 1e-3 rad.

    Parameters
    ----------
    ours, theirs : ndarray, shape (n, 7)
        ``q`` of the derived model and of :func:`simulate_mujoco`, on the same samples.
    window : ndarray of bool, shape (n,)
        The samples compared.
    about : array_like, optional
        A position or state (such as the static equilibrium) whose first six entries, the
        frame's, the peaks are measured from; by default the origin.
    """
    from vibsep_core.model import COORDINATES

    motion = ours[window, :6] if about is None else ours[window, :6] - np.asarray(about)[:6]
    peaks = np.max(np.abs(motion), axis=0)
    checked = 0
    for group in (slice(0, 3), slice(3, 6)):
        for index in np.arange(6)[group]:
            # Coordinates below 1 % of the largest of their kind are at the level where the long
            # tendons' second-order length change (about 1e-8 m in the paper case) dominates.
            if peaks[index] > 0.01 * np.max(peaks[group]):
                error = np.max(np.abs(theirs[window, index] - ours[window, index]))
                assert error < 0.01 * peaks[index], (COORDINATES[index], error, peaks[index])
                checked += 1
    assert checked >= 3
    # The shaft angle (the phase of the excitation) agrees too.
    assert np.max(np.abs(theirs[window, 6] - ours[window, 6])) < 1e-3
