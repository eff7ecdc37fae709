"""The repository's lint and architecture rules, as tests: ruff, mypy, and the import-linter contracts.

The contracts (``.importlinter`` at the repository root) write the layers down: the physics core
never imports ROS, computations never import the command line, and neither package has an import
cycle. They are checked against the sources, not the colcon-installed copy of ``vibsep_ros``.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCE_PATHS = (REPO / "vibsep_core", REPO / "ros_ws" / "src" / "vibsep_ros")
TIMEOUT_S = 120


def _run(command: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


def test_ruff_finds_nothing_in_the_repository():
    result = _run([sys.executable, "-m", "ruff", "check", "--no-cache", "."])
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("package", ["vibsep_core", "vibsep_ros"])
def test_mypy_finds_nothing(package):
    """The root ``mypy.ini`` says how strict each package is: strict on vibsep_core, typed bodies
    checked (``check_untyped_defs``) on vibsep_ros."""
    # No cache, as ruff above: the run leaves nothing behind in the tree.
    result = _run([sys.executable, "-m", "mypy", "--config-file", "mypy.ini", "--cache-dir", os.devnull,
                   "-p", package])
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_contracts_are_kept():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, SOURCE_PATHS), env.get("PYTHONPATH", "")])
    lint_imports = Path(sys.executable).with_name("lint-imports")
    result = _run([str(lint_imports), "--no-cache"], env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout, result.stdout
