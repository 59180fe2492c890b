"""Every factor: zero error at the truth, analytic Jacobians equal central differences on the
manifold, agreement with GTSAM's built-in where one exists.

The shared suite (:data:`CASES`, three tests over all of them) covers the reprojection factor
(corner chains of every setup, intrinsics fixed or a variable), the pose-chain factor, the
motion-pair factor, the component priors (``component_factor``: gauge and held components) and
the SCARA capture (its tilt-held robot prior, its corners, its gauge). A case builds the factor
and the values at the truth; ``reference`` (where GTSAM has the same factor) builds the built-in
from our values. The Jacobians are checked at a generic point near the truth (every key retracted
by a random step), against :func:`support.numerical.numerical_jacobian` of the whitened error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gtsam
import numpy as np
import pytest

from rwhe.factors.chain import Link
from rwhe.factors.motion import motion_factor
from rwhe.factors.posechain import pose_factor
from rwhe.factors.priors import COMPONENTS, FIX_SIGMA, component_factor
from rwhe.factors.projection import project
from rwhe.factors.reprojection import reprojection_factor, robust_weights
from support.numerical import linearized_blocks, numerical_jacobian, perturbed

INTR = np.array([800.0, 810.0, 320.0, 240.0, -0.2, 0.1, 1e-3, -2e-3, 0.01])
K_KEY = gtsam.symbol("k", 0)


def random_pose(rng, scale_t=0.5, scale_r=1.0):
    return gtsam.Pose3.Expmap(np.r_[rng.normal(size=3) * scale_r, rng.normal(size=3) * scale_t])


def chain(mats, signs) -> np.ndarray:
    T = np.eye(4)
    for m, s in zip(mats, signs):
        T = T @ (m if s > 0 else np.linalg.inv(m))
    return T


def scene(rng, signs):
    """A chain whose product puts the board ~0.6 m in front of the camera."""
    keys = [gtsam.symbol("a", i) for i in range(len(signs))]
    v = gtsam.Values()
    poses = [random_pose(rng, 0.2, 0.5) for _ in signs]
    # Choose the last link so the chain equals a camera-facing target pose.
    target = gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2)),
                         np.array([-0.1, -0.08, 0.6]))
    partial = chain([p.matrix() for p in poses[:-1]], signs[:-1])
    last = np.linalg.inv(partial) @ target.matrix()
    poses[-1] = gtsam.Pose3(last if signs[-1] > 0 else np.linalg.inv(last))
    for k, p in zip(keys, poses):
        v.insert(k, p)
    return keys, v


def chain_scene(rng, signs, constant=()):
    """:func:`scene` as links (those at the indices in ``constant`` as constants), the values of the
    variable ones, and the chain's true ``T_camera_board``."""
    keys, values = scene(rng, list(signs))
    mats = [values.atPose3(k).matrix() for k in keys]
    links = [Link(s, pose=m) if i in constant else Link(s, key=k) for i, (s, k, m) in enumerate(zip(signs, keys, mats))]
    v = gtsam.Values()
    for i, k in enumerate(keys):
        if i not in constant:
            v.insert(k, values.atPose3(k))
    return links, v, chain(mats, signs)


@dataclass(frozen=True)
class FactorCase:
    """One factor of the suite. ``build(rng) -> (factor, values at the truth)``; ``reference(values)
    -> (GTSAM built-ins, their values)`` with the same total error, and with ``same_keys`` the same
    keys too (then their Hessian and gradient must agree as well)."""

    name: str
    build: Callable
    reference: Callable | None = None
    same_keys: bool = False
    step: float = 0.01           # the generic point: every key retracted by about this much
    atol: float = 1e-5           # Jacobian tolerance, relative to the largest entry


# --------------------------------------------------------------------------- reprojection

