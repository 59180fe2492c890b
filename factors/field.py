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


class FieldBatch:
    """The field factors of one graph, evaluated together (as :class:`rwhe.factors.reprojection.ReprojectionBatch`
    does the corner factors): a Levenberg-Marquardt step evaluates every capture's factor at the same values,
    and one pass makes every capture's ``inv(B_i) T_i`` and field offset ``Phi_i W`` (``phi @ W`` as an (n, 6)
    product) with the residual's Jacobian on T_i, which the error needs no extra work for; each factor then
    takes its own from its memo.  The numbers are those of :func:`field_residual` up to the rounding of the
    sum ``Phi_i W`` (about 1e-16 relative).  Members share the weights' key and size."""

    def __init__(self):
        self._members: list = []        # (pose key, reading, phi, 1/sigmas, memo)
        self._stacked = None

    def add(self, pose_key: int, reading: np.ndarray, phi: np.ndarray, sigmas: np.ndarray, memo: list) -> None:
        if self._members and len(phi) != len(self._members[0][2]):
            raise ValueError("a field batch holds factors of one basis only")
        self._members.append((pose_key, reading, phi, 1.0 / sigmas, memo))
        self._stacked = None

    def evaluate(self, values, weights_key: int) -> None:
        """Evaluate every member at ``values``; each memo receives ``[key, (residual, dr/dT)]``."""
        import gtsam

        if self._stacked is None:
            B = np.stack([m[1] for m in self._members])
            self._stacked = (np.swapaxes(B[:, :3, :3], 1, 2), B[:, :3, 3], np.stack([m[2] for m in self._members]),
                             np.stack([m[3] for m in self._members]))
        inv_R, t_B, phi, w = self._stacked
        mats = [values.atPose3(m[0]).matrix() for m in self._members]
        W = values.atVector(weights_key)
        T = np.stack(mats)
        D = np.zeros_like(T)
        D[:, :3, :3] = inv_R @ T[:, :3, :3]
        D[:, :3, 3] = np.einsum("nab,nb->na", inv_R, T[:, :3, 3] - t_B)
        D[:, 3, 3] = 1.0
        offset = phi @ W.reshape(-1, 6)                  # Phi_i W = sum_m phi_im W[6m:6m+6]
        wb = W.tobytes()
        for j, (_, _, _, wj, memo) in enumerate(self._members):
            P = gtsam.Pose3(D[j])
            memo[0] = mats[j].tobytes() + wb
            memo[1] = (wj * (gtsam.Pose3.Logmap(P) - offset[j]), wj[:, None] * gtsam.Pose3.LogmapDerivative(P))


def field_factor(pose_key: int, weights_key: int, reading: np.ndarray, phi: np.ndarray, sigmas: np.ndarray,
                 *, robust: float | None = None, batch: FieldBatch | None = None):
    """GTSAM factor on (``T_base_tool_i``, W); see the module docstring.  ``batch``: a :class:`FieldBatch` of
    the graph's field factors, evaluated together (joined where it accepts this factor)."""
    import gtsam

    reading = np.asarray(reading, dtype=float)
    phi = np.asarray(phi, dtype=float)
    sigmas = np.asarray(sigmas, dtype=float)
    Phi = field_matrix(phi)                          # once: every linearisation uses it
    J_W = -(1.0 / sigmas)[:, None] * Phi              # and its Jacobian on W, a constant
    model = gtsam.noiseModel.Unit.Create(6)
    if robust is not None:
        model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(robust), model)
    memo: list = [None, None]                        # the inputs of the last evaluation and its (r, dr/dT)
    if batch is not None:
        try:
            batch.add(pose_key, reading, phi, sigmas, memo)
        except ValueError:
            batch = None

    def error_func(this, values, H):
        T = values.atPose3(pose_key).matrix()
        W = values.atVector(weights_key)
        key = T.tobytes() + W.tobytes()
        # error and Jacobian in one pass, as the corner factors: LM linearises where it evaluated the error
        if memo[0] != key and batch is not None:
            try:
                batch.evaluate(values, weights_key)
            except (RuntimeError, IndexError):        # values without another member's pose: alone
                pass
        if memo[0] != key:
            r, (J_T, _) = field_residual(T, reading, W, phi, sigmas, jacobians=True, Phi=Phi, J_W=J_W)
            memo[0], memo[1] = key, (r, J_T)
        if H is not None:
            H[0] = memo[1][1]
            H[1] = J_W
        return memo[1][0]

    return gtsam.CustomFactor(model, [pose_key, weights_key], error_func)


__all__ = ["WEIGHTS_CHAR", "FieldBatch", "field_factor", "field_matrix", "field_residual", "field_weights_key"]
