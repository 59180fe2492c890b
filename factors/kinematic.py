"""A capture's joint readings through the robot's kinematics with error parameters: one factor per capture.

Capture i's true tool pose ``T_i`` (``T_base_tool``, variable ``b<i>``), its joint
readings ``q_i`` and the chain's forward kinematics ``F_i = FK(q_i, p)`` with the free
error parameters ``p`` (a GTSAM Vector; :mod:`rwhe.robot.chain`, 7 local-POE parameters
per joint of which the estimator frees some).  Residual (GTSAM Pose3 local coordinates
``[w (rad), v (m)]``, rotation first)::

    e = Log(inv(F_i) @ T_i)

with the covariance ``C_i`` of the joint readings' noise carried to the tool,
``J_q diag(sigma_q^2) J_q^T`` plus a small floor (the estimator's; the Jacobian is
rank-deficient for fewer than six joints).  Jacobians (right perturbations
``T_i <- T_i Exp(xi)``, ``F <- F Exp(J_p dp)``)::

    de/dT_i = Jlog(D),    de/dp = -Jlog(D) Ad(inv(D)) J_p,    D = inv(F_i) @ T_i

``J_p`` (6, k): the chain's tool-tangent Jacobian on the free parameters
(:meth:`rwhe.robot.chain.Chain.forward`).  The forward kinematics of all captures is
evaluated once per parameter value by the caller's ``evaluate`` (a batch over the
captures), so one factor per capture costs no chain evaluation of its own.
"""

from __future__ import annotations

import numpy as np


def kinematic_residual(T: np.ndarray, F: np.ndarray, J_p: np.ndarray, *, jacobians: bool = False):
    """``e = Log(inv(F) @ T)`` (6,) and, with ``jacobians``, ``(de/dT (6, 6), de/dp (6, k))``.

    ``T``: the true tool pose (4, 4, m); ``F``: the forward kinematics at the readings (4, 4);
    ``J_p``: dF/dp in F's right tangent (6, k)."""
    import gtsam

    from rwhe.geometry import adjoint

    R = F[:3, :3].T
    D = np.eye(4)
    D[:3, :3] = R @ T[:3, :3]
    D[:3, 3] = R @ (T[:3, 3] - F[:3, 3])
    P = gtsam.Pose3(D)
    e = gtsam.Pose3.Logmap(P)
    if not jacobians:
        return e
    Jl = gtsam.Pose3.LogmapDerivative(P)
    D_inv = np.eye(4)
    D_inv[:3, :3] = D[:3, :3].T
    D_inv[:3, 3] = -D[:3, :3].T @ D[:3, 3]
    return e, (Jl, -Jl @ adjoint(D_inv) @ J_p)


def kinematic_factor(pose_key: int, params_key: int, index: int, evaluate, covariance: np.ndarray,
                     *, robust: float | None = None):
    """GTSAM factor on (``T_base_tool_i``, p); see the module docstring.

    ``evaluate(p)`` -> ``(F (n, 4, 4), J_p (n, 6, k))`` for every capture at the free
    parameters ``p`` (k,); this factor reads row ``index``.  ``covariance`` (6, 6) of ``e``;
    ``robust``: a Cauchy loss with that threshold (in sigmas)."""
    import gtsam

    model = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=float))
    if robust is not None:
        model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(robust), model)

    def error_func(this, values, H):
        T = values.atPose3(pose_key).matrix()
        F, J = evaluate(values.atVector(params_key))
        if H is None:
            return kinematic_residual(T, F[index], J[index])
        e, (J_T, J_P) = kinematic_residual(T, F[index], J[index], jacobians=True)
        H[0] = J_T
        H[1] = J_P
        return e

    return gtsam.CustomFactor(model, [pose_key, params_key], error_func)


__all__ = ["kinematic_factor", "kinematic_residual"]
