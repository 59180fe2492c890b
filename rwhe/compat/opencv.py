"""OpenCV's hand-eye functions on rwhe's graph: same arguments, same returns.

:func:`calibrateHandEye` and :func:`calibrateRobotWorldHandEye` take OpenCV's
argument lists (lists of 3x3 rotations, or 3-vector rotation vectors, and
3x1 translations) and return what OpenCV returns (3x3 rotation matrices, 3x1
translations, float64).  The ``method`` flag selects the closed form that
starts the solve (OpenCV's own function, :mod:`rwhe.estimation.closed_form`); rwhe's
``stochastic`` graph then refines it: one prior per capture on the robot
pose, one pose factor per capture on the target pose, both unknowns and
every robot pose estimated jointly (maximum likelihood under the noise model).

OpenCV's names in rwhe's frames (``T_a_b`` = pose of b in a):

- ``calibrateHandEye``: gripper2base = ``T_base_tool``, target2cam =
  ``T_camera_board``, the result cam2gripper = ``T_tool_camera``.  (For a
  stationary camera OpenCV's recipe passes base2gripper as gripper2base and
  gets cam2base; that works here the same way.)
- ``calibrateRobotWorldHandEye``: world2cam = ``T_camera_world`` (the board
  is the world), base2gripper = ``T_tool_base``; results base2world =
  ``T_world_base`` and gripper2cam = ``T_camera_tool``.

``noise`` (a :class:`rwhe.Noise`) gives the sigmas of the model; the default
is :class:`rwhe.Noise`'s: robot poses 0.05 deg and 0.5 mm, target poses
0.1 deg and 1 mm, each per axis (one standard deviation).  Translations are in
the caller's length unit; give ``noise`` in the same unit (the defaults assume
metres).  With ``return_covariance`` the functions also return the covariance
of the results in GTSAM Pose3 local coordinates ``[rx, ry, rz (rad), tx, ty,
tz]`` (perturbation ``T <- T @ Exp(xi)``, translation in the result's own
child frame): 6x6 for cam2gripper; 12x12 for (base2world, gripper2cam), in
that order.
"""

from __future__ import annotations

import numpy as np

from rwhe.errors import DegenerateError, InputError
from rwhe.geometry import adjoint
from rwhe.problem import Capture, Dataset, Noise
from rwhe.setups import Setup, invert

# OpenCV's flag values (cv2.CALIB_HAND_EYE_*, cv2.CALIB_ROBOT_WORLD_HAND_EYE_*), fixed by its API.
HAND_EYE_METHODS = {0: "tsai", 1: "park", 2: "horaud", 3: "andreff", 4: "daniilidis"}
ROBOT_WORLD_METHODS = {0: "shah", 1: "li"}


