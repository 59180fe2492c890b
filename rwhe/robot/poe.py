"""Product of exponentials (Brockett; Lynch & Park's space form) to and from a :class:`Chain`.

``T_base_tool(q) = exp([S_1] q_1) ... exp([S_n] q_n) @ M``: ``S_i = [w_i, v_i]`` is joint
i's screw axis in the base frame at zero joint values, ``M`` (4, 4, m) the tool's pose there.
A revolute joint has a unit ``w`` and ``v = -w x p`` (p any point of its axis, metres), so
``w . v = 0`` (a screw with pitch is no joint of a serial robot and is refused); a prismatic
joint has ``w = 0`` and a unit ``v``, its direction.  The order ``[w, v]`` is GTSAM's and
Lynch & Park's (rotation first).

To a chain: joint i's frame sits at ``p_i = w_i x v_i`` (the axis point nearest the base
origin; a prismatic joint keeps the previous frame's) with the base's orientation, so
``origin_i = Trans(p_i - p_{i-1})``, ``axis_i = w_i`` (or ``v_i``) and ``T_flange_tool =
Trans(-p_n) @ M``.  From a chain: the axes at zero joint values (offsets applied).
"""

from __future__ import annotations

import numpy as np

from rwhe.errors import InputError
from rwhe.robot.chain import Chain, ChainJoint
from rwhe.robot.frames import joint_frames

UNIT_TOL = 1e-6


def chain_from_poe(screws, home, *, names=None, field: str = "kinematics.poe") -> Chain:
    """The :class:`Chain` of space-frame screw axes ``screws`` (n, 6) ``[w, v]`` and home pose ``home``."""
    S = np.asarray(screws, dtype=float)
    if S.ndim != 2 or S.shape[1] != 6 or len(S) == 0 or not np.all(np.isfinite(S)):
        raise InputError(f"expected a list of screw axes [wx, wy, wz, vx, vy, vz], got shape {S.shape}",
                         field=f"{field}.screws")
    joints, prev = [], np.zeros(3)
    for i, (w, v) in enumerate(zip(S[:, :3], S[:, 3:])):
        nw, nv = float(np.linalg.norm(w)), float(np.linalg.norm(v))
        f = f"{field}.screws.{i}"
        if abs(nw - 1) < UNIT_TOL:
            if abs(w @ v) > UNIT_TOL * max(1.0, nv):
                raise InputError(f"w . v = {w @ v:.3g}: a revolute joint's screw has no pitch (v = -w x p)",
                                 field=f)
            p, axis, jtype = np.cross(w, v) / nw**2, w, "revolute"
        elif nw < UNIT_TOL and abs(nv - 1) < UNIT_TOL:
            p, axis, jtype = prev, v, "prismatic"
        else:
            raise InputError(f"|w| = {nw:.6g}, |v| = {nv:.6g}: a revolute joint has |w| = 1, a prismatic one "
                             "w = 0 and |v| = 1", field=f)
        T = np.eye(4)
        T[:3, 3] = p - prev
        joints.append(ChainJoint(T, axis, 0.0, jtype, None if names is None else names[i]))
        prev = p
    M = np.asarray(home, dtype=float)
    last = np.eye(4)
    last[:3, 3] = -prev
    try:
        return Chain(tuple(joints), last @ M)
    except InputError as e:
        raise InputError(e.reason, field=f"{field}.home") from None


def poe_of_chain(chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """``(screws (n, 6) [w, v] in the base frame, home (4, 4))`` with the chain's forward kinematics."""
    rows = []
    for G, j in zip(joint_frames(chain), chain.joints):
        a = G[:3, :3] @ j.axis
        if j.type == "revolute":
            rows.append(np.concatenate([a, -np.cross(a, G[:3, 3])]))
        else:
            rows.append(np.concatenate([np.zeros(3), a]))
    return np.array(rows), chain.forward(np.zeros(chain.dof))


def poe_section(chain: Chain) -> dict:
    """The dataset file's ``kinematics: {poe: ...}`` of a chain, metres and radians."""
    S, M = poe_of_chain(chain)
    return {"poe": {"screws": S.tolist(), "home": M.tolist()}}


__all__ = ["chain_from_poe", "poe_of_chain", "poe_section"]