def _reprojection(signs, *, constant=(), intrinsics_key=True, loss=None, capture_loss=None, n=12, distortion=INTR):
    """Corners of a board seen through the chain ``signs``; links listed in ``constant`` are constants."""
    def build(rng):
        links, v, T = chain_scene(rng, signs, constant)
        pts = np.c_[rng.uniform(0, 0.2, (n, 2)), np.zeros(n)]
        uv = project(pts @ T[:3, :3].T + T[:3, 3], distortion)
        if intrinsics_key:
            v.insert(K_KEY, distortion.copy())
        f = reprojection_factor(links, pts, uv, 0.5, K_KEY if intrinsics_key else distortion.copy(), loss=loss,
                                capture_loss=capture_loss)
        return f, v
    return build


K_DS2 = np.array([700.0, 690.0, 320.0, 240.0, -0.15, 0.05, 1e-3, -5e-4, 0.0])


def _ds2_case():
    """One link ``T_camera_board`` and fixed intrinsics without k3: GTSAM's projection factor, the
    camera's pose ``inv(T_camera_board)`` in the board frame and the corners as fixed landmarks."""
    store = {}

    def build(rng):
        keys, values = scene(rng, [1])
        pts = np.c_[rng.uniform(0, 0.2, (8, 2)), np.zeros(8)]
        T = values.atPose3(keys[0]).matrix()
        uv = project(pts @ T[:3, :3].T + T[:3, 3], K_DS2)
        store.update(key=keys[0], pts=pts, uv=uv)
        return reprojection_factor([Link(1, key=keys[0])], pts, uv, 0.7, K_DS2.copy()), values

    def reference(values):
        fx, fy, cx, cy, k1, k2, p1, p2, _ = K_DS2
        cal = gtsam.Cal3DS2(fx, fy, 0.0, cx, cy, k1, k2, p1, p2)
        model = gtsam.noiseModel.Isotropic.Sigma(2, 0.7)
        v = gtsam.Values()
        v.insert(1, values.atPose3(store["key"]).inverse())
        out = []
        for j, (p, uv) in enumerate(zip(store["pts"], store["uv"])):
            lk = gtsam.symbol("l", j)
            v.insert(lk, p)
            out.append(gtsam.GenericProjectionFactorCal3DS2(uv, model, 1, lk, cal))
        return out, v

    return build, reference


# --------------------------------------------------------------------------- pose chain

COV = np.diag(np.r_[np.full(3, 1e-3), np.full(3, 2e-3)] ** 2)
COV_CORR = COV + 0.3 * np.sqrt(np.outer(np.diag(COV), np.diag(COV))) * (1 - np.eye(6))   # correlated


def _pose(signs, *, constant=(), robust=None, cov=COV):
    def build(rng):
        links, v, T = chain_scene(rng, signs, constant)
        return pose_factor(links, T, cov, robust=robust), v
    return build


def _pose_prior_case():
    store = {}

    def build(rng):
        keys, values = scene(rng, [1])
        store["measured"] = values.atPose3(keys[0])
        return pose_factor([Link(1, key=keys[0])], store["measured"].matrix(), COV_CORR), values

    def reference(values):
        (k,) = list(values.keys())
        return [gtsam.PriorFactorPose3(k, store["measured"], gtsam.noiseModel.Gaussian.Covariance(COV_CORR))], values

    return build, reference


def _between_case():
    """``inv(A) @ B`` measured M: GTSAM's BetweenFactorPose3(A, B, M)."""
    store = {}

    def build(rng):
        keys, values = scene(rng, [-1, 1])
        A, B = (values.atPose3(k) for k in keys)
        store.update(keys=keys, measured=A.between(B))
        return pose_factor([Link(-1, key=keys[0]), Link(1, key=keys[1])], store["measured"].matrix(), COV_CORR), values

    def reference(values):
        a, b = store["keys"]
        model = gtsam.noiseModel.Gaussian.Covariance(COV_CORR)
        return [gtsam.BetweenFactorPose3(a, b, store["measured"], model)], values

    return build, reference


# --------------------------------------------------------------------------- motion pairs

X_KEY = gtsam.symbol("x", 0)


