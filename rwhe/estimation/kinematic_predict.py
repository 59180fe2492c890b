"""Prediction through calibrated kinematics: the board pose at new joint readings, with the
covariance of X, Z and the kinematic parameters (:mod:`rwhe.estimation.kinematic`) and the
readings' noise carried through the chain to first order."""

from __future__ import annotations

import numpy as np

from rwhe.estimation.kinematic import residual_covariances
from rwhe.estimation.model import chain_jacobians


def predict_kinematic(kres, setup, X: np.ndarray, Z: np.ndarray, joints) -> tuple[np.ndarray, np.ndarray]:
    """Predicted ``T_camera_board`` (n, 4, 4) and covariances (n, 6, 6) at joint readings ``joints``
    (n, dof; SI) through the calibrated kinematics ``kres`` (:class:`rwhe.result.kinematics.KinematicsResult`):
    the joint covariance of [X, Z, p] and the readings' noise (with the floor) carried through the
    chain; NaN covariance where the result has none."""
    chain = kres.nominal
    Q = np.asarray(joints, float).reshape(-1, chain.dof)
    F, J_p, _ = chain.forward(Q, kres.params, jacobians=True)
    J_p = J_p[:, :, kres.free]
    C_q = residual_covariances(chain, Q, kres, kres.params)
    C = kres.covariance_xzp
    Ts, covs = [], []
    for i in range(len(Q)):
        T, J_X, J_Z, J_B = chain_jacobians(setup, X, F[i], Z)
        if C is None:
            P = np.full((6, 6), np.nan)
        else:
            J = np.hstack([J_X, J_Z, J_B @ J_p[i]])
            P = J @ C @ J.T + J_B @ C_q[i] @ J_B.T
        Ts.append(T)
        covs.append(0.5 * (P + P.T))
    return np.stack(Ts), np.stack(covs)


__all__ = ["predict_kinematic"]
