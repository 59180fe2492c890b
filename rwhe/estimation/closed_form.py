"""Closed-form initial values: AX=XB and AX=ZB from per-capture board poses.

Letters, as in the literature: for OpenCV's ``calibrateHandEye`` (AX=XB) we
pass the robot motion ``T_base_tool`` (eye-in-hand) or its inverse
``T_tool_base`` (eye-to-hand) as "gripper2base" and ``T_camera_board`` as
"target2cam"; the answer "cam2gripper" is our X (``T_tool_camera``, resp.
``T_base_camera``).  For ``calibrateRobotWorldHandEye`` (A X = Z B, OpenCV's
letters): A = ``T_camera_board``, B = ``inv(T_base_tool)`` (eye-in-hand) or
``T_base_tool`` (eye-to-hand); OpenCV's X ("base2world") is the inverse of our
Z and OpenCV's Z ("gripper2cam") the inverse of our X.

Method names: ``tsai park horaud andreff daniilidis`` (AX=XB, the board pose
then by averaging) and ``shah li`` (AX=ZB).  ``auto`` runs them all and keeps
the one whose pose chain is most consistent with the data.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from rwhe.errors import DegenerateError
from rwhe.geometry import skew
from rwhe.numeric import median
from rwhe.poses import average_transforms, rotation_angle, se3_log
from rwhe.setups import Setup, invert

AXXB_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
AXZB_METHODS = ("shah", "li")
METHODS = AXXB_METHODS + AXZB_METHODS


@dataclass(frozen=True, eq=False)
class Initial:
    """A closed-form estimate and how well its pose chain fits."""

    X: np.ndarray
    Z: np.ndarray
    method: str
    score: float


def _split(T):
    return [np.ascontiguousarray(t[:3, :3]) for t in T], [np.ascontiguousarray(t[:3, 3:4]) for t in T]


def closed_form(setup: Setup, tool_poses: np.ndarray, board_poses: np.ndarray, method: str):
    """(X, Z) from one closed-form method.

    ``tool_poses`` (n, 4, 4) ``T_base_tool``; ``board_poses`` (n, 4, 4) ``T_camera_board``.
    """
    import cv2

    B = np.asarray(tool_poses, float)
    A = np.asarray(board_poses, float)
    s = setup.robot_sign
    if method in AXXB_METHODS:
        flag = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
                "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
                "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}[method]
        G = B if s < 0 else invert(B)
        Rg, tg = _split(G)
        Rt, tt = _split(A)
        R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=flag)
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, t.ravel()
        Bs = B if s > 0 else invert(B)
        Z = average_transforms(invert(Bs) @ X @ A)       # Z = B^-s X A
        return X, Z
    if method in AXZB_METHODS:
        flag = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}[method]
        Bcv = B if s > 0 else invert(B)
        Ra, ta = _split(A)
        Rb, tb = _split(Bcv)
        R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(Ra, ta, Rb, tb, method=flag)
        Zinv = np.eye(4)
        Zinv[:3, :3], Zinv[:3, 3] = R_bw, t_bw.ravel()
        Xinv = np.eye(4)
        Xinv[:3, :3], Xinv[:3, 3] = R_gc, t_gc.ravel()
        return invert(Xinv), invert(Zinv)
    raise ValueError(f"unknown initialisation method {method!r}; expected auto or one of {', '.join(METHODS)}")


def chain_residuals(setup: Setup, X, Z, tool_poses, board_poses) -> np.ndarray:
    """Per-capture pose-chain error ``Log(inv(A_i) inv(X) B_i^s Z)``, (n, 6) [w rad, v m]."""
    B = tool_poses if setup.robot_sign > 0 else invert(tool_poses)
    return se3_log(invert(board_poses) @ invert(X) @ B @ Z)


def initialise(setup: Setup, tool_poses, board_poses, method: str = "auto", *,
               rotation_sigma: float = 1e-3, translation_sigma: float = 1e-3) -> Initial:
    """Closed-form initial values; ``auto`` keeps the best-fitting method.

    The fit score is the median over captures of the squared pose-chain
    error, rotation in units of ``rotation_sigma`` (rad) and translation in
    units of ``translation_sigma`` (m).
    """
    B = np.asarray(tool_poses, float)
    A = np.asarray(board_poses, float)
    if setup.scara:
        if method not in ("auto", "scara"):
            raise ValueError(f"SCARA setups initialise with their own 4-DOF closed form, not {method!r}")
        X, Z = scara_closed_form(setup, B, A)
        return Initial(X, Z, "scara", _score(setup, X, Z, B, A, rotation_sigma, translation_sigma))
    if method != "auto" and method not in METHODS:
        raise ValueError(f"unknown initialisation method {method!r}; expected auto or one of {', '.join(METHODS)}")
    if method in ONE_SYSTEM:
        return _checked_one_system(setup, B, A, method, rotation_sigma, translation_sigma)
    best = None
    for name in _candidates(method):
        if name is None:                      # end of the quick round: stop if it fitted
            if best is not None and best.score < AUTO_GOOD_SCORE:
                break
            continue
        try:
            X, Z = closed_form(setup, B, A, name)
        except Exception:                     # a method that breaks down on this data just loses
            if method != "auto":
                raise
            continue
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
            continue
        score = _score(setup, X, Z, B, A, rotation_sigma, translation_sigma)
        if best is None or score < best.score:
            best = Initial(X, Z, name, score)
    if best is None:
        raise DegenerateError("no closed-form method gave a finite estimate on this data")
    return best


ONE_SYSTEM = ("andreff", "li")   # rotation block and translation solved in one linear system


def _score(setup, X, Z, B, A, rotation_sigma, translation_sigma) -> float:
    e = chain_residuals(setup, X, Z, B, A)
    return float(median((np.linalg.norm(e[:, :3], axis=1) / rotation_sigma) ** 2
                        + (np.linalg.norm(e[:, 3:], axis=1) / translation_sigma) ** 2))


def screw_pitches(tool_poses: np.ndarray, max_captures: int = 200) -> tuple[float, float]:
    """(largest |axis . translation|, largest |translation|) over the relative tool
    motions that rotate by more than 1 deg, metres.

    The pitch is the same for the tool motion and the camera motion it
    conjugates to.  Zero pitch everywhere (every view looking at one point from
    one distance) leaves the scale of ANDREFF's and LI's rotation block undetermined.
    """
    B = np.asarray(tool_poses, float)
    if len(B) > max_captures:
        B = B[np.unique(np.linspace(0, len(B) - 1, max_captures).round().astype(int))]
    i, j = np.triu_indices(len(B), 1)
    rel = invert(B[j]) @ B[i]
    xi = se3_log(rel)
    angle = np.linalg.norm(xi[:, :3], axis=1)
    keep = angle > math.radians(1.0)
    if not keep.any():
        return 0.0, 0.0
    axis = xi[keep, :3] / angle[keep, None]
    t = rel[keep, :3, 3]
    return float(np.max(np.abs(np.sum(axis * t, axis=1)))), float(np.max(np.linalg.norm(t, axis=1)))


def _checked_one_system(setup, B, A, method, rotation_sigma, translation_sigma) -> Initial:
    """ANDREFF or LI, refused where its answer cannot be trusted: where OpenCV's
    solve fails, or where its pose chain fits the captures far worse than
    Shah's (rotation first, then translation) does."""
    def why() -> str:
        pitch, span = screw_pitches(B)
        if pitch < 0.05 * span:
            return (f"; the relative motions are nearly pure rotations (translation along their rotation axes "
                    f"at most {1e3 * pitch:.3g} mm, against motions of up to {1e3 * span:.4g} mm), which leaves "
                    f"{method}'s one linear system without the scale of its rotation; this happens when every view "
                    "looks at the board centre from the same distance: vary the distance between views, or use "
                    "--init shah, park or tsai (docs/opencv.md)")
        return "; use --init shah, park or tsai"
    try:
        X, Z = closed_form(setup, B, A, method)
    except Exception as e:                       # cv2.error "determinant(R) is null"
        text = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        m = re.search(r"error: \(-?\d+:[^)]*\) (.*?)(?: in function .*)?$", text)
        raise DegenerateError(f"init {method}: OpenCV's closed form failed on this data "
                              f"({m.group(1) if m else text}){why()}") from None
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
        raise DegenerateError(f"init {method}: OpenCV's closed form gave a non-finite estimate{why()}")
    score = _score(setup, X, Z, B, A, rotation_sigma, translation_sigma)
    if score > AUTO_GOOD_SCORE:
        try:
            Xs, Zs = closed_form(setup, B, A, "shah")
            ref = _score(setup, Xs, Zs, B, A, rotation_sigma, translation_sigma)
        except Exception:
            ref = math.inf
        if score > 100.0 * ref:
            e = chain_residuals(setup, X, Z, B, A)
            es = chain_residuals(setup, Xs, Zs, B, A)
            raise DegenerateError(
                f"init {method}: its estimate does not fit the captures (median pose-chain translation error "
                f"{1e3 * np.median(np.linalg.norm(e[:, 3:], axis=1)):.4g} mm, against "
                f"{1e3 * np.median(np.linalg.norm(es[:, 3:], axis=1)):.3g} mm from shah){why()}")
    return Initial(X, Z, method, score)


