"""The correlated robot-error model (issue 14, items 1 and 2): factor, evidence, selection, prediction."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from rwhe import Noise
from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.errors import InputError
from rwhe.estimation import robot_field
from rwhe.estimation.batch import SolveOptions, solve
from rwhe.factors.field import FieldBatch, field_factor, field_matrix, field_residual
from rwhe.poses import se3_exp

TOL = 1e-6


def _numerical(f, x0, retract, dim, eps=1e-7):
    cols = []
    for k in range(dim):
        d = np.zeros(dim)
        d[k] = eps
        cols.append((f(retract(x0, d)) - f(retract(x0, -d))) / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("seed", range(5))
def test_field_factor_jacobians_match_numerical(seed):
    rng = np.random.default_rng(seed)
    M = 4
    reading = se3_exp(np.r_[rng.normal(size=3), rng.normal(size=3)])
    T = reading @ se3_exp(np.r_[0.01 * rng.normal(size=3), 0.005 * rng.normal(size=3)])
    W = 1e-3 * rng.normal(size=6 * M)
    phi = rng.normal(size=M)
    sig = np.r_[np.full(3, 1e-3), np.full(3, 5e-4)]
    r, (J_T, J_W) = field_residual(T, reading, W, phi, sig, jacobians=True)
    num_T = _numerical(lambda X: field_residual(X, reading, W, phi, sig), T, lambda X, d: X @ se3_exp(d), 6)
    num_W = _numerical(lambda V: field_residual(T, reading, V, phi, sig), W, lambda V, d: V + d, 6 * M)
    assert np.max(np.abs(J_T - num_T)) < TOL * np.max(np.abs(J_T))
    assert np.max(np.abs(J_W - num_W)) < TOL * np.max(np.abs(J_W))
    # the GTSAM adapter returns the same residual and Jacobians
    import gtsam
    f = field_factor(gtsam.symbol("b", 0), gtsam.symbol("w", 0), reading, phi, sig)
    v = gtsam.Values()
    v.insert(gtsam.symbol("b", 0), gtsam.Pose3(T))
    v.insert(gtsam.symbol("w", 0), W)
    A, b = f.linearize(v).jacobian()
    assert np.allclose(-b, r, atol=1e-12)
    assert np.allclose(A, np.hstack([J_T, J_W]), atol=1e-9 * np.max(np.abs(A)))


def test_field_batch_gives_each_factor_its_own_residual_and_jacobians():
    """Field factors in a FieldBatch, at two sets of values in turn (the memo must follow the values):
    the residuals and Jacobians of field_residual alone; a factor of another basis size is refused and
    evaluated alone; values without the other members' poses are evaluated alone."""
    import gtsam

    rng = np.random.default_rng(11)
    M, n = 3, 4
    sig = np.r_[np.full(3, 1e-3), np.full(3, 5e-4)]
    readings = [se3_exp(rng.normal(size=6)) for _ in range(n)]
    phis = [rng.normal(size=M) for _ in range(n)] + [rng.normal(size=M + 1)]
    batch = FieldBatch()
    kw = gtsam.symbol("w", 0)
    fs = [field_factor(gtsam.symbol("b", i), kw, readings[i % n], phis[i], sig, batch=batch) for i in range(n + 1)]
    for _ in range(2):
        Ts = [B @ se3_exp(0.01 * rng.normal(size=6)) for B in readings]
        v = gtsam.Values()
        for i in range(n + 1):
            v.insert(gtsam.symbol("b", i), gtsam.Pose3(Ts[i % n]))
        W = 1e-3 * rng.normal(size=6 * M)
        v.insert(kw, W)
        for i, f in enumerate(fs):
            w_i = W if i < n else np.r_[W, np.zeros(6)][:6 * (M + 1)]
            if i == n:
                v.update(kw, w_i)
            r, (J_T, J_W) = field_residual(Ts[i % n], readings[i % n], w_i, phis[i], sig, jacobians=True)
            A, b = f.linearize(v).jacobian()
            assert np.max(np.abs(-b - r)) < 1e-12 * np.max(np.abs(r)), i
            assert np.max(np.abs(A - np.hstack([J_T, J_W]))) < 1e-12 * np.max(np.abs(A)), i
            assert f.error(v) == pytest.approx(0.5 * float(r @ r), rel=1e-12)
    alone = gtsam.Values()
    alone.insert(gtsam.symbol("b", 1), gtsam.Pose3(readings[1]))
    alone.insert(kw, np.zeros(6 * M))
    assert np.allclose(fs[1].linearize(alone).jacobian()[1], 0.0, atol=1e-12)


