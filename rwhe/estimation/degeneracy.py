"""Information matrix of the unknowns, and a diagnosis of what the data cannot determine.

The graph's Gauss-Newton information ``H = A^T A`` (whitened Jacobian at the
estimate) is reduced to the global variables (X, Z and the intrinsics) by
eliminating each capture's robot pose: every ``b_i`` appears only in the
factors of capture i, so the Schur complement is a sum of per-capture terms,
linear in the number of captures.  Its inverse is the joint marginal
covariance; its eigen-decomposition, in units of mrad and mm, names the
directions the data leaves undetermined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwhe.factors.priors import COMPONENTS

UNDETERMINED_SIGMA = 20.0      # mrad or mm along an eigen-direction: "undetermined" (useless for a cell)
WEAK_SIGMA = 5.0               # "poorly determined"


@dataclass
class LinearSystem:
    """The graph linearised once, arranged for eliminating the local variables.

    ``rows[i]``: factor i's whitened Jacobian spread over ``[globals (p), its
    local variable (6)]`` columns and its whitened residual ``b``; ``local[i]``
    the local variable's key (None for factors on globals only).  ``Lam`` is
    the information of the globals with the locals eliminated; ``blocks[key]``
    holds that local's ``(Hgb, Hbb)``.
    """

    p: int
    rows: list
    local: list
    Lam: np.ndarray
    blocks: dict
    _joint: dict = field(default_factory=dict, repr=False)     # local key -> (Sgg, joint marginal)

    def covariance(self) -> np.ndarray:
        return np.linalg.inv(self.Lam)

    def hat_diagonal(self, i: int, Sgg: np.ndarray) -> np.ndarray:
        """Diagonal of ``A Sigma A^T`` for factor i's rows, Sigma the joint marginal
        of ``[globals, its local]`` from the Schur structure."""
        J, _ = self.rows[i]
        b = self.local[i]
        if b is None:
            Jg = J[:, :self.p]
            return np.einsum("ij,jk,ik->i", Jg, Sgg, Jg)
        memo = self._joint.get(b)
        if memo is None or memo[0] is not Sgg:     # a local's factors (prior, observation) share it
            Hgb, Hbb = self.blocks[b]
            K = np.linalg.solve(Hbb, Hgb.T)                    # Hbb^-1 Hbg, (6, p)
            Sbg = -K @ Sgg
            p = self.p
            S = np.empty((p + 6, p + 6))                       # [[Sgg, Sbg^T], [Sbg, Sbb]]
            S[:p, :p] = Sgg
            S[:p, p:] = Sbg.T
            S[p:, :p] = Sbg
            S[p:, p:] = np.linalg.inv(Hbb) + K @ Sgg @ K.T
            memo = self._joint[b] = (Sgg, S)
        return np.einsum("ij,jk,ik->i", J, memo[1], J)


def linear_system(graph, values, global_keys: list[int], dims: list[int], *,
                  keep_rows: bool = True, normal: list | None = None) -> LinearSystem:
    """Linearise every factor once and eliminate each local variable (a robot pose).

    Each non-global variable must be local to the factors that touch it and
    to no other non-global variable (true for the robot poses here).  ``keep_rows``
    False: ``Lam`` and ``blocks`` only (``rows`` left empty: no factor's Jacobian
    spread over all the globals' columns).  ``normal`` (a list, if given) receives per factor,
    in graph order, its normal equations in its own columns: ``(keys, A^T A, A^T b, b^T b, rows)``
    of its whitened linearisation ``|A dx - b|^2`` (:mod:`rwhe.estimation.deletion` scores the
    plain fit's captures from them instead of linearising the graph again).
    """
    offs = np.cumsum([0] + dims)
    g_index = {k: (offs[i], dims[i]) for i, k in enumerate(global_keys)}
    p = int(offs[-1])
    rows, local = [], []
    Lam = np.zeros((p, p))
    blocks: dict[int, tuple] = {}                  # local key -> (Hgb (p, 6), Hbb (6, 6)), summed over its factors
    lin = graph.linearize(values)                   # every factor in one call (the same linearisations)
    for i in range(lin.size()):
        lf = lin.at(i)
        A, bvec = lf.jacobian()
        keys = list(lf.keys())
        others = [k for k in keys if k not in g_index]
        if len(others) > 1:
            raise ValueError("a factor ties two eliminated variables")
        J = np.zeros((A.shape[0], p + (6 if others else 0))) if keep_rows else None
        spans = []                                  # (column of J, column of A, width) of each global
        c_local = None
        c = 0
        for k in keys:
            if k in g_index:
                o, d = g_index[k]
                spans.append((o, c, d))
            else:
                o, d, c_local = p, 6, c
            if keep_rows:
                J[:, o:o + d] = A[:, c:c + d]
            c += d
        if keep_rows:
            rows.append((J, bvec))
            local.append(others[0] if others else None)
        # the information block by block where the factor has columns: the globals' part straight into
        # Lam, the local's part beside it (a wide global, the robot-error field's weights, would otherwise
        # make every capture's product the size of the whole system)
        AtA = A.T @ A
        if normal is not None:
            normal.append((keys, AtA, A.T @ bvec, float(bvec @ bvec), len(bvec)))
        for oa, ca, da in spans:
            for ob, cb, db in spans:
                Lam[oa:oa + da, ob:ob + db] += AtA[ca:ca + da, cb:cb + db]
        if c_local is not None:
            Hgb, Hbb = blocks.setdefault(others[0], (np.zeros((p, 6)), np.zeros((6, 6))))
            for oa, ca, da in spans:
                Hgb[oa:oa + da] += AtA[ca:ca + da, c_local:c_local + 6]
            Hbb += AtA[c_local:c_local + 6, c_local:c_local + 6]
    if blocks:                                      # the locals' solves in one batched call (LAPACK per block)
        Hgbs = np.stack([b[0] for b in blocks.values()])
        K = np.linalg.solve(np.stack([b[1] for b in blocks.values()]), np.swapaxes(Hgbs, 1, 2))
        for Hgb, Ki in zip(Hgbs, K):
            Lam -= Hgb @ Ki
    return LinearSystem(p, rows, local, 0.5 * (Lam + Lam.T), blocks)


def reduced_information(graph, values, global_keys: list[int], dims: list[int], *,
                        normal: list | None = None) -> np.ndarray:
    """Information of ``global_keys`` with every other variable eliminated (see :func:`linear_system`,
    also for ``normal``)."""
    return linear_system(graph, values, global_keys, dims, keep_rows=False, normal=normal).Lam


@dataclass(frozen=True)
class Diagnosis:
    """What the data determines.

    ``undetermined`` / ``weak``: component names (``T_tool_camera.tz``, ...)
    that dominate an eigen-direction whose sigma exceeds ``UNDETERMINED_SIGMA``
    / ``WEAK_SIGMA`` (mrad, mm); ``directions``: (sigma, {name: weight}) per
    such direction; ``advice``: what motion would fix it.  Components are
    in the covariance's own tangent: rotation about, and translation along,
    the pose's own (child-frame) axes, e.g. ``T_tool_camera.tz`` is along the
    optical axis (unlike ``fix`` and ``sigmas_parent_frame``, whose
    translations are along the parent frame's axes).
    """

    undetermined: tuple[str, ...]
    weak: tuple[str, ...]
    directions: tuple[tuple[float, dict], ...]
    advice: str

    @property
    def degenerate(self) -> bool:
        return bool(self.undetermined)

    def message(self) -> str:
        if not self.undetermined and not self.weak:
            return "all 12 components are determined"
        parts = []
        if self.undetermined:
            parts.append("undetermined: " + ", ".join(self.undetermined))
        if self.weak:
            parts.append("poorly determined: " + ", ".join(self.weak))
        return "; ".join(parts) + (f". {self.advice}" if self.advice else "")

    def to_dict(self) -> dict:
        return {"undetermined": list(self.undetermined), "weak": list(self.weak), "advice": self.advice,
                "directions": [{"sigma": s, "components": w} for s, w in self.directions]}


def diagnose(Lam12: np.ndarray, names: tuple[str, ...], *, fixed: tuple[str, ...] = (),
             advice: str = "") -> Diagnosis:
    """Eigen-analysis of the 12x12 information of (X, Z) in [rad, m] tangent units (or the
    6n x 6n information of the n poses ``names``).

    Directions are measured in mrad and mm; a component is named for a
    direction when it carries at least 20 % of it.  ``fixed`` components
    (held by a prior) are left out of the names.
    """
    labels = [f"{n}.{c}" for n in names for c in COMPONENTS]
    S = np.diag(np.full(6 * len(names), 1e-3))      # 1 mrad, 1 mm (any number of poses: the several-camera graph)
    Ls = S @ Lam12 @ S
    w, V = np.linalg.eigh(0.5 * (Ls + Ls.T))
    und, weak, dirs = [], [], []
    for lam, v in zip(w, V.T):
        sigma = float(np.inf if lam <= 1e-12 * max(w.max(), 1e-300) else 1.0 / np.sqrt(lam))
        if sigma <= WEAK_SIGMA:
            continue
        weights = {labels[i]: float(v[i] ** 2) for i in np.argsort(-np.abs(v)) if v[i] ** 2 >= 0.2
                   and labels[i] not in fixed}
        if not weights:
            continue
        dirs.append((sigma, weights))
        target = und if sigma > UNDETERMINED_SIGMA else weak
        for k in weights:
            if k not in und and k not in target:
                target.append(k)
    weak = [k for k in weak if k not in und]
    return Diagnosis(tuple(und), tuple(weak), tuple(dirs), advice if (und or weak) else "")


# --------------------------------------------------------------------------- systematic robot errors

SYSTEMATIC_MIN_CAPTURES = 12
SYSTEMATIC_RHO = 0.4


def neighbour_correlation(tool_poses: np.ndarray, corrected: np.ndarray, robot_sigmas: np.ndarray) -> np.ndarray:
    """Correlation between the robot correction of each capture and that of its
    nearest neighbour (tool position): per base-frame component ``[wx wy wz vx
    vy vz]``, then pooled over the six (7 values).

    The correction of capture i is ``Log(inv(B_reported_i) B_corrected_i)``
    (the robot error the stochastic solve attributes to that reading), turned
    into the base frame and divided by the robot sigmas.  Independent robot
    errors give correlations near 0 (within a few ``1/sqrt(n)``); errors that
    depend smoothly on where the robot is (kinematic errors, a bent or
    mis-modelled link) give neighbours similar corrections.
    """
    B = np.asarray(tool_poses, float)
    z = robot_corrections(B, corrected, robot_sigmas)
    nn = _nearest_neighbours(B[:, :3, 3])
    a = z - z.mean(axis=0)
    b = a[nn]
    num, den = np.sum(a * b, axis=0), np.sqrt(np.sum(a * a, axis=0) * np.sum(b * b, axis=0))
    per = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    pooled_den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
    pooled = float(np.sum(num)) / pooled_den if pooled_den > 0 else 0.0
    return np.r_[per, pooled]


def _nearest_neighbours(p: np.ndarray, block: int = 512) -> np.ndarray:
    """Index of each point's nearest other point, in blocks of rows (memory O(block n), not O(n^2))."""
    return nearest_neighbours(p, 1, block)[:, 0]


def nearest_neighbours(p: np.ndarray, k: int, block: int = 512) -> np.ndarray:
    """Indices (n x k) of each point's ``k`` nearest other points, nearest first, in blocks of
    rows (memory O(block n), not O(n^2)); ``k`` must be below the number of points."""
    p = np.asarray(p, float)
    n = len(p)
    sq = np.sum(p * p, axis=1)
    out = np.empty((n, k), dtype=int)
    for s in range(0, n, block):
        d2 = sq[s:s + block, None] + sq[None, :] - 2.0 * p[s:s + block] @ p.T
        d2[np.arange(len(d2)), np.arange(s, s + len(d2))] = np.inf
        part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < n - 1 else np.argsort(d2, axis=1)[:, :k]
        order = np.take_along_axis(d2, part, axis=1).argsort(axis=1)
        out[s:s + block] = np.take_along_axis(part, order, axis=1)
    return out


def robot_corrections(tool_poses: np.ndarray, corrected: np.ndarray, robot_sigmas: np.ndarray) -> np.ndarray:
    """Each capture's robot correction ``Log(inv(B_reported) B_corrected)`` in sigmas, turned into the
    base frame: n x 6, ``[wx wy wz vx vy vz]`` (its norm is the whitened correction's)."""
    from rwhe.poses import se3_log
    from rwhe.setups import invert

    B = np.asarray(tool_poses, float)
    xi = se3_log(invert(B) @ np.asarray(corrected, float)) / np.asarray(robot_sigmas, float)
    R = B[:, :3, :3]
    return np.concatenate([np.einsum("nij,nj->ni", R, xi[:, :3]), np.einsum("nij,nj->ni", R, xi[:, 3:])], axis=1)


def systematic_robot_errors(tool_poses, corrected, robot_sigmas, auto: bool = False, joints: bool = False) -> str:
    """A warning when the robot's errors look systematic, else "".

    Flags when the pooled correlation of :func:`neighbour_correlation` exceeds
    ``SYSTEMATIC_RHO`` (and ``2 / sqrt(n)``; with independent errors it stayed
    below 0.24 in 320 synthetic solves of 12 to 88 captures, bench/systematic.py):
    the covariance of the stochastic model assumes independent errors per
    capture and then understates the uncertainty.  ``auto``: the solve is ``robot_errors="auto"``'s, which
    weighed the field and kept the independent model (the advice then points past it); ``joints``: the
    captures already give joint readings and the kinematics (no advice to give them).
    """
    n = len(tool_poses)
    if n < SYSTEMATIC_MIN_CAPTURES:
        return ""
    rho = neighbour_correlation(tool_poses, corrected, robot_sigmas)
    pooled = float(rho[6])
    if pooled <= max(SYSTEMATIC_RHO, 2.0 / math.sqrt(n)):
        return ""
    return ("the errors look systematic: the robot corrections of neighbouring captures correlate "
            f"({pooled:.2f}; wx wy wz vx vy vz {' '.join(f'{r:.2f}' for r in rho[:6])}; independent errors give "
            "about 0): they depend on where the robot is (its kinematics, or the camera model), so the covariance, "
            "which assumes independent errors, understates the uncertainty and the result may be biased; "
            "--split-check measures it (docs/design.md); "
            + ("auto kept the independent model (the robot errors line says why, docs/robot-errors.md)"
               + ("" if joints else "; joint readings with the robot's kinematics let it calibrate the arm itself "
                  "(docs/kinematic-calibration.md)")
               if auto else "--robot-errors auto models it (docs/robot-errors.md)"))

