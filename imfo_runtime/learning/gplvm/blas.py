"""Scoped control of scipy's OpenBLAS thread count (which jaxlib's CPU LAPACK kernels call into).

Measured here (2 cores): the VJP of a 100 x 100 Cholesky inside a jitted function takes 16 ms with
OpenBLAS's default two threads and 0.5 ms with one, and the sparse GPLVM's value-and-grad drops
from 110 ms to 10 ms: XLA already runs on both cores, and OpenBLAS's own worker threads fight its
pool for them on every small call. The exact objective's N x N factorisation on the host, by
contrast, wants every core. `blas_threads(n)` sets the count for a block and restores it after;
where scipy's OpenBLAS cannot be found (another BLAS), it does nothing.

The count is one per process, so two threads' scopes would overwrite each other's (and a scope
that ends restores whatever the other had set). Code that runs work in several threads pins the
count for the whole of it (`pinned_blas_threads`): scopes inside are then no-ops, and every
item runs with the same count whether it ran alone or beside another.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import threading
from collections.abc import Iterator
from functools import cache

__all__ = ["all_cores", "blas_threads", "pinned_blas_threads"]

_PIN_LOCK = threading.Lock()
_pins = [0]  # open pinned_blas_threads scopes (any thread)


def _loaded_openblas(*, numpy_copy: bool) -> ctypes.CDLL | None:
    """An OpenBLAS this process has loaded, its thread getter and setter typed: scipy's
    (``libscipy_openblas``), or numpy's own copy (``libscipy_openblas64_``, symbols suffixed
    ``64_``); None where none is loaded (or not on Linux)."""
    suffix = "64_" if numpy_copy else ""
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = {line.split()[-1] for line in maps if "libscipy_openblas" in line}
    except OSError:
        return None
    for path in sorted(paths):
        if ("openblas64" in os.path.basename(path)) != numpy_copy:
            continue  # the other copy (jaxlib's LAPACK goes through scipy's)
        try:
            library = ctypes.CDLL(path)
            getattr(library, f"scipy_openblas_get_num_threads{suffix}").restype = ctypes.c_int
            getattr(library, f"scipy_openblas_set_num_threads{suffix}").argtypes = [ctypes.c_int]
        except (OSError, AttributeError):
            continue
        return library
    return None


@cache
def _openblas() -> ctypes.CDLL | None:
    """scipy's OpenBLAS, which jaxlib's LAPACK calls into."""
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)

    return _loaded_openblas(numpy_copy=False)


@cache
def _numpy_openblas() -> ctypes.CDLL | None:
    """numpy's own OpenBLAS (``libscipy_openblas64_``), which numpy's ``@`` calls into."""
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)

    return _loaded_openblas(numpy_copy=True)


def all_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def blas_threads(count: int) -> Iterator[None]:
    """Run the block with scipy's OpenBLAS limited to `count` threads."""
    library = _openblas()
    with _PIN_LOCK:
        pinned = _pins[0] > 0
        if library is not None and not pinned:
            previous = library.scipy_openblas_get_num_threads()
            library.scipy_openblas_set_num_threads(count)
    if library is None or pinned:
        yield
        return
    try:
        yield
    finally:
        with _PIN_LOCK:
            library.scipy_openblas_set_num_threads(previous)


@contextlib.contextmanager
def pinned_blas_threads(count: int) -> Iterator[None]:
    """Hold scipy's (and numpy's) OpenBLAS at `count` threads for the block, in every thread: each
    `blas_threads` scope opened meanwhile (by this or another thread) changes nothing."""
    library, numpy_library = _openblas(), _numpy_openblas()
    with _PIN_LOCK:
        outermost = _pins[0] == 0
        if library is not None and outermost:
            previous = library.scipy_openblas_get_num_threads()
            library.scipy_openblas_set_num_threads(count)
        # numpy's copy too: its products (the sector layout's decoder, distances) split their
        # work by the threads free at the call, so two evaluation threads moved the last bits
        if numpy_library is not None and outermost:
            numpy_previous = numpy_library.scipy_openblas_get_num_threads64_()
            numpy_library.scipy_openblas_set_num_threads64_(count)
        _pins[0] += 1
    try:
        yield
    finally:
        with _PIN_LOCK:
            _pins[0] -= 1
            if library is not None and outermost:
                library.scipy_openblas_set_num_threads(previous)
            if numpy_library is not None and outermost:
                numpy_library.scipy_openblas_set_num_threads64_(numpy_previous)
