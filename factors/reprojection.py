"""Board-corner reprojection through a pose chain: one factor per capture.

Residual of capture i, whitened: ``r_j = (project(k, T_camera_board_i @ p_j) - uv_j) / sigma_px``
stacked over its n corners (2n rows), with ``T_camera_board_i`` a
:mod:`chain <rwhe.factors.chain>` of the unknowns and the robot pose.
Analytic Jacobians for every pose link (GTSAM right perturbation, ``[w, v]``)
and for the intrinsics ``k = [fx, fy, cx, cy, k1, k2, p1, p2, k3]``.

Optional per-corner robust loss (``"huber"`` or ``"cauchy"`` with threshold
``c`` in whitened units): linearisation uses the IRLS weights
``sqrt(w(e_j))`` per corner, the error value uses the loss itself, as GTSAM's
robust noise models do for whole factors.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rwhe.factors.chain import Link, evaluate
from rwhe.factors.projection import MIN_DEPTH, project


def robust_weights(e: np.ndarray, loss: str | None, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-residual IRLS weight ``w(e)`` and error scale ``sqrt(2 rho(e)) / e``."""
    if loss is None:
        one = np.ones_like(e)
        return one, one
    e_safe = np.maximum(e, 1e-12)
    if loss == "huber":
        w = np.where(e <= c, 1.0, c / e_safe)
        rho = np.where(e <= c, 0.5 * e * e, c * e - 0.5 * c * c)
    elif loss == "cauchy":
        w = 1.0 / (1.0 + (e / c) ** 2)
        rho = 0.5 * c * c * np.log1p((e / c) ** 2)
    else:
        raise ValueError(f"unknown robust loss {loss!r}; expected 'huber' or 'cauchy'")
    scale = np.where(e > 1e-12, np.sqrt(2.0 * rho) / e_safe, 1.0)
    return w, scale


def _chain_parts(mats: Sequence[np.ndarray], signs: Sequence[int]):
    """``T`` of the chain and, per link, ``R(P_k)`` and ``Q_k`` as :func:`rwhe.factors.chain.evaluate`
    defines them, with only the products the Jacobians need (no identity products)."""
    E = []
    for m, s in zip(mats, signs):
        if s > 0:
            E.append(m)
        else:
            inv = np.empty((4, 4))
            Rt = m[:3, :3].T
            inv[:3, :3] = Rt
            inv[:3, 3] = -(Rt @ m[:3, 3])
            inv[3] = (0.0, 0.0, 0.0, 1.0)
            E.append(inv)
    return _chain_products(E, signs, lambda a: a[:3, :3])


def _chain_parts_many(mats: np.ndarray, signs: Sequence[int]):
    """:func:`_chain_parts` of m chains of the same signs at once: ``mats`` (m, L, 4, 4); the parts are
    stacks (m, 4, 4) / (m, 3, 3), None where every chain's is the identity."""
    E = []
    for j, s in enumerate(signs):
        m = mats[:, j]
        if s > 0:
            E.append(m)
        else:
            inv = np.empty_like(m)
            Rt = np.swapaxes(m[:, :3, :3], 1, 2)
            inv[:, :3, :3] = Rt
            inv[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, m[:, :3, 3])
            inv[:, 3] = (0.0, 0.0, 0.0, 1.0)
            E.append(inv)
    return _chain_products(E, signs, lambda a: a[:, :3, :3])


def _chain_products(E: list, signs: Sequence[int], rotation):
    """The parts of :func:`_chain_parts` from the chain's factors ``E`` (matrices, or stacks of them:
    ``@`` multiplies either), ``rotation`` taking the rotation block of one."""
    L = len(E)
    prefix = [None] * (L + 1)          # prefix[k] = E_1..E_k; prefix[0] is the identity (None)
    acc = None
    for k, e in enumerate(E):
        acc = e if acc is None else acc @ e
        prefix[k + 1] = acc
    suffix = [None] * (L + 1)          # suffix[k] = E_{k+1}..E_L (0-based: E[k:]); suffix[L] identity (None)
    acc = None
    for k in range(L - 1, 0, -1):
        acc = E[k] if acc is None else E[k] @ acc
        suffix[k] = acc
    left, right = [], []
    for k, s in enumerate(signs):
        if s > 0:
            left.append(rotation(prefix[k + 1]))
            right.append(suffix[k + 1])
        else:
            left.append(None if prefix[k] is None else rotation(prefix[k]))
            right.append(suffix[k] if k > 0 else (E[0] if suffix[1] is None else E[0] @ suffix[1]))
    return prefix[L], left, right


