"""The evidence of the robot-error models: the graph linearised once, the Laplace marginal likelihood.

:func:`linearise` takes the stochastic graph at the independent model's optimum apart into the
blocks the evidence needs (:class:`Linearised`: an observation touches the globals X, Z[, K] and
its own robot pose only); :func:`log_evidences` is the exact log evidence of that linear model
for one choice of the noise scales and, with a field's features, for each field amplitude.  The
model and the grid of choices are :mod:`rwhe.estimation.robot_field`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Choice:
    """Hyperparameters of one model: ``amplitude`` 0 is the independent model."""

    scale: float            # independent robot noise / given robot sigmas
    amplitude: float        # field standard deviation / given robot sigmas
    length: float           # / workspace radius
    lever: float            # / (radius / angle)
    board: float            # board sigmas' scale (pose-only data; 1 with corners)
    log_evidence: float


@dataclass
class Linearised:
    """The graph linearised at the independent optimum: whitened normal equations per row group,
    in blocks (an observation touches the globals X, Z[, K] and its own robot pose only)."""

    p: int                                  # dims of the global variables (X, Z[, K])
    n: int
    N_gg: np.ndarray                        # (p, p) observations
    N_gi: np.ndarray                        # (n, p, 6)
    N_ii: np.ndarray                        # (n, 6, 6)
    g_g: np.ndarray                         # (p,)
    g_i: np.ndarray                         # (n, 6)
    c_obs: float
    rows_obs: int
    N_fix: np.ndarray                       # (p, p) held components (not scaled)
    g_fix: np.ndarray
    c_fix: float
    A_rob: np.ndarray                       # (n, 6, 6) whitened Jacobian of each robot prior on b_i
    b_rob: np.ndarray                       # (n, 6)
    N_gg_i: np.ndarray | None = None        # (n, p, p) each capture's share of N_gg
    g_g_i: np.ndarray | None = None         # (n, p) each capture's share of g_g
    c_i: np.ndarray | None = None           # (n,) each capture's share of c_obs
    rows_i: np.ndarray | None = None        # (n,) each capture's observation rows


def linearise(graph, values, n: int, global_keys: list[int], dims: list[int]) -> Linearised:
    """Factors 2i (robot prior on b_i) and 2i+1 (its observation) per capture, then the rest
    (:func:`rwhe.estimation.model.capture_factors`' order)."""
    import gtsam

    offs = np.cumsum([0] + list(dims))
    p = int(offs[-1])
    col = {k: np.arange(offs[i], offs[i] + dims[i]) for i, k in enumerate(global_keys)}
    N_fix, g_fix = np.zeros((p, p)), np.zeros(p)
    N_gi, N_ii, g_i = np.zeros((n, p, 6)), np.zeros((n, 6, 6)), np.zeros((n, 6))
    N_gg_i, g_g_i, c_i = np.zeros((n, p, p)), np.zeros((n, p)), np.zeros(n)
    rows_i = np.zeros(n, dtype=int)
    c_fix = 0.0
    rows_obs = 0
    A_rob, b_rob = np.zeros((n, 6, 6)), np.zeros((n, 6))
    layouts: dict = {}              # a factor's key pattern -> its columns: the same for every capture's observation
    for j in range(graph.size()):
        A, b = graph.at(j).linearize(values).jacobian()
        keys = graph.at(j).keys()
        if j < 2 * n and j % 2 == 0:
            A_rob[j // 2], b_rob[j // 2] = A, b
            continue
        i = j // 2
        bi = gtsam.symbol("b", i) if j < 2 * n else None
        pattern = tuple(None if k == bi else k for k in keys)
        lay = layouts.get(pattern)
        if lay is None:
            gcols, gpos, lpos = [], [], []
            c0 = 0
            for k in pattern:
                d = 6 if k is None else len(col[k])
                if k is None:
                    lpos = list(range(c0, c0 + 6))
                else:
                    gcols += list(col[k])
                    gpos += list(range(c0, c0 + d))
                c0 += d
            lay = layouts[pattern] = (gcols, gpos, lpos, np.ix_(gcols, gcols), np.ix_(gpos, gpos),
                                      np.ix_(gpos, lpos), np.ix_(lpos, lpos))
        gcols, gpos, lpos, gg, src_gg, src_gl, src_ll = lay
        # the factor's own normal equations once, its blocks read from them (one product, not five)
        AtA, Atb = A.T @ A, A.T @ b
        if j >= 2 * n:
            N_fix[gg] += AtA[src_gg]
            g_fix[gcols] += Atb[gpos]
            c_fix += float(b @ b)
            continue
        N_gg_i[i][gg] += AtA[src_gg]
        g_g_i[i][gcols] += Atb[gpos]
        N_gi[i][gcols] += AtA[src_gl]
        N_ii[i] += AtA[src_ll]
        g_i[i] += Atb[lpos]
        c_i[i] += float(b @ b)
        rows_i[i] += len(b)
        rows_obs += len(b)
    return Linearised(p, n, N_gg_i.sum(axis=0), N_gi, N_ii, g_g_i.sum(axis=0), g_i, float(c_i.sum()), rows_obs,
                      N_fix, g_fix, c_fix, A_rob, b_rob, N_gg_i, g_g_i, c_i, rows_i)


def restrict(lin: Linearised, keep) -> Linearised:
    """The linearised graph of the captures ``keep`` alone (indices; the held components ``N_fix``, ``g_fix``,
    ``c_fix`` kept whole): what :func:`linearise` gives of the graph without the other captures' factors, at the
    same linearisation point."""
    keep = np.asarray(keep)
    return Linearised(lin.p, len(keep), lin.N_gg_i[keep].sum(axis=0), lin.N_gi[keep], lin.N_ii[keep],
                      lin.g_g_i[keep].sum(axis=0), lin.g_i[keep], float(lin.c_i[keep].sum()),
                      int(lin.rows_i[keep].sum()), lin.N_fix, lin.g_fix, lin.c_fix, lin.A_rob[keep], lin.b_rob[keep],
                      lin.N_gg_i[keep], lin.g_g_i[keep], lin.c_i[keep], lin.rows_i[keep])


def log_evidences(lin: Linearised, scale: float, board: float, phi: np.ndarray | None, amplitudes=()) -> list[float]:
    """Laplace log evidence (up to a constant common to all models) of the linearised graph with the
    robot rows' sigmas times ``scale``, the observations' times ``board`` and, where ``phi`` (n, M) is
    given, the field with each amplitude of ``amplitudes`` (all in units of the sigmas the graph was
    built with); without ``phi`` one value, the independent model's.

    Exact for the linear model: the robot poses are eliminated capture by capture (6x6 blocks),
    then X, Z[, K] (:func:`eliminate`, shared by every field of one scale); the field's remaining
    information ``K`` plus ``1/a^2`` is factored once per amplitude (:func:`field_evidences`)."""
    e = eliminate(lin, scale, board)
    if e is None:
        return [-math.inf] * max(1, len(amplitudes))
    return [e.independent] if phi is None else field_evidences(lin, e, phi, amplitudes)


@dataclass
class Eliminated:
    """The linearised graph at one (scale, board) with the robot poses, then X, Z[, K] eliminated
    (:func:`eliminate`): what every field of that scale shares (:func:`field_evidences`)."""

    w: float
    X_g: np.ndarray          # (n, 6, p) H_ii^-1 H_ig
    x_b: np.ndarray          # (n, 6) H_ii^-1 g_i
    Y: np.ndarray            # (n, 6, 6) H_ii^-1 A_i^T
    L_g: np.ndarray          # Cholesky factor of the globals' reduced information
    y_g: np.ndarray
    independent: float       # the independent model's log evidence
    residual: float = math.inf   # its least squares' whitened residual sum of squares, c - g^T H^-1 g


def eliminate(lin: Linearised, scale: float, board: float) -> Eliminated | None:
    n, p = lin.n, lin.p
    w, ib = 1.0 / scale ** 2, 1.0 / board ** 2
    AT = np.swapaxes(lin.A_rob, 1, 2)
    H_ii = lin.N_ii * ib + w * AT @ lin.A_rob
    g_i = lin.g_i * ib + w * np.einsum("nab,nb->na", AT, lin.b_rob)
    H_ig = np.swapaxes(lin.N_gi, 1, 2) * ib                        # (n, 6, p)
    try:
        L_ii = np.linalg.cholesky(H_ii)
        Xi = np.linalg.solve(H_ii, np.concatenate([H_ig, g_i[:, :, None], AT], axis=2))
        X_g, x_b, Y = Xi[:, :, :p], Xi[:, :, p], Xi[:, :, p + 1:]    # H_ii^-1 (H_ig, g_i, A_i^T)
        F = H_ig.reshape(6 * n, p).T
        H_gg = lin.N_gg * ib + lin.N_fix - F @ X_g.reshape(6 * n, p)
        g_g = lin.g_g * ib + lin.g_fix - F @ x_b.reshape(6 * n)
        L_g = np.linalg.cholesky(0.5 * (H_gg + H_gg.T))
    except np.linalg.LinAlgError:
        return None
    y_g = np.linalg.solve(L_g, g_g)
    logdet = 2.0 * (float(np.sum(np.log(np.diagonal(L_ii, axis1=1, axis2=2)))) + float(np.sum(np.log(np.diag(L_g)))))
    quad = float(np.einsum("na,na->", g_i, x_b)) + float(y_g @ y_g)
    c = lin.c_obs * ib + lin.c_fix + w * float(np.sum(lin.b_rob ** 2))
    base = -lin.rows_obs * math.log(board) - 6 * n * math.log(scale)
    return Eliminated(w, X_g, x_b, Y, L_g, y_g, -0.5 * (c - quad) - 0.5 * logdet + base, c - quad)


def observation_floor(lin: Linearised) -> float:
    """A lower bound of the whitened residual sum of squares of the observation rows (board sigmas 1), whatever
    the robot rows and the field: the sum over captures of each capture's observation rows' own least squares
    minimum over X, Z[, K] and its robot pose (each capture free to take its own globals: the minimum of a
    sum is at least the sum of the minima), the gauge directions of one capture's rows (its robot pose and
    the globals move its chain alike) left out by the pseudo-inverse.

    Where ``e`` is a scale's :func:`eliminate` at board scale ``board``, no field of any amplitude or basis has
    a log evidence above ``e.independent + (e.residual - floor / board^2) / 2``: the field's fit term is the
    decrease of the least squares' minimum it allows, which cannot go below the observations' own, and its
    log determinant term is negative (:func:`field_evidences`)."""
    n, p = lin.n, lin.p
    H = np.zeros((n, p + 6, p + 6))
    H[:, :p, :p] = lin.N_gg_i
    H[:, :p, p:] = lin.N_gi
    H[:, p:, :p] = np.swapaxes(lin.N_gi, 1, 2)
    H[:, p:, p:] = lin.N_ii
    g = np.concatenate([lin.g_g_i, lin.g_i], axis=1)
    lam, U = np.linalg.eigh(0.5 * (H + np.swapaxes(H, 1, 2)))
    Ug = np.einsum("nab,na->nb", U, g)
    keep = lam > 1e-13 * np.max(lam, axis=1, keepdims=True)    # the rounding's null directions left out
    quad = np.sum(np.where(keep, Ug ** 2 / np.where(keep, lam, 1.0), 0.0), axis=1)
    return float(np.sum(np.clip(lin.c_i - quad, 0.0, None)))


@dataclass(frozen=True)
class FieldFeatures:
    """What the field's evidence needs of its features ``phi`` (n, M) alone, made once per basis and shared
    by every scale (:func:`field_features`)."""

    phi: np.ndarray          # (n, M)
    PP: np.ndarray           # (n, M * M) each capture's phi_i phi_i^T
    G6: np.ndarray           # (6M, 6M) kron(phi^T phi, I6)


def field_features(phi: np.ndarray) -> FieldFeatures:
    phi = np.asarray(phi, dtype=float)
    n, M = phi.shape
    # kron(phi^T phi, I6) by broadcasting: the same products as np.kron's (by 1 and 0), a fraction of its time
    G6 = ((phi.T @ phi)[:, None, :, None] * np.eye(6)[None, :, None, :]).reshape(6 * M, 6 * M)
    return FieldFeatures(phi, (phi[:, :, None] * phi[:, None, :]).reshape(n, M * M), G6)


@dataclass(frozen=True)
class ScaleTerms:
    """What the field's evidence needs of one :class:`Eliminated` alone, made once per scale and shared by
    every basis (:func:`scale_terms`)."""

    Q: np.ndarray            # (n, 36) A_i H_ii^-1 A_i^T
    P: np.ndarray            # (n, 6p) H_gi H_ii^-1 A_i^T, index (a, c) -> 6a + c
    r: np.ndarray            # (n, 6) A_i H_ii^-1 g_i - b_i


def scale_terms(lin: Linearised, e: Eliminated) -> ScaleTerms:
    n, p = lin.n, lin.p
    AT = np.swapaxes(lin.A_rob, 1, 2)
    Q = lin.A_rob @ e.Y
    P = np.swapaxes(e.X_g, 1, 2) @ AT
    r = np.einsum("nab,nb->na", lin.A_rob, e.x_b) - lin.b_rob
    return ScaleTerms(Q.reshape(n, 36), P.reshape(n, 6 * p), r)


def field_evidences(lin: Linearised, e: Eliminated, phi, amplitudes, *, terms: ScaleTerms | None = None,
                    above: float | None = None, window: float = 0.0) -> list[float | None]:
    """:func:`log_evidences` of the field with features ``phi`` (n, M; or its :func:`field_features`) and
    each of ``amplitudes`` from ``e`` (``terms``: its :func:`scale_terms`, where the caller has them).

    ``above`` (a log evidence, e.g. the best found so far minus ``window``): the amplitudes whose log
    evidence is certainly below it, and below the best of these amplitudes minus ``window``, are not
    factored and come back None.  The largest amplitude ``a_max`` (``t_min = 1/a_max^2``) is factored first;
    for ``a < a_max``, with ``K`` PSD, ``g^T (K + tI)^-1 g`` is at most ``|g|^2 / t`` and at most its value at
    ``t_min``, and ``log det(I + K/t) >= (t_min/t) log det(I + K/t_min)`` (``log(1 + x)`` is concave and 0 at
    0), so the log evidence is at most ``independent + min(a^2 |g|^2, q_max)/2 - (a/a_max)^2 L_max/2``; the
    amplitudes are taken largest first, and the same holds with any factored amplitude above ``a`` in place of
    ``a_max``: the smallest of them, the last factored, gives the tightest bound."""
    f = phi if isinstance(phi, FieldFeatures) else field_features(phi)
    M = f.phi.shape[1]
    K, g_v, _ = field_block(lin, e, f, terms)
    shifted = ShiftedTerms(K, g_v)

    def evidence(a):
        fit_v, logdet_v = shifted(1.0 / a ** 2)
        return e.independent + 0.5 * fit_v - 0.5 * logdet_v - 6 * M * math.log(a), fit_v, logdet_v

    if above is None or not amplitudes:
        return [evidence(a)[0] for a in amplitudes]
    out: list[float | None] = [None] * len(amplitudes)
    top = int(np.argmax(amplitudes))
    a_max = amplitudes[top]
    out[top], q_ref, logdet_ref = evidence(a_max)
    a_ref, L_ref = a_max, logdet_ref + 6 * M * math.log(a_max ** 2)   # log det(I + a_ref^2 K)
    g2 = float(g_v @ g_v)
    best = out[top]
    for j in sorted(range(len(amplitudes)), key=lambda j: -amplitudes[j]):
        a = amplitudes[j]
        if j == top:
            continue
        # the bound from the smallest amplitude factored so far (all of them are above a): the tightest
        bound = e.independent + 0.5 * min(a * a * g2, q_ref) - 0.5 * (a / a_ref) ** 2 * L_ref
        floor = max(above, best - window)
        if bound < floor - 1e-6 * max(1.0, abs(floor)):             # a margin for the rounding of both sides
            continue
        out[j], q_ref, logdet_ref = evidence(a)
        a_ref, L_ref = a, logdet_ref + 6 * M * math.log(a * a)
        best = max(best, out[j])
    return out


def field_block(lin: Linearised, e: Eliminated, f: FieldFeatures, terms: ScaleTerms | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(K, g_v, Z)``: the field's information ``K`` (6M, 6M; without the prior's ``1/a^2``) and vector ``g_v``
    over ``V = W / sigma`` with the robot poses, then X, Z[, K] eliminated (``e``), and ``Z = L_g^-1 H_gv``,
    the globals' coupling to ``V`` after the robot poses' elimination, whitened by their factor."""
    t = terms if terms is not None else scale_terms(lin, e)
    p, w = lin.p, e.w
    M = f.phi.shape[1]
    # V = W / sigma (per component); V's whitened columns in capture i's robot rows: -kron(phi_i^T, I6),
    # so H_iv = -w kron(phi_i^T, A_i^T), index (m, c) -> 6m + c
    S = (f.PP.T @ t.Q).reshape(M, M, 6, 6).transpose(0, 2, 1, 3).reshape(6 * M, 6 * M)
    H_gv = w * (f.phi.T @ t.P).reshape(M, p, 6).transpose(1, 0, 2).reshape(p, 6 * M)
    g_v = w * (f.phi.T @ t.r).reshape(-1)
    Z = np.linalg.solve(e.L_g, H_gv)                                # eliminate X, Z[, K] from the field's block
    K = w * f.G6 - (w * w) * S - Z.T @ Z
    g_v = g_v - Z.T @ e.y_g
    return 0.5 * (K + K.T), g_v, Z


def field_mean(lin: Linearised, e: Eliminated, phi, amplitude: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The linearised model's mean with the field of features ``phi`` (n, M; or its :func:`field_features`) and
    ``amplitude`` over every
    capture, from ``e`` (its scale's :func:`eliminate`, which the evidence made): :func:`rwhe.estimation.field_check.
    posterior_mean`'s ``(x, db)`` (``x`` the globals' step, then ``V = W / sigma``; ``db`` (n, 6) the robot poses'
    steps) by back substitution through the evidence's elimination (the field's block factored once, then the
    globals through ``L_g``, then each robot pose) instead of a dense solve of the globals and the weights
    together.  None where the field's block is not positive definite."""
    from scipy.linalg import cho_factor, cho_solve, solve_triangular

    f = phi if isinstance(phi, FieldFeatures) else field_features(phi)
    K, g_v, Z = field_block(lin, e, f)
    K[np.diag_indices_from(K)] += 1.0 / amplitude ** 2
    try:
        V = cho_solve(cho_factor(K, lower=True, check_finite=False), g_v, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    x_g = solve_triangular(e.L_g, e.y_g - Z @ V, trans="T", lower=True, check_finite=False)
    # each robot pose: H_ii^-1 (g_i - H_ig x_g - H_iv V), H_ii^-1 H_iv V = -w Y_i (Phi_i V)
    fv = f.phi @ V.reshape(-1, 6)                                   # (n, 6): Phi_i V
    db = e.x_b - e.X_g @ x_g + e.w * np.einsum("nab,nb->na", e.Y, fv)
    return np.concatenate([x_g, V]), db


class ShiftedTerms:
    """``shift -> (g^T (K + shift I)^-1 g, log det (K + shift I))`` for the field's information ``K`` (PSD up
    to rounding): one Cholesky factor per shift of ``K + shift I`` bordered by ``g``,
    ``[[K + shift I, g], [g^T, c]]`` with ``c = |g|^2 / shift + 1``: its factor's last diagonal element
    ``l`` has ``l^2 = c - g^T (K + shift I)^-1 g`` (at least 1, as ``(K + shift I)^-1 <= I / shift``), its other
    diagonal elements are the factor of ``K + shift I``.  numpy's LAPACK alone (scipy's import costs 0.2 s, more
    than the grid), no triangular solve; an eigendecomposition with the rounding's negative eigenvalues
    clipped where the factor fails.  One eigendecomposition for all shifts would be cheaper only above fifteen
    of them (measured at 180: eigh 2.7 ms, a factor 0.1 ms)."""

    def __init__(self, K: np.ndarray, g: np.ndarray):
        self.K, self.g = K, g
        m = len(K)
        self.d = np.arange(m)
        self.buf = np.empty((m + 1, m + 1))
        self.buf[:m, :m] = K
        self.buf[m, :m] = g
        self.buf[:m, m] = g
        self.g2 = float(g @ g)
        self.eig = None

    def __call__(self, shift: float) -> tuple[float, float]:
        d, M, m = self.d, self.buf, len(self.K)
        A = M.copy()
        A[d, d] += shift
        c = self.g2 / shift + 1.0
        A[m, m] = c
        try:
            L = np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            if self.eig is None:
                lam, U = np.linalg.eigh(self.K)
                self.eig = np.clip(lam, 0.0, None), U.T @ self.g
            lam, Ug = self.eig
            ev = lam + shift
            return float(np.sum(Ug ** 2 / ev)), float(np.sum(np.log(ev)))
        diag = np.diagonal(L)
        return c - float(diag[m]) ** 2, 2.0 * float(np.sum(np.log(diag[:m])))


def log_evidence(lin: Linearised, scale: float, board: float, phi: np.ndarray | None, amplitude: float) -> float:
    """One model's :func:`log_evidences` (``phi`` None: the independent model)."""
    return log_evidences(lin, scale, board, phi, (amplitude,))[0]


__all__ = ["Choice", "Eliminated", "FieldFeatures", "Linearised", "ScaleTerms", "ShiftedTerms", "eliminate",
           "field_block", "field_evidences", "field_features", "field_mean", "linearise", "log_evidence",
           "log_evidences", "observation_floor", "restrict", "scale_terms"]
