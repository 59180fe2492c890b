"""A :class:`Chain` written back as a Denavit-Hartenberg table, where it is one.

:func:`rwhe.robot.chain.from_dh` turns a table of either convention into a chain; here is the
way back.  The joint lines at zero joint values (point and direction of every axis) fix a
table up to choices that do not change the forward kinematics: the sign of each common
normal, where along two parallel axes their normal sits, and the frame after the last
joint.  ``like`` (the table the chain came from, e.g. the model's nominal one) settles them
so that a table read, converted and written comes back as it was; without it the common
normal points along ``z_i x z_{i+1}``, parallel axes keep the previous origin's height, and
the last frame is the tool's.  The last row takes as much of the way to that frame as its
parameters can (``flange_to_tool`` the rest).

What no table can hold is refused with one :class:`~rwhe.errors.InputError`: standard DH
needs joint 1 on the base z axis (pointing +z, through the origin); modified DH needs it
perpendicular to the base x axis and meeting it.  The result is checked: its forward
kinematics must equal the chain's to 1e-9 m / 1e-9 rad (nearly parallel axes put the common
normal kilometres away, as Universal Robots' own calibrated tables do, and may lose that).
"""

from __future__ import annotations

import math

import numpy as np

from rwhe.errors import InputError
from rwhe.robot.chain import Chain
from rwhe.robot.frames import joint_frames
from rwhe.robot.kinematics import CONVENTIONS, Joint, Kinematics

PARALLEL = 1e-10        # |z_i x z_{i+1}| below which two axes count as parallel
LINE_TOL = 1e-9         # m / rad: joint 1 on the base axis the convention needs
FK_TOL = 1e-9           # m / rad: the table's forward kinematics against the chain's


def _angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle from ``a`` to ``b`` about ``axis`` (all unit, a and b perpendicular to axis)."""
    return math.atan2(float(np.cross(a, b) @ axis), float(a @ b))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    w = v - (v @ axis) * axis
    n = float(np.linalg.norm(w))
    return w / n if n > 1e-9 else None


def _normal(p, u, q, w, current, hint_x, hint_o, prev_x):
    """The common normal of lines (p, u) and (q, w): foot on the first, direction, foot on the second."""
    n = np.cross(u, w)
    s = float(np.linalg.norm(n))
    if s > PARALLEL:
        x = n / s
        d = q - p
        c1 = p + (np.cross(d, w) @ n) / s**2 * u
        c2 = q + (np.cross(d, u) @ n) / s**2 * w
    else:
        anchor = current if hint_o is None else hint_o
        c1 = p + ((anchor - p) @ u) * u
        c2 = q + ((c1 - q) @ w) * w
        gap = c2 - c1
        x = _unit(gap) if np.linalg.norm(gap) > 1e-12 else (
            _perp(hint_x, u) if hint_x is not None and _perp(hint_x, u) is not None else _perp(prev_x, u))
    if hint_x is not None and x @ hint_x < 0:
        x = -x
    return c1, x, c2


def _frame(o, x, z) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 2], T[:3, 1] = x, z, np.cross(z, x)
    T[:3, 3] = o
    return T


def _template(like: Kinematics | None, chain: Chain):
    """The DH frames F_1..F_n of ``like`` at zero joint values, the last moved onto the chain's tool."""
    if like is None:
        return None
    if like.dof != chain.dof:
        raise InputError(f"the table to follow has {like.dof} joints, the chain {chain.dof}", field="kinematics.dh")
    frames, T = [], np.eye(4)
    for row in like.joints:
        T = T @ Kinematics((row,), like.convention).forward(np.zeros(1))
        frames.append(T.copy())
    frames[-1] = chain.forward(np.zeros(chain.dof)) @ np.linalg.inv(like.forward(np.zeros(like.dof))) @ frames[-1]
    return frames


