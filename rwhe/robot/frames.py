"""Frame helpers shared by the kinematics forms (:mod:`rwhe.robot.forms`).

- URDF's ``rpy``: fixed-axis (extrinsic) x, y, z rotations, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
  (:func:`rpy_to_matrix`, :func:`matrix_to_rpy`), and ``xyz + rpy`` poses.
- :func:`with_axes`: the same chain re-expressed so that every joint turns (or slides)
  about a given axis of its own frame with a zero offset; the forms whose joints have no
  offset (URDF, Universal Robots' YAML) are written from it.
- :func:`fold_tool`: the flange-to-tool difference moved into the last joint's origin, where it
  turns about and slides along that joint's axis (forms that end at the flange are written from it).
- :func:`joint_frames`: each joint's frame in the base at the zero joint values.
"""

from __future__ import annotations

import math

import numpy as np

from rwhe.robot.chain import Chain, ChainJoint, joint_motion, rotation_about

Z_AXIS = np.array([0.0, 0.0, 1.0])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF ``rpy`` (rad) to a rotation (3, 3): ``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix`: ``(roll, pitch, yaw)`` with pitch in [-pi/2, pi/2]; at
    pitch = +-pi/2 (gimbal lock) roll is 0 and yaw takes the whole rotation about z."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def xyz_rpy_to_pose(xyz, rpy) -> np.ndarray:
    """A URDF ``<origin xyz rpy>``: ``Trans(xyz) @ Rot(rpy)`` (4, 4; metres, radians)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*rpy)
    T[:3, 3] = xyz
    return T


def pose_to_xyz_rpy(T: np.ndarray) -> tuple[list[float], list[float]]:
    """Inverse of :func:`xyz_rpy_to_pose`."""
    return [float(v) for v in T[:3, 3]], list(matrix_to_rpy(T[:3, :3]))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector ``a`` to unit vector ``b`` (the identity when equal)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if np.array_equal(a, b):
        return np.eye(3)
    c = float(np.clip(a @ b, -1.0, 1.0))
    k = np.cross(a, b)
    s = float(np.linalg.norm(k))
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_about(perp / np.linalg.norm(perp), math.pi)
    return rotation_about(k / s, math.atan2(s, c))


def with_axes(chain: Chain, axes=None) -> Chain:
    """The same forward kinematics with every offset folded into its origin and joint i's
    axis equal to ``axes[i]`` (default z) in its own frame.

    ``origin_i @ M(axis, q + offset) = (origin_i @ M(axis, offset)) @ M(axis, q)``; then
    joint i's frame turns by ``R_i`` (``R_i @ axes[i] = axis_i``): ``origin_i <- R_{i-1}^T
    origin_i R_i`` and ``T_flange_tool <- R_n^T T_flange_tool``.  A joint that already has
    the axis keeps its frame exactly.
    """
    targets = [Z_AXIS] * chain.dof if axes is None else [np.asarray(a, dtype=float) for a in axes]
    joints, prev = [], np.eye(4)
    for j, a0 in zip(chain.joints, targets):
        origin = j.origin @ joint_motion(j, j.offset) if j.offset else j.origin.copy()
        R = np.eye(4)
        R[:3, :3] = rotation_between(a0 / np.linalg.norm(a0), j.axis)
        origin = prev.T @ origin @ R if not np.array_equal(R, np.eye(4)) or not np.array_equal(prev, np.eye(4)) \
            else origin
        joints.append(ChainJoint(origin, a0, 0.0, j.type, j.name))
        prev = R
    tool = prev.T @ chain.T_flange_tool if not np.array_equal(prev, np.eye(4)) else chain.T_flange_tool
    return Chain(tuple(joints), tool, chain.name)


def fold_tool(chain: Chain, T_target: np.ndarray, tol: float = 1e-12) -> Chain | None:
    """The same forward kinematics with ``T_flange_tool = T_target``, the difference
    ``D = T_flange_tool @ inv(T_target)`` moved into the last joint's origin; possible where ``D``
    turns about and slides along the last joint's axis (it then commutes with the joint's motion).
    None where it does not."""
    D = chain.T_flange_tool @ np.linalg.inv(T_target)
    last = chain.joints[-1]
    M = joint_motion(last, 1.0)
    if np.abs(M @ D - D @ M).max() > tol:
        return None
    joints = chain.joints[:-1] + (ChainJoint(last.origin @ D, last.axis, last.offset, last.type, last.name),)
    return Chain(joints, np.asarray(T_target, dtype=float).copy(), chain.name)


def joint_frames(chain: Chain) -> list[np.ndarray]:
    """Each joint's frame (4, 4) in the base at zero joint values (offsets applied), before its motion:
    ``G_i = prod_{k<i} (origin_k M_k(offset_k)) @ origin_i``."""
    out, T = [], np.eye(4)
    for j in chain.joints:
        T = T @ j.origin
        out.append(T.copy())
        T = T @ joint_motion(j, j.offset)
    return out


__all__ = ["Z_AXIS", "fold_tool", "joint_frames", "matrix_to_rpy", "pose_to_xyz_rpy", "rotation_between",
           "rpy_to_matrix", "with_axes", "xyz_rpy_to_pose"]
