"""Shared runs of the paper case; simulating once per session keeps the core tests fast."""

import pytest

from vibsep_core.integrate import simulate
from vibsep_core.params import load_params


@pytest.fixture(scope="session")
def paper_params():
    """The shipped defaults: the paper's section 5 table and section 6 case."""
    return load_params()


@pytest.fixture(scope="session")
def paper_runs(paper_params):
    """8 s from rest with the motor, per variant (RK4 at the default step)."""
    return {variant: simulate(paper_params, 8.0, variant=variant) for variant in ("paper", "exact")}