def _transforms(R, t, name_R: str, name_t: str) -> np.ndarray:
    """(n, 4, 4) from OpenCV's lists of rotations (3x3 or rotation vectors) and translations."""
    if len(R) != len(t):
        raise InputError(f"{len(R)} rotations but {len(t)} translations", field=name_t)
    out = []
    for i, (r, v) in enumerate(zip(R, t)):
        r = np.asarray(r, dtype=float)
        v = np.asarray(v, dtype=float).reshape(-1)
        if r.size == 3:
            from rwhe.poses import rotvec_to_matrix
            r = rotvec_to_matrix(r.reshape(3))
        if r.shape != (3, 3) or v.size != 3:
            raise InputError(f"expected a 3x3 matrix or 3-vector and a 3-vector, got shapes {r.shape} and "
                             f"{v.shape}", capture=i, field=f"{name_R}, {name_t}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(v))):
            raise InputError("must be finite", capture=i, field=f"{name_R}, {name_t}")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = r, v
        out.append(T)
    if len(out) < 3:
        raise InputError(f"at least 3 motions are needed, got {len(out)}", field=name_R)
    return np.stack(out)


def _solve(tool_poses: np.ndarray, board_poses: np.ndarray, init: str, noise: Noise | None):
    from rwhe.estimation.batch import solve

    ds = Dataset(setup=Setup.EYE_IN_HAND, noise=noise or Noise(), source="<opencv>",
                 captures=tuple(Capture(tool_pose=B, board_pose=A, name=str(i))
                                for i, (B, A) in enumerate(zip(tool_poses, board_poses))))
    # the independent model (docs/opencv.md): one X, as calibrateHandEye returns, not a field's
    try:
        return solve(ds, "stochastic", init=init, outliers=None, robot_errors="independent")
    except InputError:
        raise
    except Exception:          # the named closed form broke down on this data (cv2.error, DegenerateError)
        return solve(ds, "stochastic", init="auto", outliers=None, robot_errors="independent")


def _covariance(result) -> np.ndarray:
    if result.covariance is None:
        raise DegenerateError("the motions do not determine the result, so there is no covariance: "
                              + (result.diagnosis.message() if result.diagnosis is not None else ""))
    return result.covariance


def calibrateHandEye(R_gripper2base, t_gripper2base, R_target2cam, t_target2cam, method: int = 0, *,
                     return_covariance: bool = False, noise: Noise | None = None):
    """OpenCV's ``cv2.calibrateHandEye`` (AX = XB): ``(R_cam2gripper, t_cam2gripper)``.

    Returns ``T_tool_camera`` as a 3x3 rotation and a 3x1 translation, and with
    ``return_covariance`` its 6x6 covariance as a third value.  ``method`` is
    one of OpenCV's CALIB_HAND_EYE_* flags (TSAI, PARK, HORAUD, ANDREFF,
    DANIILIDIS): the closed form that starts the refinement.
    """
    if method not in HAND_EYE_METHODS:
        raise InputError(f"unknown method {method!r}; expected one of OpenCV's CALIB_HAND_EYE_* flags "
                         f"{sorted(HAND_EYE_METHODS)}", field="method")
    B = _transforms(R_gripper2base, t_gripper2base, "R_gripper2base", "t_gripper2base")
    A = _transforms(R_target2cam, t_target2cam, "R_target2cam", "t_target2cam")
    if len(A) != len(B):
        raise InputError(f"{len(B)} gripper poses but {len(A)} target poses", field="R_target2cam")
    r = _solve(B, A, HAND_EYE_METHODS[method], noise)
    out = (r.X[:3, :3].copy(), r.X[:3, 3:4].copy())
    return out + (_covariance(r)[:6, :6].copy(),) if return_covariance else out


def calibrateRobotWorldHandEye(R_world2cam, t_world2cam, R_base2gripper, t_base2gripper, method: int = 0, *,
                               return_covariance: bool = False, noise: Noise | None = None):
    """OpenCV's ``cv2.calibrateRobotWorldHandEye`` (AX = ZB):
    ``(R_base2world, t_base2world, R_gripper2cam, t_gripper2cam)``.

    ``method`` is CALIB_ROBOT_WORLD_HAND_EYE_SHAH or _LI (the starting closed
    form).  With ``return_covariance`` a fifth value: the 12x12 covariance of
    (base2world, gripper2cam).
    """
    if method not in ROBOT_WORLD_METHODS:
        raise InputError(f"unknown method {method!r}; expected one of OpenCV's CALIB_ROBOT_WORLD_HAND_EYE_* "
                         f"flags {sorted(ROBOT_WORLD_METHODS)}", field="method")
    A = _transforms(R_world2cam, t_world2cam, "R_world2cam", "t_world2cam")            # T_camera_board
    Binv = _transforms(R_base2gripper, t_base2gripper, "R_base2gripper", "t_base2gripper")  # T_tool_base
    if len(A) != len(Binv):
        raise InputError(f"{len(A)} world poses but {len(Binv)} gripper poses", field="R_base2gripper")
    r = _solve(invert(Binv), A, ROBOT_WORLD_METHODS[method], noise)
    base2world, gripper2cam = invert(r.Z), invert(r.X)
    out = (base2world[:3, :3].copy(), base2world[:3, 3:4].copy(), gripper2cam[:3, :3].copy(),
           gripper2cam[:3, 3:4].copy())
    if not return_covariance:
        return out
    C = _covariance(r)
    # inv(T Exp(xi)) = inv(T) Exp(-Ad(T) xi): reorder to (Z, X) and carry through the adjoints
    P = np.zeros((12, 12))
    P[:6, 6:] = P[6:, :6] = np.eye(6)
    J = np.zeros((12, 12))
    J[:6, :6], J[6:, 6:] = adjoint(r.Z), adjoint(r.X)
    Cr = P @ C @ P.T
    return out + (J @ Cr @ J.T,)
