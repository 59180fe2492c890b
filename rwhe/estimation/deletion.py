"""Deletion (leave-one-out) scores of a plain stochastic fit: may the outlier test skip its robust fit?

The robust fit of the outlier test (:func:`rwhe.estimation.outliers.robust_flags`) costs more than
the plain fit.  Where it names nothing (and spares nothing as systematic), the default solve's
result is the plain fit, so the robust fit could be skipped if the plain fit showed beforehand that
no capture can fail.  Its own residuals cannot show that: a gross capture pulls the plain fit toward
itself and masks its own residual (with 6 captures down to 0.39 of the threshold: docs/benchmarks.md).

What undoes the masking is the residual each capture would have if the fit were made without it.
From the plain fit's linearisation (whitened Jacobian blocks per capture: ``G`` on X and Z, ``L``
on the capture's own robot pose), with the robot poses eliminated (each capture's Schur
complement ``S_i``, ``M = sum S_i``), the fit without capture ``i`` moves X, Z by
``d_i = -(M - S_i)^-1 (g - g_i)`` (``g_i`` the capture's reduced gradient; ``g`` ~ 0 at the
optimum), one Gauss-Newton step, which is exactly ``e_i' = (I - H_ii)^-1 e_i`` for the
capture's residual in its reduced space (``H_ii`` its block of the hat matrix).  At ``d_i`` the
capture's statistics are those of :func:`rwhe.estimation.outliers.flag_outliers`, each as a
fraction of its own limit (1: the limit):

- robot reading: the whitened distance between the reading and the robot pose fitted to the
  corners (or board pose) and the reading, the reading at the weight ``w = 1 / (1 + (t / c)^2)``
  its Cauchy loss (``c = CAUCHY_C``) gives it in the robust fit when its distance is the threshold
  ``t``, over ``t``.  The distance ``d(v)`` falls as the reading's weight ``v`` grows, and the
  weight ``h(d)`` falls as the distance grows.  Reweighting from the plain fit (``v = 1``) gives
  weights that decrease to the largest fixed point ``v = h(d(v))``; if ``d(w) < t`` then
  ``h(d(w)) > h(t) = w``, so the weights never pass below ``w`` and the distance stays below
  ``t``: the reading is not flagged (as long as the robust fit follows the plain fit it starts
  near, which is what the margin and the validation are for);
- corners: the chi-square of the corners with the robot pose fitted to reading and corners (the
  plain weights: the robust fit, weighing the reading less, fits the corners at least as well),
  as a normal score against the limit of :func:`rwhe.estimation.model.corner_chi2_limit`
  (``sqrt(z) / threshold``); a board pose: its whitened norm over the threshold.

:func:`deletion_scores` gives the largest per capture; :func:`robust_fit_needed` says whether any
reaches ``SCREEN_MARGIN``.  Only the plain stochastic model is screened (no held components,
SCARA, kinematics, intrinsics refined, corner loss or estimated noise); any other problem is sent to
the robust fit as before.  With ``robot_errors`` "auto" or "correlated" the robust fit is still the
independent model's (:func:`rwhe.estimation.outliers.robust_flags`), and so are the scores: where auto
kept the independent model the plain fit is that model's own; where the field was taken, its X, Z and
robot poses are the point the independent graph is linearised at, one Gauss-Newton step from the
independent fit (the scores there within 0.3 % of those at the independent fit with a field in the
data, 4 % with gross outliers far above the limit: docs/benchmarks.md, "Cost of the correlated solve,
again").
"""

from __future__ import annotations

import numpy as np

from rwhe.estimation.model import keys, robot_sigmas, stochastic_graph

#: Skip the robust fit only when every capture's deletion score is below this fraction of its
#: limit.  The deletion score is a first-order prediction at the fit without the capture; the
#: robust fit differs from that fit in ways the score does not model: it reweights every other
#: capture too (Cauchy, c = 3: a clean reading at its typical 2.4 sigma keeps 0.6 of its weight),
#: it is nonlinear, and it cannot fully remove two gross captures that pull the same way.  On
#: bench/outlier_screen.py's 262 screened robust fits (docs/benchmarks.md, "Skipping the robust
#: fit by deletion scores") the robust fit's largest score exceeded the deletion score by at most
#: 13 % where it was near the limit (0.6-2), by 2.7 % on fits that named nothing, and every fit
#: that named a capture had a deletion score of 1.017 or more.  0.8 allows an excess of 25 %,
#: about twice the largest seen.
SCREEN_MARGIN = 0.8

#: The Cauchy constant of the robust fit's loss on each robot reading (sigmas;
#: :func:`rwhe.estimation.model.capture_factors` with ``robust_capture``).
CAUCHY_C = 3.0


def screenable(pb) -> bool:
    """Whether ``pb`` is a problem :func:`deletion_scores` models (see the module docstring)."""
    o, ds = pb.options, pb.dataset
    return (o.method == "stochastic" and not o.estimate_noise and not o.refine_intrinsics and not o.robust
            and not pb.fixed and pb.kinematic is None
            and not ds.setup.scara and len(ds.captures) >= 4)


