"""How well one calibration predicts the observations of captures it has not seen, jointly.

The quantity a user relies on is not X and Z but the board pose a calibration
predicts at a robot reading, with its covariance.  With a robot-error field the
split of the robot's error between the field and (X, Z) is not identifiable: two
calibrations of the same data may put it differently and predict alike.  So the
split check (:mod:`rwhe.checks.consistency`) asks each half of the workspace to
predict the other half's observations.

``cross_prediction(result, dataset, indices)``: for each capture ``j`` of
``indices`` the error ``e_j = Log(inv(T_pred_j) @ T_obs_j)`` of the predicted
``T_camera_board`` (:func:`rwhe.estimation.validation.predict`: X, Z, the field's
mean at the reading) against the observed one (PnP of its corners with the
covariance of the reprojection model, or its given board pose with the board
sigmas; :func:`rwhe.estimation.observations.observed_board_poses`), and the JOINT
covariance of all the ``e_j``::

    P = G C G^T + blockdiag(J_B,j S J_B,j^T + P_obs,j)

``G_j`` the Jacobian of capture j's prediction on the result's unknowns (X, Z,
and the field's weights W where the result has a field), ``C`` their covariance,
``S`` the independent robot noise the result used.  The predictions share the
errors of X, Z and W, so they are correlated; the joint form scores a common
offset once, not once per capture.  Under the model ``chi2 = e^T P^-1 e`` follows
a chi-square law with ``6 m`` degrees of freedom (m the captures with an
observation); a calibration whose sigmas are too small (an error field the model
lacks, a noise too tight) gives more.

A result with calibrated kinematics predicts through its chain
(:func:`rwhe.estimation.kinematic_predict.predict_kinematic`), which gives each
capture's covariance alone: there ``P`` is block-diagonal (an approximation that
counts a common error once per capture, so it errs towards disagreement).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rwhe.errors import RwheError
from rwhe.geometry import se3_exp, se3_log
from rwhe.setups import Setup, invert


@dataclass(frozen=True, eq=False)
class CrossPrediction:
    """``chi2`` of the captures ``names`` (those with an observation) under the joint predictive law,
    its degrees of freedom ``dof`` (6 per capture), and each capture's own ``e_j^T P_jj^-1 e_j / 6``."""

    names: tuple[str, ...]
    chi2: float
    dof: int
    nees_dof: np.ndarray

    def worst(self) -> tuple[str, float]:
        k = int(np.argmax(self.nees_dof))
        return self.names[k], float(self.nees_dof[k])


def _jacobians(result, setup: Setup, B: np.ndarray, robot_sigmas: np.ndarray):
    """Predicted ``T_camera_board`` per reading, its Jacobian ``G`` (n, 6, p) on the result's unknowns
    with their covariance ``C`` (p, p), and the independent robot noise's covariance (n, 6, 6)."""
    from rwhe.estimation.model import chain_jacobians

    S = np.diag(np.asarray(robot_sigmas, float) ** 2)
    record = (getattr(result, "extra", None) or {}).get("robot_errors") or {}
    field = record.get("model") == "correlated"
    if field:
        from rwhe.estimation.robot_field import FieldBasis
        from rwhe.factors.field import field_matrix

        phi = FieldBasis.from_dict(record["basis"]).features(B)
        W = np.asarray(record["weights"], float)
        C = record.get("covariance_xzw")
    else:
        C = result.covariance
    if C is None:
        return None
    C = np.asarray(C, float)
    Ts, Gs, Ds = [], [], []
    for i, Bi in enumerate(B):
        Phi = field_matrix(phi[i]) if field else None
        Bc = Bi @ se3_exp(Phi @ W) if field else Bi
        T, J_X, J_Z, J_B = chain_jacobians(setup, result.X, Bc, result.Z)
        Gs.append(np.hstack([J_X, J_Z] + ([J_B @ Phi] if field else [])))
        Ds.append(J_B @ S @ J_B.T)
        Ts.append(T)
    return np.stack(Ts), np.stack(Gs), C, np.stack(Ds)


def cross_prediction(result, dataset, indices) -> CrossPrediction | None:
    """The joint predictive chi-square of captures ``indices`` of ``dataset`` under ``result`` (see the
    module); None where the result has no covariance or no capture has an observation."""
    from rwhe.estimation.observations import observed_board_poses
    from rwhe.estimation.validation import predict, robot_sigmas

    caps = [dataset.captures[int(i)] for i in indices]
    noise = getattr(result, "noise", None) or dataset.noise
    cam = getattr(result, "camera_refined", None) or dataset.camera
    obs, keep = [], []
    for j, c in enumerate(caps):
        try:
            A, (A_cov,) = observed_board_poses(dataset.replace(captures=(c,), camera=cam, noise=noise))
        except RwheError:
            continue
        obs.append((A[0], A_cov))
        keep.append(j)
    if not keep:
        return None
    caps = [caps[j] for j in keep]
    setup = Setup.parse(result.setup)
    if getattr(result, "kinematics", None) is not None:
        p = predict(result, None, dataset.camera, joints=np.stack([c.joints for c in caps]))
        Ts, G, C, D = p.T_camera_board, None, None, p.covariance
    else:
        B = np.stack([c.tool_pose for c in caps])
        parts = _jacobians(result, setup, B, robot_sigmas(result, noise))
        if parts is None:
            return None
        Ts, G, C, D = parts
    m = len(caps)
    e = np.concatenate([se3_log(invert(T) @ A) for T, (A, _) in zip(Ts, obs)])
    P = np.zeros((6 * m, 6 * m))
    if G is not None:
        Gm = G.reshape(6 * m, -1)
        P += Gm @ C @ Gm.T
    for j, (_, A_cov) in enumerate(obs):
        s = slice(6 * j, 6 * j + 6)
        P[s, s] += D[j] + A_cov
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        return None
    L = np.linalg.cholesky(P + 1e-18 * np.eye(6 * m))
    chi2 = float(np.sum(np.linalg.solve(L, e) ** 2))
    own = np.array([float(e[6 * j:6 * j + 6] @ np.linalg.solve(P[6 * j:6 * j + 6, 6 * j:6 * j + 6],
                                                               e[6 * j:6 * j + 6])) / 6.0 for j in range(m)])
    return CrossPrediction(tuple(c.name for c in caps), chi2, 6 * m, own)


__all__ = ["CrossPrediction", "cross_prediction"]