AUTO_QUICK = ("shah", "park", "tsai")   # OpenCV's LI and ANDREFF fail on pure-rotation motions (docs/opencv.md)
AUTO_GOOD_SCORE = 1e3


def _candidates(method: str):
    """Methods to try: ``auto`` tries the quick three one by one (Shah takes
    about 0.6 ms for 30 captures) and stops at the first whose fit is good
    (median normalised chain error below ``AUTO_GOOD_SCORE``); the others
    only when none of those fits."""
    if method != "auto":
        return (method,)
    rest = tuple(m for m in METHODS if m not in AUTO_QUICK)
    quick = []
    for m in AUTO_QUICK:
        quick += [m, None]
    return tuple(quick) + rest


ADVICE_CAPTURES = 200


def motion_advice(setup: Setup, tool_poses: np.ndarray) -> str:
    """What is wrong with the robot motion, in words, or "" when nothing is.

    Articulated robots need relative rotations about at least two axes, of
    30 degrees or more (HALCON's advice: better 60); SCARA robots need large
    yaw differences.
    """
    B = np.asarray(tool_poses, float)
    n = len(B)
    if n < 3:
        return (f"only {n} capture{'' if n == 1 else 's'}: take at least 3, with rotations about two "
                "different axes")
    if setup.scara:
        yaw = np.degrees(np.ptp(np.unwrap(scara_yaw(B[:, :3, :3]))))
        if yaw < 30:
            return (f"the tool's yaw spans only {yaw:.1f} deg: rotate it by 30 deg or more (better 90) "
                    "between captures")
        return ""
    if n > ADVICE_CAPTURES:     # all pairs of 5,000 captures would be 12.5 million poses: subsample evenly
        B = B[np.unique(np.linspace(0, n - 1, ADVICE_CAPTURES).round().astype(int))]
        n = len(B)
    i, j = np.triu_indices(n, 1)
    rel = invert(B[i]) @ B[j]
    angles = np.degrees(rotation_angle(rel[:, :3, :3]))
    top = float(np.max(angles))
    if top < 1.0:
        return ("the tool does not rotate between captures (pure translations): the camera's position on the "
                "tool cannot be found; rotate the tool by 30 deg or more about two different axes")
    from rwhe.poses import so3_log
    axes = so3_log(rel[angles > 1.0][:, :3, :3])
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    _, sv, Vt = np.linalg.svd(axes, full_matrices=False)
    if len(sv) < 2 or sv[1] < 0.1 * sv[0]:
        return ("all relative rotations share one axis (about [{:.2f}, {:.2f}, {:.2f}] in the tool frame): "
                "the translation along it is undetermined; add captures that rotate about a second axis"
                .format(*Vt[0]))
    if top < 30.0:
        return (f"the rotations between captures span only {top:.1f} deg: translations are weakly determined; "
                "rotate by 30 deg or more (better 60) about two axes")
    return ""


