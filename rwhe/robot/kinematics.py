"""Forward kinematics of serial robots from Denavit-Hartenberg tables.

A :class:`Kinematics` turns joint values into ``T_base_tool`` (4, 4):
``T_base_tool = T_base_flange(q) @ T_flange_tool`` with the flange pose the
product of one link transform per joint.  Lengths are metres, angles radians;
:meth:`Kinematics.forward` also takes revolute joints in degrees.

Conventions, per joint row ``(a, alpha, d, theta)`` (``theta`` is the offset
added to a revolute joint's value; a prismatic joint's value is added to ``d``):

- ``standard`` (Denavit-Hartenberg 1955, as Universal Robots publish theirs):
  ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; joint i turns about
  ``z_{i-1}``.
- ``modified`` (Craig): the row holds ``a_{i-1}, alpha_{i-1}, d_i, theta_i``
  and ``T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)``; joint i turns
  about ``z_i``.

Built-in tables (:data:`MODELS`, selected with :func:`robot`) are Universal
Robots' published standard DH parameters ("DH parameters for calculations of
kinematics and dynamics", universal-robots.com) for UR3e, UR5e, UR10e and the
CB-series UR3, UR5, UR10.  Their base frame is the controller's ``Base`` frame
and their flange frame the controller's tool flange (the TCP with a zero TCP
offset); joint values are those the controller reports (``actual_q``).

Beside them, Franka Robotics' FR3 and Panda (:data:`MODEL_CONVENTION` ``modified``):
the one modified-DH (Craig) table Franka publish for both arms ("Robot and
interface specifications", Denavit-Hartenberg parameters), with the flange
``Tz(0.107 m)`` (:data:`MODEL_FLANGE`) after joint 7.  Their base frame is
``fr3_link0`` / ``panda_link0`` and their flange frame ``link8`` (libfranka's
flange ``F``; the Franka Hand's default EE frame is a further
``Rz(-45 deg) Tz(0.1034 m)``, to be given as ``flange_to_tool``).  Every other
model module (Universal Robots' calibration files, URDF chains, products of
exponentials) reads into :class:`rwhe.robot.chain.Chain` instead; :mod:`rwhe.robot.forms`
is the facade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from rwhe.errors import InputError

CONVENTIONS = ("standard", "modified")
JOINT_TYPES = ("revolute", "prismatic")
JOINT_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}


@dataclass(frozen=True)
class Joint:
    """One DH row: ``a`` and ``d`` in metres, ``alpha`` and ``theta`` (offset) in radians."""

    a: float
    alpha: float
    d: float
    theta: float = 0.0
    type: str = "revolute"

    def __post_init__(self):
        if self.type not in JOINT_TYPES:
            raise InputError(f"unknown joint type {self.type!r}; expected revolute or prismatic",
                             field="kinematics.dh")
        for k in ("a", "alpha", "d", "theta"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"{k} must be a finite number, got {v!r}", field="kinematics.dh")
            object.__setattr__(self, k, float(v))


def _ur(d1, a2, a3, d4, d5, d6) -> tuple[Joint, ...]:
    h = math.pi / 2
    return (Joint(0.0, h, d1), Joint(a2, 0.0, 0.0), Joint(a3, 0.0, 0.0),
            Joint(0.0, h, d4), Joint(0.0, -h, d5), Joint(0.0, 0.0, d6))


def _franka() -> tuple[Joint, ...]:
    """Franka's modified-DH rows (a_{i-1}, alpha_{i-1}, d_i), no joint offsets."""
    h = math.pi / 2
    return (Joint(0.0, 0.0, 0.333), Joint(0.0, -h, 0.0), Joint(0.0, h, 0.316), Joint(0.0825, h, 0.0),
            Joint(-0.0825, -h, 0.384), Joint(0.0, h, 0.0), Joint(0.088, h, 0.0))


