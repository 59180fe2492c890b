"""Rigid-motion kernels, written once: inverse, adjoint, skew, SO(3)/SE(3) maps,
rotation angle, point-set alignment, averaging, numerical Jacobians.

Pure numpy, imports nothing heavy; every other module (factors, estimators,
checks, compat, datasets) calls these instead of writing its own.  The
conventions are GTSAM's and DESIGN.md's:

* ``T_a_b`` (4, 4) maps points of frame ``b`` into frame ``a``.
* Tangent vectors are ``xi = [wx, wy, wz, vx, vy, vz]`` (rotation in rad
  first, then translation in m), as ``gtsam.Pose3.Expmap`` / ``Logmap``;
  perturbations act on the right, ``T <- T @ se3_exp(xi)``.
* The adjoint is GTSAM's ``Pose3.AdjointMap`` in that order:
  ``T @ se3_exp(xi) @ inverse(T) = se3_exp(adjoint(T) @ xi)``.

Every function takes stacks where it says so: ``(..., 3)`` in, ``(..., 3, 3)``
out, and so on.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from rwhe.errors import InputError

__all__ = [
    "skew", "make_transform", "inverse", "adjoint", "rotation_angle", "pose_difference",
    "so3_exp", "so3_log", "se3_exp", "se3_log", "numerical_jacobian",
    "project_to_rotation", "kabsch_rotation", "kabsch", "average_transforms",
    "quat_xyzw_to_rotation", "rotation_to_quat_xyzw",
]

_SMALL_ANGLE = 0.02      # rad: below it, series (error < 1e-16) replace the closed forms
_NEAR_PI = 1e-2          # rad: within it of pi, so3_log reads the axis from R + R^T


# --------------------------------------------------------------------------- basics

def skew(v: Any) -> np.ndarray:
    """Cross-product matrices ``[v]x`` (``[v]x @ u = v x u``) of 3-vectors: (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    W = np.zeros(v.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2] = -v[..., 2], v[..., 1]
    W[..., 1, 0], W[..., 1, 2] = v[..., 2], -v[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -v[..., 1], v[..., 0]
    return W


def _vee2(R: np.ndarray) -> np.ndarray:
    """``vee(R - R^T)`` = 2 sin(theta) * axis for a rotation: (..., 3, 3) -> (..., 3)."""
    return np.stack([R[..., 2, 1] - R[..., 1, 2],
                     R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], axis=-1)


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


def make_transform(R: Any, t: Any) -> np.ndarray:
    """Rigid transforms (..., 4, 4) from rotations (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inverse(T: Any) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): ``[R^T, -R^T t; 0, 1]`` (the last row is taken as [0, 0, 0, 1])."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -_mv(Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(T: Any) -> np.ndarray:
    """Adjoint maps (..., 6, 6) of rigid transforms (..., 4, 4), GTSAM's ``Pose3.AdjointMap``.

    Rotation-first tangents ``[w, v]``: ``[[R, 0], [[t]x R, R]]``, so that
    ``T @ se3_exp(xi) = se3_exp(adjoint(T) @ xi) @ T``.
    """
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., 3:, :3] = skew(T[..., :3, 3]) @ R
    return A


def rotation_angle(R: Any) -> np.ndarray | float:
    """Rotation angle in [0, pi] (rad) of a rotation or stack (..., 3, 3).

    ``atan2(|vee(R - R^T)| / 2, (trace - 1) / 2)``: accurate near 0 and near pi,
    where ``arccos`` of the trace is not (its error there is ~1e-8 rad).
    """
    R = np.asarray(R, dtype=float)
    s = 0.5 * np.linalg.norm(_vee2(R), axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    out = np.arctan2(s, c)
    return float(out) if out.ndim == 0 else out


def pose_difference(T_a: Any, T_b: Any) -> tuple[Any, Any]:
    """``(rotation_rad, translation_m)`` between two poses of the same frame pair.

    ``rotation_rad`` is the angle of ``inv(T_a) @ T_b``; ``translation_m`` is
    ``||t_a - t_b||``, the distance between the two origins in the common
    parent frame (equal to the norm of the translation of ``inv(T_a) @ T_b``,
    which is ``R_a^T (t_b - t_a)``).  Works on stacks (..., 4, 4).
    """
    T_a = np.asarray(T_a, dtype=float)
    T_b = np.asarray(T_b, dtype=float)
    R_ab = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    return rotation_angle(R_ab), (float(dt) if np.ndim(dt) == 0 else dt)


# --------------------------------------------------------------------------- Lie maps

def _exp_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sin(t)/t, (1 - cos t)/t^2, (t - sin t)/t^3, with Taylor series below _SMALL_ANGLE."""
    t2 = theta * theta
    small = theta < _SMALL_ANGLE
    ts = np.where(small, 1.0, theta)            # safe divisor
    A = np.where(small, 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)), np.sin(ts) / ts)
    B = np.where(small, 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)),
                 2.0 * (np.sin(0.5 * ts) / ts) ** 2)
    C = np.where(small, 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)),
                 (ts - np.sin(ts)) / ts ** 3)
    return A, B, C


