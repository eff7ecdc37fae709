"""The shared names, limits and exit codes load without numerics, and the core takes them from there."""

import dataclasses
import subprocess
import sys

import pytest

from vibsep_core import diagnosis, figures, model, names, sensors
from vibsep_core.params import load_params

NUMERICS = ("numpy", "scipy", "numba", "sympy", "matplotlib")

REPORT_NUMERICS = """
import importlib, sys
importlib.import_module(sys.argv[1])
print(" ".join(sorted({name.partition(".")[0] for name in sys.modules} & set(sys.argv[2:]))))
"""


@pytest.mark.parametrize("module", ["vibsep_core.names", "vibsep_core.exit_codes"])
def test_module_imports_no_numerics(module):
    """A fresh interpreter that imports ``module`` has loaded none of :data:`NUMERICS`."""
    result = subprocess.run([sys.executable, "-c", REPORT_NUMERICS, module, *NUMERICS],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [], f"{module} loads {result.stdout.strip()}"


def test_core_uses_the_shared_names():
    params = load_params()
    corners = sensors.corner_positions(params)
    assert corners.shape == (len(names.CORNER_SIGNS), 3)
    for (sign_y, sign_z), (_, y, z) in zip(names.CORNER_SIGNS, corners, strict=True):
        assert (y, z) == (sign_y * params.y_1, sign_z * params.z_1)
    assert sensors.SensorSet.corners(params).names == names.DEFAULT_SENSOR_NAMES
    assert len(names.CORNER_LABELS) == len(names.DEFAULT_SENSOR_NAMES) == len(names.CORNER_SIGNS)
    assert figures.FIGURE_KEYS is names.FIGURE_KEYS
    assert set(names.FIGURE_KEYS) <= {field.name for field in dataclasses.fields(figures.PointFigures)}
    assert model.VARIANTS is names.VARIANTS
    assert model.COORDINATES == names.COORDINATE_NAMES
    assert diagnosis.CORNER_LABELS is names.CORNER_LABELS


def test_health_limits_are_ordered():
    assert 0 < names.SPRING_ERROR < names.SPRING_WARN < 1
    assert 0 < names.UNBALANCE_WARN < 1
