"""Random impacts of the material: the impulse's momentum, the stream's statistics and seed,
and the same impacts offline and live."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import impacts, model
from vibsep_core.integrate import FixedStepSimulator, simulate

MATERIAL = {"material_mass": 5.2, "material_position": [-0.1, 0.08, 0.12]}


@pytest.mark.parametrize("drive", ["geared", "self_synchronised"])
@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_impulse_changes_the_linear_momentum_by_itself(paper_params, variant, drive):
    """No spring or damper force is impulsive: the system's linear momentum, the first three
    rows of ``M q_dot`` (every body translates with the frame), jumps by ``J n``."""
    params = paper_params.replace(drive=drive, **MATERIAL)
    state = model.static_equilibrium(variant, params)
    n = state.size // 2
    state[3:6] = [0.02, -0.03, 0.01]
    state[n:] = np.linspace(0.1, 0.5, n)
    state[n + 6:] = 100.0
    before = model.mass_matrix(variant, state[:n], params) @ state[n:]
    kicked = state.copy()
    impacts.apply_impulse(variant, kicked, params, 2.0)
    after = model.mass_matrix(variant, state[:n], params) @ kicked[n:]
    normal = model.frame_rotation(variant, state[3:6])[:, 0]
    assert_allclose(after[:3] - before[:3], 2.0 * normal, rtol=0, atol=1e-9)
    assert_allclose(kicked[:n], state[:n], rtol=0, atol=0)  # positions do not jump


def test_stream_is_poisson_and_pareto_and_seeded(paper_params):
    params = paper_params.replace(material_impact_rate=20.0, material_impact_shape=2.5,
                                  material_impact_scale=0.01, material_impact_seed=7)
    times, sizes = impacts.impact_schedule(params, 500.0)
    count = times.size  # Poisson: mean and variance rate * duration = 10000
    assert abs(count - 10000) < 4 * math.sqrt(10000)
    assert np.all(sizes >= 0.01) and np.all(np.diff(times) > 0)
    # Pareto: log(J / J_m) is exponential with mean 1 / a (maximum-likelihood estimate of a).
    shape = 1.0 / np.mean(np.log(sizes / 0.01))
    assert abs(shape - 2.5) < 4 * 2.5 / math.sqrt(count)
    again = impacts.impact_schedule(params, 500.0)
    assert_allclose(again[0], times, rtol=0, atol=0)
    assert impacts.impact_schedule(params.replace(material_impact_seed=8), 500.0)[0][0] != times[0]
    assert impacts.impact_schedule(params.replace(material_impact_rate=0.0), 500.0)[0].size == 0


def test_impacts_offline_and_live_alike(paper_params):
    params = paper_params.replace(material_impact_rate=5.0, material_impact_scale=0.05, material_impact_seed=3,
                                  **MATERIAL)
    start = model.static_equilibrium("exact", params)
    start[13] = params.omega
    offline = simulate(params, 2.0, initial_state=start)
    live = FixedStepSimulator("exact", params)
    live.continue_from(start)
    for _ in range(20):
        live.advance(100, params.omega)
    assert_allclose(live.state, offline.states[-1], rtol=0, atol=1e-9)
    quiet = simulate(params.replace(material_impact_rate=0.0), 2.0, initial_state=start)
    assert np.max(np.abs(offline.q[:, 0] - quiet.q[:, 0])) > 1e-6  # the impacts shake the deck
