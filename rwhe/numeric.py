"""Small numeric helpers shared by the estimators and the checks."""

from __future__ import annotations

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