def scara_yaw(R: np.ndarray) -> np.ndarray:
    """Rotation angle about base z of SCARA tool rotations (n, 3, 3), radians."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def scara_closed_form(setup: Setup, tool_poses, board_poses) -> tuple[np.ndarray, np.ndarray]:
    """4-DOF closed form for SCARA robots, with the gauge ``t_Z[2] = 0``.

    Both setups read ``X A_i = G_i Z`` with ``G_i = [Rz(phi_i), g_i]``:
    eye-in-hand ``G_i = inv(T_base_tool_i)``, eye-to-hand ``G_i = T_base_tool_i``.
    Relative camera rotations share the axis ``a = R_X^T e_z``; with ``R_0``
    any rotation taking ``a`` to ``e_z``, ``R_X = Rz(alpha) R_0`` and
    ``Rz(-phi_i) R_0 R_A_i = Rz(-alpha) R_Z`` (averaged).  The translations
    ``t_X + Rz(alpha) R_0 t_A_i - Rz(phi_i) t_Z = g_i`` are linear in
    ``(cos alpha, sin alpha, t_X, t_Z[:2])``: one least-squares solve.
    """
    from rwhe.poses import make_transform, matrix_to_rotvec, project_to_rotation

    B = np.asarray(tool_poses, float)
    A = np.asarray(board_poses, float)
    G = invert(B) if setup.moving_camera else B
    phi = scara_yaw(G[:, :3, :3])
    RA = A[:, :3, :3]
    # axis of the camera's relative rotations, sign from the robot's yaw
    d_phi = np.angle(np.exp(1j * (phi[:, None] - phi[None, :])))
    i, j = np.nonzero(np.triu(np.abs(d_phi) > np.radians(5.0)))
    if len(i) == 0:
        raise DegenerateError("the SCARA tool hardly rotates (all yaw differences under 5 deg): "
                              "rotate the tool by 30 deg or more between captures")
    rv = matrix_to_rotvec(RA[i] @ np.swapaxes(RA[j], 1, 2))       # R_Ai R_Aj^T = R_X^T Rz(phi_i - phi_j) R_X
    w = d_phi[i, j]
    a = np.sum(rv * np.sign(w)[:, None], axis=0)
    a /= np.linalg.norm(a)
    # R_0: a -> e_z
    v = np.cross(a, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(v), a[2]
    if s < 1e-12:
        R0 = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = v / s
        K = skew(k)
        R0 = np.eye(3) + s * K + (1 - c) * K @ K
    u = A[:, :3, 3] @ R0.T                                        # R_0 t_A_i
    n = len(B)
    M = np.zeros((3 * n, 7))
    y = (G[:, :3, 3]).reshape(-1)
    Rphi = _rz(phi)
    for k_ in range(n):
        r = slice(3 * k_, 3 * k_ + 3)
        M[r, 0] = [u[k_, 0], u[k_, 1], 0.0]            # cos(alpha) terms
        M[r, 1] = [-u[k_, 1], u[k_, 0], 0.0]           # sin(alpha) terms
        M[r, 2:5] = np.eye(3)                          # t_X
        M[r, 5:7] = -Rphi[k_][:, :2]                   # t_Z x, y (t_Z z = 0: the gauge)
        y[3 * k_ + 2] -= u[k_, 2]
    sol, *_ = np.linalg.lstsq(M, y, rcond=None)
    alpha = math.atan2(sol[1], sol[0])
    RX = _rz(alpha) @ R0
    W = project_to_rotation(np.mean(np.swapaxes(Rphi, 1, 2) @ (RX @ RA), axis=0))   # = R_Z
    X = make_transform(RX, sol[2:5])
    Z = make_transform(W, np.r_[sol[5:7], 0.0])
    return X, Z