def test_field_factor_is_zero_at_the_reading_and_a_prior_without_field():
    reading = se3_exp(np.r_[0.1, -0.2, 0.3, 0.4, 0.5, -0.6])
    phi = np.array([0.3, -0.7])
    sig = np.r_[np.full(3, 1e-3), np.full(3, 1e-4)]
    assert np.allclose(field_residual(reading, reading, np.zeros(12), phi, sig), 0, atol=1e-12)
    # W = 0: GTSAM's PriorFactorPose3 on the reading
    import gtsam
    T = reading @ se3_exp(np.r_[1e-3, 2e-3, -1e-3, 1e-4, -2e-4, 3e-4])
    prior = gtsam.PriorFactorPose3(0, gtsam.Pose3(reading), gtsam.noiseModel.Diagonal.Sigmas(sig))
    v = gtsam.Values()
    v.insert(0, gtsam.Pose3(T))
    assert np.allclose(field_residual(T, reading, np.zeros(12), phi, sig), prior.whitenedError(v), atol=1e-9)
    # the field shifts the expected correction: residual zero at T = reading Exp(Phi W)
    W = 1e-3 * np.arange(12.0)
    T2 = reading @ se3_exp(field_matrix(phi) @ W)
    assert np.allclose(field_residual(T2, reading, W, phi, sig), 0, atol=1e-8)


def test_log_evidence_equals_the_exact_gaussian_marginal_likelihood():
    """The block elimination of log_evidence against log N(y; 0, G P G^T + S) on a small linear model
    (the flat priors as N(0, kappa^2), kappa large: the improper constant cancels in differences)."""
    rng = np.random.default_rng(3)
    n, p, M, rows = 4, 3, 2, 5
    A_o = [rng.normal(size=(rows, p + 6)) for _ in range(n)]          # each observation: globals + own pose
    b_o = [rng.normal(size=rows) for _ in range(n)]
    A_r = rng.normal(size=(n, 6, 6)) + 3 * np.eye(6)
    b_r = rng.normal(size=(n, 6))
    phi = rng.normal(size=(n, M))
    N_gg = sum(a[:, :p].T @ a[:, :p] for a in A_o)
    N_gi = np.stack([a[:, :p].T @ a[:, p:] for a in A_o])
    N_ii = np.stack([a[:, p:].T @ a[:, p:] for a in A_o])
    g_g = sum(a[:, :p].T @ b for a, b in zip(A_o, b_o))
    g_i = np.stack([a[:, p:].T @ b for a, b in zip(A_o, b_o)])
    lin = robot_field.Linearised(p, n, N_gg, N_gi, N_ii, g_g, g_i, float(sum(b @ b for b in b_o)), rows * n,
                                 np.zeros((p, p)), np.zeros(p), 0.0, A_r, b_r)

    def exact(scale, board, amp):
        D = p + 6 * n + 6 * M
        G = np.zeros((rows * n + 6 * n, D))
        s = np.zeros(rows * n + 6 * n)
        for i in range(n):
            G[rows * i:rows * (i + 1), :p] = A_o[i][:, :p]
            G[rows * i:rows * (i + 1), p + 6 * i:p + 6 * i + 6] = A_o[i][:, p:]
            s[rows * i:rows * (i + 1)] = board
            r0 = rows * n + 6 * i
            G[r0:r0 + 6, p + 6 * i:p + 6 * i + 6] = A_r[i]
            G[r0:r0 + 6, p + 6 * n:] = -np.kron(phi[i][None, :], np.eye(6)) if amp else 0.0
            s[r0:r0 + 6] = scale
        kappa = 1e4
        P = np.diag(np.r_[np.full(p + 6 * n, kappa ** 2), np.full(6 * M, amp ** 2)])
        C = G @ P @ G.T + np.diag(s ** 2)
        y = np.concatenate(b_o + [b_r.reshape(-1)])
        _, logdet = np.linalg.slogdet(C)
        return -0.5 * (y @ np.linalg.solve(C, y) + logdet) + (p + 6 * n) * math.log(kappa)

    cases = [(1.0, 1.0, 0.5), (0.3, 2.0, 2.0), (2.0, 0.5, 0.0), (1.0, 1.0, 0.0)]
    mine = [robot_field.log_evidence(lin, s, b, phi if a else None, a) for s, b, a in cases]
    ref = [exact(s, b, a) for s, b, a in cases]
    assert np.allclose(np.diff(mine), np.diff(ref), atol=1e-4)


