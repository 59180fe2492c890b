"""Board poses from corners: PnP on OpenCV.

A pose ``T_camera_board`` maps board points (metres, board frame) into the optical frame of the
camera (z forward).
"""

from __future__ import annotations

import hashlib

import cv2
import numpy as np

from rwhe.errors import InputError, RwheError
from rwhe.problem import Board, Camera, Corners, Dataset


class PnPError(RwheError):
    """No board pose could be computed from the corners of one image."""



def _pnp_rms(obj, uv, rvec, tvec, camera) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - uv) ** 2, axis=1))))


#: Poses already computed, by the content of their inputs (:func:`solve_pnp`); at most this many kept.
PNP_MEMO_SIZE = 4096
_memo: dict[bytes, np.ndarray] = {}


def solve_pnp(corners: Corners, board: Board, camera: Camera, *, fast: bool = False) -> np.ndarray:
    """``T_camera_board`` (4, 4), metres, from the corners of one image.

    cv2.solvePnP ITERATIVE, with IPPE (planar boards) and SQPNP as
    alternatives; the valid solution (board in front of the camera) with the
    smallest reprojection RMS wins.  ``fast`` (for initial values that a
    solver refines anyway) takes the first valid of IPPE (planar boards) and
    SQPNP, polished by ``solvePnPRefineLM``.  Raises :class:`PnPError`.

    The same inputs give the same pose, so each is computed once per process: a command that
    checks the conventions and then solves (``rwhe calibrate``) ran the same PnP twice.  The memo
    is keyed by a digest of everything the pose depends on (board points, pixels, K, distortion,
    ``fast``) and returns a copy.
    """
    n = len(corners)
    if n < 4:
        raise PnPError(f"PnP needs at least 4 corners, got {n}")
    obj = board.lookup(corners.ids).astype(np.float64)
    uv = corners.uv.astype(np.float64)
    h = hashlib.blake2b(digest_size=20)
    for a in (obj, uv, np.asarray(camera.K, dtype=np.float64), np.asarray(camera.dist, dtype=np.float64)):
        h.update(np.ascontiguousarray(a).tobytes())
        h.update(repr(a.shape).encode())
    key = h.digest() + (b"f" if fast else b"a")
    if key in _memo:
        return _memo[key].copy()
    T = _solve_pnp(obj, uv, camera, n, fast)
    if len(_memo) >= PNP_MEMO_SIZE:
        _memo.clear()
    _memo[key] = T
    return T.copy()


def clear_pnp_memo() -> None:
    """Forget the poses :func:`solve_pnp` remembers (for timing it, or to free the memory)."""
    _memo.clear()


def _planar(obj: np.ndarray) -> bool:
    """Whether the points ``obj`` (n, 3) lie in a plane (smallest singular value of the centred points
    below 1e-9 m).  Points all at one height, a flat board in its own frame, are: their centred heights
    are zero to a few ulp, far below the limit, so the SVD is not needed for them."""
    z = obj[:, 2]
    if z.max() == z.min():
        return True
    return bool(np.linalg.svd(obj - obj.mean(axis=0), compute_uv=False)[-1] < 1e-9)


def _solve_pnp(obj: np.ndarray, uv: np.ndarray, camera: Camera, n: int, fast: bool) -> np.ndarray:
    planar = _planar(obj)
    if not planar and n < 6:
        raise PnPError(f"PnP on a non-planar board needs at least 6 points, got {n}")
    methods = [cv2.SOLVEPNP_ITERATIVE] + ([cv2.SOLVEPNP_IPPE] if planar else []) + [cv2.SOLVEPNP_SQPNP]
    if fast:
        methods = ([cv2.SOLVEPNP_IPPE] if planar else []) + [cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE]
    best, best_rms = None, np.inf
    for method in methods:
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, uv, camera.K, camera.dist, flags=method)
        except cv2.error:
            continue
        if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            continue
        R, _ = cv2.Rodrigues(rvec)
        if np.any(obj @ R[2] + tvec[2] <= 0):      # a point behind the camera (its depth: row z of R p + t)
            continue
        if fast:
            # polish to the reprojection minimum: cheap, and the pose errors use it
            rvec, tvec = cv2.solvePnPRefineLM(obj, uv, camera.K, camera.dist, rvec, tvec)
            best = (cv2.Rodrigues(rvec)[0], tvec.reshape(3))
            break
        rms = _pnp_rms(obj, uv, rvec, tvec, camera)
        if rms < best_rms:
            best, best_rms = (R, tvec.reshape(3)), rms
    if best is None:
        raise PnPError(f"PnP found no pose with the board in front of the camera ({n} corners)")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = best
    return T


def pnp_poses(dataset: Dataset) -> np.ndarray:
    """``T_camera_board`` of every capture (n, 4, 4), metres.

    PnP on the corners; a capture's ``board_pose`` where it has no corners.
    """
    out = np.empty((len(dataset.captures), 4, 4))
    for i, cap in enumerate(dataset.captures):
        if cap.corners is not None:
            if dataset.camera is None or dataset.board is None:
                raise InputError("PnP needs the camera and the board", file=dataset.source, field="camera")
            try:
                out[i] = solve_pnp(cap.corners, dataset.board, dataset.camera)
            except PnPError as e:
                raise PnPError(f"capture {i}: {e}") from None
        elif cap.board_pose is not None:
            out[i] = cap.board_pose
        else:
            raise InputError("no corners and no board pose", file=dataset.source, capture=i, field="corners")
    return out