# Universal Robots' published standard DH parameters (metres): d1, a2, a3, d4, d5, d6; Franka's table.
MODELS: dict[str, tuple[Joint, ...]] = {
    "UR3e": _ur(0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "UR5e": _ur(0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "UR10e": _ur(0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "UR3": _ur(0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "UR5": _ur(0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "UR10": _ur(0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
    "FR3": _franka(),
    "Panda": _franka(),
}
#: Convention of each built-in table that is not ``standard``.
MODEL_CONVENTION: dict[str, str] = {"FR3": "modified", "Panda": "modified"}
_F = np.eye(4)
_F[2, 3] = 0.107
#: Fixed flange transform after the last row of a built-in table (4, 4, m), where it is not the identity.
MODEL_FLANGE: dict[str, np.ndarray] = {"FR3": _F, "Panda": _F}


@dataclass(frozen=True, eq=False)
class Kinematics:
    """A serial chain: DH rows, their convention, and the flange-to-tool offset.

    ``T_flange_tool`` (4, 4, metres) is the TCP offset; the identity makes the
    tool frame the flange.  ``name`` is the model name of built-in tables.
    """

    joints: tuple[Joint, ...]
    convention: str = "standard"
    T_flange_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str | None = None

    def __post_init__(self):
        if self.convention not in CONVENTIONS:
            raise InputError(f"unknown convention {self.convention!r}; expected standard or modified",
                             field="kinematics.convention")
        joints = tuple(self.joints)
        if not joints:
            raise InputError("the kinematics has no joints", field="kinematics.dh")
        object.__setattr__(self, "joints", joints)
        T = np.asarray(self.T_flange_tool, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"flange_to_tool must be 4x4, got shape {T.shape}",
                             field="kinematics.flange_to_tool")
        object.__setattr__(self, "T_flange_tool", T)

    @property
    def dof(self) -> int:
        return len(self.joints)

    def forward(self, q, unit: str = "rad") -> np.ndarray:
        """``T_base_tool`` (..., 4, 4) of joint values ``q`` (..., dof).

        Revolute joints in ``unit`` (``rad`` or ``deg``), prismatic ones in metres.
        """
        if unit not in JOINT_UNITS:
            raise InputError(f"unknown joint unit {unit!r}; expected rad or deg", field="kinematics.joint_unit")
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != self.dof:
            raise InputError(f"expected {self.dof} joint values, got shape {q.shape}", field="joints")
        scale = np.array([JOINT_UNITS[unit] if j.type == "revolute" else 1.0 for j in self.joints])
        return self.chain.forward(q * scale)

    @cached_property
    def chain(self):
        """The :class:`rwhe.robot.chain.Chain` of this table (:func:`rwhe.robot.chain.from_dh`): the one
        forward kinematics every form of a robot model goes through."""
        from rwhe.robot.chain import from_dh

        return from_dh(self)


def robot(model: str, T_flange_tool=None) -> Kinematics:
    """The built-in kinematics of ``model`` (a key of :data:`MODELS`, case-insensitive);
    ``T_flange_tool`` (4, 4, m) follows the model's flange."""
    names = {k.lower(): k for k in MODELS}
    key = names.get(str(model).lower())
    if key is None:
        raise InputError(f"unknown robot model {model!r}; expected one of {', '.join(MODELS)}",
                         field="kinematics.model")
    tool = np.eye(4) if T_flange_tool is None else np.asarray(T_flange_tool, dtype=float)
    if key in MODEL_FLANGE:
        tool = MODEL_FLANGE[key] @ tool
    return Kinematics(MODELS[key], MODEL_CONVENTION.get(key, "standard"), tool, key)


def forward(model, q, unit: str = "rad") -> np.ndarray:
    """``T_base_tool`` (..., 4, 4) of joint values ``q`` (..., dof) for a model name, a Kinematics or a
    :class:`rwhe.robot.chain.Chain` (revolute joints in ``unit``, prismatic ones in metres)."""
    from rwhe.robot.chain import Chain

    if isinstance(model, Chain):
        if unit not in JOINT_UNITS:
            raise InputError(f"unknown joint unit {unit!r}; expected rad or deg", field="kinematics.joint_unit")
        q = np.array(q, dtype=float)
        revolute = np.array([j.type == "revolute" for j in model.joints])
        if q.ndim and q.shape[-1] == model.dof:
            q[..., revolute] *= JOINT_UNITS[unit]
        return model.forward(q)
    kin = model if isinstance(model, Kinematics) else robot(model)
    return kin.forward(q, unit)
