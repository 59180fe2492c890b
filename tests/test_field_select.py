"""The field's hyperparameters by the blocked cross-validated predictive log density (rwhe.estimation.field_select)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from rwhe.estimation import field_select, robot_field
from rwhe.estimation.field_evidence import Choice, Linearised, log_evidence
from rwhe.estimation.folds import make_folds

P, ROWS = 3, 8


def _poses(n, rng):
    B = np.tile(np.eye(4), (n, 1, 1))
    B[:, :3, 3] = rng.normal(size=(n, 3)) * np.r_[1.0, 0.3, 0.1]
    return B


def _model(rng, n, M):
    """A small linear model: each capture's observation rows (globals + its own robot pose), its robot
    prior's whitened Jacobian, the field's features."""
    A_o = rng.normal(size=(n, ROWS, P + 6))
    A_r = rng.normal(size=(n, 6, 6)) + 3 * np.eye(6)
    phi = rng.normal(size=(n, M))
    return A_o, A_r, phi


def _lin(A_o, b_o, A_r, b_r):
    n = len(A_o)
    Ag, Al = A_o[:, :, :P], A_o[:, :, P:]
    T = lambda a: np.swapaxes(a, 1, 2)
    N_gg_i, N_gi, N_ii = T(Ag) @ Ag, T(Ag) @ Al, T(Al) @ Al
    g_g_i, g_i = np.einsum("nra,nr->na", Ag, b_o), np.einsum("nra,nr->na", Al, b_o)
    c_i = np.einsum("nr,nr->n", b_o, b_o)
    return Linearised(P, n, N_gg_i.sum(0), N_gi, N_ii, g_g_i.sum(0), g_i, float(c_i.sum()), ROWS * n,
                      np.zeros((P, P)), np.zeros(P), 0.0, A_r, b_r, N_gg_i, g_g_i, c_i, np.full(n, ROWS))


def _draw(rng, A_o, A_r, phi, scale, board, amp):
    """Observations and readings drawn from the linear model itself: X, Z and the robot poses arbitrary (flat
    priors), the field's weights from their prior, the readings off the true poses by the field and the noise."""
    n, M = phi.shape
    g, db = rng.normal(size=P), rng.normal(size=(n, 6))
    V = amp * rng.normal(size=6 * M)
    field = np.stack([np.kron(phi[i][None, :], np.eye(6)) @ V for i in range(n)])
    b_r = np.einsum("nab,nb->na", A_r, db) - field - scale * rng.normal(size=(n, 6))
    b_o = np.einsum("nra,na->nr", A_o, np.concatenate([np.tile(g, (n, 1)), db], axis=1))
    return b_o + board * rng.normal(size=(n, ROWS)), b_r


def _dense_predictive(A_o, b_o, A_r, b_r, phi, train, test, scale, board, amp):
    """log N(y_test; mean, cov) of the held-out captures' observations: the training captures' rows solved
    densely (flat priors on the globals and robot poses, N(0, amp^2) on the field's weights), the posterior's
    covariance, the held-out robot poses' independent noise and the observation noise carried to the rows."""
    M = phi.shape[1]
    t = len(train)
    m6 = 6 * M if amp else 0
    D = P + 6 * t + m6
    G, y = [], []
    for k, i in enumerate(train):
        r = np.zeros((ROWS, D))
        r[:, :P], r[:, P + 6 * k:P + 6 * k + 6] = A_o[i][:, :P], A_o[i][:, P:]
        G.append(r / board)
        y.append(b_o[i] / board)
        r = np.zeros((6, D))
        r[:, P + 6 * k:P + 6 * k + 6] = A_r[i]
        if amp:
            r[:, P + 6 * t:] = -np.kron(phi[i][None, :], np.eye(6))
        G.append(r / scale)
        y.append(b_r[i] / scale)
    if amp:
        r = np.zeros((m6, D))
        r[:, P + 6 * t:] = np.eye(m6) / amp
        G.append(r)
        y.append(np.zeros(m6))
    G, y = np.vstack(G), np.concatenate(y)
    cov = np.linalg.inv(G.T @ G)
    mean = cov @ G.T @ y
    sel = np.r_[np.arange(P), np.arange(P + 6 * t, D)]            # (globals, weights)
    mu, C = mean[sel], cov[np.ix_(sel, sel)]
    L, m, S = [], [], []
    for i in test:
        Ai = np.linalg.inv(A_r[i])
        J = A_o[i][:, P:] @ Ai
        row = np.zeros((ROWS, len(sel)))
        row[:, :P] = A_o[i][:, :P]
        if amp:
            row[:, P:] = J @ np.kron(phi[i][None, :], np.eye(6))
        L.append(row)
        m.append(row @ mu + J @ b_r[i])
        S.append(scale ** 2 * J @ J.T)
    L = np.vstack(L)
    cov_y = L @ C @ L.T + np.kron(np.eye(len(test)), np.zeros((ROWS, ROWS)))
    for k, Sk in enumerate(S):
        cov_y[ROWS * k:ROWS * (k + 1), ROWS * k:ROWS * (k + 1)] += Sk
    cov_y += board ** 2 * np.eye(len(cov_y))
    return multivariate_normal(np.concatenate(m), cov_y).logpdf(b_o[test].reshape(-1))


def _choices(lin, phi, cases):
    return [Choice(s, a, 1.0, 0.0, bd, log_evidence(lin, s, bd, phi if a else None, a)) for s, a, bd in cases]


