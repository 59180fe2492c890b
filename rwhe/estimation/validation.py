"""Out-of-sample prediction: what a calibration says about captures it has not seen.

``predict(result, tool_poses)`` gives, per robot reading, the predicted
``T_camera_board`` (4x4, metres) through the setup's chain with the result's
X and Z (eye_in_hand: ``inv(B @ X) @ Z``; eye_to_hand: ``inv(X) @ B @ Z``)
and its 6x6 covariance in the tangent of ``T_camera_board`` (GTSAM Pose3
right perturbation ``T <- T @ Exp(xi)``, ``[rx ry rz (rad), tx ty tz (m)]``):
the result's 12x12 covariance of (X, Z) plus the robot noise the result used
(its estimated noise where it estimated one), both carried through the chain
to first order.

``cross_validate(dataset, options, k=5, folds="random"|"blocked")`` trains on
k-1 folds and predicts each held-out capture from its robot reading alone;
per held-out capture it reports the corner reprojection RMS (px, where the
capture has corners), the error at the board in mm (RMS over the board's
points of the 3D distance between predicted and observed points in the
camera frame; at the board origin for pose-only data, which have no board
geometry), the rotation error in degrees, and the standardised error
``e^T (P_pred + P_obs)^-1 e / 6`` of the 6-vector ``e = Log(inv(T_pred) @
T_obs)``, where ``T_obs`` is PnP of the capture's corners (covariance of the
reprojection model at the PnP pose) or its given board pose (the board
sigmas).  A calibration whose sigmas are honest gives a mean near 1.

Blocked folds (:mod:`rwhe.estimation.folds`) are slabs along the principal axis of the tool positions: the
captures sorted by their position's projection on the direction in which
the workspace extends most, cut into k contiguous groups of (nearly) equal
size.  Equal sizes keep every training set at (k-1)/k of the captures, as
with random folds, so the two differ only in whether the held-out captures
lie among the training ones or beyond them; the principal axis is the
direction in which an error that depends on where the robot is (a link a
little long, an encoder zero a little off) changes most across the
workspace.  k-means on the positions would give compact cells too, but of
unequal sizes (and a seed-dependent answer).

Light at import: numpy and rwhe's data model; GTSAM and OpenCV load only
when a solve or a PnP runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import InputError, RwheError
from rwhe.estimation.folds import FOLD_KINDS, make_folds
from rwhe.estimation.model import chain_jacobians
from rwhe.estimation.model import robot_sigmas as model_robot_sigmas
from rwhe.geometry import rotation_angle, se3_log
from rwhe.problem import Camera, Dataset, Noise
from rwhe.result import NoiseEstimate
from rwhe.setups import Setup, invert

# --------------------------------------------------------------------------- prediction

@dataclass(frozen=True, eq=False)
class Prediction:
    """``T_camera_board`` (n, 4, 4), metres, and ``covariance`` (n, 6, 6) per
    robot reading; ``camera`` is the camera the result implies (refined
    intrinsics where it refined them, else the one given), or None."""

    T_camera_board: np.ndarray
    covariance: np.ndarray
    camera: Camera | None = None


def robot_sigmas(result, noise: Noise | None = None) -> np.ndarray:
    """The robot sigmas ``[rx ry rz (rad), tx ty tz (m)]`` for predicting with ``result``.

    ``noise`` where given (an override); else the noise the result says its
    solve used (``Result.noise``, results since it was recorded); else, for
    older results, its estimate (``noise_estimated``).  SCARA robots do not
    tilt: their rx, ry are 0.
    """
    used = noise if noise is not None else getattr(result, "noise", None)
    est = getattr(result, "noise_estimated", None)
    if used is None and est and "robot_rotation_deg" in est:
        used = NoiseEstimate.from_dict(est).applied_to(Noise())
    if used is None:
        raise ValueError("the result does not say which robot noise it used (a result file from before "
                         "rwhe recorded it): give the noise it was solved with (noise=dataset.noise)")
    return model_robot_sigmas(result.setup, used, held=0.0)


def recovered_readings(result, tool_poses) -> np.ndarray | None:
    """The joint readings (n, dof; NaN rows where the branch has none) of ``tool_poses`` (n, 4, 4) on the
    branch a result recovered its own readings from (``auto`` on tool poses and a Universal Robots
    model: ``extra["robot_errors"]["joints_from_tool_poses"]``, :mod:`rwhe.robot.ik`); None where the
    result did not."""
    rec = ((getattr(result, "extra", None) or {}).get("robot_errors") or {}).get("joints_from_tool_poses")
    kin = getattr(result, "kinematics", None)
    if not rec or kin is None or tool_poses is None:
        return None
    from rwhe.robot.ik import joints_from_tool_poses
    return joints_from_tool_poses(kin.nominal, np.asarray(tool_poses, dtype=float).reshape(-1, 4, 4),
                                  tuple(rec["signs"]))


def unreached(result, Q: np.ndarray) -> tuple[int, str] | None:
    """(the first row of :func:`recovered_readings`' ``Q`` that no readings give, the result's branch), or None."""
    bad = np.flatnonzero(~np.all(np.isfinite(Q), axis=1))
    if not bad.size:
        return None
    return int(bad[0]), result.extra["robot_errors"]["joints_from_tool_poses"]["branch"]


def _readings(result, tool_poses) -> np.ndarray:
    """:func:`recovered_readings`, or the ValueError that the result predicts from joint readings."""
    Q = recovered_readings(result, tool_poses)
    if Q is None:
        raise ValueError("the result calibrated the robot's kinematics: predict from joint readings")
    miss = unreached(result, Q)
    if miss:
        raise ValueError(f"tool pose {miss[0]}: no joint readings on the result's branch ({miss[1]}) "
                         "give it; predict from joint readings")
    return Q


def predict(result, tool_poses, camera: Camera | None = None, *, noise: Noise | None = None,
            joints=None) -> Prediction:
    """Predicted ``T_camera_board`` and its covariance at each robot reading.

    ``tool_poses``: the controller's ``T_base_tool`` (4, 4) or (n, 4, 4), metres.
    ``noise``: overrides the robot noise the result records it used (needed
    only for old result files that record none; see :func:`robot_sigmas`).
    Without a covariance in the result (degenerate data) the covariance is NaN.
    A result that calibrated the kinematics (``result.kinematics``) predicts from
    the joint readings ``joints`` (dof,) or (n, dof) (SI) through its calibrated
    chain, with the parameters' covariance (:func:`rwhe.estimation.kinematic_predict.predict_kinematic`);
    ``tool_poses`` are then ignored (may be None), unless the result recovered its joint readings from
    tool poses (``auto`` on a Universal Robots model, :mod:`rwhe.robot.ik`): without ``joints``, each tool
    pose's readings are recovered on the result's branch.
    """
    kin = getattr(result, "kinematics", None)
    if kin is not None:
        if joints is None:
            joints = _readings(result, tool_poses)
        from rwhe.estimation.kinematic_predict import predict_kinematic
        Ts, covs = predict_kinematic(kin, Setup.parse(result.setup), result.X, result.Z, joints)
        return Prediction(Ts, covs, getattr(result, "camera_refined", None) or camera)
    B = np.asarray(tool_poses, dtype=float)
    if B.ndim == 2:
        B = B[None]
    if B.ndim != 3 or B.shape[1:] != (4, 4):
        raise ValueError(f"tool_poses must be (4, 4) or (n, 4, 4), got {np.shape(tool_poses)}")
    setup = Setup.parse(result.setup)
    field = (getattr(result, "extra", None) or {}).get("robot_errors") or {}
    if field.get("model") == "correlated":         # the robot's error field at each reading
        from rwhe.estimation.robot_field import predict_field
        Ts, covs = predict_field(field, setup, result.X, result.Z, B, robot_sigmas(result, noise))
        return Prediction(Ts, covs, getattr(result, "camera_refined", None) or camera)
    S_B = np.diag(robot_sigmas(result, noise) ** 2)
    C = result.covariance
    Ts, covs = [], []
    for Bi in B:
        T, J_X, J_Z, J_B = chain_jacobians(setup, result.X, Bi, result.Z)
        P = J_B @ S_B @ J_B.T
        if C is None:
            P = np.full((6, 6), np.nan)
        else:
            J = np.hstack([J_X, J_Z])
            P = P + J @ C @ J.T
        Ts.append(T)
        covs.append(0.5 * (P + P.T))
    cam = getattr(result, "camera_refined", None) or camera
    return Prediction(np.stack(Ts), np.stack(covs), cam)


# --------------------------------------------------------------------------- folds

# --------------------------------------------------------------------------- cross-validation

@dataclass(frozen=True)
class HeldOut:
    """One held-out capture: its errors against what the training folds predicted."""

    index: int
    name: str
    fold: int
    reprojection_rms_px: float | None     # None without corners
    n_corners: int
    board_error_mm: float                 # RMS over board points (origin for pose-only data)
    rotation_error_deg: float
    nees_dof: float                       # e^T (P_pred + P_obs)^-1 e / 6; NaN without covariance


@dataclass(frozen=True)
class CrossValidation:
    """Per held-out capture ``rows`` and their summary; ``failed`` lists the
    folds whose training solve failed, (fold, message); their captures have no row."""

    folds: str
    k: int
    seed: int
    rows: tuple[HeldOut, ...]
    failed: tuple[tuple[int, str], ...] = ()

    @property
    def rms_px(self) -> float | None:
        """Reprojection RMS over every held-out corner (None without corners)."""
        rs = [(r.reprojection_rms_px, r.n_corners) for r in self.rows if r.reprojection_rms_px is not None]
        if not rs:
            return None
        return math.sqrt(sum(v * v * n for v, n in rs) / sum(n for _, n in rs))

    @property
    def rms_mm(self) -> float:
        return _rms([r.board_error_mm for r in self.rows])

    @property
    def rms_deg(self) -> float:
        return _rms([r.rotation_error_deg for r in self.rows])

    @property
    def mean_nees_dof(self) -> float:
        v = [r.nees_dof for r in self.rows if np.isfinite(r.nees_dof)]
        return float(np.mean(v)) if v else float("nan")

    def summary(self) -> dict:
        return {"folds": self.folds, "k": self.k, "held_out": len(self.rows), "failed_folds": len(self.failed),
                "rms_px": self.rms_px, "rms_mm": self.rms_mm, "rms_deg": self.rms_deg,
                "mean_nees_dof": self.mean_nees_dof}


def _rms(v) -> float:
    """RMS over the finite values (a held-out capture whose observation failed has NaN errors)."""
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def _used_noise(result, noise: Noise) -> Noise:
    """The noise the result's solve used; for results that do not record it, the dataset's
    with the result's estimated sigmas, where it estimated them."""
    from rwhe.estimation.noise import noise_used

    if getattr(result, "noise", None) is not None:
        return result.noise
    return noise_used(noise, result.noise_estimated, None)