def _motion(n_pairs, *, correlated):
    """``A_p X = X B_p`` exactly at the truth; a pair-diagonal or a dense upper-triangular sqrt-information."""
    def build(rng):
        X = random_pose(rng).matrix()
        A = [random_pose(rng).matrix() for _ in range(n_pairs)]
        B = [np.linalg.inv(X) @ a @ X for a in A]
        if correlated:
            R = np.triu(rng.normal(size=(6 * n_pairs,) * 2)) + 5 * np.eye(6 * n_pairs)
        else:
            R = np.kron(np.eye(n_pairs), np.linalg.cholesky(np.linalg.inv(COV)).T)
        v = gtsam.Values()
        v.insert(X_KEY, gtsam.Pose3(X))
        return motion_factor(X_KEY, A, B, R), v
    return build


def _motion_between_case():
    """One pair, its residual ``Log(inv(B) inv(X) A X)``: GTSAM's BetweenFactorPose3 from X to A X, measured B."""
    store = {}

    def build(rng):
        X = random_pose(rng).matrix()
        A = random_pose(rng).matrix()
        B = np.linalg.inv(X) @ A @ X
        store["A"], store["B"] = A, B
        v = gtsam.Values()
        v.insert(X_KEY, gtsam.Pose3(X))
        return motion_factor(X_KEY, [A], [B], np.linalg.cholesky(np.linalg.inv(COV_CORR)).T), v

    def reference(values):
        X = values.atPose3(X_KEY).matrix()
        v = gtsam.Values()
        v.insert(1, gtsam.Pose3(X))
        v.insert(2, gtsam.Pose3(store["A"] @ X))
        model = gtsam.noiseModel.Gaussian.Covariance(COV_CORR)
        return [gtsam.BetweenFactorPose3(1, 2, gtsam.Pose3(store["B"]), model)], v

    return build, reference


# --------------------------------------------------------------------------- component priors

P_KEY = gtsam.symbol("p", 0)


def _component_values(T, R0, comps):
    phi = gtsam.Rot3.Logmap(gtsam.Rot3(R0.T @ T[:3, :3]))
    return [phi[COMPONENTS.index(c)] if COMPONENTS.index(c) < 3 else T[COMPONENTS.index(c) - 3, 3] for c in comps]


def _component(comps, sigma=0.01, *, store=None):
    """``comps`` of a pose held at their true values; ``R0`` a rotation near the pose's own."""
    def build(rng):
        T = random_pose(rng).matrix()
        R0 = T[:3, :3] @ gtsam.Rot3.Expmap(rng.normal(size=3) * 0.1).matrix()
        if store is not None:
            store.update(T=T, R0=R0)
        v = gtsam.Values()
        v.insert(P_KEY, gtsam.Pose3(T))
        return component_factor(P_KEY, comps, _component_values(T, R0, comps), R0, sigma), v
    return build


def _translation_prior_case():
    store = {}

    def reference(values):
        t = store["T"][:3, 3]
        return [gtsam.PoseTranslationPrior3D(P_KEY, t, gtsam.noiseModel.Isotropic.Sigma(3, 0.01))], values

    return _component(("tx", "ty", "tz"), store=store), reference


def _rotation_prior_case():
    """rx, ry, rz held at 0 relative to R0 is GTSAM's PoseRotationPrior3D measured R0 (the pose's
    rotation, so R0 = R at the truth)."""
    store = {}

    def build(rng):
        T = random_pose(rng).matrix()
        store["R0"] = T[:3, :3]
        v = gtsam.Values()
        v.insert(P_KEY, gtsam.Pose3(T))
        return component_factor(P_KEY, ("rx", "ry", "rz"), [0.0, 0.0, 0.0], T[:3, :3], 0.01), v

    def reference(values):
        return [gtsam.PoseRotationPrior3D(P_KEY, gtsam.Rot3(store["R0"]),
                                          gtsam.noiseModel.Isotropic.Sigma(3, 0.01))], values

    return build, reference


# --------------------------------------------------------------------------- SCARA