def deletion_scores(pb, start, normal: list | None = None) -> np.ndarray | None:
    """Per capture of ``pb`` its largest deletion score (a fraction of its limit, see the module
    docstring) at the plain fit ``start`` of the same captures; None where the fit without a
    capture is not determined (too few captures, a singular information).  ``normal``: the plain
    fit's own linearisation at ``start``, per factor of its graph (what
    :func:`rwhe.estimation.fit.fit` fills in as ``normal``); without it the graph is built and
    linearised here."""
    ds, thr = pb.dataset, pb.options.outlier_threshold
    kx, kz, kb, _ = keys()
    n = len(ds.captures)
    if normal is None or len(normal) != 2 * n:
        normal = linearised(pb, start)
    # Per capture its products (every block 6x6, 12x6 or 12x12): robot prior rows (e_r, R) act on
    # b<i> only; observation rows (e, G on X and Z, L on b<i>).
    RR, Re, rr = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty(n)
    GG, GL, LL = np.zeros((n, 12, 12)), np.zeros((n, 12, 6)), np.empty((n, 6, 6))
    Ge, Le, ee, rows = np.zeros((n, 12)), np.empty((n, 6)), np.empty(n), np.empty(n)
    for i in range(n):
        _, RR[i], Atb, rr[i], _ = normal[2 * i]
        Re[i] = -Atb
        fkeys, AtA, Atb, ee[i], rows[i] = normal[2 * i + 1]
        at = {k: slice(6 * j, 6 * j + 6) for j, k in enumerate(fkeys)}
        lo = at[kb(i)]
        LL[i], Le[i] = AtA[lo, lo], -Atb[lo]
        for gk, gs in ((kx, slice(0, 6)), (kz, slice(6, 12))):
            c = at.get(gk)
            if c is None:
                continue
            Ge[i, gs] = -Atb[c]
            GL[i, gs] = AtA[c, lo]
            for hk, hs in ((kx, slice(0, 6)), (kz, slice(6, 12))):
                h = at.get(hk)
                if h is not None:
                    GG[i, gs, hs] = AtA[c, h]
    N = RR + LL                                     # each capture's information on its robot pose
    Ninv = np.linalg.inv(N)
    S = GG - GL @ Ninv @ np.swapaxes(GL, 1, 2)      # Schur blocks on X, Z
    g = Ge - np.einsum("nab,nb->na", GL @ Ninv, Re + Le)
    M, g_all = S.sum(axis=0), g.sum(axis=0)
    try:
        d = -np.linalg.solve(M[None] - S, (g_all[None] - g)[..., None])[..., 0]   # the fit without each
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(d)):
        return None
    Lr = Le + np.einsum("nab,na->nb", GL, d)        # L^T r, r = e + G d: the observation at the fit without it
    r2 = ee + 2 * np.einsum("na,na->n", d, Ge) + np.einsum("na,nab,nb->n", d, GG, d)
    w = 1.0 / (1.0 + (thr / CAUCHY_C) ** 2)         # the reading's weight in the robust fit were it at the limit
    bw = -np.linalg.solve(w * RR + LL, (w * Re + Lr)[..., None])[..., 0]
    robot2 = rr + 2 * np.einsum("na,na->n", bw, Re) + np.einsum("na,nab,nb->n", bw, RR, bw)
    robot = np.sqrt(np.maximum(robot2, 0.0)) / thr
    bb = -np.einsum("nab,nb->na", Ninv, Re + Lr)    # its robot pose fitted at the plain weights
    chi2 = r2 + 2 * np.einsum("na,na->n", bb, Lr) + np.einsum("na,nab,nb->n", bb, LL, bb)
    corners = np.array([c.corners is not None for c in ds.captures])
    dof = np.maximum(rows - 6, 1)
    z = (chi2 - dof) / np.sqrt(2 * dof)
    obs = np.where(corners, np.sqrt(np.maximum(z, 0.0)), np.sqrt(np.maximum(chi2, 0.0))) / thr
    return np.maximum(robot, obs)


def linearised(pb, start) -> list:
    """The normal equations per factor of ``pb``'s plain stochastic graph at the plain fit ``start``
    (the list :func:`rwhe.estimation.degeneracy.linear_system` fills as ``normal``)."""
    import gtsam

    kx, kz, kb, _ = keys()
    graph, _ = stochastic_graph(pb, pb.dataset.noise, robot_sigmas(pb.dataset.setup, pb.dataset.noise))
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(start.X))
    values.insert(kz, gtsam.Pose3(start.Z))
    for i, c in enumerate(start.captures):
        values.insert(kb(i), gtsam.Pose3(c.T_base_tool_corrected))
    lin = graph.linearize(values)
    out = []
    for j in range(lin.size()):
        f = lin.at(j)
        A, b = f.jacobian()
        out.append((list(f.keys()), A.T @ A, A.T @ b, float(b @ b), len(b)))
    return out


def robust_fit_needed(pb, start, normal: list | None = None) -> bool:
    """False only where ``pb`` is screenable, ``start`` (its plain fit, same captures) exists and
    every capture's deletion score is below ``SCREEN_MARGIN``: then the robust fit would name nothing.
    ``normal``: the plain fit's linearisation (:func:`deletion_scores`)."""
    if start is None or not screenable(pb) or [c.name for c in start.captures] != [c.name for c in pb.dataset.captures]:
        return True
    s = deletion_scores(pb, start, normal)
    return s is None or not bool(np.all(s < SCREEN_MARGIN))
