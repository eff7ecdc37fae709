"""The derived model against other models of the same machine: the small-angle variant and
an independent engine (MuJoCo, :mod:`mujoco_reference` next to this file) that builds its own
equations from the three bodies."""

import mujoco_reference
import numpy as np
import pytest

from vibsep_core import analysis, model
from vibsep_core.integrate import simulate

pytest.importorskip("mujoco")


def test_paper_and_exact_agree_at_paper_amplitudes(paper_runs):
    paper = analysis.steady_state(paper_runs["paper"])
    exact = analysis.steady_state(paper_runs["exact"])
    largest = {kind: max(exact[name]["amplitude"] for name in names)
               for kind, names in (("m", ("x", "y", "z")), ("rad", ("psi", "theta", "phi")))}
    for name in exact:
        kind = "m" if name in ("x", "y", "z") else "rad"
        if exact[name]["amplitude"] > 0.01 * largest[kind]:
            assert paper[name]["amplitude"] == pytest.approx(exact[name]["amplitude"], rel=0.01)
            assert abs(paper[name]["phase_rad"] - exact[name]["phase_rad"]) < 0.01


@pytest.mark.parametrize(
    "changes",
    [{}, {"beta": np.deg2rad(45.0), "y_d": 0.012},
     {"spring_stiffness_factors": [1.0, 1.0, 0.6, 1.0], "unbalance_factors": [1.0, 0.8]},
     {"spring_stiffness_factors": [1.0, 0.5, 1.0, 1.0], "spring_damping_factors": [1.0, 1.0, 0.3, 1.0],
      "unbalance_factors": [0.7, 1.0], "gear_phase_error": 0.2, "beta": np.deg2rad(30.0)}],
    ids=["paper-case", "beta-45deg", "weak-spring-unequal-shafts", "faults-beta-30deg"])
def test_mujoco_agrees_with_exact_over_two_seconds_of_steady_running(paper_params, changes):
    params = paper_params.replace(**changes)
    start = model.static_equilibrium("exact", params)
    start[13] = 0.998 * params.omega  # near the steady speed, so the transient is the frame's only
    duration, compared = 6.0, 2.0
    ours = simulate(params, duration, variant="exact", method="adaptive", initial_state=start)
    t, theirs = mujoco_reference.simulate_mujoco(params, duration, start)
    mujoco_reference.assert_agrees_with_mujoco(ours.q, theirs, t >= duration - compared)