def reprojection_residual(mats: Sequence[np.ndarray], signs: Sequence[int], points: np.ndarray,
                          uv: np.ndarray, k: np.ndarray, sigma_px: float, *,
                          jacobians: bool = False, loss: str | None = None, loss_c: float = 1.345,
                          intrinsics_jacobian: bool = True):
    """Whitened residual (2n,) of one capture; with ``jacobians`` also the list
    of (2n, 6) Jacobians per link and the (2n, 9) Jacobian on the intrinsics
    (None when ``intrinsics_jacobian`` is False, for fixed intrinsics).

    ``points`` (n, 3) board frame, metres; ``uv`` (n, 2) pixels.  The
    projection is :func:`rwhe.factors.projection.project`'s, written out here
    once for the residual and its derivatives together (one pass, whitening
    folded into the coefficients).
    """
    out = _evaluate(mats, signs, points, uv, k, sigma_px, jacobians, loss, loss_c, intrinsics_jacobian)
    return out[0] if not jacobians else (out[1], out[2], out[3])


def _evaluate(mats, signs, points, uv, k, sigma_px, jacobians, loss, loss_c, intrinsics_jacobian):
    """``(error residual, linearisation residual, link Jacobians, intrinsics Jacobian)``; the last three
    None without ``jacobians``.  The two residuals differ only under a robust loss (the loss's scale
    for the error, the IRLS weight for the linearisation)."""
    T, left_R, right_T = _chain_parts(mats, signs)
    one = lambda a: None if a is None else a[None]  # noqa: E731 - a stack of one capture
    out = _evaluate_stacked(T[None], [one(a) for a in left_R], [one(a) for a in right_T], signs, points[None],
                            uv[None], k, sigma_px, jacobians, loss, loss_c, intrinsics_jacobian)
    return tuple(None if a is None else [j[0] for j in a] if isinstance(a, list) else a[0] for a in out)


def _map(T, points):
    """Points (m, n, 3) mapped by their capture's pose ``T`` (m, 4, 4)."""
    return points @ np.swapaxes(T[:, :3, :3], 1, 2) + T[:, None, :3, 3]


def _buffer(work: dict | None, name: str, shape: tuple) -> np.ndarray:
    """An array of ``shape`` for ``name``: the one kept in ``work`` where it has that shape (a batch
    evaluates at every step: fresh arrays of a few hundred kB cost their page faults each time, more
    than the arithmetic), else a new one (kept there)."""
    if work is None:
        return np.empty(shape)
    a = work.get(name)
    if a is None or a.shape != shape:
        a = work[name] = np.empty(shape)
    return a


