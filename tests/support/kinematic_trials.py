"""Kinematic calibration (issue 15): one Monte Carlo trial, the summary of many, the acceptance.

Shared by ``tests/test_kinematic_calibration.py`` and the benchmark ``python bench/kinematic_calibration.py``
(which documents the trial).  Acceptance per robot and setup (:func:`passes`): every free parameter
within 3 sigma of the truth (in the calibration's terms) in at least 95 % of the trials, the mean
NEES/dof of the parameters in :data:`NEES_RANGE`, the held-out prediction within 1.3x the floor and
at most half of the nominal kinematics' error.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from rwhe import solve
from rwhe.datasets.synthetic_kinematics import equivalent_parameters, heldout_joints, simulate_kinematic
from rwhe.estimation.kinematic import residual_covariances
from rwhe.estimation.kinematic_predict import predict_kinematic
from rwhe.estimation.validation import predict
from rwhe.geometry import inverse, se3_log

#: the mean NEES/dof of the free parameters over the trials (issue 15's range for the real FR3 set)
NEES_RANGE = (0.7, 1.5)
WITHIN_3_SIGMA = 0.95
OVER_FLOOR = 1.3
OVER_NOMINAL = 0.5

CASES = (("UR5e", "eye_in_hand"), ("UR5e", "eye_to_hand"), ("FR3", "eye_in_hand"), ("FR3", "eye_to_hand"))


def board_error_mm(T_pred, T_true, points) -> float:
    """RMS over the predictions of the board points' RMS 3D error (mm)."""
    d = np.einsum("nij,pj->npi", T_pred[:, :3, :3] - T_true[:, :3, :3], points) + (T_pred[:, None, :3, 3]
                                                                                   - T_true[:, None, :3, 3])
    return 1e3 * float(np.sqrt(np.mean(np.sum(d ** 2, axis=2))))


def trial(robot: str, setup: str, seed: int, n: int = 30, n_test: int = 30) -> dict:
    rng = np.random.default_rng(seed)
    ds, tr = simulate_kinematic(robot, setup, n_captures=n, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = solve(ds, calibrate_kinematics="geometric")
        k = r.kinematics
        p_eq, _, _ = equivalent_parameters(tr, k.free)
        e = (k.params - p_eq)[k.free]
        z = e / k.sigmas[k.free]
        nees = float(e @ np.linalg.solve(k.covariance, e)) / len(e)
        q_true, q_read, T_true = heldout_joints(tr, ds, n_test, rng)
        T_cal, P_cal = predict_kinematic(k, r.setup, r.X, r.Z, q_read)
        # the independent solve with the nominal chain (the dataset as read), predicting from nominal FK of the
        # readings (the default, auto, would calibrate the kinematics from the joints itself)
        r_nom = solve(ds, robot_errors="independent")
        T_nom = predict(r_nom, ds.kinematics.forward(q_read)).T_camera_board
        # the floor: the true chain's tool poses, the robot noise that of the joint readings at the tool
        C = residual_covariances(tr.chain, np.stack([c.joints for c in ds.captures]), ds.noise)
        s = np.sqrt(np.mean(np.diagonal(C, axis1=1, axis2=2), axis=0))
        noise = replace(ds.noise, robot_rotation_rad=float(np.mean(s[:3])), robot_translation_m=float(np.mean(s[3:])))
        true_ds = ds.replace(noise=noise, captures=tuple(replace(c, tool_pose=tr.chain.forward(c.joints))
                                                         for c in ds.captures))
        r_true = solve(true_ds, robot_errors="independent")
        T_floor = predict(r_true, tr.chain.forward(q_read)).T_camera_board
    pts = ds.board.points
    err = np.stack([se3_log(inverse(a) @ b) for a, b in zip(T_cal, T_true)])
    pred_nees = float(np.mean([x @ np.linalg.solve(P, x) for x, P in zip(err, P_cal)])) / 6
    return {"robot": robot, "setup": setup, "seed": seed, "free": int(k.free.sum()), "held": len(k.held),
            "weak": list(k.weak), "names": k.free_names, "z": z.tolist(), "nees_dof": nees,
            "calibrated_mm": board_error_mm(T_cal, T_true, pts), "floor_mm": board_error_mm(T_floor, T_true, pts),
            "nominal_mm": board_error_mm(T_nom, T_true, pts), "prediction_nees_dof": pred_nees,
            "outliers": len(r.outliers)}


def summary(rows: list[dict]) -> dict:
    z = np.array([r["z"] for r in rows])
    within = (np.abs(z) <= 3).mean(axis=0)
    cal, floor, nom = (np.array([r[k] for r in rows]) for k in ("calibrated_mm", "floor_mm", "nominal_mm"))
    return {"trials": len(rows), "free": rows[0]["free"], "held": rows[0]["held"],
            "worst_within_3_sigma": float(within.min()), "worst_parameter": rows[0]["names"][int(within.argmin())],
            "mean_nees_dof": float(np.mean([r["nees_dof"] for r in rows])),
            "mean_prediction_nees_dof": float(np.mean([r["prediction_nees_dof"] for r in rows])),
            "calibrated_mm": float(np.mean(cal)), "floor_mm": float(np.mean(floor)), "nominal_mm": float(np.mean(nom)),
            "calibrated_over_floor": float(np.mean(cal) / np.mean(floor)),
            "calibrated_over_nominal": float(np.mean(cal) / np.mean(nom)),
            "trials_with_weak": sum(1 for r in rows if r["weak"]),
            "trials_with_outliers": sum(1 for r in rows if r["outliers"])}


def passes(s: dict) -> dict[str, bool]:
    """Which acceptance criteria the summary ``s`` (:func:`summary`) meets."""
    return {"within_3_sigma": s["worst_within_3_sigma"] >= WITHIN_3_SIGMA,
            "nees": NEES_RANGE[0] <= s["mean_nees_dof"] <= NEES_RANGE[1],
            "over_floor": s["calibrated_over_floor"] <= OVER_FLOOR,
            "over_nominal": s["calibrated_over_nominal"] <= OVER_NOMINAL}


__all__ = ["CASES", "NEES_RANGE", "board_error_mm", "passes", "summary", "trial"]
