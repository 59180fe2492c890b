"""The robot's reading error as a smooth field plus independent noise: one factor per capture.

Capture i's true tool pose ``T_i`` (``T_base_tool``) and its reading ``B_i``:
``Log(inv(B_i) @ T_i) = Phi_i @ W + e_i`` with ``e_i ~ N(0, diag(sigmas^2))``
(GTSAM Pose3 local coordinates ``[w (rad), v (m)]``, rotation first).  ``W``
(a GTSAM Vector of 6*M) holds the field's weights, basis function m's six
weights at ``W[6m:6m+6]``; ``Phi_i = kron(phi(x_i)^T, I6)`` (6 x 6M) with
``phi(x_i)`` the M basis values at the capture's pose (see
:mod:`rwhe.estimation.robot_field`).  With ``W = 0`` it is GTSAM's
``PriorFactorPose3(B_i)``.

Residual ``r = S^-1 (Log(inv(B_i) T_i) - Phi_i W)``; Jacobians
``dr/dT_i = S^-1 LogmapDerivative(inv(B_i) T_i)`` (right perturbation
``T_i <- T_i Exp(xi)``) and ``dr/dW = -S^-1 Phi_i``.
"""

from __future__ import annotations

import numpy as np

#: GTSAM key character of the field's weights (one Vector variable, ``w0``)
WEIGHTS_CHAR = "w"
_EYE6 = np.eye(6)


def field_weights_key() -> int:
    """The GTSAM key of the field's weights ``W``."""
    import gtsam
    return gtsam.symbol(WEIGHTS_CHAR, 0)


def field_matrix(phi: np.ndarray) -> np.ndarray:
    """``Phi = kron(phi^T, I6)``, (6, 6M), from the M basis values ``phi`` (the same products as ``np.kron``,
    by broadcasting: a fifth of its time, and it is made per capture)."""
    return (np.asarray(phi, dtype=float)[None, :, None] * _EYE6[:, None, :]).reshape(6, -1)


def field_residual(T: np.ndarray, reading: np.ndarray, W: np.ndarray, phi: np.ndarray, sigmas: np.ndarray,
                   *, jacobians: bool = False, Phi: np.ndarray | None = None, J_W: np.ndarray | None = None):
    """Whitened residual (6,) and, with ``jacobians``, ``(dr/dT (6, 6), dr/dW (6, 6M))``.

    ``T``, ``reading``: 4x4 (metres); ``W``: (6M,); ``phi``: (M,); ``sigmas``: (6,)
    [rx ry rz (rad), tx ty tz (m)] of the independent part; ``Phi``: :func:`field_matrix` of
    ``phi`` where the caller keeps it, ``J_W``: ``dr/dW`` (constant: ``-S^-1 Phi``) likewise.
    """
    import gtsam

    inv_R = reading[:3, :3].T
    D = np.eye(4)
    D[:3, :3] = inv_R @ T[:3, :3]
    D[:3, 3] = inv_R @ (T[:3, 3] - reading[:3, 3])
    P = gtsam.Pose3(D)
    Phi = field_matrix(phi) if Phi is None else Phi
    w = 1.0 / np.asarray(sigmas, dtype=float)
    r = w * (gtsam.Pose3.Logmap(P) - Phi @ W)
    if not jacobians:
        return r
    return r, (w[:, None] * gtsam.Pose3.LogmapDerivative(P), -(w[:, None] * Phi) if J_W is None else J_W)


def field_factor(pose_key: int, weights_key: int, reading: np.ndarray, phi: np.ndarray, sigmas: np.ndarray,
                 *, robust: float | None = None):
    """GTSAM factor on (``T_base_tool_i``, W); see the module docstring."""
    import gtsam

    reading = np.asarray(reading, dtype=float)
    phi = np.asarray(phi, dtype=float)
    sigmas = np.asarray(sigmas, dtype=float)
    Phi = field_matrix(phi)                          # once: every linearisation uses it
    J_W = -(1.0 / sigmas)[:, None] * Phi              # and its Jacobian on W, a constant
    model = gtsam.noiseModel.Unit.Create(6)
    if robust is not None:
        model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(robust), model)

    def error_func(this, values, H):
        T = values.atPose3(pose_key).matrix()
        W = values.atVector(weights_key)
        if H is None:
            return field_residual(T, reading, W, phi, sigmas, Phi=Phi)
        r, (J_T, _) = field_residual(T, reading, W, phi, sigmas, jacobians=True, Phi=Phi, J_W=J_W)
        H[0] = J_T
        H[1] = J_W
        return r

    return gtsam.CustomFactor(model, [pose_key, weights_key], error_func)


__all__ = ["WEIGHTS_CHAR", "field_factor", "field_matrix", "field_residual", "field_weights_key"]
