"""Material on the deck: a point mass moving with the frame and the bed's dashpot, against a
heavier frame, the MuJoCo model with an added body, and the energy balance."""

import mujoco_reference
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import simpson

from vibsep_core import model
from vibsep_core.integrate import simulate

DISSIPATION = ("b_x", "b_y", "b_z", "b_x5", "b_y5", "b_z5", "bearing_friction_torque", "bearing_viscous_friction")
DRIVES = ["geared", "self_synchronised"]
VARIANTS = ["paper", "exact"]
#: 10 % of the frame, 0.1 m above its centre of mass (+x is down), off-centre across the deck.
MATERIAL = {"material_mass": 5.2, "material_position": [-0.1, 0.08, 0.12]}


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("variant", VARIANTS)
def test_material_at_the_centre_of_mass_is_a_heavier_frame(paper_params, variant, drive):
    """The same equations as a frame of mass ``M + m``, but for the material's weight ``m g``
    on x (the heavier frame's weight is balanced by the springs' preload)."""
    base = paper_params.replace(drive=drive)
    mass = 5.2
    loaded = base.replace(material_mass=mass)
    heavier = base.replace(M=base.M + mass)
    rng = np.random.default_rng(3)
    n = model.n_dof(base)
    weight = np.zeros(n)
    weight[0] = mass * base.g
    for _ in range(5):
        state = np.concatenate([rng.uniform(-0.05, 0.05, 6), rng.uniform(-3, 3, n - 6),
                                rng.uniform(-0.5, 0.5, 6), rng.uniform(50, 110, n - 6)])
        assert_allclose(model.mass_matrix(variant, state[:n], loaded), model.mass_matrix(variant, state[:n], heavier),
                        rtol=1e-13, atol=1e-13)
        assert_allclose(model.generalized_forces(variant, state, loaded),
                        model.generalized_forces(variant, state, heavier) + weight, rtol=1e-12, atol=1e-9)
    # Running: the same motion about the sagged equilibrium, m g over the vertical stiffness of
    # the four springs and the coupling lower (their offset points tilt it by 1e-5 of that).
    runs = [simulate(p, 3.0, variant=variant) for p in (loaded, heavier)]
    sag = model.static_equilibrium(variant, loaded)[0] - model.static_equilibrium(variant, heavier)[0]
    assert_allclose(sag, mass * base.g / (4 * base.k_x + base.k_x5), rtol=1e-4)
    motions = [run.q[:, :6] - model.static_equilibrium(variant, run.params)[:6] for run in runs]
    assert_allclose(motions[0], motions[1], rtol=0, atol=1e-9)  # of a 1.3 mm, 0.26 mrad motion
    assert_allclose(runs[0].q[:, 6:], runs[1].q[:, 6:], rtol=1e-10, atol=1e-9)  # shaft angles


@pytest.mark.parametrize("beta", [0.0, np.deg2rad(45.0)], ids=["beta-0", "beta-45deg"])
def test_offset_material_agrees_with_mujoco(paper_params, beta):
    params = paper_params.replace(beta=beta, material_damping=150.0, **MATERIAL)
    start = model.static_equilibrium("exact", params)
    start[13] = 0.99 * params.omega
    duration, compared = 6.0, 2.0
    ours = simulate(params, duration, variant="exact", method="adaptive", initial_state=start)
    t, theirs = mujoco_reference.simulate_mujoco(params, duration, start)
    # Peaks from the equilibrium, which the material's weight moves off the origin.
    mujoco_reference.assert_agrees_with_mujoco(ours.q, theirs, t >= duration - compared, about=start)


def material_point_speed_squared(variant, run):
    """``|v|^2`` (n,) of the material's point from the frame's motion (finite-difference rotation rate)."""
    point = [run.params.material_position]
    values = []
    for q, qd in zip(run.q, run.qd, strict=True):
        frame_state = np.concatenate([q[:6], [0.0], qd[:6], [0.0]])
        values.append(np.sum(model.body_point_velocities(variant, frame_state, point) ** 2))
    return np.array(values)


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("variant", VARIANTS)
def test_energy_lost_is_the_work_of_the_bed_damping(paper_params, variant, drive):
    params = paper_params.replace(drive=drive, T_s=0.0, T_s_2=0.0, material_damping=200.0, **MATERIAL,
                                  **{key: 0.0 for key in DISSIPATION})
    start = model.static_equilibrium(variant, params)
    n = start.size // 2
    start[n:n + 6] = [1e-2, 5e-2, -3e-2, 0.1, -0.08, 0.05]
    start[n + 6:] = params.omega
    run = simulate(params, 1.0, variant=variant, method="adaptive", initial_state=start, sample_dt=2e-4,
                   rtol=1e-11, atol=1e-13)
    energy = np.array([model.total_energy(variant, state, params) for state in run.states])
    power = params.material_damping * material_point_speed_squared(variant, run)
    every = 250
    work = np.array([simpson(power[:i + 1], x=run.t[:i + 1]) for i in range(0, run.t.size, every)])
    lost = energy[0] - energy[::every]
    assert lost[-1] > 1e-3 * energy[0]
    assert_allclose(lost, work, rtol=0, atol=1e-4 * lost[-1])
