"""Every factor: zero error at the truth, analytic Jacobians equal numerical ones,
agreement with GTSAM's built-ins where one exists."""

import gtsam
import numpy as np
import pytest

from rwhe.factors.chain import Link
from rwhe.factors.posechain import pose_factor
from rwhe.factors.projection import project
from rwhe.factors.reprojection import reprojection_factor, robust_weights


def random_pose(rng, scale_t=0.5, scale_r=1.0):
    return gtsam.Pose3.Expmap(np.r_[rng.normal(size=3) * scale_r, rng.normal(size=3) * scale_t])


def numerical_jacobian(f, values, key, dim=6):
    """Central differences of f(values) along GTSAM's retract of `key`."""
    eps = 1e-6
    base = values.atPose3(key) if dim == 6 else values.atVector(key)
    cols = []
    for a in range(dim):
        d = np.zeros(dim)
        d[a] = eps
        out = []
        for sgn in (1, -1):
            v = gtsam.Values(values)
            if dim == 6:
                v.update(key, base.retract(sgn * d))
            else:
                v.update(key, base + sgn * d)
            out.append(f(v))
        cols.append((out[0] - out[1]) / (2 * eps))
    return np.stack(cols, axis=1)


INTR = np.array([800.0, 810.0, 320.0, 240.0, -0.2, 0.1, 1e-3, -2e-3, 0.01])


def scene(rng, signs):
    """A chain whose product puts the board ~0.6 m in front of the camera."""
    keys = [gtsam.symbol("a", i) for i in range(len(signs))]
    v = gtsam.Values()
    poses = [random_pose(rng, 0.2, 0.5) for _ in signs]
    # Choose the last link so the chain equals a camera-facing target pose.
    target = gtsam.Pose3(gtsam.Rot3.Rx(np.pi) .compose(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2)),
                         np.array([-0.1, -0.08, 0.6]))
    partial = np.eye(4)
    for p, s in zip(poses[:-1], signs[:-1]):
        partial = partial @ (p.matrix() if s > 0 else np.linalg.inv(p.matrix()))
    last = np.linalg.inv(partial) @ target.matrix()
    poses[-1] = gtsam.Pose3(last if signs[-1] > 0 else np.linalg.inv(last))
    for k, p in zip(keys, poses):
        v.insert(k, p)
    return keys, v


@pytest.mark.parametrize("signs", [(-1, -1, 1), (-1, 1, 1), (1, -1), (1,)])
def test_reprojection_zero_at_truth_and_jacobians(signs):
    rng = np.random.default_rng(1)
    keys, values = scene(rng, list(signs))
    pts = np.c_[rng.uniform(0, 0.2, (12, 2)), np.zeros(12)]
    mats = [values.atPose3(k).matrix() for k in keys]
    T = np.eye(4)
    for m, s in zip(mats, signs):
        T = T @ (m if s > 0 else np.linalg.inv(m))
    uv = project(pts @ T[:3, :3].T + T[:3, 3], INTR)
    kkey = gtsam.symbol("k", 0)
    values.insert(kkey, INTR.copy())
    links = [Link(s, key=k) for s, k in zip(signs, keys)]
    f = reprojection_factor(links, pts, uv, 0.5, kkey)
    assert f.error(values) == pytest.approx(0.0, abs=1e-18)
    # perturb away from the truth so Jacobians are checked at a generic point
    for k in keys:
        values.update(k, values.atPose3(k).retract(rng.normal(size=6) * 0.01))
    values.update(kkey, INTR * (1 + 0.01 * rng.normal(size=9)))
    lin = f.linearize(values)
    A, b = lin.jacobian()
    fun = lambda v: f.unwhitenedError(v)
    col = 0
    for k in keys:
        Jn = numerical_jacobian(fun, values, k)
        np.testing.assert_allclose(A[:, col:col + 6], Jn, rtol=1e-5, atol=1e-5)
        col += 6
    Jn = numerical_jacobian(fun, values, kkey, dim=9)
    np.testing.assert_allclose(A[:, col:col + 9], Jn, rtol=1e-5, atol=1e-4)


def test_projection_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.4, 1.5, 50)]
    K = np.array([[INTR[0], 0, INTR[2]], [0, INTR[1], INTR[3]], [0, 0, 1]])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, INTR[4:])
    np.testing.assert_allclose(project(P, INTR), ref.reshape(-1, 2), atol=1e-9)


