"""One internal form of a serial robot's kinematics, and its error parameters.

A :class:`Chain` is a list of joints, each a fixed ``origin`` (4, 4, metres: the
joint's frame in the previous joint's moved frame), a unit ``axis`` in that frame,
an ``offset`` added to the joint value and a ``type``; then ``T_flange_tool``::

    T_base_tool(q) = origin_1 @ M_1(q_1 + offset_1) @ ... @ origin_n @ M_n(q_n + offset_n) @ T_flange_tool

with ``M_i`` a rotation about ``axis_i`` (revolute, radians) or a translation along
it (prismatic, metres).  Every input form (DH tables of either convention, Universal
Robots' calibration files, URDF chains, products of exponentials) converts to this
one; :func:`from_dh` converts a :class:`rwhe.robot.kinematics.Kinematics`.

Error parameters (:meth:`Chain.forward`'s ``params``, 7 per joint, joint i's at
``params[7i:7i+7]``): ``[w (3, rad), v (3, m), d_offset]`` with
``origin_i <- origin_i @ Exp([w, v])`` (GTSAM Pose3 local coordinates, rotation
first) and ``offset_i <- offset_i + d_offset``.  This is the local product of
exponentials: each joint's fixed transform may err in all six directions, so no
parameter is singular when neighbouring axes are parallel (classical DH is, at UR
joints 2-4).  The set is redundant (a rotation of ``origin_i`` about its own axis
is the offset; a shift along a revolute axis moves into the next origin) and some
directions are taken up by the camera and board poses; which ones the data
determine is decided by the estimator from its information matrix, not here.

Jacobians (:meth:`Chain.forward` with ``jacobians=True``) are in the tangent of
``T_base_tool`` at the tool, GTSAM's right perturbation ``T <- T @ Exp(xi)``,
``xi = [w, v]``: ``dT/dparams`` (..., 6, 7n) and ``dT/dq`` (..., 6, n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwhe.errors import InputError
from rwhe.geometry import adjoint, inverse, so3_exp

JOINT_TYPES = ("revolute", "prismatic")
PARAMS_PER_JOINT = 7
PARAM_LABELS = ("origin rotation x", "origin rotation y", "origin rotation z",
                "origin translation x", "origin translation y", "origin translation z", "offset")


def _finite_pose(T, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{what} must be a finite 4x4 matrix, got shape {T.shape}", field=what)
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 0:
        raise InputError(f"{what} is not a rigid transform (its rotation is not orthonormal, or its last row "
                         "is not 0 0 0 1)", field=what)
    return T


@dataclass(frozen=True, eq=False)
class ChainJoint:
    """One joint: ``origin`` (4, 4, m), unit ``axis`` (3,), ``offset`` (rad or m), ``type``, ``name``."""

    origin: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    type: str = "revolute"
    name: str | None = None

    def __post_init__(self):
        if self.type not in JOINT_TYPES:
            raise InputError(f"unknown joint type {self.type!r}; expected revolute or prismatic",
                             field="kinematics.chain.type")
        object.__setattr__(self, "origin", _finite_pose(self.origin, "kinematics.chain.origin"))
        a = np.asarray(self.axis, dtype=float).reshape(-1)
        n = float(np.linalg.norm(a)) if a.shape == (3,) and np.all(np.isfinite(a)) else 0.0
        if n < 1e-9:
            raise InputError(f"a joint axis must be a non-zero 3-vector, got {self.axis!r}",
                             field="kinematics.chain.axis")
        object.__setattr__(self, "axis", a / n)
        if not (isinstance(self.offset, (int, float, np.floating)) and math.isfinite(self.offset)):
            raise InputError(f"offset must be a finite number, got {self.offset!r}", field="kinematics.chain.offset")
        object.__setattr__(self, "offset", float(self.offset))

    @property
    def twist(self) -> np.ndarray:
        """The joint's unit twist ``[w, v]`` in its own frame: ``[axis, 0]`` or ``[0, axis]``."""
        z = np.zeros(3)
        return np.concatenate([self.axis, z] if self.type == "revolute" else [z, self.axis])


