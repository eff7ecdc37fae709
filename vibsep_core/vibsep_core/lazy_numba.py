"""``numba.njit`` with numba imported at the first call of a kernel, not at the import of a module.

Importing numba and loading its target costs a process about half a second (AMD EPYC and Intel
Xeon alike, see ``launch_scripts/bench/RESULTS.md``), more than a short ``vibsep simulate``
computes. The core's modules import this module as ``numba`` (``from . import lazy_numba as
numba``) and decorate their kernels with ``@numba.njit(...)`` as before; each kernel is then a
:class:`Kernel` that stands for the numba dispatcher until it is first called. The first call of
any kernel imports numba and makes every kernel's dispatcher at once, puts the dispatchers in
place of the kernels in the globals of every ``vibsep_*`` module (a kernel compiled later sees
the dispatchers of the kernels it calls, as with plain numba), and calls it. From then on
``njit`` is numba's own.

With :func:`use_native` (the command line does it when :mod:`vibsep_core.native`'s
ahead-of-time compiled kernels are built and current) a call from Python of a kernel that is
among them runs the compiled function instead, and numba is imported only if a kernel that is
not among them is called.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_lock = threading.RLock()
_kernels: list[Kernel] = []
_numba: Any = None  # the numba module once imported
_native: Mapping[str, Callable[..., Any]] = {}


class Kernel:
    """A function decorated with :func:`njit` before numba was imported.

    Calling it calls its ahead-of-time compiled twin (after :func:`use_native`) or, importing
    numba first if needed, its numba dispatcher. Any other attribute is the dispatcher's.
    """

    def __init__(self, py_func: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func = py_func
        self.options = options
        self.key = f"{py_func.__module__}.{py_func.__qualname__}"
        self.dispatcher: Any = None
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__module__ = py_func.__module__
        self.__doc__ = py_func.__doc__
        self.__wrapped__ = py_func

    def __call__(self, *args: Any) -> Any:
        dispatcher = self.dispatcher
        if dispatcher is None:
            native = _native.get(self.key)
            if native is not None:
                try:
                    return native(*args)
                except TypeError:  # arguments of another type or layout than compiled for
                    pass
            dispatcher = resolve(self)
        return dispatcher(*args)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):  # protocols (pickle, copy) and a half-made instance: not the dispatcher's
            raise AttributeError(name)
        return getattr(resolve(self), name)

    def __repr__(self) -> str:
        return f"<lazy numba kernel {self.key}>"

    def __reduce__(self) -> tuple[Callable[[str, str], Any], tuple[str, str]]:
        """Pickled by name, as numba's dispatchers are: unpickled as what the module holds then."""
        return _by_name, (self.__module__, self.__qualname__)


def _by_name(module: str, qualname: str) -> Any:
    """The module's attribute ``qualname`` (a kernel or, once numba is imported, its dispatcher)."""
    import importlib

    return getattr(importlib.import_module(module), qualname)


def njit(**options: Any) -> Callable[[F], F]:
    """``numba.njit(**options)``: a :class:`Kernel` until numba is imported, then numba's dispatcher."""
    def decorate(function: F) -> F:
        with _lock:
            if _numba is not None:
                return _numba.njit(**options)(function)  # type: ignore[no-any-return]
            kernel = Kernel(function, options)
            _kernels.append(kernel)
            return kernel  # type: ignore[return-value]  # calls as the function does
    return decorate


def resolve(kernel: Kernel) -> Any:
    """The numba dispatcher of ``kernel``; the first call imports numba and makes every kernel's."""
    with _lock:
        if kernel.dispatcher is None:
            _import_numba()
        return kernel.dispatcher


def _import_numba() -> None:
    global _numba
    import numba

    _numba = numba
    for kernel in _kernels:
        kernel.dispatcher = numba.njit(**kernel.options)(kernel.py_func)
    by_kernel = {id(kernel): kernel.dispatcher for kernel in _kernels}
    for name, module in list(sys.modules.items()):
        if not name.startswith("vibsep_") or module is None:
            continue
        namespace = vars(module)
        for attribute, value in list(namespace.items()):
            if isinstance(value, Kernel):
                namespace[attribute] = by_kernel[id(value)]


def numba_imported() -> bool:
    """Whether a kernel call has imported numba in this process."""
    return _numba is not None


def use_native(functions: Mapping[str, Callable[..., Any]]) -> None:
    """Run the kernels named in ``functions`` (``module.qualname`` -> compiled function) from Python
    calls by those functions, while numba is not imported; an empty mapping: numba for every kernel."""
    global _native
    _native = dict(functions)
