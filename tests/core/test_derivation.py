"""The committed generated code is what a fresh derivation gives."""

from vibsep_core import derivation


def test_generated_module_is_current():
    source = derivation.generate_source([derivation.derive(variant) for variant in derivation.VARIANTS])
    assert source == derivation.GENERATED_PATH.read_text(encoding="utf-8"), (
        "run: python -m vibsep_core.derivation")


def test_euler_form_equals_lagrange_general_form_for_exact_kinematics():
    """For the true angular velocity, Lagrange's rotational terms are Euler's equations."""
    import numpy as np
    import sympy as sp
    from numpy.testing import assert_allclose

    from vibsep_core.params import load_params

    euler = derivation.derive("exact")
    general = derivation.derive("exact", euler_form=False)
    arguments = [*euler.q, *euler.q_dot, *euler.params]
    difference = sp.lambdify(arguments, list(euler.force - general.force), "math")
    scale = sp.lambdify(arguments, list(general.force), "math")
    rng = np.random.default_rng(7)
    p = load_params().as_vector()
    for _ in range(5):
        q = rng.uniform(-0.5, 0.5, 7)
        q_dot = rng.uniform(-20, 20, 7)
        values = [*q, *q_dot, *p]
        assert_allclose(difference(*values), 0.0, atol=1e-9 * np.max(np.abs(scale(*values))))


def test_dynamics_refuse_a_bare_parameter_vector():
    """The kernels read parameter-only constants past the 47 parameters: a bare vector is refused."""
    import numpy as np
    import pytest

    from vibsep_core import model
    from vibsep_core.params import load_params

    params = load_params()
    for variant, code in model.VARIANT_CODE.items():
        with pytest.raises(ValueError, match="kernel parameter vector"):
            model.dynamics(code, np.zeros(7), np.zeros(7), params.as_vector(), np.empty((7, 7)), np.empty(7))
        force = np.empty(7)
        model.dynamics(code, np.zeros(7), np.zeros(7), model.kernel_parameters(params), np.empty((7, 7)), force)
        assert np.all(np.isfinite(force)), variant
