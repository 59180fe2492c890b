"""The dense information of the robot-error field's graph, put together from its factors' Jacobians.

The field's solve (:func:`rwhe.estimation.optimize.local_schur_solver`) and its covariance
(:func:`rwhe.estimation.optimize.local_schur_information`) read the dense information ``H = A^T A``
and ``eta = A^T b`` of the field graph's linearisation (:func:`rwhe.estimation.robot_field.add_robot_error_model`'s
layout: per capture its field factor on (``b<i>``, ``w0``), then its observation; then the graph's other
factors; the weights' prior last).  GTSAM's ``hessian`` of it costs 2.7 ms at 30 x 88, and most of that is
not the products: it costs 2.3 ms without the 30 field factors.  Here the parts are made where they are:

- the weights' block ``H_WW``: the field factors' columns on W are constant (``-S^-1 Phi_i``,
  :mod:`rwhe.factors.field`), so ``sum_i Phi_i^T S^-2 Phi_i = kron(phi^T phi, S^-2)`` plus the prior's
  ``diag(1 / field_sigmas^2)`` is made once per graph (:class:`FieldInformation`);
- each field factor's block on its robot pose ``R_i`` and its coupling ``R_i^T J_W,i``, batched over the
  captures (``J_W,i`` is a Kronecker product: no 6 x 6M product is formed);
- every other factor (the observations, held components, the prior's ``eta``) from its own Jacobian,
  scattered by key.

The numbers are GTSAM's up to the rounding of the sums (about 1e-16 relative).
"""

from __future__ import annotations

import numpy as np


