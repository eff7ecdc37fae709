"""The ahead-of-time compiled kernels (vibsep_core.native) against numba's, and their staleness check.

``vibsep simulate --out`` runs in a fresh interpreter on the compiled kernels (the test checks that
it never imports numba); the same run here on numba's kernels (the reference) must give the same
trajectory to rounding: per coordinate group (translations, frame angles, shaft angles and their
rates) within 1e-12 of the group's largest value with the fixed step, 1e-10 (the integrator's
rtol) with the adaptive one, for both variants, both drives and both integrators.
``launch_scripts/setup_env.sh`` builds the extension; these tests fail without it.
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import integrate, native
from vibsep_core.params import load_params

RUN_S = 8.0
#: Relative to the largest value of each coordinate group over the run. The adaptive integrator's
#: steps follow its error estimate, which rounding moves: its runs agree to about its own
#: tolerance (rtol 1e-10) instead.
RELATIVE = {"fixed": 1e-12, "adaptive": 1e-10}

RUN_CLI = """
import json, sys
from vibsep_core import cli, lazy_numba
status = cli.main(sys.argv[1:])
print(json.dumps({"status": status, "numba": "numba" in sys.modules or lazy_numba.numba_imported()}))
"""


def _groups(n_dof):
    return [slice(0, 3), slice(3, 6), slice(6, n_dof)]


@pytest.mark.parametrize("method", ["fixed", "adaptive"])
@pytest.mark.parametrize("drive", ["geared", "self_synchronised"])
@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_compiled_run_is_numbas_to_rounding(tmp_path, variant, drive, method):
    assert native.load(), "the extension is not built or stale: run bash launch_scripts/setup_env.sh"
    out = tmp_path / "run.npz"
    result = subprocess.run(
        [sys.executable, "-c", RUN_CLI, "simulate", "--duration", str(RUN_S), "--model", variant,
         "--method", method, "--set", f"drive={drive}", "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=True)
    report = json.loads(result.stdout.splitlines()[-1])
    assert report == {"status": 0, "numba": False}
    compiled = integrate.Trajectory.load(out)
    reference = integrate.simulate(load_params().replace(drive=drive), RUN_S, variant=variant, method=method)
    assert_allclose(compiled.t, reference.t, rtol=0, atol=0)
    for name in ("q", "qd"):
        ours, theirs = getattr(compiled, name), getattr(reference, name)
        for group in _groups(theirs.shape[1]):
            scale = np.max(np.abs(theirs[:, group]))
            print(f"{variant} {drive} {method} {name}[{group.start}:{group.stop}]: largest difference "
                  f"{np.max(np.abs(ours[:, group] - theirs[:, group])) / scale:.2e} of the largest value")
            assert_allclose(ours[:, group], theirs[:, group], rtol=0, atol=RELATIVE[method] * scale,
                            err_msg=f"{name}[{group.start}:{group.stop}]")
    assert_allclose(compiled.torque, reference.torque, rtol=0, atol=RELATIVE[method] * np.max(np.abs(reference.torque)))


def test_a_changed_source_makes_the_extension_stale(tmp_path, monkeypatch):
    assert native.load()
    stamp = json.loads(native.STAMP.read_text())
    copy = tmp_path / "sources.json"
    copy.write_text(json.dumps({**stamp, "hash": "0" * 64}))
    monkeypatch.setattr(native, "STAMP", copy)
    assert native.load() == {}
    copy.write_text(json.dumps(stamp))
    assert set(native.load()) == set(native.EXPORTED)
