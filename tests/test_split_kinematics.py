"""The split check of a calibration with calibrated kinematics (rwhe.checks.split_prediction with
rwhe.estimation.kinematic_predict.kinematic_prediction_parts).

Each half predicts the other's board poses through its calibrated chain at their joint readings; the
predictions share the errors of X, Z and the kinematic parameters, so their covariance is joint
(``G C G^T`` off the diagonal), not block-diagonal: a common error counts once.  On data from the
kinematic model itself every split passes with NEES/dof near 1; readings whose noise is given three
times too small fail, the interleaved control too.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rwhe.checks.consistency import split_check
from rwhe.checks.split_prediction import cross_prediction
from rwhe.datasets.synthetic_kinematics import simulate_kinematic
from rwhe.estimation.batch import SolveOptions, solve
from rwhe.estimation.kinematic_predict import kinematic_prediction_parts, predict_kinematic
from rwhe.geometry import se3_exp, se3_log
from rwhe.setups import Setup, invert

GEOMETRIC = SolveOptions(calibrate_kinematics="geometric")


@pytest.fixture(scope="module")
def ur5e():
    return simulate_kinematic("UR5e", "eye_in_hand", n_captures=40, seed=0)


def test_the_parts_are_the_numerical_jacobian_and_give_predict_kinematic(ur5e):
    """G of two captures equals the numerical derivative of their predicted T_camera_board on
    [X, Z, p_free] (right perturbations, as the covariance's tangent), and G C G^T + D per capture is
    predict_kinematic's covariance."""
    ds, _ = ur5e
    r = solve(ds.replace(captures=ds.captures[:30]), options=GEOMETRIC, outliers=None)
    k = r.kinematics
    setup = Setup.parse(r.setup)
    Q = np.stack([c.joints for c in ds.captures[30:32]])
    Ts, G, C, D = kinematic_prediction_parts(k, setup, r.X, r.Z, Q)
    free = np.flatnonzero(k.free)
    assert G.shape == (2, 6, 12 + len(free)) and C.shape == (12 + len(free),) * 2 and D.shape == (2, 6, 6)

    def predicted(x):
        kx = replace(k, params=k.params + np.bincount(free, x[12:], minlength=len(k.params)))
        T, _ = predict_kinematic(kx, setup, r.X @ se3_exp(x[:6]), r.Z @ se3_exp(x[6:12]), Q)
        return T

    eps = 1e-7
    num = np.stack([np.stack([se3_log(invert(T0) @ T1) for T0, T1 in zip(Ts, predicted(eps * e))]) / eps
                    for e in np.eye(G.shape[2])], axis=-1)
    np.testing.assert_allclose(num, G, atol=2e-5 * np.abs(G).max())
    _, P = predict_kinematic(k, setup, r.X, r.Z, Q)
    for Gi, Di, Pi in zip(G, D, P):
        np.testing.assert_allclose(Gi @ C @ Gi.T + Di, Pi, rtol=1e-10, atol=1e-20)


def test_a_shared_kinematic_error_counts_once(ur5e):
    """Near noise-free captures, a result whose worst-determined free kinematic parameter is off by 20 of
    its sigmas: the joint chi-square of the held-out captures (each five times) stays within the
    triangle bound ``(sqrt(chi2_0) + sqrt(d' C^-1 d))^2`` (``||G d||^2 <= d' C^-1 d`` in the joint
    metric), while their own chi-squares summed (what a block-diagonal covariance gives) count the
    common error once per capture, far beyond it."""
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=40, seed=0, pixel_px=1e-4,
                               joint_sigma_deg=1e-6)
    r = solve(ds.replace(captures=ds.captures[:20]), options=GEOMETRIC, outliers=None)
    held = list(range(20, 40)) * 5
    base = cross_prediction(r, ds, held)
    assert base.dof == 600 and len(base.names) == 100 and base.chi2 < 0.05 * base.dof, base.chi2
    k = r.kinematics
    C = k.covariance_xzp
    j = 12 + int(np.argmax(np.diag(C)[12:]))
    d = np.zeros(len(C))
    d[j] = 20.0 * np.sqrt(C[j, j])
    free = np.flatnonzero(k.free)
    off = replace(r, kinematics=replace(k, params=k.params + np.bincount(free, d[12:], minlength=len(k.params))))
    got = cross_prediction(off, ds, held)
    bound = float(d @ np.linalg.solve(C, d))
    assert 0.2 * bound < got.chi2 <= (np.sqrt(base.chi2) + np.sqrt(bound)) ** 2, (got.chi2, base.chi2, bound)
    assert 6 * np.sum(got.nees_dof) > 3 * (np.sqrt(base.chi2) + np.sqrt(bound)) ** 2, (6 * np.sum(got.nees_dof), bound)


def test_kinematic_data_pass_and_too_tight_joint_noise_fails(ur5e):
    ds, _ = ur5e
    rep = split_check(ds, GEOMETRIC)
    assert [t.name for t in rep.tests] == ["base x", "base y", "base z", "interleaved"]
    assert all(t.kind == "prediction" and t.dof == 240 for t in rep.tests)
    assert rep.warning() == "", rep.format()
    nees = [t.chi2 / t.dof for t in rep.tests]
    assert 0.8 < np.mean(nees) < 1.2, nees
    tight = ds.replace(noise=replace(ds.noise, joint_rad=ds.noise.joint_rad / 3, pixel_px=ds.noise.pixel_px / 3))
    bad = split_check(tight, GEOMETRIC)
    assert all(not t.consistent for t in bad.tests), bad.format()
