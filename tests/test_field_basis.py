"""The field's exact-kernel basis (rwhe.estimation.field_basis): the Gaussian process in weight space.

At the training readings ``phi phi^T`` is the kernel matrix (to the truncation); at a new reading the
weights carry the process's conditional mean and the remainder its conditional variance, so the
prediction of a weight-space solve is the Gaussian process's posterior, mean and covariance; result
files written with the random Fourier features predict as before.  Each holds for the kernel as defined
and for the centred one (the process less its mean over the training readings, the default basis's).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rwhe.estimation import field_basis, robot_field
from rwhe.estimation.field_basis import (
    RANK_RTOL,
    FourierBasis,
    KernelBasis,
    basis_from_dict,
    make_basis,
    remainder_covariance,
    se_kernel,
)
from rwhe.estimation.field_check import posterior_mean
from rwhe.poses import se3_exp


def _readings(rng, n, spread_m=0.3):
    """n tool readings: positions in a box of ``spread_m`` metres, orientations a few degrees apart."""
    return np.stack([se3_exp(np.r_[0.05 * rng.normal(size=3), spread_m * rng.uniform(-1, 1, 3)]) for _ in range(n)])


def _se(B1, B2, length_m):
    d2 = np.sum((B1[:, None, :3, 3] - B2[None, :, :3, 3]) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / length_m ** 2)


def _kernel(B1, B2, length_m, train=None):
    """The squared-exponential kernel over tool position, from the definition; with ``train`` (readings), the
    centred kernel of the process less its mean over them: ``k(x, x') - m(x) - m(x') + mean m``."""
    k = _se(B1, B2, length_m)
    if train is None:
        return k
    m1, m2 = _se(B1, train, length_m).mean(axis=1), _se(B2, train, length_m).mean(axis=1)
    return k - m1[:, None] - m2[None, :] + _se(train, train, length_m).mean()


CENTRED = pytest.mark.parametrize("centred", [False, True])


@CENTRED
@pytest.mark.parametrize("length_m", [0.05, 0.2, 0.8])
def test_the_basis_reproduces_the_training_kernel(length_m, centred):
    B = _readings(np.random.default_rng(1), 40)
    basis = make_basis(B, length_m, 0.0, kind="exact", centred=centred)
    assert isinstance(basis, KernelBasis) and basis.centred == centred
    phi = basis.features(B)
    K = _kernel(B, B, length_m, B if centred else None)
    assert np.max(np.abs(phi @ phi.T - K)) < 1e-8
    # the rank: the eigenvalues above RANK_RTOL of the largest, at most N (centred: N - 1, the mean gone); a long
    # length scale drops some
    lam = np.linalg.eigvalsh(K)
    assert phi.shape == (40, int(np.sum(lam > RANK_RTOL * lam[-1])))
    if length_m == 0.8 or centred:
        assert phi.shape[1] < 40
    if centred:                                     # the process less its mean: every field sums to 0 there
        assert np.max(np.abs(phi.sum(axis=0))) < 1e-8 * np.max(np.abs(phi))
    assert np.all(basis.lam > RANK_RTOL * basis.lam.max())
    # deterministic: the same readings give the same basis
    assert np.array_equal(make_basis(B, length_m, 0.0, kind="exact", centred=centred).features(B), phi)


@CENTRED
def test_the_remainder_is_zero_at_the_training_readings_and_the_prior_far_away(centred):
    rng = np.random.default_rng(2)
    B = _readings(rng, 30)
    basis = make_basis(B, 0.2, 0.0, kind="exact", centred=centred)
    assert np.max(np.abs(basis.remainder(B))) < 1e-8
    far = B[:3].copy()
    far[:, :3, 3] += 100.0                                   # 500 length scales away
    # the prior there: 1 (centred: the process there less the training readings' mean, which their centred
    # values do not give: 1 + its variance less what the weights carry)
    t = B if centred else None
    prior = float(_kernel(far[:1], far[:1], 0.2, t)[0, 0])
    assert math.isclose(prior, 1.0 + (_se(B, B, 0.2).mean() if centred else 0.0), rel_tol=1e-12)
    # it is the process's conditional variance given the training values (the centred process's: given its values
    # at the training readings, whose sum is 0), between the readings and far from them
    for new in (_readings(rng, 20), far):
        r = basis.remainder(new)
        K, k, kk = _kernel(B, B, 0.2, t), _kernel(new, B, 0.2, t), _kernel(new, new, 0.2, t)
        assert np.allclose(r, kk - k @ np.linalg.pinv(K, rcond=1e-10, hermitian=True) @ k.T, atol=1e-7)
        assert np.allclose(basis.remainder_diag(new), np.diag(r), atol=1e-7)
        assert np.all(np.diag(r) >= 0) and np.all(np.diag(r) <= prior + 1e-12) and np.max(np.diag(r)) > 1e-3
    if not centred:
        assert np.allclose(np.diag(basis.remainder(far)), 1.0, atol=1e-12)
    new = _readings(rng, 20)
    r = basis.remainder(new)
    # in the field's units: kron with the component variances
    sig = np.r_[np.full(3, 2e-3), np.full(3, 1e-3)]
    R = remainder_covariance(basis, sig, new)
    assert R.shape == (120, 120)
    assert np.allclose(R[6:12, 12:18], r[1, 2] * np.diag(sig ** 2), atol=1e-20)


def _toy_linearised(y, scale):
    """A linearised graph (rwhe.estimation.field_evidence.Linearised) of n captures whose observation
    measures the robot pose's correction directly with unit whitened noise, ``y_i = db_i + n_i``, with the
    robot prior ``db_i = Phi_i V + e_i``, ``e_i ~ N(0, scale^2)``, at the reading (b_rob 0); one global held
    by a unit prior (nothing observes it)."""
    n = len(y)
    eye = np.broadcast_to(np.eye(6), (n, 6, 6)).copy()
    p = 1
    return robot_field.Linearised(p, n, np.zeros((p, p)), np.zeros((n, p, 6)), eye, np.zeros(p), y.copy(),
                                  float(np.sum(y ** 2)), 6 * n, np.eye(p), np.zeros(p), 0.0, eye.copy(),
                                  np.zeros((n, 6)), np.zeros((n, p, p)), np.zeros((n, p)), np.sum(y ** 2, axis=1))


@CENTRED
def test_the_weight_space_mean_and_covariance_are_the_gaussian_process_posterior(centred):
    """On the toy graph the field's mean at new readings, phi(x*) V_mean from the linearised model's
    posterior (rwhe.estimation.field_check.posterior_mean, the algebra of the solve's start), equals the
    process's posterior mean k*^T (a^2 K + (s^2 + 1) I)^-1 y a^2 computed directly; and the weights'
    posterior covariance carried to the new readings plus the remainder equals the process's posterior
    covariance."""
    rng = np.random.default_rng(3)
    n, length, a, s = 25, 0.25, 2.0, 0.5
    B = _readings(rng, n)
    new = _readings(rng, 7)
    y = rng.normal(size=(n, 6))
    basis = make_basis(B, length, 0.0, kind="exact", centred=centred)
    phi = basis.features(B)
    x, _ = posterior_mean(_toy_linearised(y, s), np.arange(n), s, 1.0, phi, a)
    V = x[1:].reshape(phi.shape[1], 6)
    t = B if centred else None
    K, k, kk = _kernel(B, B, length, t), _kernel(new, B, length, t), _kernel(new, new, length, t)
    C = a ** 2 * K + (s ** 2 + 1.0) * np.eye(n)
    gp_mean = a ** 2 * k @ np.linalg.solve(C, y)
    assert np.max(np.abs(basis.features(new) @ V - gp_mean)) < 1e-8 * np.max(np.abs(gp_mean))
    # the covariance: per component, V's posterior (phi^T phi / (s^2 + 1) + I / a^2)^-1, carried by phi*
    ph = basis.features(new)
    cov_V = np.linalg.inv(phi.T @ phi / (s ** 2 + 1.0) + np.eye(phi.shape[1]) / a ** 2)
    mine = ph @ cov_V @ ph.T + a ** 2 * basis.remainder(new)
    gp_cov = a ** 2 * (kk - a ** 2 * k @ np.linalg.solve(C, k.T))
    assert np.max(np.abs(mine - gp_cov)) < 1e-8 * a ** 2
    assert np.max(np.abs(ph @ cov_V @ ph.T - gp_cov)) > 0.05 * a ** 2       # without the remainder: not it


@CENTRED
def test_predicted_covariance_matches_monte_carlo_on_the_models_own_prior(centred):
    """Fields drawn from the process itself at training and new readings, noisy values at the training
    ones: the weight-space prediction at the new readings with the remainder has NEES/dof 1 over 2000 draws;
    without it the prediction is overconfident."""
    rng = np.random.default_rng(4)
    n, m, length, s = 30, 10, 0.2, 0.3
    B, new = _readings(rng, n), _readings(rng, m, spread_m=0.45)     # the new readings partly outside
    basis = make_basis(B, length, 0.0, kind="exact", centred=centred)
    phi, ph = basis.features(B), basis.features(new)
    both = np.concatenate([B, new])
    L = np.linalg.cholesky(_kernel(both, both, length, B if centred else None) + 1e-10 * np.eye(n + m))
    cov_V = np.linalg.inv(phi.T @ phi / s ** 2 + np.eye(phi.shape[1]))
    P_with = ph @ cov_V @ ph.T + basis.remainder(new)
    P_without = ph @ cov_V @ ph.T
    nees = np.zeros(2)
    trials = 2000
    for _ in range(trials):
        f = L @ rng.normal(size=n + m)
        yv = f[:n] + s * rng.normal(size=n)
        e = f[n:] - ph @ (cov_V @ phi.T @ yv / s ** 2)
        nees += [e @ np.linalg.solve(P_with, e), e @ np.linalg.solve(P_without + 1e-12 * np.eye(m), e)]
    nees /= trials * m
    assert 0.93 < nees[0] < 1.07, nees
    assert nees[1] > 1.5, nees


@CENTRED
def test_the_exact_basis_round_trips_through_its_dict(centred):
    """And a file written before the centred basis (no "centred" key) loads as the kernel it was made with."""
    B = _readings(np.random.default_rng(5), 12)
    basis = make_basis(B, 0.3, 0.1, kind="exact", centred=centred)
    assert ("centred" in basis.to_dict()) == centred
    again = basis_from_dict(basis.to_dict())
    assert again.centred == centred
    new = _readings(np.random.default_rng(6), 4)
    assert isinstance(again, KernelBasis)
    assert np.array_equal(again.features(new), basis.features(new))
    assert np.array_equal(again.remainder(new), basis.remainder(new))


def test_result_files_with_random_features_predict_as_before():
    """A record as result files before the exact basis wrote it (basis keys without "kind", random Fourier
    features): it loads as those features, with no remainder, and predicts with the old formula
    ``J C J^T + J_B S J_B^T`` exactly; an unknown kind is named."""
    from rwhe.estimation.model import chain_jacobians
    from rwhe.factors.field import field_matrix
    from rwhe.setups import Setup

    rng = np.random.default_rng(7)
    B = _readings(rng, 20)
    basis = make_basis(B, 0.3, 0.0, kind="rff")
    d = basis.to_dict()
    assert sorted(d) == ["R_mean", "beta", "center_m", "length_m", "lever_m", "omega"]
    M = field_basis.FEATURES
    W = 1e-4 * rng.normal(size=6 * M)
    C = np.diag(rng.uniform(1e-8, 1e-6, 12 + 6 * M))
    sig = np.r_[np.full(3, 1e-3), np.full(3, 5e-4)]
    record = {"model": "correlated", "basis": d, "weights": W.tolist(), "covariance_xzw": C.tolist(),
              "field_sigmas": (3 * sig).tolist()}
    X, Z = se3_exp(np.r_[0.1, 0.2, 0.3, 0.01, 0.02, 0.1]), se3_exp(np.r_[0.3, -0.1, 0.2, 0.5, 0.1, 0.0])
    setup = Setup.parse("eye_in_hand")
    new = _readings(rng, 3)
    Ts, covs = robot_field.predict_field(record, setup, X, Z, new, sig)
    loaded = basis_from_dict(d)
    assert isinstance(loaded, FourierBasis) and not np.any(loaded.remainder(new))
    for Bi, T, P in zip(new, Ts, covs):
        Phi = field_matrix(loaded.features(Bi[None])[0])
        T_old, J_X, J_Z, J_B = chain_jacobians(setup, X, Bi @ se3_exp(Phi @ W), Z)
        J = np.hstack([J_X, J_Z, J_B @ Phi])
        P_old = J @ C @ J.T + J_B @ np.diag(sig ** 2) @ J_B.T
        assert np.array_equal(T, T_old)
        assert np.allclose(P, 0.5 * (P_old + P_old.T), rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="robot_errors.basis: unknown kind 'nystrom'; expected 'exact' or 'rff'"):
        basis_from_dict({**d, "kind": "nystrom"})


def test_the_default_basis_is_the_exact_kernel_and_its_rank_at_most_the_captures():
    assert field_basis.BASIS == "exact"
    B = _readings(np.random.default_rng(8), 15)
    basis = make_basis(B, 0.05, 0.0)
    # centred (the default): rank N - 1, the mean over the training readings gone (it is X's or Z's)
    assert field_basis.CENTRED and basis.centred
    assert isinstance(basis, KernelBasis) and basis.features(B).shape == (15, 14)
    assert math.isclose(float(se_kernel(np.zeros((1, 6)), np.zeros((1, 6)), 1.0)[0, 0]), 1.0)


def _record(rng, kind, n_train=20):
    """A correlated record with the field of ``kind`` over ``n_train`` readings, random weights and a random
    positive-definite joint covariance of (X, Z, W); and those readings."""
    B = _readings(rng, n_train)
    basis = make_basis(B, 0.2, 0.0, kind=kind)
    p = 12 + 6 * basis.features(B[:1]).shape[1]
    A = rng.normal(size=(p, p))
    sig = np.r_[np.full(3, 1e-3), np.full(3, 5e-4)]
    return {"model": "correlated", "basis": basis.to_dict(), "weights": (1e-4 * rng.normal(size=p - 12)).tolist(),
            "covariance_xzw": (1e-7 * (A @ A.T / p + np.eye(p))).tolist(), "field_sigmas": (3 * sig).tolist()}, B, sig


def _frames():
    from rwhe.setups import Setup
    X, Z = se3_exp(np.r_[0.1, 0.2, 0.3, 0.01, 0.02, 0.1]), se3_exp(np.r_[0.3, -0.1, 0.2, 0.5, 0.1, 0.0])
    return Setup.parse("eye_in_hand"), X, Z


@pytest.mark.parametrize("kind", ["exact", "rff"])
def test_predict_field_is_the_joint_predictions_diagonal_blocks(kind):
    """Reading by reading (no (n, n) matrix) the covariances are the joint prediction's diagonal blocks
    ``G C G^T + D``, at training readings (no remainder) and new ones partly outside them."""
    rng = np.random.default_rng(9)
    record, B, sig = _record(rng, kind)
    setup, X, Z = _frames()
    at = np.concatenate([B[:4], _readings(rng, 8, spread_m=0.6)])
    Ts, covs = robot_field.predict_field(record, setup, X, Z, at, sig)
    Tj, G, C, D = robot_field.field_prediction(record, setup, X, Z, at, sig)
    assert np.array_equal(Ts, Tj)
    if kind == "exact":
        assert np.any(basis_from_dict(record["basis"]).remainder_diag(at[4:]) > 0.1)   # the remainder enters
    for i, (Gi, P) in enumerate(zip(G, covs)):
        full = Gi @ C @ Gi.T + D[6 * i:6 * i + 6, 6 * i:6 * i + 6]
        assert np.max(np.abs(P - 0.5 * (full + full.T))) <= 1e-12 * np.max(np.abs(full))
    # the remainder's diagonal is the (n, n) remainder's
    basis = basis_from_dict(record["basis"])
    assert np.allclose(basis.remainder_diag(at), np.diag(basis.remainder(at)), rtol=0, atol=1e-12)


def test_predict_field_makes_no_matrix_of_the_readings_squared(monkeypatch):
    """3,000 readings: predict_field never forms the (n, n) remainder or the joint prediction (each is
    refused here), and its peak allocation stays below one (n, n) array of floats."""
    import tracemalloc

    rng = np.random.default_rng(10)
    record, _, sig = _record(rng, "exact")
    setup, X, Z = _frames()
    n = 3000
    at = _readings(rng, n, spread_m=0.4)

    def refused(*args, **kwargs):
        raise AssertionError("an (n, n) matrix of the readings")
    for name in ("field_prediction", "remainder_covariance"):
        monkeypatch.setattr(robot_field, name, refused)
    monkeypatch.setattr(KernelBasis, "remainder", refused)
    tracemalloc.start()
    try:
        Ts, covs = robot_field.predict_field(record, setup, X, Z, at, sig)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert Ts.shape == (n, 4, 4) and covs.shape == (n, 6, 6) and np.all(np.isfinite(covs))
    assert peak < 8 * n * n, peak
