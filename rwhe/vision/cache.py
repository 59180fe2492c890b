"""A cache of image detections in the dataset's folder, so that a second run does not detect again.

Entries live in ``.rwhe-cache/detections/`` beside the dataset file (or in
the dataset folder), one small JSON file per image, named by a SHA-256 of
the image file's bytes and of the detector settings (board geometry,
camera, ``min_corners``, accuracy mode, :data:`DETECTOR_VERSION` and the
OpenCV version).  Changing the image, the board or the detector code
therefore misses the cache instead of returning stale corners.  A folder
that cannot be written (no write permission, or marked read-only by its
mode bits, as ``../shared`` is) gives no cache, silently; an entry that
cannot be read back (truncated, edited, another key) is ignored and
rewritten.  ``RWHE_CACHE=0`` in the environment turns the cache off.

Pure Python (no cv2): :mod:`rwhe.vision.detection` passes in what it detects.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

# Bump when rwhe's detection code changes what it returns for the same image and settings.
DETECTOR_VERSION = 4
FORMAT = "rwhe-detection/1"
FOLDER = ".rwhe-cache"


def cache_folder(source: str | os.PathLike | None) -> Path | None:
    """``<dataset folder>/.rwhe-cache/detections`` if it can be used, else None.

    ``source``: the dataset file or folder.  The dataset folder must be
    writable by us and not marked read-only (no write bit set); the cache
    folder is created on first use.
    """
    if source is None or os.environ.get("RWHE_CACHE", "1").strip().lower() in ("0", "off", "no", "false"):
        return None
    p = Path(source)
    folder = p if p.is_dir() else p.parent
    try:
        mode = folder.stat().st_mode
    except OSError:
        return None
    if not (mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)) or not os.access(folder, os.W_OK | os.X_OK):
        return None
    out = folder / FOLDER / "detections"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return out if out.is_dir() and os.access(out, os.W_OK | os.X_OK) else None


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, tuple):
        return list(v)
    return v


def settings_digest(board, camera, min_corners: int, accuracy: str, opencv_version: str) -> str:
    """SHA-256 (hex) of everything besides the image that decides a detection."""
    b = {k: _plain(getattr(board, k, None)) for k in
         ("type", "cols", "rows", "square", "marker", "separation", "dictionary", "legacy", "spacing",
          "asymmetric")}
    cam = None
    if camera is not None:
        cam = {"K": _plain(np.asarray(camera.K, dtype=float)), "dist": _plain(np.asarray(camera.dist, dtype=float)),
               "image_size": _plain(camera.image_size)}
    doc = {"version": DETECTOR_VERSION, "opencv": opencv_version, "board": b, "camera": cam,
           "min_corners": int(min_corners), "accuracy": accuracy}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def entry_key(image_bytes: bytes, settings: str) -> str:
    h = hashlib.sha256(image_bytes)
    h.update(settings.encode())
    return h.hexdigest()


def load(folder: Path, key: str) -> dict | None:
    """The stored detection for ``key``: a dict with found, ids (n,), uv (n, 2),
    n_corners, refined, reason; None when absent or not a valid entry."""
    try:
        with open(folder / f"{key}.json", encoding="utf-8") as f:
            e = json.load(f)
        if not isinstance(e, dict) or e.get("format") != FORMAT or e.get("key") != key:
            return None
        found, refined, reason, n = e["found"], e["refined"], e["reason"], e["n_corners"]
        if not (isinstance(found, bool) and isinstance(refined, bool) and isinstance(reason, str)
                and isinstance(n, int) and not isinstance(n, bool) and n >= 0):
            return None
        ids = uv = None
        if found:
            ids = np.asarray(e["ids"], dtype=np.int64)
            uv = np.asarray(e["uv"], dtype=float)
            if ids.ndim != 1 or uv.shape != (ids.size, 2) or ids.size != n or not np.all(np.isfinite(uv)):
                return None
        return {"found": found, "ids": ids, "uv": uv, "n_corners": n, "refined": refined, "reason": reason}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store(folder: Path, key: str, found: bool, ids, uv, n_corners: int, refined: bool, reason: str) -> None:
    """Write one entry atomically (temporary file and rename); failures are ignored."""
    e = {"format": FORMAT, "key": key, "found": bool(found), "n_corners": int(n_corners),
         "refined": bool(refined), "reason": str(reason),
         "ids": None if ids is None else [int(i) for i in ids],
         "uv": None if uv is None else [[float(a), float(b)] for a, b in np.asarray(uv, dtype=float)]}
    if e["uv"] is not None and not all(math.isfinite(v) for r in e["uv"] for v in r):
        return
    from rwhe.io.atomic import write_atomic

    with contextlib.suppress(OSError):               # no fsync: a lost entry is detected again
        write_atomic(folder / f"{key}.json", json.dumps(e), durable=False)
