"""Parameter loading: the shipped case, and one clear error for every kind of bad input."""

import math
import re

import pytest
import yaml

from vibsep_core.params import DEFAULT_PARAMS_PATH, PARAM_KEYS, ParameterError, load_params, parse_assignment


def test_default_file_is_the_paper_case():
    params = load_params()
    assert set(yaml.safe_load(DEFAULT_PARAMS_PATH.read_text())) == set(PARAM_KEYS)
    # Section 5 table and section 6 case, converted to SI.
    assert params.M == 52.37 and params.M_d == 7.37
    assert params.y_d == pytest.approx(5.7e-3) and params.omega == pytest.approx(104.72)
    assert params.beta == 0.0 and params.z_5 == pytest.approx(-0.32)
    assert params.r_O21 == pytest.approx((-0.05, 0.0, 0.0))
    assert params.r_O22 == pytest.approx((0.05, 0.0, 0.0))
    assert params.as_vector().shape == (52,)
    # Bearing friction on, no material on the deck.
    assert params.bearing_friction_torque > 0 and params.bearing_viscous_friction > 0
    assert params.material_mass == 0.0 and params.material_damping == 0.0
    # The faults default to the paper's healthy machine.
    assert params.spring_stiffness_factors == (1.0,) * 4 and params.spring_damping_factors == (1.0,) * 4
    assert params.unbalance_factors == (1.0, 1.0) and params.gear_phase_error == 0.0


def _write(tmp_path, values):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(values))
    return path


@pytest.mark.parametrize(
    ("change", "field", "message"),
    [
        ({"kx": 1.0}, "kx", "did you mean 'k_x'"),
        ({"M": -1.0}, "M", "must be > 0 kg"),
        ({"J_zd": 0.0}, "J_zd", "must be > 0"),
        ({"k_y": -5.0}, "k_y", "must be >= 0 N/m"),
        ({"b_z5": -0.1}, "b_z5", "must be >= 0 N s/m"),
        ({"y_d": -0.001}, "y_d", "must be >= 0 m"),
        ({"g": math.nan}, "g", "must be >= 0"),
        ({"omega": math.inf}, "omega", "must be > 0 rad/s"),
        ({"beta": 4.0}, "beta", "must be in [-3.14159, 3.14159] rad"),
        ({"M_d": "heavy"}, "M_d", "must be a number"),
        ({"r_O21": [0.0, 0.0]}, "r_O21", "vector of 3"),
        ({"r_O22": [0.0, "a", 0.0]}, "r_O22", "component 1"),
        ({"J_z1": 10.0}, "J_z1", "rigid body"),
        ({"spring_stiffness_factors": [1.0, 1.0, -0.4, 1.0]}, "spring_stiffness_factors",
         "component 2 must be >= 0 (got -0.4)"),
        ({"spring_stiffness_factors": [1.0, 1.0, 0.6]}, "spring_stiffness_factors",
         "must be a vector of 4 values, got 3 values"),
        ({"spring_damping_factors": [1.0, math.inf, 1.0, 1.0]}, "spring_damping_factors",
         "component 1 must be >= 0"),
        ({"unbalance_factors": [1.0, 0.8, 1.0]}, "unbalance_factors", "must be a vector of 2 values"),
        ({"unbalance_factors": [math.nan, 1.0]}, "unbalance_factors", "component 0 must be >= 0"),
        ({"unbalance_factors": 1.0}, "unbalance_factors", "must be a vector of 2 values"),
        ({"gear_phase_error": 3.5}, "gear_phase_error", "must be in [-3.14159, 3.14159] rad"),
        ({"gear_phase_error": math.inf}, "gear_phase_error", "must be in [-3.14159, 3.14159] rad"),
        ({"y_d": 0.05}, "y_d", "below half the shaft spacing |r_O22 - r_O21| / 2 = 0.05 m"),
        ({"y_d": 7.19e16}, "y_d", "or the eccentric masses collide"),
        ({"unbalance_factors": [1.0, 9.0]}, "unbalance_factors", "(0.0513 m) must be below half"),
        ({"r_O22": [-0.05, 0.0, 0.0]}, "y_d", "|r_O22 - r_O21| / 2 = 0 m"),
    ],
)
def test_bad_value_names_field_and_rule(tmp_path, paper_params, change, field, message):
    values = paper_params.as_dict() | change
    with pytest.raises(ParameterError, match=re.escape(message)) as error:
        load_params(_write(tmp_path, values))
    assert error.value.field == field
    assert str(error.value).startswith(f"{field}: ")
    assert "\n" not in str(error.value)


def test_missing_key(tmp_path, paper_params):
    values = paper_params.as_dict()
    del values["T_s"]
    with pytest.raises(ParameterError, match="T_s: missing"):
        load_params(_write(tmp_path, values))


@pytest.mark.parametrize(
    ("text", "message"),
    [("M: [1", "not valid YAML"), ("- 1\n- 2\n", "must be a mapping")],
)
def test_malformed_file(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message):
        load_params(path)


def test_unreadable_file(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_params(tmp_path / "absent.yaml")


@pytest.mark.parametrize(
    ("text", "expected"),
    [("k_x=1e5", ("k_x", 1e5)), ("r_O21=-0.05,0,0.01", ("r_O21", [-0.05, 0.0, 0.01])),
     (" y_d = 0.019", ("y_d", 0.019)),
     ("spring_stiffness_factors=1,1,0.6,1", ("spring_stiffness_factors", [1.0, 1.0, 0.6, 1.0])),
     ("unbalance_factors=1,0.8", ("unbalance_factors", [1.0, 0.8])),
     ("gear_phase_error=0.1", ("gear_phase_error", 0.1))],
)
def test_parse_assignment(text, expected):
    assert parse_assignment(text) == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [("k_x", "expected KEY=VALUE"), ("k_x=stiff", "not a number"), ("k_xx=1", "did you mean 'k_x'"),
     ("y_d=1,2", "takes one number")],
)
def test_bad_assignment(text, message):
    with pytest.raises(ParameterError, match=message):
        parse_assignment(text)


def test_replace_validates(paper_params):
    assert paper_params.replace(y_d=0.019).y_d == 0.019
    with pytest.raises(ParameterError, match="k_x: must be >= 0"):
        paper_params.replace(k_x=-1.0)
