"""Small numeric helpers shared by the estimators and the checks."""

from __future__ import annotations

import threading

import numpy as np


def median(a, axis: int | None = None):
    """``np.median(a, axis=axis)``, the same numbers (the same partition, the mean of the same one or
    two middle values, NaN where a NaN was among them), without np.median's test for masked arrays:
    its first call imports numpy.ma, about 8 ms of every command that takes a median.  ``a``: a
    non-empty array of numbers; ``axis``: None (all of it) or one axis."""
    a = np.asarray(a)
    if a.size == 0 or a.dtype.kind not in "biuf":
        return np.median(a, axis=axis)
    if axis is None:
        a, axis = a.ravel(), 0
    sz = a.shape[axis]
    kth = [sz // 2 - 1, sz // 2] if sz % 2 == 0 else [(sz - 1) // 2]
    inexact = a.dtype.kind == "f"
    if inexact:
        kth.append(-1)                      # the largest last: a NaN, if any, is there
    part = np.partition(a, kth, axis=axis)
    index = part.shape[axis] // 2
    sel = [slice(None)] * part.ndim
    sel[axis] = slice(index, index + 1) if part.shape[axis] % 2 == 1 else slice(index - 1, index + 1)
    out = np.mean(part[tuple(sel)], axis=axis)
    if inexact:
        last = part.take(-1, axis=axis)
        nan = np.isnan(last)
        if nan.any():
            if isinstance(out, np.generic):
                return last
            np.copyto(out, last, where=nan)
    return out


__all__ = ["median"]


#: the thread-count functions of the OpenBLAS builds numpy and scipy ship (set, get), by symbol name
_OPENBLAS_SYMBOLS = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                     ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
                     ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
                     ("openblas_set_num_threads", "openblas_get_num_threads"))


_CONTROLS: dict = {}            # (numpy imported, scipy.linalg imported) -> _scan_openblas()


def _openblas_controls() -> list:
    """(set, get) of every OpenBLAS library loaded in this process (Linux: from /proc/self/maps; elsewhere
    none found, and :func:`single_threaded_blas` does nothing).  Looked up once for each state of numpy
    and scipy.linalg being imported (the two that bring an OpenBLAS): reading the map and opening the
    libraries costs about 3 ms."""
    import sys

    key = ("numpy" in sys.modules, "scipy.linalg" in sys.modules)
    if key not in _CONTROLS:
        _CONTROLS[key] = _scan_openblas()
    return _CONTROLS[key]


def _scan_openblas() -> list:
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            paths = {parts[5].strip() for parts in (line.split(None, 5) for line in f) if len(parts) == 6}
    except OSError:
        return []
    out = []
    for path in sorted(p for p in paths if "openblas" in p.rsplit("/", 1)[-1].lower() and ".so" in p):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _OPENBLAS_SYMBOLS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, setter.restype, getter.restype = [ctypes.c_int], None, ctypes.c_int
                out.append((setter, getter))
                break
    return out


_BLAS_LOCK = threading.Lock()
_BLAS_DEPTH = 0                 # blocks entered and not yet left, in every thread
_BLAS_SAVED: list = []          # (set, get, count) of each OpenBLAS when a block first saw it


def _address(fn) -> int:
    """The address of a ctypes function: the same library's setter from two scans of the process's libraries
    (:func:`_openblas_controls` scans again once scipy.linalg is imported) is two Python objects at one address."""
    import ctypes

    return int(ctypes.cast(fn, ctypes.c_void_p).value or 0)


def _take_new_libraries() -> None:
    """Under the lock, inside a block: every OpenBLAS loaded and not yet saved, its count saved and set to one
    (a library known by its setter's address: saved again, it would be restored to the one thread set here)."""
    seen = {_address(s) for s, _, _ in _BLAS_SAVED}
    for s, g in _openblas_controls():
        if _address(s) not in seen:
            _BLAS_SAVED.append((s, g, g()))
            s(1)


class single_threaded_blas:
    """``with single_threaded_blas():`` OpenBLAS on one thread inside, the counts as they were after.

    The robot-error field's evidence factors a few dozen matrices of a few hundred rows: OpenBLAS's
    threads cost more than they give there, and on a machine whose other cores are busy (another
    process, the recording worker) they wait on each other: ``rwhe calibrate --robot-errors auto`` of
    30 captures took 2.3-5.6 s with two threads beside a busy core, 0.89-1.04 s with one (docs/benchmarks.md,
    "The orientation in the kernel, the joint noise before the kinematic choice, the field's BLAS threads").
    A no-op where no OpenBLAS is found.

    The counts are the process's: blocks entered from several threads share one, each library's count saved
    when a block first sees it and restored at the last exit.  A library loaded inside a block (scipy's,
    which the field's solve imports only where the field is taken) is taken at the next entry or by
    :func:`single_thread_new_blas`."""

    def __enter__(self):
        global _BLAS_DEPTH
        with _BLAS_LOCK:
            _take_new_libraries()
            _BLAS_DEPTH += 1
        return self

    def __exit__(self, *exc):
        global _BLAS_DEPTH, _BLAS_SAVED
        with _BLAS_LOCK:
            _BLAS_DEPTH -= 1
            if _BLAS_DEPTH == 0:
                for s, _, n in _BLAS_SAVED:
                    s(n)
                _BLAS_SAVED = []
        return False


def single_thread_new_blas() -> None:
    """Inside a :class:`single_threaded_blas` block: the OpenBLAS libraries loaded since it was entered on one
    thread too (their counts restored at its exit); outside one, nothing."""
    with _BLAS_LOCK:
        if _BLAS_DEPTH > 0:
            _take_new_libraries()


__all__ += ["single_thread_new_blas", "single_threaded_blas"]