def held_out_errors(result, dataset: Dataset, indices, fold: int = 0) -> list[HeldOut]:
    """The rows of :class:`CrossValidation` for captures ``indices`` of ``dataset``, predicted by ``result``."""
    from rwhe.estimation.observations import observed_board_poses
    from rwhe.factors.reprojection import corner_residuals_px

    idx = [int(i) for i in indices]
    caps = [dataset.captures[i] for i in idx]
    joints = None
    if getattr(result, "kinematics", None) is not None and all(c.joints is not None for c in caps):
        joints = np.stack([c.joints for c in caps])          # calibrated kinematics: from the joint readings
    elif getattr(result, "kinematics", None) is not None:    # or through readings recovered from the tool poses
        joints = recovered_readings(result, np.stack([c.tool_pose for c in caps]))
        miss = None if joints is None else unreached(result, joints)
        if miss:
            raise InputError(f"no joint readings on the training solve's branch ({miss[1]}) give this tool pose",
                             file=dataset.source, capture=idx[miss[0]], field="tool_pose")
    pred = predict(result, np.stack([c.tool_pose for c in caps]), dataset.camera,
                   noise=None if getattr(result, "noise", None) is not None else dataset.noise, joints=joints)
    cam = pred.camera
    obs_noise = _used_noise(result, dataset.noise)
    pts = dataset.board.points if dataset.board is not None else np.zeros((1, 3))
    rows = []
    for j, (i, c) in enumerate(zip(idx, caps)):
        T = pred.T_camera_board[j]
        one = dataset.replace(captures=(c,), camera=cam, noise=obs_noise)
        try:
            A, (A_cov,) = observed_board_poses(one)
            A, A_cov = A[0], A_cov
        except RwheError:
            A, A_cov = None, None
        rp, nc = None, 0
        if c.corners is not None:
            r = corner_residuals_px([T], [1], dataset.board.lookup(c.corners.ids), c.corners.uv,
                                    cam.intrinsics_vector())
            rp, nc = math.sqrt(float(np.sum(r ** 2)) / len(r)), len(r)
        if A is None:
            rows.append(HeldOut(i, c.name, fold, rp, nc, float("nan"), float("nan"), float("nan")))
            continue
        d = (pts @ T[:3, :3].T + T[:3, 3]) - (pts @ A[:3, :3].T + A[:3, 3])
        mm = 1e3 * math.sqrt(float(np.mean(np.sum(d ** 2, axis=1))))
        deg = math.degrees(float(rotation_angle(T[:3, :3].T @ A[:3, :3])))
        e = se3_log(invert(T) @ A)
        P = pred.covariance[j] + A_cov
        nees = float(e @ np.linalg.solve(P, e)) / 6.0 if np.all(np.isfinite(P)) else float("nan")
        rows.append(HeldOut(i, c.name, fold, rp, nc, mm, deg, nees))
    return rows