def so3_exp(w: Any) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``w`` (..., 3) in rad (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    A, B, _ = _exp_coefficients(theta)
    W = skew(w)
    return np.eye(3) + A[..., None, None] * W + B[..., None, None] * (W @ W)


def so3_log(R: Any) -> np.ndarray:
    """Rotation vectors (..., 3), angle in [0, pi] rad, of rotations (..., 3, 3).

    Exact inverse of :func:`so3_exp` on rotations; near pi the axis comes from
    the symmetric part ``(R + R^T) / 2 - cos(theta) I = (1 - cos theta) n n^T``
    and its sign from the antisymmetric part, so the result stays accurate up
    to pi itself (where both signs are valid).
    """
    R = np.asarray(R, dtype=float)
    v = _vee2(R)
    theta = np.arctan2(0.5 * np.linalg.norm(v, axis=-1),
                       0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0))
    small = theta < _SMALL_ANGLE
    ts = np.where(small | (theta > np.pi - _NEAR_PI), 1.0, theta)
    t2 = theta * theta
    factor = np.where(small, 0.5 + t2 / 12.0 + 7.0 * t2 * t2 / 720.0 + 31.0 * t2 ** 3 / 30240.0,
                      ts / (2.0 * np.sin(ts)))
    w = factor[..., None] * v
    near_pi = theta > np.pi - _NEAR_PI
    if np.any(near_pi):
        Rp, th, vp = R[near_pi], theta[near_pi], v[near_pi]
        S = 0.5 * (Rp + np.swapaxes(Rp, -1, -2)) - np.cos(th)[:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)
        col = S[np.arange(len(k)), :, k]          # (1 - cos) n n_k
        n = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.where(np.sum(n * vp, axis=-1) < 0, -1.0, 1.0)
        w[near_pi] = (sign * th)[:, None] * n
    return w


def se3_exp(xi: Any) -> np.ndarray:
    """Transforms (..., 4, 4) of tangent vectors ``xi = [w (rad), v (m)]`` (..., 6).

    GTSAM's ``Pose3.Expmap``: ``R = so3_exp(w)``, ``t = V(w) v`` with
    ``V = I + (1 - cos t)/t^2 W + (t - sin t)/t^3 W^2``.
    """
    xi = np.asarray(xi, dtype=float)
    w, v = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    A, B, C = _exp_coefficients(theta)
    W = skew(w)
    W2 = W @ W
    R = np.eye(3) + A[..., None, None] * W + B[..., None, None] * W2
    V = np.eye(3) + B[..., None, None] * W + C[..., None, None] * W2
    return make_transform(R, _mv(V, v))


def se3_log(T: Any) -> np.ndarray:
    """Tangent vectors ``[w (rad), v (m)]`` (..., 6) of transforms (..., 4, 4); GTSAM's ``Pose3.Logmap``."""
    T = np.asarray(T, dtype=float)
    w = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    ts = np.where(small, 1.0, theta)
    t2 = theta * theta
    half = 0.5 * ts                             # D = (1 - (t/2) cot(t/2)) / t^2
    D = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 ** 3 / 1209600.0,
                 (1.0 - half * np.cos(half) / np.sin(half)) / ts ** 2)
    W = skew(w)
    V_inv = np.eye(3) - 0.5 * W + D[..., None, None] * (W @ W)
    return np.concatenate([w, _mv(V_inv, T[..., :3, 3])], axis=-1)


def numerical_jacobian(f: Callable[[np.ndarray], Any], T: Any, eps: float = 1e-6) -> np.ndarray:
    """``d f(T @ se3_exp(xi)) / d xi`` at ``xi = 0`` by central differences, (m, 6).

    The right perturbation of GTSAM's Pose3 (``xi = [w, v]``); ``f`` maps a
    4x4 pose to an (m,) vector.  For checking analytic Jacobians and for
    bounds that must not share code with the factors.
    """
    T = np.asarray(T, dtype=float)
    cols = []
    for a in range(6):
        d = np.zeros(6)
        d[a] = eps
        cols.append((np.asarray(f(T @ se3_exp(d))) - np.asarray(f(T @ se3_exp(-d)))) / (2 * eps))
    return np.stack(cols, axis=1)


# --------------------------------------------------------------------------- fitting