def _scara(setup, which, observe="corners"):
    """A factor of capture 0 of a noise-free SCARA dataset as the batch graph builds it: the robot
    prior with the tilt held (rx, ry at FIX_SIGMA), the corners or board pose through the setup's chain,
    or the gauge (z of Z held)."""
    def build(rng):
        from rwhe.datasets.synthetic import simulate
        from rwhe.estimation.batch import capture_factors

        ds, truth = simulate(setup, n_captures=3, seed=int(rng.integers(1000)), noise_free=True, observe=observe)
        values = gtsam.Values()
        if which == "gauge":
            values.insert(gtsam.symbol("z", 0), gtsam.Pose3(truth.Z))
            return component_factor(gtsam.symbol("z", 0), ["tz"], [truth.Z[2, 3]], truth.Z[:3, :3]), values
        sigmas = np.r_[FIX_SIGMA, FIX_SIGMA, ds.noise.robot_sigmas()[2:]]
        fs = capture_factors(ds.setup, 0, ds.captures[0], ds.board, ds.noise, sigmas, truth.camera.intrinsics_vector())
        factor = fs[0 if which == "robot" else 1][0]
        by_letter = {"x": truth.X, "z": truth.Z, "b": truth.tool_poses[0]}
        for k in factor.keys():
            values.insert(k, gtsam.Pose3(by_letter[chr(gtsam.Symbol(k).chr())]))
        return factor, values
    return build


# --------------------------------------------------------------------------- the suite

def _with_reference(name, pair, **kw):
    build, reference = pair
    return FactorCase(name, build, reference, **kw)


CASES = [
    FactorCase("reprojection eye_in_hand chain, intrinsics variable", _reprojection((-1, -1, 1))),
    FactorCase("reprojection eye_to_hand chain, intrinsics variable", _reprojection((-1, 1, 1))),
    FactorCase("reprojection chain, fixed intrinsics", _reprojection((-1, 1, 1), intrinsics_key=False)),
    FactorCase("reprojection chain with a constant link", _reprojection((-1, -1, 1), constant=(1,))),
    FactorCase("reprojection two links", _reprojection((1, -1))),
    FactorCase("reprojection one link", _reprojection((1,))),
    _with_reference("reprojection vs GenericProjectionFactorCal3DS2", _ds2_case()),
    FactorCase("pose chain eye_in_hand", _pose((-1, -1, 1))),
    FactorCase("pose chain eye_to_hand, correlated covariance", _pose((-1, 1, 1), cov=COV_CORR), step=0.05),
    FactorCase("pose chain with a constant link", _pose((-1, 1), constant=(0,)), step=0.05),
    _with_reference("pose prior vs PriorFactorPose3", _pose_prior_case(), same_keys=True, step=0.05),
    _with_reference("pose between vs BetweenFactorPose3", _between_case(), same_keys=True, step=0.05),
    FactorCase("motion pairs, independent", _motion(3, correlated=False), step=0.05),
    FactorCase("motion pairs, correlated", _motion(3, correlated=True), step=0.05),
    _with_reference("motion pair vs BetweenFactorPose3", _motion_between_case(), step=0.05),
    FactorCase("component prior: all six", _component(COMPONENTS)),
    FactorCase("component prior: SCARA-like rx, ry, tz", _component(("rx", "ry", "tz"))),
    FactorCase("component prior at FIX_SIGMA", _component(("ry", "tx"), FIX_SIGMA)),
    _with_reference("component prior vs PoseTranslationPrior3D", _translation_prior_case(), same_keys=True),
    _with_reference("component prior vs PoseRotationPrior3D", _rotation_prior_case(), same_keys=True),
    FactorCase("SCARA eye_in_hand robot prior, tilt held", _scara("scara_eye_in_hand", "robot"), step=1e-3),
    FactorCase("SCARA eye_in_hand corners", _scara("scara_eye_in_hand", "corners")),
    FactorCase("SCARA eye_to_hand corners", _scara("scara_eye_to_hand", "corners")),
    FactorCase("SCARA eye_to_hand board pose", _scara("scara_eye_to_hand", "board_pose", observe="board_pose")),
    FactorCase("SCARA gauge: z of Z held", _scara("scara_eye_in_hand", "gauge")),
]
IDS = [c.name for c in CASES]


