"""The robust losses' curvature in the linearisation (factors/robust.py) and the outlier test's robust fit
that uses it (rwhe.estimation.optimize.loss_curvature): the linear model with it is the loss's exact
second-order model, and the fit reaches the minimum of the reweighted iteration, in fewer steps."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from rwhe.estimation.model import capture_kernel, corner_chi2_limit  # noqa: E402
from rwhe.factors.robust import BlockLoss, curvature_factor  # noqa: E402


def _vector_graph(kernel, prior: np.ndarray):
    """One linear factor ``r(x) = x - prior`` (6 rows, unit sigmas) under ``kernel`` (Block scheme)."""
    g = gtsam.NonlinearFactorGraph()
    model = gtsam.noiseModel.Robust.Create(kernel, gtsam.noiseModel.Unit.Create(prior.size))
    g.add(gtsam.PriorFactorVector(0, prior, model))
    return g


def _error(g, x):
    v = gtsam.Values()
    v.insert(0, np.asarray(x, dtype=float))
    return g.error(v)


def _numerical_hessian(g, x, h=1e-4):
    n = x.size
    H = np.zeros((n, n))
    E = np.eye(n) * h
    for i in range(n):
        for j in range(n):
            H[i, j] = (_error(g, x + E[i] + E[j]) - _error(g, x + E[i] - E[j])
                       - _error(g, x - E[i] + E[j]) + _error(g, x - E[i] - E[j])) / (4 * h * h)
    return H


@pytest.mark.parametrize("loss,kernel,sizes", [
    (BlockLoss.cauchy(3.0), lambda: gtsam.noiseModel.mEstimator.Cauchy.Create(3.0), (0.5, 2.4, 3.0, 4.5, 20.0)),
    (BlockLoss("log", corner_chi2_limit(6, 6.0)), lambda: capture_kernel(6, 6.0), (1.0, 4.0, 7.0, 30.0)),
])
def test_linearisation_with_the_curvature_is_the_loss_second_order_model(loss, kernel, sizes):
    """For a linear residual the Gauss-Newton Hessian is the exact one: the reweighted linearisation
    plus curvature_factor must have the numerical Hessian of the robust error (and the reweighted
    one alone must not, where the loss bends), the same gradient, and zero value at zero."""
    rng = np.random.default_rng(3)
    tau = math.sqrt(corner_chi2_limit(6, 6.0))
    for e in sizes:
        if loss.kind == "log" and abs(e - tau) < 0.3:
            continue            # the kernel's second derivative jumps at its bend
        d = rng.normal(size=6)
        x = e * d / np.linalg.norm(d)          # |r| = e at x (prior at zero)
        g = _vector_graph(kernel(), np.zeros(6))
        v = gtsam.Values()
        v.insert(0, x)
        lin = g.linearize(v)
        extra = curvature_factor(lin.at(0), loss, {0: 6})
        model = lin.clone()
        if extra is not None:
            model.push_back(extra)
            z = gtsam.VectorValues()
            z.insert(0, np.zeros(6))
            assert extra.error(z) == 0.0
        H, eta = model.hessian()
        H_num = _numerical_hessian(g, x)
        scale = np.abs(H_num).max()
        assert np.abs(H - H_num).max() < 1e-4 * scale, (e, H - H_num)   # the differences' rounding
        H0, eta0 = lin.hessian()
        np.testing.assert_allclose(eta, eta0, rtol=0, atol=1e-15)
        bends = loss.kind == "cauchy" or e > tau
        assert (np.abs(H0 - H_num).max() > 1e-2 * scale) == bends, e


@pytest.mark.parametrize("n_keys", [2, 3])
def test_curvature_factor_on_several_variables(n_keys):
    """A linear residual ``sum_k A_k x_k - c`` (6 rows) on 2 or 3 variables of 6, 3 (and 6) dofs under the
    Cauchy loss, at 1.5 and 5 sigma: the cross blocks too are the numerical Hessian's."""
    rng = np.random.default_rng(7 + n_keys)
    dims = [6, 3, 6][:n_keys]
    A = [rng.normal(size=(6, d)) for d in dims]
    for e in (1.5, 5.0):
        c = rng.normal(size=6)
        c *= e / np.linalg.norm(c)                  # |r| = e at x = 0

        def error_func(this, values, H):
            r = sum(A_k @ values.atVector(k) for k, A_k in enumerate(A)) - c
            if H is not None:
                for k, A_k in enumerate(A):
                    H[k] = A_k
            return r

        g = gtsam.NonlinearFactorGraph()
        model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(3.0),
                                               gtsam.noiseModel.Unit.Create(6))
        g.add(gtsam.CustomFactor(model, list(range(n_keys)), error_func))
        v = gtsam.Values()
        for k, d in enumerate(dims):
            v.insert(k, np.zeros(d))
        lin = g.linearize(v)
        model_lin = lin.clone()
        model_lin.push_back(curvature_factor(lin.at(0), BlockLoss.cauchy(3.0), dict(enumerate(dims))))
        ordering = gtsam.Ordering()
        for k in range(n_keys):
            ordering.push_back(k)
        H, _ = model_lin.hessian(ordering)

        def err(x):
            vv = gtsam.Values()
            o = 0
            for k, d in enumerate(dims):
                vv.insert(k, x[o:o + d])
                o += d
            return g.error(vv)

        n, h = sum(dims), 1e-4
        E = np.eye(n) * h
        H_num = np.array([[(err(E[i] + E[j]) - err(E[i] - E[j]) - err(E[j] - E[i]) + err(-E[i] - E[j])) / (4 * h * h)
                           for j in range(n)] for i in range(n)])
        assert np.abs(H - H_num).max() < 1e-4 * np.abs(H_num).max(), (n_keys, e)


