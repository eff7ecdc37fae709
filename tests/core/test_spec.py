"""The machine's specification: the spec: section of a parameter file, deviations and levels."""

import math

import pytest
import yaml
from numpy.testing import assert_allclose

from vibsep_core import spec
from vibsep_core.names import FIGURE_KEYS
from vibsep_core.params import DEFAULT_PARAMS_PATH, ParameterError, load_params

SECTION = {
    "stroke_mm": {"nominal": 8.0, "warn_pct": 10, "error_pct": 25},
    "acceleration_g": {"nominal": 4.5, "warn_pct": 10, "error_pct": 20},
    "working_angle_deg": {"nominal": 45.0, "warn_abs": 3, "error_abs": 6},
    "speed_rpm": {"nominal": 960, "warn_pct": 2, "error_pct": 5},
    "lateral_mm": {"nominal": 0.0, "warn_abs": 0.5},
}


def params_file_with(tmp_path, section):
    """The shipped parameter file with ``spec: section`` appended."""
    path = tmp_path / "machine.yaml"
    path.write_text(DEFAULT_PARAMS_PATH.read_text(encoding="utf-8") + "\n"
                    + yaml.safe_dump({"spec": section}), encoding="utf-8")
    return path


def test_spec_keys_are_the_figures_the_monitor_reports():
    assert set(spec.SPEC_KEYS) <= {*FIGURE_KEYS, "speed_rpm"}


def test_load_spec_reads_the_section_and_load_params_ignores_it(tmp_path):
    path = params_file_with(tmp_path, SECTION)
    assert load_params(path) == load_params()
    loaded = spec.load_spec(path)
    assert loaded.keys == spec.SPEC_KEYS  # report order, not file order
    stroke = loaded.tolerances[0]
    assert (stroke.nominal, stroke.warn_pct, stroke.error_pct, stroke.warn_abs) == (8.0, 10.0, 25.0, None)
    assert_allclose([stroke.band(spec.Level.WARN), stroke.band(spec.Level.ERROR)], [0.8, 2.0], rtol=1e-12)


def test_a_file_without_a_spec_has_none():
    assert spec.load_spec(None) is None
    assert spec.load_spec(DEFAULT_PARAMS_PATH) is None


# Deviations against hand arithmetic: 100 (value - nominal) / nominal and the bands' levels.
@pytest.mark.parametrize(("key", "value", "percent", "level"), [
    ("stroke_mm", 8.0, 0.0, spec.Level.OK),
    ("stroke_mm", 8.79, 9.875, spec.Level.OK),
    ("stroke_mm", 7.1, -11.25, spec.Level.WARN),
    ("stroke_mm", 10.4, 30.0, spec.Level.ERROR),
    ("acceleration_g", 3.5, -100 / 4.5, spec.Level.ERROR),
    ("working_angle_deg", 47.5, 2.5 / 45 * 100, spec.Level.OK),
    ("working_angle_deg", 41.0, -4 / 45 * 100, spec.Level.WARN),
    ("working_angle_deg", 52.0, 7 / 45 * 100, spec.Level.ERROR),
    ("speed_rpm", 1000.0, 40 / 960 * 100, spec.Level.WARN),
    ("lateral_mm", 0.6, math.nan, spec.Level.WARN),
])
def test_deviation_percent_and_level(key, value, percent, level):
    section = spec.parse_spec(SECTION)
    found = spec.deviations(section, {key: value}, "corner_1")
    assert list(found) == [key]  # the figures not given are left out
    result = found[key]
    assert_allclose(result.deviation_pct, percent, rtol=1e-12, atol=1e-12)
    assert_allclose(result.deviation, value - SECTION[key]["nominal"], rtol=1e-12, atol=1e-12)
    assert result.level == level
    assert result.reason.startswith(f"corner_1 {key} ")
    if level != spec.Level.OK:
        assert f"past {level.name}" in result.reason


def test_undefined_figure_is_a_warn_and_worst_picks_the_highest_level():
    section = spec.parse_spec(SECTION)
    found = spec.deviations(section, {"stroke_mm": 8.0, "working_angle_deg": math.nan, "speed_rpm": 900.0})
    assert found["working_angle_deg"].level == spec.Level.WARN
    assert spec.worst(found).key == "speed_rpm"  # -6.25 %: past ERROR at 5 %
    assert spec.worst({}) is None


@pytest.mark.parametrize(("section", "field", "words"), [
    ([1, 2], "spec", "must be a mapping"),
    ({}, "spec", "must be a mapping"),
    ({"stroke": {"nominal": 8, "warn_pct": 10}}, "spec.stroke", "unknown figure"),
    ({"stroke_mm": 8}, "spec.stroke_mm", "must be a mapping"),
    ({"stroke_mm": {"nominal": 8, "warn": 10}}, "spec.stroke_mm.warn", "unknown key"),
    ({"stroke_mm": {"warn_pct": 10}}, "spec.stroke_mm.nominal", "missing"),
    ({"stroke_mm": {"nominal": -1, "warn_pct": 10}}, "spec.stroke_mm.nominal", "[0, 100] mm"),
    ({"stroke_mm": {"nominal": "8", "warn_pct": 10}}, "spec.stroke_mm.nominal", "must be a number"),
    ({"stroke_mm": {"nominal": True, "warn_pct": 10}}, "spec.stroke_mm.nominal", "must be a number"),
    ({"working_angle_deg": {"nominal": 95, "warn_abs": 3}}, "spec.working_angle_deg.nominal", "[0, 90] deg"),
    ({"stroke_mm": {"nominal": 8, "warn_pct": 0}}, "spec.stroke_mm.warn_pct", "(0, 1000] %"),
    ({"stroke_mm": {"nominal": 8, "error_abs": math.inf}}, "spec.stroke_mm.error_abs", "(0, 100] mm"),
    ({"stroke_mm": {"nominal": 8}}, "spec.stroke_mm", "needs a tolerance"),
    ({"stroke_mm": {"nominal": 8, "warn_pct": 10, "warn_abs": 1}}, "spec.stroke_mm.warn_pct", "not both"),
    ({"lateral_mm": {"nominal": 0, "warn_pct": 10}}, "spec.lateral_mm.warn_pct", "give warn_abs"),
    ({"stroke_mm": {"nominal": 8, "warn_pct": 30, "error_abs": 2}}, "spec.stroke_mm", "must not be wider"),
])
def test_bad_entries_name_the_field_and_the_rule(tmp_path, section, field, words):
    with pytest.raises(ParameterError) as caught:
        spec.load_spec(params_file_with(tmp_path, section))
    assert caught.value.field == field
    assert words in str(caught.value)
    assert "\n" not in str(caught.value)