def _evaluate_stacked(T, left_R, right_T, signs, points, uv, k, sigma_px, jacobians, loss, loss_c,
                      intrinsics_jacobian, work: dict | None = None):
    """:func:`_evaluate` of m captures at once: the chain's parts (:func:`_chain_parts`) stacked over the
    captures (:func:`_chain_parts_many`), ``points`` (m, n, 3) and ``uv`` (m, n, 2) their corners (the
    rows past a capture's own corners are padding, whose results are ignored).  Residuals (m, 2n),
    Jacobians (m, 2n, 6) per link and (m, 2n, 9).  ``work``: arrays to reuse (:func:`_buffer`); the
    results are then views into them, valid until the next call with the same ``work``."""
    P = _map(T, points)
    m, n = points.shape[:2]
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = (float(v) for v in k)
    w_s = 1.0 / sigma_px
    iz = 1.0 / np.maximum(P[..., 2], MIN_DEPTH)
    x = P[..., 0] * iz
    y = P[..., 1] * iz
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + (2.0 * p1) * xy + p2 * (r2 + 2.0 * xx)
    yd = y * radial + p1 * (r2 + 2.0 * yy) + (2.0 * p2) * xy
    r = _buffer(work, "r", (m, n, 2))
    r[..., 0] = (fx * xd + cx - uv[..., 0]) / sigma_px       # as (project(P) - uv) / sigma, bit for bit
    r[..., 1] = (fy * yd + cy - uv[..., 1]) / sigma_px
    if loss is not None:
        w, scale = robust_weights(np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2), loss, loss_c)
    r_err = r.reshape(m, -1) if loss is None else (r * scale[..., None]).reshape(m, -1)
    if not jacobians:
        return r_err, None, None, None
    drad = k1 + r2 * (2.0 * k2 + (3.0 * k3) * r2)
    cross = 2.0 * xy * drad + (2.0 * p1) * x + (2.0 * p2) * y       # d xd / dy == d yd / dx
    fxs, fys = fx * w_s, fy * w_s
    if loss is not None:
        sw = np.sqrt(w)
        r *= sw[..., None]
        fxw, fyw = fxs * sw, fys * sw
    else:
        fxw, fyw = fxs, fys
    a = fxw * (radial + 2.0 * xx * drad + (2.0 * p1) * y + (6.0 * p2) * x) * iz
    b = fxw * cross * iz
    c = fyw * cross * iz
    d = fyw * (radial + 2.0 * yy * drad + (6.0 * p1) * y + (2.0 * p2) * x) * iz
    J_P = _buffer(work, "J_P", (m, n, 2, 3))                  # d r / d P, whitened (and weighted)
    J_P[..., 0, 0] = a
    J_P[..., 0, 1] = b
    J_P[..., 0, 2] = -(a * x + b * y)
    J_P[..., 1, 0] = c
    J_P[..., 1, 1] = d
    J_P[..., 1, 2] = -(c * x + d * y)
    J2 = J_P.reshape(m, 2 * n, 3)
    L = len(signs)
    # all links at once: M_k = J_P R(P_k) (2n, 3) and q_k = Q_k p (n, 3); J_k = s_k [q_k x m, m] per row m
    M = _buffer(work, "M", (L, m, 2 * n, 3))
    q = _buffer(work, "q", (L, m, n, 3))
    for j, (RL, Q) in enumerate(zip(left_R, right_T)):
        M[j] = J2 if RL is None else J2 @ RL
        q[j] = points if Q is None else _map(Q, points)
    M4 = M.reshape(L, m, n, 2, 3)
    q4 = q[:, :, :, None, :]
    out = _buffer(work, "out", (L, m, n, 2, 6))
    out[..., 0] = q4[..., 1] * M4[..., 2] - q4[..., 2] * M4[..., 1]
    out[..., 1] = q4[..., 2] * M4[..., 0] - q4[..., 0] * M4[..., 2]
    out[..., 2] = q4[..., 0] * M4[..., 1] - q4[..., 1] * M4[..., 0]
    out[..., 3:] = M4
    for j, s in enumerate(signs):
        if s < 0:
            np.negative(out[j], out=out[j])
    J_links = [o.reshape(m, 2 * n, 6) for o in out]
    if not intrinsics_jacobian:
        return r_err, r.reshape(m, -1), J_links, None
    J_k = _buffer(work, "J_k", (m, n, 2, 9))
    J_k[...] = 0.0
    r2x, r2y = x * r2, y * r2
    J_k[..., 0, 0] = xd
    J_k[..., 1, 1] = yd
    J_k[..., 0, 2] = 1.0
    J_k[..., 1, 3] = 1.0
    J_k[..., 0, 4] = fx * r2x
    J_k[..., 1, 4] = fy * r2y
    J_k[..., 0, 5] = fx * r2x * r2
    J_k[..., 1, 5] = fy * r2y * r2
    J_k[..., 0, 6] = fx * 2.0 * xy
    J_k[..., 1, 6] = fy * (r2 + 2.0 * yy)
    J_k[..., 0, 7] = fx * (r2 + 2.0 * xx)
    J_k[..., 1, 7] = fy * 2.0 * xy
    J_k[..., 0, 8] = fx * x * r2 ** 3
    J_k[..., 1, 8] = fy * y * r2 ** 3
    sk = w_s if loss is None else w_s * np.sqrt(w)[..., None, None]
    return r_err, r.reshape(m, -1), J_links, (J_k * sk).reshape(m, 2 * n, 9)