def project_to_rotation(M: Any) -> np.ndarray:
    """Nearest rotation(s) in the Frobenius norm to ``M`` (..., 3, 3), via SVD."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def kabsch_rotation(P: Any, Q: Any) -> np.ndarray:
    """The rotation (3, 3) minimising ``sum_i |R p_i - q_i|^2`` over rows of ``P``, ``Q`` (n, 3).

    No centring: for direction sets (rotation axes, unit vectors) as they are;
    :func:`kabsch` centres point sets first.  SVD of ``P^T Q`` with the
    determinant fixed to +1 (a reflection is never returned).
    """
    U, _, Vt = np.linalg.svd(np.asarray(P, dtype=float).T @ np.asarray(Q, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return Vt.T @ D @ U.T


def kabsch(P: Any, Q: Any) -> np.ndarray:
    """Rigid transform (4, 4) ``T`` with ``T @ p_i ~= q_i`` in least squares, point sets (n, 3) (Kabsch)."""
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    R = kabsch_rotation(P - mp, Q - mq)
    return make_transform(R, mq - R @ mp)


def average_transforms(Ts: Any, weights: Any = None) -> np.ndarray:
    """Mean (4, 4) of transforms ``Ts`` (n, 4, 4) of the same frame pair.

    Rotation: chordal L2 mean, the rotation nearest to ``sum w_i R_i``;
    translation: the weighted mean of the ``t_i``.  ``weights`` (n,) must be
    >= 0 with a positive sum; default equal.  Bad shapes or weights raise
    :class:`InputError`.
    """
    Ts = np.asarray(Ts, dtype=float)
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4) or len(Ts) == 0:
        raise InputError(f"expected a stack of transforms of shape (n, 4, 4), got {Ts.shape}")
    w = np.ones(len(Ts)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(Ts),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise InputError(f"weights must be {len(Ts)} finite values >= 0 with a positive sum, "
                         f"got shape {w.shape}")
    w = w / w.sum()
    R = project_to_rotation(np.einsum("n,nij->ij", w, Ts[:, :3, :3]))
    return make_transform(R, w @ Ts[:, :3, 3])


# --------------------------------------------------------------------------- quaternions

def quat_xyzw_to_rotation(q: Any) -> np.ndarray:
    """Rotations (..., 3, 3) of unit Hamilton quaternions (..., 4) ``[x, y, z, w]`` (not checked:
    :func:`rwhe.poses.quat_to_matrix` validates and normalises)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    R = np.empty(np.shape(x) + (3, 3))
    R[..., 0, 0] = w * w + x * x - y * y - z * z
    R[..., 1, 1] = w * w - x * x + y * y - z * z
    R[..., 2, 2] = w * w - x * x - y * y + z * z
    R[..., 0, 1] = 2.0 * (x * y - z * w)
    R[..., 1, 0] = 2.0 * (x * y + z * w)
    R[..., 0, 2] = 2.0 * (x * z + y * w)
    R[..., 2, 0] = 2.0 * (x * z - y * w)
    R[..., 1, 2] = 2.0 * (y * z - x * w)
    R[..., 2, 1] = 2.0 * (y * z + x * w)
    return R


def rotation_to_quat_xyzw(R: Any) -> np.ndarray:
    """Unit quaternions (n, 4) ``[x, y, z, w]`` of rotations (n, 3, 3), canonical sign: ``w >= 0``, and
    for ``w == 0`` (half turns) the first non-zero of x, y, z positive.

    Read off the largest of the trace and the three diagonal elements (the well-conditioned one of
    the four ways), then normalised."""
    M = np.asarray(R, dtype=float)
    tr = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    choice = np.argmax(np.stack([M[:, 0, 0], M[:, 1, 1], M[:, 2, 2], tr], axis=1), axis=1)
    q = np.empty((len(M), 4))
    s = choice == 3
    q[s, 0] = M[s, 2, 1] - M[s, 1, 2]
    q[s, 1] = M[s, 0, 2] - M[s, 2, 0]
    q[s, 2] = M[s, 1, 0] - M[s, 0, 1]
    q[s, 3] = 1.0 + tr[s]
    for i in range(3):
        s = choice == i
        j, k = (i + 1) % 3, (i + 2) % 3
        q[s, i] = 1.0 - tr[s] + 2.0 * M[s, i, i]
        q[s, j] = M[s, j, i] + M[s, i, j]
        q[s, k] = M[s, k, i] + M[s, i, k]
        q[s, 3] = M[s, k, j] - M[s, j, k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    first = np.take_along_axis(q[:, :3], np.argmax(q[:, :3] != 0, axis=1)[:, None], axis=1)[:, 0]
    q[(q[:, 3] < 0) | ((q[:, 3] == 0) & (first < 0))] *= -1.0
    return q
