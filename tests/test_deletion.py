"""The outlier test's deletion screen (rwhe.estimation.deletion, issue 16): the robust fit is
skipped only where no capture's leave-one-out score comes near its limit, and a skipped test
gives the result the robust fit would have given."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import rwhe.estimation.outliers as O
from rwhe import solve
from rwhe.datasets.synthetic import simulate
from rwhe.estimation.deletion import SCREEN_MARGIN, deletion_scores, robust_fit_needed, screenable
from rwhe.estimation.model import robot_sigmas
from rwhe.geometry import se3_exp


def recorded(monkeypatch):
    """Record every robust fit's problem and start; returns the list."""
    seen = []
    orig = O.robust_flags

    def rf(pb, shared=None, start=None, corrected=True):
        seen.append((pb, start))
        return orig(pb, shared, start, corrected=corrected)
    monkeypatch.setattr(O, "robust_flags", rf)
    return seen


def off_reading(ds, i, sigmas):
    d = np.ones(6) / math.sqrt(6)
    caps = list(ds.captures)
    caps[i] = replace(caps[i], tool_pose=caps[i].tool_pose @ se3_exp(sigmas * d * robot_sigmas(ds.setup, ds.noise)))
    return ds.replace(captures=tuple(caps))


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_a_clean_set_skips_the_robust_fit_with_the_same_result(monkeypatch, setup):
    ds, _ = simulate(setup, n_captures=20, seed=5)
    monkeypatch.setattr(O, "SCREEN", False)
    seen = recorded(monkeypatch)
    full = solve(ds)
    pb, start = seen[0]
    assert full.outliers == () and len(seen) == 1
    assert deletion_scores(pb, start).max() < SCREEN_MARGIN and not robust_fit_needed(pb, start)
    monkeypatch.setattr(O, "SCREEN", True)
    skipped = solve(ds)
    assert len(seen) == 1                       # no robust fit this time
    np.testing.assert_array_equal(skipped.X, full.X)
    np.testing.assert_array_equal(skipped.Z, full.Z)
    np.testing.assert_array_equal(skipped.covariance, full.covariance)
    assert skipped.warnings == full.warnings and skipped.outliers == ()


def test_a_masked_reading_is_sent_to_the_robust_fit(monkeypatch):
    """Six captures, one reading off by 8 sigma: the plain fit leans toward it, so its own plain
    residual hides it; its residual without it does not, and the robust fit drops it."""
    ds, _ = simulate("eye_in_hand", n_captures=6, seed=0)
    bad = off_reading(ds, 0, 8.0)
    seen = recorded(monkeypatch)
    res = solve(bad)
    assert [o.name for o in res.outliers] == [bad.captures[0].name]
    pb, start = seen[0]
    s = deletion_scores(pb, start)
    assert s[0] > 1.0 and int(np.argmax(s)) == 0 and robust_fit_needed(pb, start)


def test_the_deletion_score_is_the_fit_without_the_capture(monkeypatch):
    """Capture 3's score from the formula equals what an actual fit of the other captures gives it,
    its robot pose then fitted to its corners and its reading, the reading at the weight the robust
    fit's Cauchy loss gives a reading at the threshold (first order: within 2 %)."""
    import gtsam

    from rwhe.estimation.batch import SolveOptions
    from rwhe.estimation.deletion import CAUCHY_C
    from rwhe.estimation.model import keys, stochastic_graph

    ds, _ = simulate("eye_to_hand", n_captures=8, seed=2)
    bad = off_reading(ds, 3, 5.0)
    monkeypatch.setattr(O, "SCREEN", False)
    seen = recorded(monkeypatch)
    solve(bad)
    pb, start = seen[0]
    thr = pb.options.outlier_threshold
    w = 1.0 / (1.0 + (thr / CAUCHY_C) ** 2)
    others = solve(bad.replace(captures=bad.captures[:3] + bad.captures[4:]), options=SolveOptions(outliers=None))
    kx, kz, kb, _ = keys()
    one = replace(pb, dataset=bad.replace(captures=(bad.captures[3],)))
    graph, _ = stochastic_graph(one, bad.noise, robot_sigmas(bad.setup, bad.noise) / math.sqrt(w))
    for k, T in ((kx, others.X), (kz, others.Z)):
        graph.add(gtsam.NonlinearEqualityPose3(k, gtsam.Pose3(T)))
    v = gtsam.Values()
    v.insert(kx, gtsam.Pose3(others.X))
    v.insert(kz, gtsam.Pose3(others.Z))
    v.insert(kb(0), gtsam.Pose3(bad.captures[3].tool_pose))
    v = gtsam.LevenbergMarquardtOptimizer(graph, v).optimize()
    robot = float(np.linalg.norm(graph.at(0).whitenedError(v))) / math.sqrt(w) / thr
    s = deletion_scores(pb, start)
    assert s[3] == pytest.approx(robot, rel=0.02)
    assert int(np.argmax(s)) == 3 and robot > 0.5      # the reading moved is the one it scores highest


@pytest.mark.parametrize("robot_errors", ["independent", "correlated"])
def test_the_screen_reads_the_independent_graphs_linearisation(monkeypatch, robot_errors):
    """The screen reads normal-equation factor 2i as capture i's robot prior and 2i+1 as its observation of the
    independent graph: it is given the plain fit's linearisation, and with the field taken the independent
    graph's at the field's estimate, made from the field graph's observation rows (their sigma the PnP one)
    and the readings' priors: the same normal equations as its own linearisation (deletion.linearised),
    even where the covariance took the field graph's factor by factor (the dense path, forced here)."""
    import rwhe.estimation.optimize as opt
    from rwhe.estimation.deletion import linearised

    monkeypatch.setattr(opt, "local_schur_information", lambda *a, **k: None)
    given = []
    orig = O.robust_fit_needed

    def spy(pb, start, normal=None):
        given.append((pb, start, normal))
        return orig(pb, start, normal)
    monkeypatch.setattr(O, "robust_fit_needed", spy)
    ds, _ = simulate(seed=4, n_captures=12)
    res = solve(ds, robot_errors=robot_errors)
    assert res.extra.get("robot_errors", {"model": "independent"})["model"] == robot_errors
    assert len(given) == 1
    pb, start, normal = given[0]
    assert len(normal) == 2 * len(ds.captures)
    own = linearised(pb, start)
    for (k1, AtA1, Atb1, bb1, r1), (k2, AtA2, Atb2, bb2, r2) in zip(normal, own):
        assert list(k1) == list(k2) and r1 == r2
        np.testing.assert_allclose(AtA1, AtA2, rtol=1e-9, atol=1e-9 * np.max(np.abs(AtA2)))
        np.testing.assert_allclose(Atb1, Atb2, rtol=1e-9, atol=1e-9 * np.max(np.abs(AtA2)))
        assert bb1 == pytest.approx(bb2, rel=1e-9)
    if robot_errors == "correlated":         # the field graph's pixel sigma differs from the given one
        assert res.extra["robot_errors"]["pixel_px_pnp"] != pytest.approx(ds.noise.pixel_px, rel=1e-3)


def test_estimate_noise_is_not_screened(monkeypatch):
    """The screen models the given noise only (screenable): with estimate_noise the robust fit runs, on a
    clean set too, where the same set without it is screened and skips it."""
    ds, _ = simulate(seed=5, n_captures=12)
    seen = recorded(monkeypatch)
    assert solve(ds).outliers == () and seen == []
    assert solve(ds, estimate_noise=True).outliers == () and len(seen) >= 1
    assert all(not screenable(pb) for pb, _ in seen)
