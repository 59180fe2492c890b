"""Prediction through calibrated kinematics: the board pose at new joint readings, with the
covariance of X, Z and the kinematic parameters (:mod:`rwhe.estimation.kinematic`) and the
readings' noise carried through the chain to first order."""

from __future__ import annotations

import numpy as np

from rwhe.estimation.kinematic import residual_covariances
from rwhe.estimation.model import chain_jacobians


def kinematic_prediction_parts(kres, setup, X: np.ndarray, Z: np.ndarray, joints):
    """The parts of the JOINT predictive law at joint readings ``joints`` (n, dof; SI) through the
    calibrated kinematics ``kres`` (:class:`rwhe.result.kinematics.KinematicsResult`): predicted
    ``T_camera_board`` (n, 4, 4), the Jacobian ``G`` (n, 6, p) of each prediction on [X, Z, p] (the free
    kinematic parameters), their joint covariance ``C`` (p, p; None where the result has none), and each
    reading's own noise carried through the chain ``D`` (n, 6, 6; independent across readings).  The
    covariance of all predictions together is ``G C G^T + blockdiag(D)``: they share the errors of X, Z
    and p (:func:`rwhe.checks.split_prediction.cross_prediction`)."""
    chain = kres.nominal
    Q = np.asarray(joints, float).reshape(-1, chain.dof)
    F, J_p, _ = chain.forward(Q, kres.params, jacobians=True)
    J_p = J_p[:, :, kres.free]
    C_q = residual_covariances(chain, Q, kres, kres.params)
    Ts, Gs, Ds = [], [], []
    for i in range(len(Q)):
        T, J_X, J_Z, J_B = chain_jacobians(setup, X, F[i], Z)
        Ts.append(T)
        Gs.append(np.hstack([J_X, J_Z, J_B @ J_p[i]]))
        Ds.append(J_B @ C_q[i] @ J_B.T)
    return np.stack(Ts), np.stack(Gs), kres.covariance_xzp, np.stack(Ds)


def predict_kinematic(kres, setup, X: np.ndarray, Z: np.ndarray, joints) -> tuple[np.ndarray, np.ndarray]:
    """Predicted ``T_camera_board`` (n, 4, 4) and covariances (n, 6, 6) at joint readings ``joints``
    (n, dof; SI) through the calibrated kinematics ``kres`` (:class:`rwhe.result.kinematics.KinematicsResult`):
    the joint covariance of [X, Z, p] and the readings' noise (with the floor) carried through the
    chain; NaN covariance where the result has none."""
    Ts, G, C, D = kinematic_prediction_parts(kres, setup, X, Z, joints)
    covs = []
    for Gi, Di in zip(G, D):
        P = np.full((6, 6), np.nan) if C is None else Gi @ C @ Gi.T + Di
        covs.append(0.5 * (P + P.T))
    return Ts, np.stack(covs)


__all__ = ["kinematic_prediction_parts", "predict_kinematic"]
