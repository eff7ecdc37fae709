"""The core's kernels compiled ahead of time: a CPython extension that runs without numba.

``python -m vibsep_core.native`` (run by ``launch_scripts/setup_env.sh`` after the numba warm-up)
compiles the kernels of :data:`EXPORTED` with numba's ahead-of-time compiler (``numba.pycc``) from
the same Python functions numba compiles just in time, each for the argument types the warm-up
called it with, into ``__pycache__/vibsep_native/`` next to the modules, together with a hash of
the kernels' source files. The extension needs numpy only; it follows the derivation as the
kernels do (the generated module is one of its sources), and is rebuilt when a source changes.

:func:`load` returns the compiled functions (for :func:`vibsep_core.lazy_numba.use_native`), or an
empty mapping when the extension is missing or older than the sources: numba is then used, with
the same results to rounding (``tests/core/test_native.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.machinery
import importlib.util
import json
import sys
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

#: The kernels called from Python on the way of ``vibsep simulate``: both drives, both variants,
#: both integrators, the equilibrium and the parameter-only terms (``module.qualname``).
EXPORTED = tuple(f"vibsep_core.{name}" for name in (
    "integrate.rk4_run", "integrate.rk4_run_sync", "integrate.dopri5_run", "integrate.dopri5_run_sync",
    "model.dynamics", "model.dynamics_sync",
    *(f"_generated.{kind}_{variant}{drive}" for kind in ("constants", "energy")
      for variant in ("paper", "exact") for drive in ("", "_sync")),
))
MODULE_NAME = "_vibsep_native"
BUILD_DIR = Path(__file__).resolve().parent / "__pycache__" / "vibsep_native"
STAMP = BUILD_DIR / "sources.json"


def _identifier(key: str) -> str:
    """The extension's name of the kernel ``key`` (``vibsep_core.integrate.rk4_run`` -> ``integrate__rk4_run``)."""
    return key.removeprefix("vibsep_core.").replace(".", "__")


def sources_hash(files: list[str]) -> str:
    """sha256 of the contents of ``files`` (paths relative to the package), in that order."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parent
    for name in files:
        digest.update(name.encode() + b"\0" + (package / name).read_bytes() + b"\0")
    return digest.hexdigest()


def _extension_path() -> Path | None:
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = BUILD_DIR / f"{MODULE_NAME}{suffix}"
        if path.is_file():
            return path
    return None


def load() -> Mapping[str, Callable[..., Any]]:
    """``module.qualname`` -> compiled function of every exported kernel; empty if not built or stale."""
    path = _extension_path()
    try:
        stamp = json.loads(STAMP.read_text())
        current = path is not None and stamp["hash"] == sources_hash(stamp["files"])
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    if not current or path is None:
        return {}
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    if spec is None or spec.loader is None:
        return {}
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError:
        return {}
    return {key: getattr(module, _identifier(key)) for key in stamp["exported"] if hasattr(module, _identifier(key))}


def build(verbose: bool = True) -> Path:
    """Compile :data:`EXPORTED` into the extension and write its stamp; returns the extension's path.

    The kernels are first called by :func:`vibsep_core.warmup.warm_kernels` (from numba's disk
    cache when it is warm), which fixes the argument types each is compiled for.
    """
    from numba.core.errors import NumbaPendingDeprecationWarning

    from . import lazy_numba, warmup

    warmup.warm_kernels()
    kernels = {kernel.key: kernel for kernel in lazy_numba._kernels}
    missing = [key for key in EXPORTED if key not in kernels or not kernels[key].dispatcher.signatures]
    if missing:
        raise RuntimeError(f"kernels not found or never called by the warm-up: {', '.join(missing)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        from numba.pycc import CC

        compiler = CC(MODULE_NAME)  # type: ignore[no-untyped-call]  # numba has no type hints
    compiler.output_dir = str(BUILD_DIR)
    compiler.verbose = False
    for key in EXPORTED:
        dispatcher = kernels[key].dispatcher
        arguments = dispatcher.signatures[0]
        result = dispatcher.overloads[arguments].signature.return_type
        compiler.export(_identifier(key), result(*arguments))(kernels[key].py_func)  # type: ignore[no-untyped-call]
    package = Path(__file__).resolve().parent
    files = sorted({str(Path(sys.modules[kernel.py_func.__module__].__file__ or "").resolve().relative_to(package))
                    for kernel in kernels.values()})
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    STAMP.unlink(missing_ok=True)  # a failed build leaves no stamp: load() then gives numba
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        compiler.compile()
    STAMP.write_text(json.dumps({"hash": sources_hash(files), "files": files, "exported": list(EXPORTED)},
                                indent=1))
    path = _extension_path()
    if path is None:
        raise RuntimeError(f"numba.pycc wrote no {MODULE_NAME} extension into {BUILD_DIR}")
    if verbose:
        print(f"vibsep_core.native: {len(EXPORTED)} kernels compiled into {path} in "
              f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return path


def main(argv: list[str] | None = None) -> int:
    """Build the extension (``python -m vibsep_core.native``)."""
    parser = argparse.ArgumentParser(prog="python -m vibsep_core.native", description=__doc__.splitlines()[0])
    parser.add_argument("--if-stale", action="store_true",
                        help="build only if the extension is missing or older than its sources")
    args = parser.parse_args(argv)
    if args.if_stale and load():
        print("vibsep_core.native: the extension is current", file=sys.stderr)
        return 0
    build()
    return 0


if __name__ == "__main__":
    sys.exit(main())
