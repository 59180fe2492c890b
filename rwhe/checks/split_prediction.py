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

    P = G C G^T + D + blockdiag(P_obs,j)

``G_j`` the Jacobian of capture j's prediction on the result's unknowns (X, Z,
and the field's weights W where the result has a field), ``C`` their covariance,
``D`` the rest carried through each capture's chain: ``blockdiag(J_B,j S J_B,j^T)``
with ``S`` the independent robot noise the result used and, with a field, the
field's variance at the predicted readings that its weights do not carry,
correlated across them (:func:`rwhe.estimation.robot_field.field_prediction`).  The predictions share the
errors of X, Z and W, so they are correlated; the joint form scores a common
offset once, not once per capture.  Under the model ``chi2 = e^T P^-1 e`` follows
a chi-square law with ``6 m`` degrees of freedom (m the captures with an
observation); a calibration whose sigmas are too small (an error field the model
lacks, a noise too tight) gives more.

A result with calibrated kinematics predicts through its chain at the captures'
joint readings (:func:`rwhe.estimation.kinematic_predict.kinematic_prediction_parts`):
there ``G_j`` is the Jacobian on [X, Z, p] (p the free kinematic parameters), ``C``
their joint covariance (``Result.kinematics.covariance_xzp``) and ``D`` each
reading's joint noise carried through the chain, so the predictions share the
errors of the calibrated kinematics as they share those of X and Z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rwhe.errors import RwheError
from rwhe.geometry import se3_log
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
    with their covariance ``C`` (p, p), and the covariance of the rest (6n, 6n): the independent robot
    noise and, with a field, the field's variance its weights do not carry
    (:func:`rwhe.estimation.robot_field.field_prediction`)."""
    from rwhe.estimation.model import chain_jacobians

    record = (getattr(result, "extra", None) or {}).get("robot_errors") or {}
    if record.get("model") == "correlated":
        from rwhe.estimation.robot_field import field_prediction

        Ts, G, C, D = field_prediction(record, setup, result.X, result.Z, B, robot_sigmas)
        return None if C is None else (Ts, G, C, D)
    S = np.diag(np.asarray(robot_sigmas, float) ** 2)
    C = result.covariance
    if C is None:
        return None
    C = np.asarray(C, float)
    n = len(B)
    Ts, Gs = [], []
    D = np.zeros((6 * n, 6 * n))
    for i, Bi in enumerate(B):
        T, J_X, J_Z, J_B = chain_jacobians(setup, result.X, Bi, result.Z)
        Gs.append(np.hstack([J_X, J_Z]))
        D[6 * i:6 * i + 6, 6 * i:6 * i + 6] = J_B @ S @ J_B.T
        Ts.append(T)
    return np.stack(Ts), np.stack(Gs), C, D


def cross_prediction(result, dataset, indices) -> CrossPrediction | None:
    """The joint predictive chi-square of captures ``indices`` of ``dataset`` under ``result`` (see the
    module); None where the result has no covariance or no capture has an observation."""
    from scipy.linalg import block_diag

    from rwhe.estimation.observations import observed_board_poses
    from rwhe.estimation.validation import robot_sigmas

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
        from rwhe.estimation.kinematic_predict import kinematic_prediction_parts
        from rwhe.estimation.validation import recovered_readings

        Q = (np.stack([c.joints for c in caps]) if all(c.joints is not None for c in caps)
             else recovered_readings(result, np.stack([c.tool_pose for c in caps])))
        if Q is None or not np.all(np.isfinite(Q)):
            return None
        Ts, G, C, D = kinematic_prediction_parts(result.kinematics, setup, result.X, result.Z, Q)
        if C is None:
            return None
        D = block_diag(*D)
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
    P += D
    for j, (_, A_cov) in enumerate(obs):
        P[6 * j:6 * j + 6, 6 * j:6 * j + 6] += A_cov
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        return None
    L = np.linalg.cholesky(P + 1e-18 * np.eye(6 * m))
    chi2 = float(np.sum(np.linalg.solve(L, e) ** 2))
    own = np.array([float(e[6 * j:6 * j + 6] @ np.linalg.solve(P[6 * j:6 * j + 6, 6 * j:6 * j + 6],
                                                               e[6 * j:6 * j + 6])) / 6.0 for j in range(m)])
    return CrossPrediction(tuple(c.name for c in caps), chi2, 6 * m, own)


__all__ = ["CrossPrediction", "cross_prediction"]