def test_fold_log_densities_equal_the_gaussian_predictive_density_of_a_dense_refit():
    """Each fold's score, closed form (two evidences), against the held-out observations' Gaussian log
    density under the dense posterior of the training captures: equal up to one constant per fold."""
    rng = np.random.default_rng(11)
    n, M = 12, 3
    A_o, A_r, phi = _model(rng, n, M)
    b_o, b_r = _draw(rng, A_o, A_r, phi, 1.0, 1.0, 2.0)
    lin = _lin(A_o, b_o, A_r, b_r)
    B = _poses(n, rng)
    cases = [(1.0, 0.0, 1.0), (0.3, 0.0, 2.0), (1.0, 2.0, 1.0), (0.5, 0.3, 0.7), (2.0, 5.0, 1.5)]
    mine = field_select.fold_log_densities(lin, B, _choices(lin, phi, cases), {(1.0, 0.0): phi}, k=3, min_training=6)
    assert mine is not None and mine.shape == (len(cases), 3)
    for f, test in enumerate(make_folds(B, 3, "blocked")):
        train = np.setdiff1d(np.arange(n), test)
        ref = [_dense_predictive(A_o, b_o, A_r, b_r, phi, train, test, s, bd, a) for s, a, bd in cases]
        assert np.allclose(mine[:, f] - mine[0, f], np.subtract(ref, ref[0]), atol=1e-6)


def _drawn(seed=5, n=30, M=3):
    """(lin, phi, tool poses) of data drawn with independent robot noise 1, board sigmas 1, a field of amplitude 2."""
    rng = np.random.default_rng(seed)
    A_o, A_r, phi = _model(rng, n, M)
    b_o, b_r = _draw(rng, A_o, A_r, phi, 1.0, 1.0, 2.0)
    return _lin(A_o, b_o, A_r, b_r), phi, _poses(n, rng)


def test_an_overconfident_noise_scale_predicts_worse_by_the_cv_density_and_the_truth_best():
    """Data drawn with independent robot noise 1 and a field of amplitude 2: the scales below the truth score
    lower, each the more the smaller (overconfident predictions), and so do those above it; the true one best."""
    lin, phi, B = _drawn()
    scales = (0.1, 0.3, 1.0, 3.0, 10.0)
    cv = field_select.cv_log_density(lin, B, _choices(lin, phi, [(s, 2.0, 1.0) for s in scales]), {(1.0, 0.0): phi})
    assert int(np.argmax(cv)) == 2
    assert cv[0] < cv[1] < cv[2] and cv[2] > cv[3] > cv[4]


def test_select_keeps_the_evidence_mode_or_takes_the_best_cv_within_the_window():
    lin, phi, B = _drawn()
    models = sorted(_choices(lin, phi, [(s, a, 1.0) for s in (0.3, 1.0, 3.0) for a in (0.3, 1.0, 2.0, 10.0)]),
                    key=lambda c: -c.log_evidence)
    feats = {(1.0, 0.0): phi}
    assert field_select.select(models, lin, B, feats, "evidence") == (models[0], None)
    cv = field_select.cv_log_density(lin, B, models, feats)
    best, score = field_select.select(models, lin, B, feats, "cv")
    assert best == models[int(np.argmax(cv))] and score == pytest.approx(float(np.max(cv)))
    near = [j for j, c in enumerate(models) if c.log_evidence >= models[0].log_evidence - field_select.TIE_WINDOW]
    tie, _ = field_select.select(models, lin, B, feats, "tiebreak")
    assert tie == models[max(near, key=lambda j: cv[j])]
    with pytest.raises(ValueError, match="unknown selection 'mean'; expected one of evidence, cv, tiebreak"):
        field_select.select(models, lin, B, feats, "mean")


def test_a_model_the_evidence_could_not_score_does_not_turn_the_selection_off(monkeypatch):
    """A grid model with evidence -inf is left out of the CV scoring; a scale whose fold cannot be eliminated
    scores -inf on that fold while the others are still scored (both used to make ``select`` keep the
    evidence's mode, silently)."""
    lin, phi, B = _drawn()
    models = sorted(_choices(lin, phi, [(s, a, 1.0) for s in (0.3, 1.0) for a in (1.0, 2.0)]),
                    key=lambda c: -c.log_evidence)
    feats = {(1.0, 0.0): phi}
    ref = field_select.select(models, lin, B, feats, "cv")
    assert ref[1] is not None
    bad = Choice(0.5, 1.0, 1.0, 0.0, 1.0, -math.inf)
    assert field_select.select(models + [bad], lin, B, feats, "cv") == ref
    real = field_select.eliminate
    monkeypatch.setattr(field_select, "eliminate", lambda sub, scale, board: None if scale == 0.3 else
                        real(sub, scale, board))
    d = field_select.fold_log_densities(lin, B, models, feats)
    lost = np.array([c.scale == 0.3 for c in models])
    assert np.all(d[lost] == -math.inf) and np.all(np.isfinite(d[~lost]))
    best, score = field_select.select(models, lin, B, feats, "cv")
    assert best.scale == 1.0 and score is not None


def test_the_solve_records_the_selection_and_keeps_the_evidence_by_default(monkeypatch):
    from rwhe.datasets.synthetic import simulate, with_error_field
    from rwhe.estimation.batch import solve

    ds, truth = simulate(seed=5, n_captures=40)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    assert robot_field.SELECTION == "evidence"
    rec = solve(ds, robot_errors="correlated").extra["robot_errors"]
    assert "selection" not in rec and "cv_log_density" not in rec
    monkeypatch.setattr(robot_field, "SELECTION", "cv")
    rec2 = solve(ds, robot_errors="correlated").extra["robot_errors"]
    assert rec2["selection"] == "cv" and np.isfinite(rec2["cv_log_density"])
    assert rec2["log_evidence_field_mode"] == pytest.approx(rec["log_evidence_field"])
    assert rec2["log_evidence_field"] <= rec["log_evidence_field"] + 1e-9