def test_block_loss_rejects_an_unknown_kind():
    with pytest.raises(ValueError, match="unknown block loss 'huber'"):
        BlockLoss("huber", 1.0)


def _robust_fit_pairs(ds, **kw):
    """Each robust fit of ``rwhe.solve(ds, **kw)``'s outlier test, made with the curvature (as the solve
    does) and by the reweighted iteration alone, at the same tolerance and run to a tight one, from the
    same start: ``(values, errors, reweighted errors, tight values, tight errors)``."""
    import rwhe.estimation.outliers as O
    from rwhe import solve

    pairs = []
    orig = O.levenberg_marquardt

    def both(graph, v0, opts, **k):
        values, hist = orig(graph, v0, opts, **k)
        assert "curvature" in k
        _, irls_hist = orig(graph, v0, opts)
        tight, tight_hist = orig(graph, v0, replace(opts, min_error=1e-15, max_iterations=2000))
        pairs.append((values, hist, irls_hist, tight, tight_hist))
        return values, hist

    O.levenberg_marquardt = both
    screen, O.SCREEN = O.SCREEN, False
    try:
        result = solve(ds, **kw)
    finally:
        O.levenberg_marquardt = orig
        O.SCREEN = screen
    return result, pairs


@pytest.mark.parametrize("fraction,far,seed", [(0.2, False, 101), (0.3, False, 100), (0.2, True, 100)])
def test_robust_fit_reaches_the_reweighted_minimum_in_fewer_steps(fraction, far, seed):
    """Gross outliers (20 and 30 % at 5-10 deg / 2-5 cm; 20 % at 15-40 deg / 5-20 cm): the fit with the
    curvature ends where the reweighted iteration ends when run to convergence (every pose within
    1e-5 mm and 1e-6 deg: not another minimum of the non-convex loss), and nearer to it than the
    reweighted iteration's stop at the same tolerance, in at most one step more than that takes (its
    last step of the loss's model), and fewer in all but the far outliers' (whose fits travel far from
    the plain fit, where the loss's model is indefinite and the reweighted steps are taken)."""
    from rwhe.datasets.synthetic import simulate
    from rwhe.problem import Noise

    noise = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    extra = dict(outlier_rotation_deg=(15.0, 40.0), outlier_translation_m=(0.05, 0.2)) if far else {}
    ds, truth = simulate("eye_in_hand", n_captures=30, seed=seed, noise=noise, outlier_fraction=fraction, **extra)
    result, pairs = _robust_fit_pairs(ds)
    assert pairs
    for values, hist, irls_hist, tight, tight_hist in pairs:
        assert len(hist) <= len(irls_hist) + 1 and len(irls_hist) < len(tight_hist), \
            (len(hist), len(irls_hist), len(tight_hist))
        assert hist[-1] - tight_hist[-1] <= 1e-12 * tight_hist[-1]
        assert far or hist[-1] < irls_hist[-1]
        for k in tight.keys():
            xi = values.atPose3(k).localCoordinates(tight.atPose3(k))
            assert math.degrees(np.linalg.norm(xi[:3])) < 1e-6 and 1e3 * np.linalg.norm(xi[3:]) < 1e-5, k
    assert far or sum(len(p[1]) for p in pairs) < sum(len(p[2]) for p in pairs)
    assert {n for n, _ in result.outliers} == {ds.captures[i].name for i in truth.outliers}
