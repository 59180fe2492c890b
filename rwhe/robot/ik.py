"""Joint readings from tool poses: the inverse kinematics of Universal Robots' arms, branch by branch.

A robot controller reports the tool pose as the forward kinematics of its joint readings through its
model of the arm.  Where a dataset gives those tool poses and names that model, the readings can be
recovered, and with them the physical model of the arm's systematic error: the chain's own geometry
(:mod:`rwhe.estimation.kinematic`), which a field over the tool pose cannot see where the error follows
the wrist angles (docs/robot-errors.md, "Tool poses and a named model").

Universal Robots' arms (the standard DH tables of :data:`rwhe.robot.kinematics.MODELS`: joints 2, 3 and 4
parallel, the wrist offsets ``d4, d5, d6``) have eight solutions for a pose, one per choice of three
signs, the :data:`BRANCHES`: the shoulder (which side of the base axis the wrist centre is reached from),
the wrist (the sign of joint 5) and the elbow (the sign of joint 3).  A robot program that does not cross
a singularity stays on one branch, so a branch is chosen for all captures together, by the data
(:func:`rwhe.estimation.auto_kinematics.auto_with_kinematics`).  The closed form is solved on the model's
published table and refined by Newton's method on the chain itself (a chain read from a robot's
calibration file differs from the table by a fraction of a millimetre); a pose that the chain does not
reach to :data:`TOLERANCE` on the branch gives no solution.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from rwhe.geometry import inverse, se3_log

#: the eight branches: (shoulder, wrist, elbow) signs, +1 or -1
BRANCHES: tuple[tuple[int, int, int], ...] = tuple(itertools.product((1, -1), repeat=3))
#: the residual ``|Log(inv(F(q)) T)|`` (rad and m together) a solution must reach
TOLERANCE = 1e-9
#: Newton steps on the chain after the closed form
NEWTON_STEPS = 20
#: below this |sin(joint 5)| or |sin(joint 3)| the branch is at a singularity and gives no solution
SINGULAR = 1e-6


def branch_name(branch) -> str:
    """``"shoulder +, wrist -, elbow +"``."""
    s, w, e = (("+" if b > 0 else "-") for b in branch)
    return f"shoulder {s}, wrist {w}, elbow {e}"


def ur_table(chain):
    """The published DH table (six :class:`rwhe.robot.kinematics.Joint`) of a chain named after a
    Universal Robots model (UR3e, UR5e, UR10e, UR3, UR5, UR10), or None."""
    from rwhe.robot.kinematics import MODEL_CONVENTION, MODELS

    names = {k.lower(): k for k in MODELS if k not in MODEL_CONVENTION}
    key = names.get(str(getattr(chain, "name", None) or "").lower())
    if key is None or chain.dof != 6 or any(j.type != "revolute" for j in chain.joints):
        return None
    return MODELS[key]


def _dh(joint, q) -> np.ndarray:
    """Standard DH link transforms (n, 4, 4) ``Rz(q + theta) Tz(d) Tx(a) Rx(alpha)`` at joint values (n,)."""
    t = np.asarray(q, float) + joint.theta
    ct, st = np.cos(t), np.sin(t)
    ca, sa = math.cos(joint.alpha), math.sin(joint.alpha)
    A = np.zeros(t.shape + (4, 4))
    A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3] = ct, -st * ca, st * sa, joint.a * ct
    A[..., 1, 0], A[..., 1, 1], A[..., 1, 2], A[..., 1, 3] = st, ct * ca, -ct * sa, joint.a * st
    A[..., 2, 1], A[..., 2, 2], A[..., 2, 3] = sa, ca, joint.d
    A[..., 3, 3] = 1.0
    return A


def dh_forward(table, Q) -> np.ndarray:
    """Forward kinematics (n, 4, 4) of a standard DH table at joint values Q (n, 6), flange frame."""
    Q = np.atleast_2d(np.asarray(Q, float))
    T = np.broadcast_to(np.eye(4), (len(Q), 4, 4)).copy()
    for i, j in enumerate(table):
        T = T @ _dh(j, Q[:, i])
    return T


def ur_closed_form(table, T06, branch) -> np.ndarray:
    """Joint values (n, 6; NaN rows where the branch has no solution) of a UR table's flange poses
    ``T06`` (n, 4, 4) on ``branch`` (shoulder, wrist, elbow signs); the table's theta offsets are
    taken off.  The derivation: the wrist centre ``p05 = p06 - d6 z6`` lies ``d4`` along joint 2's
    axis ``z1 = (sin q1, -cos q1, 0)`` (q1); ``z6 . z1 = cos q5`` (q5); ``R06^T z1 = (s5 c6, -s5 s6, c5)``
    (q6); frame 4 in frame 1 is a planar two-link arm turned by ``q2 + q3 + q4`` (q2, q3, q4)."""
    shoulder, wrist, elbow = branch
    a2, a3, d4, d6 = table[1].a, table[2].a, table[3].d, table[5].d
    T06 = np.asarray(T06, float).reshape(-1, 4, 4)
    p, R = T06[:, :3, 3], T06[:, :3, :3]
    p05 = p - d6 * R[:, :, 2]
    r = np.hypot(p05[:, 0], p05[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.arctan2(p05[:, 1], p05[:, 0])
        s = np.arcsin(d4 / r)
        q1 = phi + (s if shoulder > 0 else math.pi - s)
        s1, c1 = np.sin(q1), np.cos(q1)
        c5 = (p[:, 0] * s1 - p[:, 1] * c1 - d4) / d6
        q5 = wrist * np.arccos(c5)
        s5 = np.sin(q5)
        z1 = np.stack([s1, -c1, np.zeros_like(s1)], axis=1)
        v = np.einsum("nji,nj->ni", R, z1)                        # R06^T z1
        q6 = np.arctan2(-v[:, 1] / s5, v[:, 0] / s5)
        # frame 4 in frame 1: inv(A1) T06 inv(A6) inv(A5)
        A1 = _dh(table[0], q1 - table[0].theta)
        A5 = _dh(table[4], q5 - table[4].theta)
        A6 = _dh(table[5], q6 - table[5].theta)
        T14 = np.linalg.inv(A1) @ T06 @ np.linalg.inv(A5 @ A6)
        x, y = T14[:, 0, 3], T14[:, 1, 3]
        c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
        q3 = elbow * np.arccos(c3)
        q2 = np.arctan2(y, x) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
        q234 = np.arctan2(T14[:, 1, 0], T14[:, 0, 0])
        q4 = q234 - q2 - q3
    Q = np.stack([q1, q2, q3, q4, q5, q6], axis=1) - np.array([j.theta for j in table])
    bad = (~np.all(np.isfinite(Q), axis=1) | (np.abs(s5) < SINGULAR) | (np.abs(np.sin(q3)) < SINGULAR)
           | (np.abs(d4 / r) > 1.0) | (np.abs(c5) > 1.0) | (np.abs(c3) > 1.0))
    Q[bad] = np.nan
    return np.angle(np.exp(1j * Q))                                # wrapped to (-pi, pi]


def joints_from_tool_poses(chain, T_base_tool, branch, table=None) -> np.ndarray | None:
    """Joint values (n, 6) whose forward kinematics through ``chain`` is each tool pose (n, 4, 4) on
    ``branch``; None where the chain is not a Universal Robots model (:func:`ur_table`) and no ``table``
    (the UR DH table the chain is near, for the closed form) is given; NaN rows where a pose has no
    solution on the branch to :data:`TOLERANCE` (a singularity, out of reach, or a pose the chain's
    forward kinematics did not give)."""
    table = ur_table(chain) if table is None else table
    if table is None:
        return None
    T = np.asarray(T_base_tool, float).reshape(-1, 4, 4)
    zero = np.zeros((1, 6))
    C = inverse(chain.forward(zero)[0]) @ dh_forward(table, zero)[0]      # tool -> the table's flange
    Q = ur_closed_form(table, T @ C, branch)
    ok = np.all(np.isfinite(Q), axis=1)
    if not np.any(ok):
        return Q
    q = Q[ok]
    target = T[ok]
    for _ in range(NEWTON_STEPS):
        F, _, J = chain.forward(q, jacobians=True)
        e = np.stack([se3_log(inverse(Fi) @ Ti) for Fi, Ti in zip(F, target)])
        if np.max(np.linalg.norm(e, axis=1)) < 0.1 * TOLERANCE:
            break
        try:
            q = q + np.linalg.solve(J, e[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
    F = chain.forward(q)
    err = np.array([np.linalg.norm(se3_log(inverse(Fi) @ Ti)) for Fi, Ti in zip(F, target)])
    q[~(err < TOLERANCE)] = np.nan
    Q[ok] = np.angle(np.exp(1j * q))
    return Q


__all__ = ["BRANCHES", "NEWTON_STEPS", "SINGULAR", "TOLERANCE", "branch_name", "dh_forward", "joints_from_tool_poses",
           "ur_closed_form", "ur_table"]