def _seed(case: FactorCase) -> int:
    return sum(map(ord, case.name))


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_zero_at_truth(case):
    factor, values = case.build(np.random.default_rng(_seed(case)))
    assert factor.error(values) == pytest.approx(0.0, abs=1e-16)
    assert np.abs(factor.whitenedError(values)).max() < 1e-7


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_jacobians_match_central_differences(case):
    rng = np.random.default_rng(_seed(case))
    factor, values = case.build(rng)
    values = perturbed(values, factor.keys(), rng, case.step)
    blocks, b = linearized_blocks(factor, values)
    np.testing.assert_allclose(-b, factor.whitenedError(values), rtol=1e-12, atol=1e-12)
    for k, A in zip(factor.keys(), blocks):
        Jn = numerical_jacobian(factor.whitenedError, values, k)
        scale = max(np.abs(Jn).max(), 1.0)
        np.testing.assert_allclose(A, Jn, rtol=0, atol=case.atol * scale, err_msg=gtsam.DefaultKeyFormatter(k))


REFERENCED = [c for c in CASES if c.reference is not None]


@pytest.mark.parametrize("case", REFERENCED, ids=[c.name for c in REFERENCED])
def test_agrees_with_the_gtsam_builtin(case):
    """At a generic point: the same error as GTSAM's factor; with the same keys also the same
    Gauss-Newton Hessian and gradient (the whitened Jacobians may differ by a rotation of the rows)."""
    rng = np.random.default_rng(_seed(case))
    factor, values = case.build(rng)
    values = perturbed(values, factor.keys(), rng, case.step)
    refs, ref_values = case.reference(values)
    ours = factor.error(values)
    theirs = sum(f.error(ref_values) for f in refs)
    assert ours > 1e-6                                   # a point where the comparison means something
    assert ours == pytest.approx(theirs, rel=1e-9)
    if case.same_keys:
        (ref,) = refs
        assert list(ref.keys()) == list(factor.keys())
        A, b = factor.linearize(values).jacobian()
        Ar, br = ref.linearize(ref_values).jacobian()
        np.testing.assert_allclose(A.T @ A, Ar.T @ Ar, rtol=1e-7, atol=1e-9 * np.abs(Ar.T @ Ar).max())
        np.testing.assert_allclose(A.T @ b, Ar.T @ br, rtol=1e-7, atol=1e-9 * np.abs(Ar.T @ br).max())


ROBUST = [
    ("reprojection huber", _reprojection((-1, -1, 1), loss="huber"), _reprojection((-1, -1, 1))),
    ("reprojection cauchy", _reprojection((-1, 1, 1), loss="cauchy"), _reprojection((-1, 1, 1))),
    ("reprojection capture kernel",
     _reprojection((-1, -1, 1), capture_loss=gtsam.noiseModel.mEstimator.Cauchy.Create(3.0)),
     _reprojection((-1, -1, 1))),
    ("pose chain cauchy", _pose((-1, -1, 1), robust=3.0), _pose((-1, -1, 1))),
]


@pytest.mark.parametrize("name, robust, plain", ROBUST, ids=[r[0] for r in ROBUST])
def test_robust_factor_is_the_plain_one_at_truth(name, robust, plain):
    """A loss weighs a zero residual by one: at the truth a robust factor's error and whitened
    Jacobian are the plain factor's (whose Jacobians the suite checks)."""
    f_r, v = robust(np.random.default_rng(7))
    f_p, v_p = plain(np.random.default_rng(7))
    assert f_r.error(v) == pytest.approx(0.0, abs=1e-16)
    A_r, b_r = f_r.linearize(v).jacobian()
    A_p, b_p = f_p.linearize(v_p).jacobian()
    np.testing.assert_allclose(A_r, A_p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b_r, b_p, atol=1e-12)


def test_projection_jacobians_match_central_differences():
    rng = np.random.default_rng(3)
    P = np.c_[rng.uniform(-0.3, 0.3, (20, 2)), rng.uniform(0.4, 1.5, 20)]
    _, J_P, J_k = project(P, INTR, jacobians=True)
    h = 1e-6
    for a in range(3):
        d = np.zeros(3)
        d[a] = h
        np.testing.assert_allclose(J_P[:, :, a], (project(P + d, INTR) - project(P - d, INTR)) / (2 * h), atol=1e-4)
    for a in range(9):
        d = np.zeros(9)
        d[a] = h * max(1.0, abs(INTR[a]))
        num = (project(P, INTR + d) - project(P, INTR - d)) / (2 * d[a])
        np.testing.assert_allclose(J_k[:, :, a], num, rtol=1e-6, atol=1e-4)


