"""One BLAS thread for the small dense algebra of the fits.

The identification and calibration fits solve hundreds of least-squares problems of a few
thousand rows and a dozen columns. OpenBLAS spreads each over its threads, whose spinning workers
then compete with the caller on a shared machine: measured on 2 loaded cores, the identification
of a 30 s passage took 58 s with OpenBLAS's default threads and 2.3 s with one. numpy and scipy
each load their own OpenBLAS; :func:`single_threaded` sets every loaded one to one thread for
the duration of a block and restores it after (what ``threadpoolctl`` does, for OpenBLAS alone).
Elsewhere than Linux, or without OpenBLAS, it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Callable, Iterator
from pathlib import Path

#: (getter, setter) symbol names of the OpenBLAS builds numpy and scipy ship, and of a plain one.
_SYMBOLS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
            ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
            ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
            ("openblas_get_num_threads", "openblas_set_num_threads"))


#: dlopen's RTLD_NOLOAD on Linux (glibc), which the ctypes module does not name.
_RTLD_NOLOAD = 4


def _loaded_openblas() -> list[tuple[Callable[[], int], Callable[[int], None]]]:
    """(get, set) of each OpenBLAS mapped into this process."""
    try:
        maps = Path("/proc/self/maps").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return []
    paths = sorted({line.split(None, 5)[-1] for line in maps.splitlines()
                    if "openblas" in line.rsplit("/", 1)[-1].lower() and "/" in line})
    found = []
    for path in paths:
        try:
            library = ctypes.CDLL(path, mode=_RTLD_NOLOAD)  # the mapped library itself, never a new load
        except OSError:
            continue
        for getter, setter in _SYMBOLS:
            if hasattr(library, getter) and hasattr(library, setter):
                get, put = getattr(library, getter), getattr(library, setter)
                get.restype, put.argtypes = ctypes.c_int, [ctypes.c_int]
                found.append((get, put))
                break
    return found


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Run the block with every loaded OpenBLAS on one thread; restore the counts after."""
    libraries = _loaded_openblas()
    before = [get() for get, _ in libraries]
    for _, put in libraries:
        put(1)
    try:
        yield
    finally:
        for (_, put), count in zip(libraries, before, strict=True):
            put(count)
