"""vibsep_core.lazy_numba: the core imports without numba; the first kernel call swaps in numba's dispatchers.

Each check runs in a fresh interpreter (numba, once imported, stays), and reports what it saw.
"""

import json
import pickle
import subprocess
import sys

from vibsep_core import integrate, lazy_numba

CHECK = """
import json, sys
from vibsep_core import integrate, model, sensors, lazy_numba
from vibsep_core.params import load_params
seen = {"after_import": "numba" in sys.modules,
        "kernel_before": type(integrate.rk4_run).__name__}
params = load_params()
model.static_equilibrium("exact", params)  # calls model.dynamics: the first kernel call
seen |= {"after_call": "numba" in sys.modules and lazy_numba.numba_imported(),
         "kernels_after": sorted({type(module.__dict__[name]).__name__ for module in (integrate, model, sensors)
                                  for name in ("rk4_run", "state_derivative", "dynamics", "motor_1_torque")
                                  if name in module.__dict__}),
         "same_dispatcher": integrate.state_derivative is model.state_derivative}
print(json.dumps(seen))
"""


def test_numba_is_imported_at_the_first_kernel_call_and_dispatchers_replace_the_kernels():
    result = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300, check=True)
    seen = json.loads(result.stdout.splitlines()[-1])
    assert seen["after_import"] is False
    assert seen["kernel_before"] == "Kernel"
    assert seen["after_call"] is True
    assert seen["kernels_after"] == ["CPUDispatcher"]  # no Kernel left where numba compiles callers
    assert seen["same_dispatcher"] is True


def test_a_kernel_pickles_by_name():
    # A Kernel before numba is imported in this process, numba's dispatcher after: either by name.
    assert isinstance(integrate.rk4_run, lazy_numba.Kernel) != lazy_numba.numba_imported()
    assert pickle.loads(pickle.dumps(integrate.rk4_run)) is integrate.rk4_run
