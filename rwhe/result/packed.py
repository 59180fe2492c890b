"""Large symmetric matrices in result files: the lower triangle's float64 numbers, base64.

The robot-error field's joint covariance of (X, Z, W) is ``(12 + 6M)^2`` numbers (M up to the captures
less one); written as JSON lists it made the demo's result file 4 MB and a 200-capture one about 30 MB.
Written as ``{"packed": "lower float64 base64", "n": n, "data": "..."}`` (the row-major lower triangle,
little-endian IEEE doubles, so every number is kept to the bit) it is 0.28 of that.  Readers take both
forms: files written before keep their lists.
"""

from __future__ import annotations

import base64
import binascii

import numpy as np

from rwhe.errors import InputError

PACKED = "lower float64 base64"


def pack_symmetric(M) -> dict:
    """``M`` (n, n) as the file's packed form (its lower triangle; the upper is taken as its mirror)."""
    M = np.asarray(M, dtype="<f8")
    n = M.shape[0]
    if M.shape != (n, n):
        raise ValueError(f"expected a square matrix, got shape {M.shape}")
    low = M[np.tril_indices(n)]
    return {"packed": PACKED, "n": int(n), "data": base64.b64encode(low.tobytes()).decode("ascii")}


def unpack_symmetric(value, field: str = "covariance") -> np.ndarray | None:
    """The (n, n) matrix of a file's value: None, a list of lists (files before the packed form) or the
    packed form; InputError naming ``field`` where it is neither."""
    if value is None:
        return None
    if isinstance(value, dict):
        n = value.get("n")
        if value.get("packed") != PACKED or not isinstance(n, int) or n < 0 or not isinstance(value.get("data"), str):
            raise InputError(f"expected a packed matrix {{packed: {PACKED!r}, n, data}}, got keys {sorted(value)}",
                             field=field)
        try:
            raw = base64.b64decode(value["data"], validate=True)
        except (binascii.Error, ValueError):
            raise InputError("the packed matrix's data is not base64", field=field) from None
        if len(raw) != 8 * n * (n + 1) // 2:
            raise InputError(f"the packed matrix holds {len(raw)} bytes; n = {n} needs {4 * n * (n + 1)}", field=field)
        M = np.zeros((n, n))
        M[np.tril_indices(n)] = np.frombuffer(raw, dtype="<f8")
        return M + np.tril(M, -1).T
    M = np.asarray(value, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise InputError(f"expected a square matrix, got shape {M.shape}", field=field)
    return M


__all__ = ["PACKED", "pack_symmetric", "unpack_symmetric"]