def cross_validate(dataset: Dataset, options=None, k: int = 5, folds: str = "random", seed: int = 0,
                   exclude=(), **overrides) -> CrossValidation:
    """k-fold held-out prediction of ``dataset`` under ``options`` (rwhe.SolveOptions; keywords override).

    Each fold's captures are predicted from their robot readings alone by a
    solve on the other folds.  A fold whose training solve fails (the rest
    cannot determine the unknowns, say) is listed in ``failed``, not hidden.
    ``exclude`` names captures that are not scored (e.g. those the calibration
    of all captures dropped as outliers: no model predicts a gross error); they
    still take part in the training folds, where the solve's own outlier test
    meets them.
    """
    from rwhe.estimation.batch import SolveOptions, solve

    options = options or SolveOptions()
    if overrides:
        options = replace(options, **overrides)
    rows, failed = fold_rows(dataset, options, make_folds(dataset.tool_poses, k, folds, seed), solve,
                             held_out_errors, exclude)
    rows.sort(key=lambda r: r.index)
    return CrossValidation(folds, k, seed, tuple(rows), tuple(failed))


def fold_rows(dataset, options, parts, solve, score, exclude=()) -> tuple[list, list]:
    """``(rows, failed)`` of the folds ``parts`` (index arrays): ``solve(train, options=options)`` on
    the other captures, ``score(result, dataset, test, fold)`` the rows of the held-out ones, those
    named in ``exclude`` left out; a training solve that fails gives ``(fold, message)`` in ``failed``.
    One loop for one camera (:func:`cross_validate`) and several
    (:func:`rwhe.estimation.multi_validation.multi_cross_validate`)."""
    rows, failed = [], []
    skip = set(exclude)
    for f, test in enumerate(parts):
        held = set(test.tolist())
        train = dataset.replace(captures=tuple(c for i, c in enumerate(dataset.captures) if i not in held))
        try:
            res = solve(train, options=options)
        except RwheError as e:
            failed.append((f, str(e)))
            continue
        try:
            rows += [r for r in score(res, dataset, test, f) if r.name not in skip]
        except RwheError as e:                  # a held-out capture the fold's model cannot predict
            failed.append((f, str(e)))
    return rows, failed