def test_unknown_robot_error_model_is_named():
    with pytest.raises(InputError, match="unknown robot error model 'smooth'; expected one of independent, "
                                         "correlated, auto"):
        SolveOptions(robot_errors="smooth")


def test_where_only_the_independent_model_exists_auto_is_it_and_correlated_is_refused():
    """The methods other than stochastic, SCARA setups and the motion-pairs formulation have no field: the
    default (auto) solves as independent, correlated is refused by name."""
    from rwhe.estimation.motion_pairs import as_motion_pairs

    ds, _ = simulate(seed=3, n_captures=12)
    scara, _ = simulate("scara_eye_in_hand", seed=3, n_captures=12)
    for data, kw, msg in ((ds, dict(method="linear"), "robot_errors='correlated' needs the stochastic method "
                           "(every robot pose a variable), not 'linear'"),
                          (scara, {}, "robot_errors='correlated' is not available for SCARA setups (their robot "
                           "poses are held to base-z rotations); use independent"),
                          (as_motion_pairs(ds), {}, "robot_errors='correlated' needs the fixed-target formulation "
                           "(a board seen by every capture), not motion_pairs")):
        with pytest.raises(InputError) as e:
            solve(data, robot_errors="correlated", **kw)
        assert e.value.field == "robot_errors" and msg in str(e.value)
        auto, ind = solve(data, **kw), solve(data, robot_errors="independent", **kw)
        assert np.array_equal(auto.X, ind.X) and "robot_errors" not in (getattr(auto, "extra", None) or {})


def test_the_field_is_centred_unless_its_gauge_pose_is_held():
    """A field the same at every capture is X's gauge (eye-in-hand): the field less its mean over the training
    readings, X carrying the mean; with a component of X held (fix) the mean is no gauge, and the field keeps
    it.  A held component of Z leaves X's gauge, and the centring, as they were."""
    ds, truth = simulate(seed=5, n_captures=30)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        free = solve(ds, robot_errors="correlated", outliers=None)
        x_held = solve(ds, robot_errors="correlated", outliers=None, fix={"T_tool_camera.tz": None})
        z_held = solve(ds, robot_errors="correlated", outliers=None, fix={"T_base_board.tz": None})
    assert free.extra["robot_errors"]["basis"].get("centred") is True
    assert "centred" not in x_held.extra["robot_errors"]["basis"]
    assert z_held.extra["robot_errors"]["basis"].get("centred") is True