def test_projection_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.4, 1.5, 50)]
    K = np.array([[INTR[0], 0, INTR[2]], [0, INTR[1], INTR[3]], [0, 0, 1]])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, INTR[4:])
    np.testing.assert_allclose(project(P, INTR), ref.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_error_and_weights(loss):
    e = np.array([0.0, 0.5, 1.0, 3.0, 10.0])
    w, scale = robust_weights(e, loss, 1.345)
    m = (gtsam.noiseModel.mEstimator.Huber if loss == "huber" else gtsam.noiseModel.mEstimator.Cauchy).Create(1.345)
    np.testing.assert_allclose(w, [m.weight(x) for x in e], rtol=1e-12)
    np.testing.assert_allclose(0.5 * (scale * e) ** 2, [m.loss(x) for x in e], rtol=1e-9, atol=1e-15)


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


@pytest.mark.parametrize("intrinsics_key", [False, True])
@pytest.mark.parametrize("loss", [None, "cauchy"])
def test_batched_factors_equal_the_factors_alone(intrinsics_key, loss):
    """A ReprojectionBatch evaluates all its factors in one pass at the first factor's call: each gets
    the error, whitened residual and Jacobians it gets alone (captures of different sizes, so the
    padding must not leak), and values lacking another member's variables still evaluate."""
    from rwhe.factors.reprojection import ReprojectionBatch

    rng = np.random.default_rng(11)
    signs = (-1, 1, 1)
    mats = []
    for _ in signs:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)).matrix(), rng.normal(0, 0.05, 3)
        mats.append(T)
    shared = {0: gtsam.Pose3(mats[0]), 2: gtsam.Pose3(mats[2])}   # X and Z, common to every capture
    values = gtsam.Values()
    for key, pose in shared.items():
        values.insert(key, pose)
    if intrinsics_key:
        values.insert(K_KEY, INTR.copy())
    batch = ReprojectionBatch()
    alone, together = [], []
    for i in range(5):
        B = mats[1] @ gtsam.Pose3.Expmap(rng.normal(0, 0.05, 6)).matrix()
        values.insert(10 + i, gtsam.Pose3(B))
        T = chain([mats[0], B, mats[2]], signs)
        n = 6 + 5 * i
        pts = rng.uniform(-0.1, 0.1, (n, 3)) * [1, 1, 0]
        pts = (pts - T[:3, 3] + [0, 0, 0.6]) @ T[:3, :3]
        uv = project(pts @ T[:3, :3].T + T[:3, 3], INTR) + rng.normal(0, 2.0, (n, 2))
        links = [Link(-1, key=0), Link(1, key=10 + i), Link(1, key=2)]
        k = K_KEY if intrinsics_key else INTR.copy()
        alone.append(reprojection_factor(links, pts, uv, 0.5, k, loss=loss))
        together.append(reprojection_factor(links, pts, uv, 0.5, k, loss=loss, batch=batch))
    v = perturbed(values, list(values.keys()), rng, 0.01)
    for a, b in zip(reversed(alone), reversed(together)):        # the last member asks first
        assert b.error(v) == pytest.approx(a.error(v), rel=1e-12)
        la, lb = a.linearize(v), b.linearize(v)
        Aa, ba = la.jacobian()
        Ab, bb = lb.jacobian()
        np.testing.assert_allclose(Ab, Aa, rtol=0, atol=1e-9 * np.abs(Aa).max())
        np.testing.assert_allclose(bb, ba, rtol=0, atol=1e-9 * np.abs(ba).max())
    lone = gtsam.Values()                                        # only the first capture's variables
    for key in [0, 2, 10] + ([K_KEY] if intrinsics_key else []):
        lone.insert(key, v.atPose3(key) if key != K_KEY else v.atVector(key))
    assert together[0].error(lone) == pytest.approx(alone[0].error(lone), rel=1e-12)