def cross_validation_summary(dataset: Dataset, options=None, k: int = 5, seed: int = 0, exclude=(),
                             *, run=None) -> dict:
    """Random and blocked k-fold :func:`cross_validate` of ``dataset``, as the result file's
    ``cross_validation`` entry: ``{"k", "seed", "excluded", "random": summary, "blocked": summary}``
    (see :meth:`CrossValidation.summary`; failed folds with their messages).  Fewer than 2k
    captures: k drops to ``n // 2`` (at least 2 per fold).  ``exclude``: capture names not scored
    (the outliers of the calibration of all captures).  ``run``: the cross-validation of one fold
    kind (default :func:`cross_validate`; several cameras:
    :func:`rwhe.estimation.multi_validation.multi_cross_validate`)."""
    run = run or cross_validate
    n = len(dataset.captures)
    k = max(2, min(k, n // 2))
    out = {"k": k, "seed": seed, "excluded": sorted(exclude)}
    for kind in FOLD_KINDS:
        cv = run(dataset, options, k=k, folds=kind, seed=seed, exclude=exclude)
        out[kind] = {**cv.summary(), "failed": [{"fold": f, "message": m} for f, m in cv.failed]}
    return out


def format_cross_validation(cv: dict, result=None) -> str:
    """The printed table of :func:`cross_validation_summary`, beside the result's own largest sigmas."""
    lines = [f"held-out prediction ({cv['k']}-fold; each capture predicted from its robot pose alone by a solve "
             "on the others):",
             f"  {'folds':8s} {'held out':>8s} {'px':>8s} {'mm':>8s} {'deg':>8s} {'NEES/dof':>9s}"]

    def num(v, f):
        return f"{v:{f}}" if v is not None and np.isfinite(v) else f"{'-':>{f.split('.')[0]}s}"

    for kind in FOLD_KINDS:
        s = cv[kind]
        lines.append(f"  {kind:8s} {s['held_out']:8d} {num(s['rms_px'], '8.3f')} {num(s['rms_mm'], '8.3f')} "
                     f"{num(s['rms_deg'], '8.4f')} {num(s['mean_nees_dof'], '9.2f')}"
                     + (f"  ({s['failed_folds']} fold(s) failed)" if s["failed_folds"] else ""))
    if cv.get("excluded"):
        lines.append(f"  not scored: {len(cv['excluded'])} capture(s) the calibration dropped as outliers "
                     f"({', '.join(cv['excluded'])})")
    if result is not None and result.covariance is not None:
        sig = result.sigmas()
        parts = [f"{name} {1e3 * float(np.max(v[3:])):.3f} mm, {math.degrees(float(np.max(v[:3]))):.4f} deg"
                 for name, v in sig.items()]
        lines.append("  largest sigmas: " + "; ".join(parts))
    lines.append("  mm: RMS 3D error of the board's points in the camera (where a gripper would go); NEES/dof near "
                 "1: the sigmas predict the held-out errors, above 1: they are optimistic by about its square root")
    return "\n".join(lines)


__all__ = ["Prediction", "predict", "robot_sigmas", "chain_jacobians", "make_folds", "HeldOut",
           "CrossValidation", "held_out_errors", "cross_validate", "fold_rows", "cross_validation_summary",
           "format_cross_validation"]