def corner_residuals_px(mats, signs, points, uv, k) -> np.ndarray:
    """Unwhitened reprojection residual per corner (n, 2), pixels."""
    T, _, _ = evaluate(list(mats), list(signs))
    P = points @ T[:3, :3].T + T[:3, 3]
    return project(P, k) - uv


def corner_residuals_px_many(chains, signs, points, uv, k) -> list[np.ndarray]:
    """:func:`corner_residuals_px` of several captures at once: ``chains`` a list of m chains (each
    its L matrices, all of the same ``signs``), ``points`` and ``uv`` the m captures' own corner arrays;
    one (n_i, 2) array per capture (equal to the one-by-one results up to the rounding of the chain's
    products)."""
    if not chains:
        return []
    sizes = [len(p) for p in points]
    n = max(sizes)
    P = np.zeros((len(sizes), n, 3))
    U = np.zeros((len(sizes), n, 2))
    for j, (p, u) in enumerate(zip(points, uv)):
        P[j, :len(p)] = p
        U[j, :len(u)] = u
    T, _, _ = _chain_parts_many(np.array([np.stack(c) for c in chains], dtype=float), signs)
    r = project(_map(T, P).reshape(-1, 3), k).reshape(len(sizes), n, 2) - U
    return [r[j, :s] for j, s in enumerate(sizes)]


class ReprojectionBatch:
    """The reprojection factors of one graph, evaluated together.

    A Levenberg-Marquardt step evaluates every capture's factor at the same values; one vectorised
    pass over all their corners costs about what two captures cost one by one (the per-call numpy
    overhead dominates a capture of 88 corners).  The first factor asked at new values evaluates
    all members (:meth:`evaluate`) and each takes its own rows from its memo; the numbers are those
    of the factor alone, up to the rounding of the matrix products (the residuals and Jacobians agree
    to about 1e-15 relative).  Members must share the chain's signs, the pixel sigma, the robust loss
    and the intrinsics; :meth:`accepts` says whether a factor can join.  Meant for batch solves, where
    every factor is evaluated each step (not for iSAM2, which relinearises a few).
    """

    def __init__(self):
        self._members: list = []
        self._config = None
        self._stacked = None
        self._work: dict = {}

    def accepts(self, config) -> bool:
        return self._config is None or self._config == config

    def add(self, config, inputs, memo, points: np.ndarray, uv: np.ndarray) -> None:
        """A member: ``inputs(values, pose)`` gives its ``(mats, k, memo key)`` (``pose(key)``: a variable's
        matrix); ``memo`` receives
        ``[key, (error residual, linearisation residual, link Jacobians, intrinsics Jacobian)]``."""
        if not self.accepts(config):
            raise ValueError("a reprojection batch holds factors of one chain, sigma, loss and intrinsics only")
        self._config = config
        self._members.append((inputs, memo, points, uv))
        self._stacked = None

    def _stack(self):
        if self._stacked is None:
            sizes = [len(m[2]) for m in self._members]
            points = np.zeros((len(sizes), max(sizes), 3))
            uv = np.zeros((len(sizes), max(sizes), 2))
            for j, (_, _, p, u) in enumerate(self._members):
                points[j, :len(p)] = p
                uv[j, :len(u)] = u
            self._stacked = points, uv, sizes
        return self._stacked

    def evaluate(self, values) -> None:
        """Evaluate every member at ``values`` and leave each its rows in its memo."""
        signs, sigma_px, loss, loss_c, k_var, _ = self._config
        known: dict = {}             # each variable read once (X and Z are in every member)

        def pose(key):
            m = known.get(key)
            if m is None:
                m = known[key] = values.atPose3(key).matrix()
            return m
        got = [inputs(values, pose) for inputs, _, _, _ in self._members]
        points, uv, sizes = self._stack()
        for _, memo, _, _ in self._members:     # the results below overwrite the arrays the memos show
            memo[0] = None
        T, left_R, right_T = _chain_parts_many(np.array([g[0] for g in got]), signs)
        r_err, r_lin, J_links, J_k = _evaluate_stacked(T, left_R, right_T, signs, points, uv, got[0][1],
                                                       sigma_px, True, loss, loss_c, k_var, self._work)
        for j, ((_, memo, _, _), g, n) in enumerate(zip(self._members, got, sizes)):
            memo[0] = g[2]
            memo[1] = (r_err[j, :2 * n], r_lin[j, :2 * n], [J[j, :2 * n] for J in J_links],
                       None if J_k is None else J_k[j, :2 * n])