def rotation_about(axis: np.ndarray, angle) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about the unit ``axis`` by ``angle`` (...,)."""
    return so3_exp(np.multiply.outer(np.asarray(angle, dtype=float), np.asarray(axis, dtype=float)))


def joint_motion(joint: ChainJoint, value) -> np.ndarray:
    """``M(value)`` (..., 4, 4): the joint's motion for joint values (...,) (offset already added)."""
    value = np.asarray(value, dtype=float)
    M = np.broadcast_to(np.eye(4), value.shape + (4, 4)).copy()
    if joint.type == "revolute":
        M[..., :3, :3] = rotation_about(joint.axis, value)
    else:
        M[..., :3, 3] = value[..., None] * joint.axis
    return M


def _expmap(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GTSAM's Pose3 ``Expmap(xi)`` (4, 4) and its right Jacobian ``ExpmapDerivative(xi)`` (6, 6)."""
    import gtsam

    xi = np.asarray(xi, dtype=float)
    if not np.any(xi):
        return np.eye(4), np.eye(6)
    return gtsam.Pose3.Expmap(xi).matrix(), gtsam.Pose3.ExpmapDerivative(xi)


@dataclass(frozen=True, eq=False)
class Chain:
    """A serial chain of :class:`ChainJoint`, then ``T_flange_tool`` (4, 4, m); ``name`` of built-in models."""

    joints: tuple[ChainJoint, ...]
    T_flange_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str | None = None

    def __post_init__(self):
        joints = tuple(self.joints)
        if not joints:
            raise InputError("the kinematics has no joints", field="kinematics.chain")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "T_flange_tool", _finite_pose(self.T_flange_tool, "kinematics.flange_to_tool"))

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def n_params(self) -> int:
        """Length of the error-parameter vector: 7 per joint."""
        return PARAMS_PER_JOINT * self.dof

    def param_names(self) -> list[str]:
        """Names of the error parameters in order, e.g. ``"joint 2 origin translation x"``."""
        return [f"joint {i + 1} {lab}" for i in range(self.dof) for lab in PARAM_LABELS]

    def _check(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != self.dof:
            raise InputError(f"expected {self.dof} joint values, got shape {q.shape}", field="joints")
        return q

    def forward(self, q, params=None, *, jacobians: bool = False):
        """``T_base_tool`` (..., 4, 4) at joint values ``q`` (..., dof) (revolute rad, prismatic m).

        ``params``: error parameters (7 dof,) or None (the nominal chain).  With
        ``jacobians`` returns ``(T, J_params (..., 6, 7 dof), J_q (..., 6, dof))``.
        """
        q = self._check(q)
        n = self.dof
        p = np.zeros(self.n_params) if params is None else np.asarray(params, dtype=float).reshape(-1)
        if p.shape != (self.n_params,):
            raise InputError(f"expected {self.n_params} kinematic parameters, got {p.size}", field="kinematics.params")
        batch = q.shape[:-1]
        origins, exp_jac = [], []
        for i, j in enumerate(self.joints):
            E, Jr = _expmap(p[7 * i:7 * i + 6])
            origins.append(j.origin @ E)
            exp_jac.append(Jr)
        motions = [joint_motion(j, q[..., i] + j.offset + p[7 * i + 6]) for i, j in enumerate(self.joints)]
        # suffix after joint i's motion: S_i = origin_{i+1} M_{i+1} ... T_flange_tool
        S = np.broadcast_to(self.T_flange_tool, batch + (4, 4)).copy()
        after_motion, after_origin = [None] * n, [None] * n
        for i in range(n - 1, -1, -1):
            after_motion[i] = S
            S = motions[i] @ S
            after_origin[i] = S
            S = origins[i] @ S
        T = S
        if not jacobians:
            return T
        J_p = np.zeros(batch + (6, self.n_params))
        J_q = np.zeros(batch + (6, n))
        for i, j in enumerate(self.joints):
            col = adjoint(inverse(after_motion[i])) @ j.twist
            J_q[..., :, i] = col
            J_p[..., :, 7 * i + 6] = col
            J_p[..., :, 7 * i:7 * i + 6] = adjoint(inverse(after_origin[i])) @ exp_jac[i]
        return T, J_p, J_q

    def perturbed(self, params) -> Chain:
        """The chain with the error ``params`` applied to its origins and offsets (same FK as
        ``forward(q, params)``)."""
        p = np.asarray(params, dtype=float).reshape(-1)
        if p.shape != (self.n_params,):
            raise InputError(f"expected {self.n_params} kinematic parameters, got {p.size}", field="kinematics.params")
        joints = []
        for i, j in enumerate(self.joints):
            E, _ = _expmap(p[7 * i:7 * i + 6])
            joints.append(ChainJoint(j.origin @ E, j.axis, j.offset + p[7 * i + 6], j.type, j.name))
        return Chain(tuple(joints), self.T_flange_tool, self.name)

    def to_dict(self) -> dict:
        """The result file's ``kinematics.chain`` form: ``{"chain": [{origin, axis, offset, type}],
        "flange_to_tool"}`` (metres, radians)."""
        out = []
        for j in self.joints:
            d = {"origin": j.origin.tolist(), "axis": j.axis.tolist(), "offset": j.offset, "type": j.type}
            if j.name is not None:
                d["name"] = j.name
            out.append(d)
        d = {"chain": out, "flange_to_tool": self.T_flange_tool.tolist()}
        if self.name is not None:
            d["name"] = self.name
        return d

    @staticmethod
    def from_dict(d: dict) -> Chain:
        """Inverse of :meth:`to_dict`."""
        joints = tuple(ChainJoint(np.array(j["origin"], dtype=float), np.array(j["axis"], dtype=float),
                                  float(j.get("offset", 0.0)), j.get("type", "revolute"), j.get("name"))
                       for j in d["chain"])
        return Chain(joints, np.array(d.get("flange_to_tool", np.eye(4)), dtype=float), d.get("name"))


def _rz(theta: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_about(np.array([0.0, 0.0, 1.0]), theta)
    return T


def _rx(alpha: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_about(np.array([1.0, 0.0, 0.0]), alpha)
    return T


def _tz(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _tx(a: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = a
    return T


def from_dh(kin) -> Chain:
    """The :class:`Chain` of a DH :class:`rwhe.robot.kinematics.Kinematics` (same forward kinematics).

    Standard rows ``Rz(theta + q) Tz(d) Tx(a) Rx(alpha)``: joint i turns about z of
    the previous link's frame, so its origin is the previous row's ``Tz(d) Tx(a)
    Rx(alpha)`` and the last one's goes into ``T_flange_tool``.  Modified (Craig)
    rows ``Rx(alpha) Tx(a) Rz(theta + q) Tz(d)``: the origin is the previous row's
    ``Tz(d)`` then this row's ``Rx(alpha) Tx(a)``.  A revolute joint's offset is
    ``theta``; a prismatic joint's offset is ``d`` and its ``theta`` is fixed.
    """
    joints = []
    carry = np.eye(4)
    for row in kin.joints:
        revolute = row.type == "revolute"
        if kin.convention == "standard":
            origin = carry if revolute else carry @ _rz(row.theta)
            carry = (_tz(row.d) if revolute else np.eye(4)) @ _tx(row.a) @ _rx(row.alpha)
        else:
            origin = carry @ _rx(row.alpha) @ _tx(row.a) @ (np.eye(4) if revolute else _rz(row.theta))
            carry = _tz(row.d) if revolute else np.eye(4)
        joints.append(ChainJoint(origin, np.array([0.0, 0.0, 1.0]), row.theta if revolute else row.d, row.type))
    return Chain(tuple(joints), carry @ kin.T_flange_tool, kin.name)


__all__ = ["JOINT_TYPES", "PARAMS_PER_JOINT", "PARAM_LABELS", "Chain", "ChainJoint", "from_dh", "joint_motion",
           "rotation_about"]