class FieldInformation:
    """``(lin, keys, dims) -> (H, eta)`` for the field graph of ``n`` captures with features ``phi`` (n, M),
    the independent sigmas ``sigmas`` (6,) of its field factors and the prior sigmas ``field_sigmas`` (6,) of
    the weights (key ``weights_key``); ``keys`` (with their ``dims``) the ordering of ``H``'s columns.
    ``normal`` (after a call): the observations' normal equations ``(keys, A^T A, A^T b, b^T b, rows)``, one
    per capture, of the linearisation last read (the deletion screen's rows, :meth:`RobotErrorModel.plain_normal
    <rwhe.estimation.robot_field.RobotErrorModel.plain_normal>`)."""

    def __init__(self, n: int, phi: np.ndarray, sigmas: np.ndarray, field_sigmas: np.ndarray, weights_key: int):
        self.n, self.kw = n, weights_key
        self.phi = np.asarray(phi, dtype=float)
        self.w = 1.0 / np.asarray(sigmas, dtype=float)
        M = self.phi.shape[1]
        # kron(phi^T phi, S^-2) by broadcasting (np.kron's products), plus the prior's diagonal
        self.H_WW = ((self.phi.T @ self.phi)[:, None, :, None] * np.diag(self.w ** 2)[None, :, None, :]).reshape(
            6 * M, 6 * M) + np.diag(np.tile(1.0 / np.asarray(field_sigmas, dtype=float) ** 2, M))
        self.normal: list = []
        self.last = None
        self._coupling = None

    def __call__(self, lin, keys, dims) -> tuple[np.ndarray, np.ndarray]:
        n, phi, w, kw = self.n, self.phi, self.w, self.kw
        offs = np.cumsum([0] + list(dims))
        at = {k: (int(o), int(d)) for k, o, d in zip(keys, offs[:-1], dims)}
        size = int(offs[-1])
        H, eta = np.zeros((size, size)), np.zeros(size)
        if lin.size() < 2 * n + 1:
            raise ValueError("field_information: not the field graph's layout")
        R, r, pose_at = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty(n, dtype=int)
        normal = []
        groups: dict = {}               # an observation's key pattern (its pose None) -> [(pose column, A^T A, A^T b)]
        for i in range(n):
            f = lin.at(2 * i)
            fk = list(f.keys())
            if len(fk) != 2 or fk[1] != kw or at[fk[0]][1] != 6:
                raise ValueError("field_information: not the field graph's layout")
            A, b = f.jacobian()
            R[i], r[i], pose_at[i] = A[:, :6], b, at[fk[0]][0]
            pose_key = fk[0]
            f = lin.at(2 * i + 1)
            fk = list(f.keys())
            A, b = f.jacobian()
            AtA, Atb = A.T @ A, A.T @ b
            normal.append((fk, AtA, Atb, float(b @ b), len(b)))
            pattern = tuple(None if k == pose_key else k for k in fk)
            groups.setdefault(pattern, []).append((pose_at[i], AtA, Atb))
        for pattern, members in groups.items():
            _scatter_group(H, eta, at, pattern, members)
        for j in range(2 * n, lin.size()):
            f = lin.at(j)
            fk = list(f.keys())
            A, b = f.jacobian()
            if j == lin.size() - 1:                      # the weights' prior: its A^T A is in H_WW
                if fk != [kw]:
                    raise ValueError("field_information: not the field graph's layout")
                o, d = at[kw]
                eta[o:o + d] += A.T @ b
                continue
            _scatter_group(H, eta, at, tuple(fk), [(0, A.T @ A, A.T @ b)])
        # the field factors: [R_i | -S^-1 Phi_i] on (b_i, W), Phi_i = kron(phi_i^T, I6), column 6m + c
        RT = np.swapaxes(R, 1, 2)
        H_bW = -((RT * w[None, None, :])[:, :, None, :] * phi[:, None, :, None]).reshape(n, 6, -1)
        o, d = at[kw]
        rows = pose_at[:, None] + np.arange(6)[None, :]                 # (n, 6) each robot pose's columns
        H[rows[:, :, None], rows[:, None, :]] += RT @ R
        first = np.array_equal(pose_at, 6 * np.arange(n))               # the robot poses first: slices, no gather
        lo = slice(0, 6 * n) if first else rows.reshape(-1)
        H[lo, o:o + d] += H_bW.reshape(6 * n, d)
        H[o:o + d, lo] += H_bW.reshape(6 * n, d).T
        eta[rows] += np.einsum("nab,nb->na", RT, r)
        H[o:o + d, o:o + d] += self.H_WW
        eta[o:o + d] -= (phi.T @ (r * w[None, :])).reshape(-1)
        self.normal, self.last = normal, lin
        # bound_product's structure: the robot poses first, in capture order, then the globals
        self._coupling = None
        if first:
            g = np.arange(6 * n, size)
            wcols = (g >= o) & (g < o + d)
            self._coupling = (RT * w[None, None, :], np.flatnonzero(~wcols), np.flatnonzero(wcols))
        return H, eta

    def bound_product(self):
        """``(H_bg, sol) -> H_bg^T sol`` (p, k) for the robot poses' coupling ``H_bg`` (6n, p) to the globals of
        the information made last (the robot poses first, then the globals) and ``sol`` (6n, k), bound to that
        information (one made later, of another linearisation, does not change it): what the Schur complement
        of the robot poses needs (:func:`rwhe.estimation.optimize.local_schur_solver`).  The weights' columns
        of capture i's rows are ``-D_i kron(phi_i^T, I6)`` (``D_i = R_i^T S^-1``), so their product is
        ``-sum_i phi_i (D_i^T sol_i)``: 1.6 Mflop instead of the dense product's 13 at 30 x 88.  The dense
        product where that information was not in that order."""
        coupling = self._coupling
        return lambda H_bg, sol: self._product(coupling, H_bg, sol)

    def _product(self, coupling, H_bg: np.ndarray, sol: np.ndarray) -> np.ndarray:
        if coupling is None:
            return H_bg.T @ sol
        D, narrow, wide = coupling
        n, k = self.n, sol.shape[1]
        out = np.empty((H_bg.shape[1], k))
        out[narrow] = H_bg[:, narrow].T @ sol
        E = np.swapaxes(D, 1, 2) @ sol.reshape(n, 6, k)             # (n, 6, k): D_i^T sol_i
        out[wide] = -(self.phi.T @ E.reshape(n, 6 * k)).reshape(-1, k)
        return out


def _scatter_group(H, eta, at, pattern, members) -> None:
    """Add factors' ``A^T A``, ``A^T b`` to ``H``, ``eta`` (columns ``at`` per key): ``members`` of one key
    ``pattern``, each ``(pose column, A^T A, A^T b)``, a None in the pattern standing for the member's own robot
    pose (6 columns from its pose column), all members added in one indexed sum per block."""
    cols, c = [], 0                                    # per key of the pattern: its columns in H (or None), in A
    for k in pattern:
        d = 6 if k is None else at[k][1]
        cols.append((None if k is None else np.arange(at[k][0], at[k][0] + d), np.arange(c, c + d)))
        c += d
    AtA = np.stack([m[1] for m in members])
    Atb = np.stack([m[2] for m in members])
    pose = np.array([m[0] for m in members])[:, None] + np.arange(6)[None, :]      # (g, 6)
    for ha, ca in cols:
        if ha is None:
            eta[pose] += Atb[:, ca]
        else:
            eta[ha] += Atb[:, ca].sum(axis=0)
        for hb, cb in cols:
            blk = AtA[:, ca[:, None], cb[None, :]]
            if ha is None and hb is None:
                H[pose[:, :, None], pose[:, None, :]] += blk
            elif ha is None:
                H[pose[:, :, None], hb[None, None, :]] += blk
            elif hb is None:
                H[ha[None, :, None], pose[:, None, :]] += blk
            else:
                H[np.ix_(ha, hb)] += blk.sum(axis=0)


__all__ = ["FieldInformation"]