def reprojection_factor(links: Sequence[Link], points: np.ndarray, uv: np.ndarray, sigma_px: float,
                        intrinsics: np.ndarray | int, *, loss: str | None = None, loss_c: float = 1.345,
                        capture_loss=None, batch: ReprojectionBatch | None = None):
    """GTSAM factor of one capture's corners.

    ``links`` give ``T_camera_board`` as a chain of variables (Pose3 keys) and
    constants; ``intrinsics`` is a fixed 9-vector or the key of a Vector(9)
    variable.  The noise model is Unit: whitening happens inside.
    ``capture_loss``: a GTSAM m-estimator applied to the whole capture's
    whitened residual norm (one weight per capture, not per corner).
    ``batch``: a :class:`ReprojectionBatch` of the graph's factors, evaluated together
    (joined where it accepts this factor, else evaluated alone).
    """
    import gtsam

    links = list(links)
    signs = [l.sign for l in links]
    const = [None if l.is_variable else np.asarray(l.pose, dtype=float) for l in links]
    var_pos = [i for i, l in enumerate(links) if l.is_variable]
    keys = [links[i].key for i in var_pos]
    k_var = not isinstance(intrinsics, np.ndarray)
    if k_var:
        keys.append(int(intrinsics))
        k_fixed = None
    else:
        k_fixed = np.asarray(intrinsics, dtype=float)
    points = np.ascontiguousarray(points, dtype=float)
    uv = np.ascontiguousarray(uv, dtype=float)
    model = gtsam.noiseModel.Unit.Create(2 * points.shape[0])
    if capture_loss is not None:
        model = gtsam.noiseModel.Robust.Create(capture_loss, model)

    memo: list = [None, None]     # the inputs of the last evaluation and its result

    var_keys = [(i, links[i].key) for i in var_pos]

    def inputs(values, pose=None):
        mats = list(const)
        for i, key in var_keys:
            mats[i] = values.atPose3(key).matrix() if pose is None else pose(key)
        if not k_var:
            return mats, k_fixed, b"".join([mats[i].tobytes() for i in var_pos])
        k = values.atVector(keys[-1])
        return mats, k, b"".join([mats[i].tobytes() for i in var_pos]) + k.tobytes()

    config = (tuple(signs), float(sigma_px), loss, float(loss_c), k_var,
              int(intrinsics) if k_var else k_fixed.tobytes())
    if batch is not None and batch.accepts(config):
        batch.add(config, inputs, memo, points, uv)
    else:
        batch = None

    def error_func(this, values, H):
        mats, k, key = inputs(values)
        # Error and linearisation in one pass: LM evaluates the error at a trial point and, when it
        # accepts the step, linearises at that same point next; the Jacobians computed with the error
        # are reused then (same inputs, same numbers).
        if memo[0] != key and batch is not None:
            try:
                batch.evaluate(values)
            except (RuntimeError, IndexError):      # values without another member's variables: alone
                pass
        if memo[0] != key:
            memo[0], memo[1] = key, _evaluate(mats, signs, points, uv, k, sigma_px, True, loss, loss_c, k_var)
        ev = memo[1]
        if H is None:
            return ev[0]
        for slot, i in enumerate(var_pos):
            H[slot] = ev[2][i]
        if k_var:
            H[len(var_pos)] = ev[3]
        return ev[1]

    return gtsam.CustomFactor(model, keys, error_func)
