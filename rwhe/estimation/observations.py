"""What a solve is given, checked before it starts: the dataset's captures against the
method (:func:`validate`), the camera's motion against the robot's (:func:`check_motion`),
and the observed board poses ``T_camera_board`` with their covariances
(:func:`observed_board_poses`).  Batch, session and motion pairs use these alone."""

from __future__ import annotations

import numpy as np

from rwhe.errors import DegenerateError, InputError
from rwhe.factors.reprojection import reprojection_residual
from rwhe.geometry import rotation_angle
from rwhe.numeric import median
from rwhe.poses import check_transform
from rwhe.problem import Dataset


def validate(dataset: Dataset, options) -> None:
    """Raise InputError naming the file, capture and field for data ``options`` (a
    :class:`rwhe.estimation.options.SolveOptions`) cannot solve."""
    src = dataset.source
    if len(dataset.captures) < 3:
        raise InputError(f"{len(dataset.captures)} captures: at least 3 are needed", file=src, field="captures")
    for i, c in enumerate(dataset.captures):
        if c.corners is None and c.board_pose is None:
            raise InputError("has neither corners nor a board pose (images must be detected first)",
                             file=src, capture=i, field="corners")
        if c.corners is not None:
            if dataset.camera is None:
                raise InputError("corners need camera intrinsics", file=src, field="camera")
            if dataset.board is None:
                raise InputError("corners need a board", file=src, field="board")
            if len(c.corners) < 4:
                raise InputError(f"only {len(c.corners)} corners; at least 4 are needed", file=src,
                                 capture=i, field="corners")
            bad = ~dataset.board.has_ids(c.corners.ids)
            if bad.any():
                raise InputError(f"corner id {int(c.corners.ids[bad][0])} is not on the board", file=src,
                                 capture=i, field="corners.ids")
    from rwhe.checks.conventions import refuse_unit_slips
    refuse_unit_slips(dataset)                      # one capture in mm inside an m file: a singular solve
    if options.refine_intrinsics and not dataset.has_corners:
        raise InputError("refine_intrinsics needs corners: pose-only captures carry no pixel information",
                         file=src, field="refine_intrinsics")
    if options.refine_intrinsics and options.method != "stochastic":
        raise InputError("refine_intrinsics needs the stochastic method", file=src, field="method")
    if options.refine_intrinsics and dataset.setup.scara:
        raise InputError("refine_intrinsics is not available for SCARA setups: with the board nearly parallel "
                         "to the image in every view the intrinsics cannot be separated from the poses "
                         "(calibrate the camera beforehand, as HALCON requires)", file=src, field="refine_intrinsics")
    if getattr(options, "robot_errors", None) == "correlated":       # auto: the independent model there
        if options.method != "stochastic":
            raise InputError(f"robot_errors='correlated' needs the stochastic method (every robot pose a variable), "
                             f"not {options.method!r}", file=src, field="robot_errors")
        if dataset.setup.scara:
            raise InputError("robot_errors='correlated' is not available for SCARA setups (their robot poses are "
                             "held to base-z rotations); use independent", file=src, field="robot_errors")
    names = set(dataset.setup.unknown_names)
    for k, T in options.start:
        if k not in names:
            raise InputError(f"unknown start pose {k!r}; expected {' or '.join(sorted(names))}", file=src,
                             field="start")
        check_transform(T, field=f"start.{k}", file=src)


#: The robot and the camera turn by the same angle between any two captures (the rotation
#: angle is invariant under AX = XB).  Past this median difference (deg) the tool poses and
#: the observations do not belong together; real datasets stay under 1.3 deg.
MOTION_MISMATCH_DEG = 5.0


def motion_mismatch(B: np.ndarray, A: np.ndarray) -> tuple[float, float, float]:
    """(difference, robot turn, camera turn), deg: per capture the median over the other
    captures of |angle(B_i^-1 B_j) - angle(A_i^-1 A_j)| (and of each angle), then the
    median over captures; robust to fewer than half of the captures being outliers."""
    def angles(R):
        return np.degrees(rotation_angle(np.einsum("iba,jbc->ijac", R, R)))    # angle of R_i^T R_j
    tb, ta = angles(B[:, :3, :3]), angles(A[:, :3, :3])
    n = len(B)
    off = ~np.eye(n, dtype=bool)

    def med(M):                     # of each row's off-diagonal median (one call for all rows)
        return float(median(median(M[off].reshape(n, n - 1), axis=1)))
    return med(np.abs(tb - ta)), med(tb), med(ta)


def convention_findings(dataset: Dataset) -> list[str]:
    """The convention check's warnings (rwhe/check.py), for a diagnosis to quote."""
    from rwhe.checks.conventions import calibrate_warnings
    return [w.removeprefix("convention check: ") for w in calibrate_warnings(dataset)
            if not w.startswith("convention check: not run")]


def check_motion(dataset: Dataset, B: np.ndarray, A: np.ndarray) -> None:
    """Raise DegenerateError where the camera's motion does not follow the robot's
    (copied corners, a wrong pose convention): no estimate fits such data, and a solve
    would report a confident nonsense (issue 12 items 5 and 15)."""
    if len(B) < 3:
        return
    d, tb, ta = motion_mismatch(B, A)
    if d <= MOTION_MISMATCH_DEG:
        return
    same = "; every capture sees the board the same way" if ta < 1e-2 else ""
    msg = (f"the camera's motion does not follow the robot's: between two captures the robot turns a median "
           f"{tb:.3g} deg, the camera {ta:.3g} deg{same} (they turn by the same angle when the data belong "
           f"together; median difference {d:.3g} deg, at most {MOTION_MISMATCH_DEG:g} expected)")
    found = convention_findings(dataset)
    if found:
        msg += "; the convention check finds: " + "; ".join(found)
    else:
        msg += ": the observations are not of these tool poses (copied or misordered corners or images?)"
    raise DegenerateError(msg)


def observed_board_poses(dataset: Dataset, *, covariances: bool = True) -> tuple[np.ndarray, list]:
    """``T_camera_board`` per capture (n, 4, 4) and its 6x6 covariance [w, v].

    From corners: PnP, with the covariance of the reprojection model at the
    PnP pose.  From board poses: the pose and the stated board sigmas.
    """
    poses, covs = [], []
    cam = dataset.camera
    k = cam.intrinsics_vector() if cam is not None else None
    for i, c in enumerate(dataset.captures):
        if c.corners is not None:
            from rwhe.vision.pnp import solve_pnp
            pts = dataset.board.lookup(c.corners.ids)
            try:
                # stochastic refines the poses anyway; the pose-error methods use the PnP pose itself
                T = solve_pnp(c.corners, dataset.board, cam, fast=not covariances)
            except Exception as e:
                raise DegenerateError(f"capture {i} ({c.name}): corners: no board pose fits them ({e}); check "
                                      "camera.K, camera.dist, the board geometry and these corners") from None
            poses.append(T)
            if not covariances:
                continue
            _, (J,), _ = reprojection_residual([T], [1], pts, c.corners.uv, k, dataset.noise.pixel_px,
                                               jacobians=True)
            covs.append(np.linalg.inv(J.T @ J + 1e-12 * np.eye(6)))
        else:
            poses.append(c.board_pose)
            covs.append(np.diag(dataset.noise.board_sigmas() ** 2))
    return np.stack(poses), covs

