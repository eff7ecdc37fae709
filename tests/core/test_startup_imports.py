"""What the ``vibsep`` command imports: heavy packages only on the paths that use them.

Start-up time is measured in launch_scripts/bench/bench_startup.py; here each path runs in a fresh
interpreter and the test checks ``sys.modules`` afterwards, which no machine load can change.
"""

import json
import os
import subprocess
import sys

import pytest

from vibsep_core.cli import EXIT_BROKEN_PIPE

#: Drawing and symbolic packages: never on the paths below.
NEVER = ("sympy", "matplotlib")

REPORT_MODULES = """
import json, sys
from vibsep_core import cli
status = cli.main(sys.argv[2:]) if len(sys.argv) > 2 else 0
with open(sys.argv[1], "w") as stream:
    json.dump({"status": status, "modules": sorted(sys.modules)}, stream)
"""


def modules_after(tmp_path, *cli_args: str) -> set[str]:
    """Modules loaded by a fresh interpreter that imports ``vibsep_core.cli`` and runs ``cli_args``."""
    report = tmp_path / "modules.json"
    subprocess.run([sys.executable, "-c", REPORT_MODULES, str(report), *cli_args], check=True,
                   stdout=subprocess.DEVNULL, timeout=300)
    result = json.loads(report.read_text())
    assert result["status"] == 0
    return set(result["modules"])


def loaded(modules: set[str], package: str) -> list[str]:
    return sorted(name for name in modules if name == package or name.startswith(package + "."))


@pytest.mark.parametrize(("cli_args", "absent", "present"), [
    # The parser alone: no numerics at all, so that --help and usage errors answer at once.
    ((), (*NEVER, "numpy", "numba", "scipy", "yaml", "tqdm"), ("argparse",)),
    (("modes", "--json"), (*NEVER, "scipy.interpolate", "tqdm"), ("numba",)),
    # simulate's JSON report needs scipy.interpolate (whole-revolution resampling), not a progress
    # bar; that the lazy import shows up also shows that the check can see one. Its kernels are
    # the ahead-of-time compiled ones (vibsep_core.native, built by setup_env.sh): no numba.
    (("simulate", "--duration", "1", "--json", "--no-progress"), (*NEVER, "tqdm", "numba", "llvmlite"),
     ("scipy.interpolate", "vibsep_core.native")),
    # The text report prints no harmonics: neither numba nor scipy.
    (("simulate", "--duration", "8"), (*NEVER, "tqdm", "numba", "llvmlite", "scipy"), ("_vibsep_native",)),
    (("simulate", "--duration", "8", "--method", "adaptive", "--set", "drive=self_synchronised"),
     (*NEVER, "numba", "scipy"), ("_vibsep_native",)),
])
def test_cli_path_imports_only_what_it_uses(tmp_path, cli_args, absent, present):
    modules = modules_after(tmp_path, *cli_args)
    assert {package: loaded(modules, package) for package in absent} == {package: [] for package in absent}
    assert set(present) <= modules


@pytest.mark.parametrize("cli_args", [("modes", "--json"), ("simulate", "--duration", "1", "--json")])
def test_closed_stdout_ends_quietly(cli_args):
    """``vibsep ... | head`` with the reader gone: exit 141 (128 + SIGPIPE), nothing on stderr."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # no reader from the start: the first write fails, whatever the timing
    try:
        result = subprocess.run([sys.executable, "-m", "vibsep_core.cli", *cli_args], stdout=write_end,
                                stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write_end)
    assert (result.returncode, result.stderr) == (EXIT_BROKEN_PIPE, "")