def test_auto_keeping_the_given_sigmas_says_what_the_evidence_found():
    """Robot errors 5x the given sigmas, independent: auto keeps the independent model with the given sigmas
    (the noise is not estimated unless asked) and says that the evidence puts the noise 4.5-6.5x higher; with
    estimate_noise it says nothing (the variance components estimate it).  A smooth field on 8 captures: the
    evidence favours it, but the blocked check cannot be made (7 captures), which the result says."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    given = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3, noise=true)
    ds = ds.replace(noise=given)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve(ds, robot_errors="auto", outliers=None)
        est = solve(ds, robot_errors="auto", outliers=None, estimate_noise=True)
    rec = res.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["independent_scale"] in (4.5, 6.5)
    said = [w for w in res.warnings if "puts the robot's independent noise at" in w]
    assert len(said) == 1 and said[0].startswith(f"robot errors: the evidence puts the robot's independent noise at "
                                                 f"{rec['independent_scale']:g}x the given sigmas (log Bayes factor ")
    assert not any("puts the robot's independent noise" in w for w in est.warnings)
    ds, truth = simulate(seed=5, n_captures=7)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        few = solve(ds, robot_errors="auto", outliers=None)
    assert few.extra["robot_errors"]["model"] == "independent"
    assert [w for w in few.warnings if "blocked check that must confirm it cannot be made" in w] == [
        f"robot errors: the evidence favours a correlated robot error (log Bayes factor "
        f"{few.extra['robot_errors']['log_evidence_field'] - few.extra['robot_errors']['log_evidence_independent']:.1f}"
        "), but with 7 captures the blocked check that must confirm it cannot be made (each of its 5 folds needs 6 "
        "training captures): the independent model is kept, and its sigmas may be optimistic"]


def test_reduces_to_the_independent_model_when_the_field_amplitude_vanishes(monkeypatch):
    ds, _ = simulate(seed=4)
    ref = solve(ds)
    monkeypatch.setattr(robot_field, "GRID_AMPLITUDE", (1e-4,))
    monkeypatch.setattr(robot_field, "GRID_SCALE", (1.0,))
    monkeypatch.setattr(robot_field, "pnp_pixel_sigma", lambda d, poses=None: d.noise.pixel_px)
    res = solve(ds, robot_errors="correlated")
    assert res.extra["robot_errors"]["model"] == "correlated"
    sig = np.sqrt(np.diag(ref.covariance))
    from rwhe.poses import se3_log
    from rwhe.setups import invert
    d = np.r_[se3_log(invert(ref.X) @ res.X), se3_log(invert(ref.Z) @ res.Z)]
    assert np.max(np.abs(d) / sig) < 0.05
    assert np.allclose(np.sqrt(np.diag(res.covariance)), sig, rtol=0.05)


def _auto_model(seed):
    ds, _ = simulate(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return solve(ds, robot_errors="auto")


def test_auto_picks_independent_on_independent_noise_and_leaves_the_solve_as_it_was():
    res = _auto_model(100)
    assert res.extra["robot_errors"]["model"] == "independent"
    ref = solve(simulate(seed=100)[0])
    assert np.allclose(res.X, ref.X, atol=1e-12) and np.allclose(res.covariance, ref.covariance, atol=1e-15)


def test_correlated_field_wins_the_evidence_and_prediction_uses_it():
    ds, truth = simulate(seed=5, n_captures=40)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve(ds, robot_errors="auto")
    rec = res.extra["robot_errors"]
    assert rec["model"] == "correlated"
    assert rec["log_evidence_field"] > rec["log_evidence_independent"] + robot_field.AUTO_LOG_BF
    assert not any(w.startswith("the errors look systematic") for w in res.warnings)
    # prediction at a reading: the chain through B Exp(Phi(x) W_hat)
    from rwhe.estimation.validation import chain_jacobians, predict
    B = ds.captures[3].tool_pose
    basis = robot_field.basis_from_dict(rec["basis"])
    Bc = B @ se3_exp(field_matrix(basis.features(B[None])[0]) @ np.asarray(rec["weights"]))
    pred = predict(res, B)
    assert np.allclose(pred.T_camera_board[0], chain_jacobians(res.setup, res.X, Bc, res.Z)[0], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(pred.covariance[0]) > 0)
    # a result file keeps the field: the same prediction after writing and reading it
    import tempfile
    from pathlib import Path

    from rwhe.result import dumps_result, load_result
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.json"
        path.write_text(dumps_result(res.to_dict()))
        again = predict(load_result(path), B)
    assert np.allclose(again.T_camera_board, pred.T_camera_board, atol=1e-12)
    assert np.allclose(again.covariance, pred.covariance, rtol=1e-9, atol=1e-20)


@pytest.mark.slow
def test_auto_picks_independent_in_95_percent_of_independent_trials():
    picks = [_auto_model(200 + s).extra["robot_errors"]["model"] for s in range(40)]
    assert picks.count("independent") >= 38


def test_blocked_check_equals_a_dense_least_squares_prediction():
    """held_out_squared_error against the training rows solved densely and the held-out captures'
    observation rows evaluated at their field-corrected readings."""
    from rwhe.estimation.field_check import held_out_squared_error

    rng = np.random.default_rng(7)
    n, p, M, rows = 7, 3, 2, 8
    A_o = [rng.normal(size=(rows, p + 6)) for _ in range(n)]
    b_o = [rng.normal(size=rows) for _ in range(n)]
    A_r = rng.normal(size=(n, 6, 6)) + 3 * np.eye(6)
    b_r = rng.normal(size=(n, 6))
    phi = rng.normal(size=(n, M))
    N_gg_i = np.stack([a[:, :p].T @ a[:, :p] for a in A_o])
    g_g_i = np.stack([a[:, :p].T @ b for a, b in zip(A_o, b_o)])
    N_gi = np.stack([a[:, :p].T @ a[:, p:] for a in A_o])
    N_ii = np.stack([a[:, p:].T @ a[:, p:] for a in A_o])
    g_i = np.stack([a[:, p:].T @ b for a, b in zip(A_o, b_o)])
    lin = robot_field.Linearised(p, n, N_gg_i.sum(0), N_gi, N_ii, g_g_i.sum(0), g_i, 0.0, rows * n, np.zeros((p, p)),
                                 np.zeros(p), 0.0, A_r, b_r, N_gg_i, g_g_i, np.array([b @ b for b in b_o]))
    train, test = np.array([0, 2, 3, 5, 6]), np.array([1, 4])

    def dense(scale, board, amp):
        t = len(train)
        D = p + 6 * t + (6 * M if amp else 0)
        G, y = [], []
        for k, i in enumerate(train):
            r = np.zeros((rows, D))
            r[:, :p], r[:, p + 6 * k:p + 6 * k + 6] = A_o[i][:, :p], A_o[i][:, p:]
            G.append(r / board)
            y.append(b_o[i] / board)
            r = np.zeros((6, D))
            r[:, p + 6 * k:p + 6 * k + 6] = A_r[i]
            if amp:
                r[:, p + 6 * t:] = -np.kron(phi[i][None, :], np.eye(6))
            G.append(r / scale)
            y.append(b_r[i] / scale)
        if amp:
            r = np.zeros((6 * M, D))
            r[:, p + 6 * t:] = np.eye(6 * M) / amp
            G.append(r)
            y.append(np.zeros(6 * M))
        x = np.linalg.lstsq(np.vstack(G), np.concatenate(y), rcond=None)[0]
        v = x[p + 6 * t:] if amp else np.zeros(6 * M)
        ss = 0.0
        for i in test:
            db = np.linalg.solve(A_r[i], b_r[i] + np.kron(phi[i][None, :], np.eye(6)) @ v)
            ss += float(np.sum((A_o[i] @ np.r_[x[:p], db] - b_o[i]) ** 2))
        return ss

    for scale, board, amp in [(1.0, 1.0, 0.0), (0.3, 2.0, 0.0), (0.5, 1.0, 2.0), (2.0, 0.7, 0.3)]:
        mine = held_out_squared_error(lin, train, test, scale, board, phi if amp else None, amp).sum()
        assert mine == pytest.approx(dense(scale, board, amp), rel=1e-9)


def test_auto_records_the_blocked_check_and_refuses_the_field_where_it_fails(monkeypatch):
    """With the field in the data the check favours it (t below the limit); where the check is made to
    refuse (its limit below any t), auto returns the independent solve unchanged, with the check recorded."""
    from rwhe.estimation import field_check

    ds, truth = simulate(seed=5, n_captures=40)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        took = solve(ds, robot_errors="auto").extra["robot_errors"]
        assert took["model"] == "correlated"
        assert took["predictive_check"]["t"] < field_check.REFUSE_T and took["predictive_check"]["ratio"] < 1
        monkeypatch.setattr(field_check, "REFUSE_T", -math.inf)
        refused = solve(ds, robot_errors="auto")
        ref = solve(ds)
        noise = solve(ds, robot_errors="auto", estimate_noise=True)
    rec = refused.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["predictive_check"] == took["predictive_check"]
    from rwhe.cli.report import format_result
    assert (f"blocked check on the training captures: field / independent held-out RMS "
            f"{rec['predictive_check']['ratio']:.2f}, t {rec['predictive_check']['t']:+.1f} (auto refuses the field "
            "from t -inf)") in format_result(refused)
    assert np.allclose(refused.X, ref.X, atol=1e-12) and np.allclose(refused.covariance, ref.covariance, atol=1e-15)
    # estimate_noise: not the variance components, which would inflate the independent noise to cover the field
    assert np.allclose(noise.X, ref.X, atol=1e-12) and np.allclose(noise.covariance, ref.covariance, atol=1e-15)
    assert [w for w in noise.warnings if "the noise is not re-estimated" in w] == [
        f"robot errors: the evidence finds the robot's errors correlated (log Bayes factor "
        f"{rec['log_evidence_field'] - rec['log_evidence_independent']:.1f}) but the field does not predict beyond "
        f"the training poses (blocked check t = {rec['predictive_check']['t']:+.1f}); the noise is not re-estimated: "
        "variance-component estimation would inflate the independent robot noise to cover the correlated error"]


@pytest.mark.parametrize("gross", ["corners", "reading"])
def test_estimate_noise_with_the_field_judges_outliers_as_without_it(monkeypatch, gross):
    """Where the plain fit takes the field (corners: half of one capture's corners 5 px off), or the fit
    without its suspects does (reading: one robot reading of another pose, 11 deg and 2 m off, which hides
    the field from the evidence of all captures), the evidence has estimated the variance components with
    the field: ``estimate_noise`` then leaves the solve and its outlier test as they are without it (the
    same capture dropped, the same readings kept as systematic, the same estimate).  Judged instead by the
    field's noise (its small independent part, the PnP pixel sigma), the independent robust fit of the
    outlier test can fail other captures (on Koide's sets it did; docs/benchmarks.md)."""
    from rwhe.estimation import outliers

    ds, truth = simulate(seed=5, n_captures=40)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.002, tilt_deg=0.05)
    bad = ds.captures[7]
    if gross == "corners":
        uv = bad.corners.uv.copy()
        uv[:len(uv) // 2] += 5.0
        bad = replace(bad, corners=replace(bad.corners, uv=uv))
    else:
        bad = replace(bad, tool_pose=bad.tool_pose @ se3_exp(np.r_[0.2, 0.0, 0.0, 2.0, 0.0, 0.0]))
    ds = ds.replace(captures=ds.captures[:7] + (bad,) + ds.captures[8:])
    kept = lambda r: [w for w in r.warnings if "as their neighbours' do" in w]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = solve(ds, robot_errors="auto")
        noise = solve(ds, robot_errors="auto", estimate_noise=True)
        monkeypatch.setattr(outliers, "correlated_errors_found", lambda result: False)
        old = solve(ds, robot_errors="auto", estimate_noise=True)
    assert plain.extra["robot_errors"]["model"] == "correlated"
    assert [o.name for o in plain.outliers if o.dropped] == [bad.name]
    assert [o.name for o in noise.outliers if o.dropped] == [bad.name]
    assert kept(noise) == kept(plain) and len(kept(plain)) == 1
    assert np.allclose(noise.X, plain.X, atol=1e-12) and np.allclose(noise.covariance, plain.covariance, atol=1e-15)
    # Forced, the old behaviour named other readings here while pnp_pixel_sigma overstated the corners' noise
    # 1.44x (its degrees of freedom: N - 6 for 2N residuals); with the pixel sigma per axis it keeps the same
    # ones on these data, so the test now holds the rule (the solve as without estimate_noise), not its harm.
    assert [o.name for o in old.outliers if o.dropped] == [bad.name]


@pytest.mark.parametrize("model", ["auto", "correlated"])
def test_gross_errors_a_field_would_explain_are_dropped_where_the_noise_is_estimated(model):
    """A robot prior 5x too tight (0.25 deg / 1 mm errors under 0.05 deg / 0.2 mm) and two gross readings
    (5-7 deg, 30-50 mm): the field's evidence beats the independent model's on all 20 captures (a field of large
    amplitude and short length explains two spikes), and judged by the given noise, as a field's outlier test
    is, 18 of 20 fail and none is named (X 3.1 mm off).  With the noise estimated, too many failing sends the
    test to the independent model with the noise the data show: both named and dropped, then the model
    chosen on the 18 kept.  Without estimate_noise the given noise stands: none named, the warning says so."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    given = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1, noise=true, outlier_fraction=0.1)
    ds = ds.replace(noise=given)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve(ds, robot_errors=model, estimate_noise=True)
        plain = solve(ds, robot_errors=model)
    assert {o.name for o in res.outliers if o.dropped} == {ds.captures[i].name for i in truth.outliers}
    assert len(res.captures) == 18 and np.linalg.norm(res.X[:3, 3] - truth.X[:3, 3]) < 1.0e-3
    assert plain.extra["robot_errors"]["model"] == "correlated" and plain.outliers == ()
    assert any("18 of 20 captures disagree with the noise model" in w for w in plain.warnings)
    assert np.linalg.norm(plain.X[:3, 3] - truth.X[:3, 3]) > 2e-3


@pytest.mark.parametrize("pixel_px", [0.1, 0.3, 1.0])
def test_pnp_pixel_sigma_recovers_the_corner_noise_per_axis(pixel_px):
    # 30 captures x 88 corners x 2 axes: the estimate's own spread is about 1 / sqrt(2 * 5100) = 1 %;
    # dividing the 2N residuals by N - 6 instead of 2N - 6 (the defect this guards) gives 1.41x
    from rwhe.estimation.noise import pnp_pixel_sigma
    from rwhe.problem import Noise

    ds, _ = simulate("eye_in_hand", n_captures=30, seed=1, noise=Noise(pixel_px=pixel_px))
    assert pnp_pixel_sigma(ds) == pytest.approx(pixel_px, rel=0.04)