def test_reprojection_agrees_with_gtsam_generic_projection_factor():
    """No distortion, camera-pose chain of one link: same whitened error as GTSAM's built-in."""
    rng = np.random.default_rng(3)
    keys, values = scene(rng, [1])       # T_camera_board
    pose_cb = values.atPose3(keys[0])
    pts = np.c_[rng.uniform(0, 0.2, (5, 2)), np.zeros(5)]
    k = np.array([700.0, 700.0, 320.0, 240.0, 0, 0, 0, 0, 0])
    uv = project(pts @ pose_cb.rotation().matrix().T + pose_cb.translation(), k) + rng.normal(size=(5, 2))
    ours = reprojection_factor([Link(1, key=keys[0])], pts, uv, 0.7, k).error(values)
    cal = gtsam.Cal3_S2(700.0, 700.0, 0.0, 320.0, 240.0)
    model = gtsam.noiseModel.Isotropic.Sigma(2, 0.7)
    pose_wc = pose_cb.inverse()        # GTSAM's factor wants the camera's pose in the point frame
    v = gtsam.Values()
    v.insert(1, pose_wc)
    total = 0.0
    for j in range(5):
        lk = gtsam.symbol("l", j)
        v.insert(lk, pts[j])
        f = gtsam.GenericProjectionFactorCal3_S2(uv[j], model, 1, lk, cal)
        total += f.error(v)
    assert ours == pytest.approx(total, rel=1e-9)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_error_and_weights(loss):
    e = np.array([0.0, 0.5, 1.0, 3.0, 10.0])
    w, scale = robust_weights(e, loss, 1.345)
    m = gtsam.noiseModel.mEstimator.Huber.Create(1.345) if loss == "huber" else gtsam.noiseModel.mEstimator.Cauchy.Create(1.345)
    np.testing.assert_allclose(w, [m.weight(x) for x in e], rtol=1e-12)
    np.testing.assert_allclose(0.5 * (scale * e) ** 2, [m.loss(x) for x in e], rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("signs", [(-1, -1, 1), (-1, 1, 1)])
def test_pose_factor_zero_at_truth_and_jacobians(signs):
    rng = np.random.default_rng(4)
    keys, values = scene(rng, list(signs))
    mats = [values.atPose3(k).matrix() for k in keys]
    T = np.eye(4)
    for m, s in zip(mats, signs):
        T = T @ (m if s > 0 else np.linalg.inv(m))
    cov = np.diag(np.r_[np.full(3, 1e-3), np.full(3, 2e-3)] ** 2)
    f = pose_factor([Link(s, key=k) for s, k in zip(signs, keys)], T, cov)
    assert f.error(values) == pytest.approx(0.0, abs=1e-18)
    for k in keys:
        values.update(k, values.atPose3(k).retract(rng.normal(size=6) * 0.05))
    A, _ = f.linearize(values).jacobian()
    fun = lambda v: f.unwhitenedError(v)
    for i, k in enumerate(keys):
        np.testing.assert_allclose(A[:, 6 * i:6 * i + 6], numerical_jacobian(fun, values, k), rtol=1e-5, atol=1e-4)


def test_pose_factor_with_constant_link_matches_between_factor():
    """Chain inv(C) @ V with C constant is GTSAM's BetweenFactor(C -> V) measured M."""
    rng = np.random.default_rng(5)
    C = random_pose(rng)
    V = random_pose(rng)
    M = random_pose(rng)
    cov = np.diag(np.r_[np.full(3, 0.01), np.full(3, 0.02)] ** 2)
    v = gtsam.Values()
    v.insert(7, V)
    ours = pose_factor([Link(-1, pose=C.matrix()), Link(1, key=7)], M.matrix(), cov).error(v)
    v.insert(8, C)
    ref = gtsam.BetweenFactorPose3(8, 7, M, gtsam.noiseModel.Gaussian.Covariance(cov)).error(v)
    assert ours == pytest.approx(ref, rel=1e-9)


def _reference_residual(mats, signs, points, uv, k, sigma, loss=None, c=1.345):
    """The residual and Jacobians written plainly (project() + chain.evaluate() + projected_jacobians()),
    as factors/reprojection.py computed them before its one-pass rewrite (issue 16)."""
    from rwhe.factors.chain import evaluate, projected_jacobians

    T, left_R, right_T = evaluate(list(mats), list(signs))
    P = points @ T[:3, :3].T + T[:3, 3]
    pred, J_P, J_k = project(P, k, jacobians=True)
    r = (pred - uv) / sigma
    n = len(points)
    if loss is not None:
        e = np.linalg.norm(r, axis=1)
        w, scale = robust_weights(e, loss, c)
        r_err = r * scale[:, None]
        sw = np.sqrt(w)
        r, J_P, J_k = r * sw[:, None], J_P * sw[:, None, None], J_k * sw[:, None, None]
    else:
        r_err = r
    J_links = [J.reshape(2 * n, 6) for J in projected_jacobians(J_P / sigma, points, list(signs), left_R, right_T)]
    return r_err.reshape(-1), r.reshape(-1), J_links, (J_k / sigma).reshape(2 * n, 9)


@pytest.mark.parametrize("signs", [(-1, -1, 1), (-1, 1, 1), (1,), (1, -1), (-1,), (1, 1, -1, 1)])
@pytest.mark.parametrize("loss", [None, "huber", "cauchy"])
def test_one_pass_residual_equals_the_plain_formulas(signs, loss):
    from rwhe.factors.reprojection import reprojection_residual

    rng = np.random.default_rng(len(signs) * 7 + (loss is None))
    mats = []
    for _ in signs:
        R = gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)).matrix()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(0, 0.05, 3)
        mats.append(T)
    # put the board 0.6 m in front of the camera through the chain
    from rwhe.factors.chain import evaluate
    T0, _, _ = evaluate(mats, list(signs))
    pts = rng.uniform(-0.1, 0.1, (40, 3)) * [1, 1, 0]
    pts = (pts - T0[:3, 3] + [0, 0, 0.6]) @ T0[:3, :3]
    k = np.array([800.0, 790.0, 320.0, 240.0, -0.2, 0.1, 0.001, -0.002, 0.01])
    P = pts @ T0[:3, :3].T + T0[:3, 3]
    uv = project(P, k) + rng.normal(0, 3.0, (40, 2))
    e_ref, r_ref, J_ref, Jk_ref = _reference_residual(mats, signs, pts, uv, k, 0.7, loss)
    e = reprojection_residual(mats, signs, pts, uv, k, 0.7, loss=loss)
    r, J, Jk = reprojection_residual(mats, signs, pts, uv, k, 0.7, jacobians=True, loss=loss)
    np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r, r_ref, rtol=0, atol=1e-12)
    assert len(J) == len(signs)
    for a, b in zip(J, J_ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(Jk, Jk_ref, rtol=1e-12, atol=1e-9)
    assert reprojection_residual(mats, signs, pts, uv, k, 0.7, jacobians=True, loss=loss,
                                 intrinsics_jacobian=False)[2] is None