def _base_check(convention: str, p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Where joint 1's axis meets the base axis the convention needs (refused where it does not)."""
    if convention == "standard":
        off = math.hypot(p[0], p[1])
        if np.linalg.norm(u - [0, 0, 1.0]) > LINE_TOL or off > LINE_TOL:
            tilt = math.degrees(math.acos(float(np.clip(u[2], -1, 1))))
            raise InputError(f"not expressible as a standard DH table: joint 1 must turn about the base +z axis "
                             f"(its axis is {tilt:.3g} deg from +z, {off * 1e3:.3g} mm from the origin); write it "
                             "as URDF, POE or a modified table", field="kinematics.chain")
        return np.zeros(3)
    meet = p - (p[1] * u[1] + p[2] * u[2]) / max(u[1] ** 2 + u[2] ** 2, 1e-300) * u
    if abs(u[0]) > LINE_TOL or math.hypot(meet[1], meet[2]) > LINE_TOL:
        raise InputError("not expressible as a modified DH table: joint 1's axis must be perpendicular to the "
                         "base x axis and meet it; write it as URDF or POE", field="kinematics.chain")
    return meet


def dh_of_chain(chain: Chain, convention: str = "standard", like: Kinematics | None = None) -> Kinematics:
    """The DH table (``convention`` standard or modified) with the chain's forward kinematics.

    ``like``: a table whose sign and frame choices to keep (same number of joints).
    """
    if convention not in CONVENTIONS:
        raise InputError(f"unknown convention {convention!r}; expected standard or modified",
                         field="kinematics.convention")
    G = joint_frames(chain)
    P = [g[:3, 3] for g in G]
    U = [g[:3, :3] @ j.axis for g, j in zip(G, chain.joints)]
    tmpl = _template(like, chain)
    n = chain.dof
    tool0 = chain.forward(np.zeros(n))
    meet = _base_check(convention, P[0], U[0])
    o, x, z = np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])   # the current frame: the base
    rows = []
    for i in range(n):
        hint_x = None if tmpl is None else tmpl[i][:3, 0]
        hint_o = None if tmpl is None else tmpl[i][:3, 3]
        if convention == "modified":
            # Rx(alpha_{i-1}) Tx(a_{i-1}): along x to where axis i meets it, then z onto axis i
            if i:
                meet = P[i] + ((o - P[i]) @ U[i]) * U[i]
            a_prev, alpha_prev = float((meet - o) @ x), _angle(z, U[i], x)
            o, z = meet, U[i]
        if i < n - 1:
            c1, xi, c2 = _normal(P[i], U[i], P[i + 1], U[i + 1], o, hint_x, hint_o, x)
        else:       # after the last joint: the template's last frame (or the tool's)
            target = tool0 if tmpl is None else tmpl[i]
            c1 = P[i] + ((target[:3, 3] - P[i]) @ U[i]) * U[i]
            xi = _perp(target[:3, 0], U[i])
            xi = xi if xi is not None else _perp(x, U[i])
            c2 = c1
        # Rz(theta_i) Tz(d_i): about and along axis i from the current origin to the normal's foot
        d_i, theta_i = float((c1 - o) @ U[i]), _angle(x, xi, U[i])
        jtype = chain.joints[i].type
        if convention == "modified":
            rows.append(Joint(a_prev, alpha_prev, d_i, theta_i, jtype))
            o, x = c1, xi
            continue
        if i < n - 1:
            a_i, alpha_i = float((c2 - c1) @ xi), _angle(U[i], U[i + 1], xi)
            o, x, z = c2, xi, U[i + 1]
        else:       # Tx(a_n) Rx(alpha_n) as far as they carry the frame onto the target
            a_i = float((target[:3, 3] - c1) @ xi)
            tz = _perp(target[:3, 2], xi)
            alpha_i = 0.0 if tz is None else _angle(U[i], tz, xi)
            T = _frame(c1, xi, U[i])
            o, x, z = c1 + a_i * xi, xi, T[:3, :3] @ np.array([0.0, -math.sin(alpha_i), math.cos(alpha_i)])
        rows.append(Joint(a_i, alpha_i, d_i, theta_i, jtype))
    kin = Kinematics(tuple(rows), convention, np.linalg.inv(_frame(o, x, z)) @ tool0, chain.name)
    _check(kin, chain)
    return kin


def _check(kin: Kinematics, chain: Chain) -> None:
    q = np.vstack([np.zeros(chain.dof), np.random.default_rng(0).uniform(-3.0, 3.0, (12, chain.dof))])
    A, B = kin.forward(q), chain.forward(q)
    dp = float(np.abs(A[:, :3, 3] - B[:, :3, 3]).max())
    dr = float(np.abs(A[:, :3, :3] - B[:, :3, :3]).max())
    if not (dp < FK_TOL and dr < FK_TOL):
        raise InputError(f"not expressible as a {kin.convention} DH table to {FK_TOL:g}: the table's forward "
                         f"kinematics is {dp * 1e3:.3g} mm / {dr:.3g} rad off the chain's (nearly parallel axes?); "
                         "write it as URDF or POE", field="kinematics.chain")


def dh_section(kin: Kinematics) -> dict:
    """The dataset file's ``kinematics`` section of a table, in metres and radians
    (``units: {length: m, angle: rad}`` beside it)."""
    rows = []
    for r in kin.joints:
        row = {"a": r.a, "alpha": r.alpha, "d": r.d, "theta": r.theta}
        if r.type != "revolute":
            row["type"] = r.type
        rows.append(row)
    return {"convention": kin.convention, "dh": rows, "flange_to_tool": kin.T_flange_tool.tolist()}


__all__ = ["FK_TOL", "dh_of_chain", "dh_section"]
