"""The correlated solve made cheaper (issue 14, "Cost"), its results unchanged: the field's choice and
X, Z, W against a run of the code before (tests/data/robot_field_reference.json, written by the solve of
main at 89778de on the cases below, and written again, the choices unchanged, when pnp_pixel_sigma's degrees
of freedom were mended: 2N - 6 per capture, not N - 6, so the PnP pixel sigma was 1.44x the corners' noise;
written again when the grid took the orientation into the kernel, an intended change of the choice: lever 1
in every case; and when the independent model's evidence took the finer INDEPENDENT_SCALES: its best scale and
evidence in three cases, every choice and estimate unchanged),
and the pieces that replaced GTSAM's solve of the field's graph against it."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.batch import solve

REFERENCE = json.loads((Path(__file__).parent / "data" / "robot_field_reference.json").read_text())
CHOICE = ("model", "scale", "amplitude", "length_radius", "lever", "independent_scale")
EVIDENCE = ("board_scale", "log_evidence_independent", "log_evidence_field", "pixel_px_pnp")


def _with_field(setup, seed, n, **kw):
    ds, truth = simulate(setup, seed=seed, n_captures=n, **kw)
    return with_error_field(ds, truth, np.random.default_rng(seed), scale=0.01, tilt_deg=0.3)


def _case(name):
    if name.startswith("bench"):
        return simulate("eye_in_hand", n_captures=30, seed=3)[0]     # bench/robot_errors_cost.py's data
    if name.startswith("field"):
        return _with_field("eye_in_hand", 5, 40)
    if name.startswith("eth"):
        return _with_field("eye_to_hand", 8, 24)
    if name.startswith("poses"):
        return _with_field("eye_in_hand", 6, 25, observe="board_pose")
    return _with_field("eye_in_hand", 7, 25)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_the_field_chooses_and_estimates_as_before(name):
    ref = REFERENCE[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve(_case(name), **ref["options"])
    rec = res.extra["robot_errors"]
    assert {k: rec.get(k) for k in CHOICE} == {k: ref.get(k) for k in CHOICE}
    for k in EVIDENCE:
        if k in ref:
            assert rec[k] == pytest.approx(ref[k], rel=1e-9), k
    # The number of BLAS threads alone (the same code on one thread or two; OpenBLAS picks its kernels by
    # CPU too) moves the robust case's X by 7.5e-9 and its weights by 7.7e-7: the reweighting amplifies the
    # rounding of the weights' information, of condition 1e9 and more.  A change of the solve moves them by
    # orders of magnitude more; the field's choice above is compared exactly.
    assert _rel(res.X, ref["X"]) < 1e-7 and _rel(res.Z, ref["Z"]) < 1e-7
    if "weights" in ref:
        assert _rel(rec["weights"], ref["weights"]) < 1e-5
    if "predictive_check" in ref:
        for k, v in ref["predictive_check"].items():
            assert rec["predictive_check"][k] == pytest.approx(v, rel=1e-9), k
    # the covariance inverts an information of condition 1e9 and more (the weights): its rounding shows
    assert _rel(res.covariance, ref["covariance"]) < 1e-7


def _field_graph(name="bench", **options):
    """The field's graph and start values of case ``name`` (what the correlated solve optimises)."""
    import rwhe.estimation.robot_field as rf

    got = {}
    orig = rf.add_robot_error_model

    def keep(*a, **k):
        got["m"] = orig(*a, **k)
        return got["m"]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rf, "add_robot_error_model", keep)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solve(_case(name), **{"robot_errors": "correlated", "outliers": None, **options})
    return got["m"]


@pytest.mark.parametrize("name", ["bench_correlated", "field_correlated_robust", "eth_field_correlated",
                                  "poses_field_correlated", "intrinsics_field_correlated"])
def test_the_field_information_is_gtsams_hessian(name):
    """rwhe.estimation.field_information (the weights' block made once, the field factors batched, the rest
    scattered by key) equals GTSAM's dense hessian of the field graph's linearisation, in two orderings, at
    the start and at a moved point, and so does its product of the robot poses' coupling; the observations'
    normal equations it keeps are their own Jacobians'."""
    import gtsam

    from rwhe.estimation.optimize import _ordering

    m = _field_graph(name, **{k: v for k, v in REFERENCE[name]["options"].items() if k != "robot_errors"})
    values = gtsam.Values(m.values)
    rng = np.random.default_rng(1)
    delta = gtsam.VectorValues()
    for k in m.values.keys():
        delta.insert(k, 1e-4 * rng.standard_normal(m.values.zeroVectors().at(k).size))
    moved = m.values.retract(delta)
    zero = m.values.zeroVectors()
    loc = [k for k in m.values.keys() if gtsam.Symbol(k).chr() == ord("b")]
    glob = [k for k in m.values.keys() if k not in set(loc)]
    for vals in (values, moved):
        lin = m.graph.linearize(vals)
        for keys in (loc + glob, loc + glob[::-1]):
            dims = [zero.at(k).size for k in keys]
            H, eta = m.information(lin, keys, dims)
            H0, eta0 = lin.hessian(_ordering(keys))
            assert np.max(np.abs(H - H0)) < 1e-12 * np.max(np.abs(H0))
            assert np.max(np.abs(eta - np.ravel(eta0))) < 1e-10 * np.max(np.abs(eta0))
            # the Schur complement's product by the coupling's structure: the dense product's
            m6 = 6 * len(loc)
            sol = rng.standard_normal((m6, 7))
            dense = H[:m6, m6:].T @ sol
            product = m.information.bound_product()
            assert np.max(np.abs(product(H[:m6, m6:], sol) - dense)) < 1e-12 * np.max(np.abs(dense))
        for i, (keys, AtA, Atb, bb, rows) in enumerate(m.information.normal):
            A, b = lin.at(2 * i + 1).jacobian()
            assert keys == list(lin.at(2 * i + 1).keys()) and rows == len(b) and bb == float(b @ b)
            np.testing.assert_array_equal(AtA, A.T @ A)
            np.testing.assert_array_equal(Atb, A.T @ b)


def test_the_local_schur_step_is_the_damped_graphs_own_solve():
    import gtsam

    m = _field_graph()
    lin = m.graph.linearize(m.values)
    step = m.linear_solver()(lin)
    for lam in (1e-5, 1e-2, 10.0):
        damped = lin.clone()
        for k in m.values.keys():
            d = m.values.zeroVectors().at(k).size
            damped.push_back(gtsam.JacobianFactor(k, np.sqrt(lam) * np.eye(d), np.zeros(d),
                                                  gtsam.noiseModel.Unit.Create(d)))
        ref, mine = damped.optimize(), step(lam)
        scale = max(np.max(np.abs(ref.at(k))) for k in m.values.keys())
        assert max(np.max(np.abs(ref.at(k) - mine.at(k))) for k in m.values.keys()) < 1e-9 * scale


def test_the_local_schur_solver_leaves_a_graph_whose_locals_are_tied_to_gtsam():
    import gtsam

    from rwhe.estimation.optimize import local_schur_solver

    m = _field_graph()
    kb0, kb1 = gtsam.symbol("b", 0), gtsam.symbol("b", 1)
    g = gtsam.NonlinearFactorGraph(m.graph)
    g.add(gtsam.BetweenFactorPose3(kb0, kb1, m.values.atPose3(kb0).between(m.values.atPose3(kb1)),
                                   gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    locals_ = [k for k in m.values.keys() if gtsam.Symbol(k).chr() == ord("b")]
    assert local_schur_solver(m.values, locals_)(g.linearize(m.values)) is None
    assert local_schur_solver(m.values, locals_)(m.graph.linearize(m.values)) is not None


def test_the_reduced_information_from_the_dense_one_equals_the_factor_by_factor_one():
    from rwhe.estimation.degeneracy import reduced_information
    from rwhe.estimation.optimize import local_schur_information

    m = _field_graph()
    import gtsam

    keys = [gtsam.symbol("x", 0), gtsam.symbol("z", 0), gtsam.symbol("w", 0)]
    dims = [6, 6, m.values.atVector(keys[2]).size]
    ref = reduced_information(m.graph, m.values, keys, dims)
    mine = local_schur_information(m.graph.linearize(m.values), m.values, keys)
    assert np.max(np.abs(mine - ref)) < 1e-10 * np.max(np.abs(ref))
    mine = local_schur_information(m.graph.linearize(m.values), m.values, keys, m.information)   # the solve's way
    assert np.max(np.abs(mine - ref)) < 1e-10 * np.max(np.abs(ref))


def test_the_shifted_terms_equal_the_eigendecomposition():
    from rwhe.estimation.field_evidence import ShiftedTerms

    rng = np.random.default_rng(3)
    A = rng.normal(size=(40, 30))
    K, g = A.T @ A, rng.normal(size=30)
    lam, U = np.linalg.eigh(K)
    terms = ShiftedTerms(K, g)
    for shift in (1e-3, 1.0, 30.0):
        fit, logdet = terms(shift)
        assert fit == pytest.approx(float(np.sum((U.T @ g) ** 2 / (lam + shift))), rel=1e-10)
        assert logdet == pytest.approx(float(np.sum(np.log(lam + shift))), rel=1e-10)
        assert terms.eig is None                        # every shift by its Cholesky factor
    # an information that is not PSD (rounding): the eigendecomposition, its negative eigenvalues clipped at 0
    V = np.linalg.qr(rng.normal(size=(30, 30)))[0]
    lam = np.r_[-1.0, np.linspace(1.0, 5.0, 29)]
    terms = ShiftedTerms((V * lam) @ V.T, g)
    fit, logdet = terms(1e-3)
    assert terms.eig is not None
    ev = np.clip(lam, 0.0, None) + 1e-3
    assert fit == pytest.approx(float(np.sum((V.T @ g) ** 2 / ev)), rel=1e-9)
    assert logdet == pytest.approx(float(np.sum(np.log(ev))), rel=1e-9)


def _grid_args(name):
    """``(lin, tool poses, boards)`` the correlated solve of case ``name`` gives its evidence grid."""
    import rwhe.estimation.robot_field as rf

    got = {}
    orig = rf.evidence_grid

    def keep(lin, B, **kw):
        got["args"] = (lin, B, kw["boards"])
        return orig(lin, B, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rf, "evidence_grid", keep)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solve(_case(name), robot_errors="correlated", outliers=None)
    return got["args"]


@pytest.mark.parametrize("name", ["bench_correlated", "field_auto", "poses_field_correlated"])
def test_the_pruned_grid_has_the_full_grids_best_and_every_model_near_it(name):
    """The solve's grid (window 2) leaves out only models the full grid puts more than 2 log-units below
    its best; the best and the models within the window are the full grid's, with the same numbers."""
    import rwhe.estimation.robot_field as rf

    orig = rf.evidence_grid
    lin, B, boards = _grid_args(name)
    ind, full = orig(lin, B, boards=boards)
    ind2, pruned = orig(lin, B, boards=boards, window=rf.SEPARABLE_WINDOW)
    assert ind2 == ind
    assert len(full) == (len(rf.GRID_SCALE) * len(rf.GRID_LENGTH) * len(rf.GRID_LEVER) * len(rf.GRID_AMPLITUDE)
                         * len(boards))
    near = [c for c in full if c.log_evidence >= full[0].log_evidence - rf.SEPARABLE_WINDOW]
    assert pruned == near and pruned[0] == full[0]
    assert rf.separable(pruned) == rf.separable(full)


@pytest.mark.parametrize("name", ["bench_correlated", "field_auto", "poses_field_correlated"])
def test_the_observation_floor_bounds_every_field_of_a_scale(name):
    """No field of any basis and amplitude has a log evidence above its scale's bound from
    observation_floor, the bound by which the grid skips whole scales; on the bench data (independent
    errors) it skips the two largest scales, whose fields the full grid puts 83 and 257 below the best."""
    import rwhe.estimation.robot_field as rf
    from rwhe.estimation.field_evidence import eliminate, observation_floor

    lin, B, boards = _grid_args(name)
    _, full = rf.evidence_grid(lin, B, boards=boards)
    floor = observation_floor(lin)
    skipped = []
    for bd in boards:
        for s in rf.GRID_SCALE:
            e = eliminate(lin, s, bd)
            if e is None:
                continue
            bound = e.independent + 0.5 * max(0.0, e.residual - floor / bd ** 2)
            top = max(c.log_evidence for c in full if c.scale == s and c.board == bd)
            assert top <= bound + 1e-9 * abs(bound), (s, bd)
            if bound < full[0].log_evidence - rf.SEPARABLE_WINDOW - 1.0:
                skipped.append(s)
    if name == "bench_correlated":
        assert skipped == [3.0, 10.0]


def test_the_gaussian_field_solve_reads_its_start_error_from_the_linearisation():
    """levenberg_marquardt(gaussian=True) (the field's solve without a robust loss) takes the start's error from
    the first linearisation: the same error to the rounding, the same steps and estimate."""
    import gtsam

    from rwhe.estimation.optimize import levenberg_marquardt
    from rwhe.estimation.options import SolveOptions

    m = _field_graph()
    runs = [levenberg_marquardt(m.graph, gtsam.Values(m.values), SolveOptions(), linear_solver=m.linear_solver(),
                                model_stop=True, gaussian=g) for g in (False, True)]
    (v0, h0), (v1, h1) = runs
    assert len(h0) == len(h1) and np.allclose(h0, h1, rtol=1e-12, atol=0)
    assert m.graph.linearize(m.values).error(m.values.zeroVectors()) == pytest.approx(m.graph.error(m.values),
                                                                                       rel=1e-12)
    for k in v0.keys():
        a, b = (np.asarray(v.atPose3(k).matrix() if gtsam.Symbol(k).chr() != ord("w") else v.atVector(k))
                for v in (v0, v1))
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(a)))


def test_a_bound_product_keeps_its_linearisation_after_another_is_made():
    """A step factory's Schur product (rwhe.estimation.optimize.local_schur_solver) is bound to the
    linearisation it was made from: after the information of another point is made, the bound product still
    equals the first linearisation's dense product, where a product bound to the information made after it does not."""
    import gtsam

    m = _field_graph("bench_correlated", **{k: v for k, v in REFERENCE["bench_correlated"]["options"].items()
                                            if k != "robot_errors"})
    zero = m.values.zeroVectors()
    loc = [k for k in m.values.keys() if gtsam.Symbol(k).chr() == ord("b")]
    keys = loc + [k for k in m.values.keys() if k not in set(loc)]
    dims = [zero.at(k).size for k in keys]
    rng = np.random.default_rng(2)
    delta = gtsam.VectorValues()
    for k in m.values.keys():
        delta.insert(k, 0.05 * rng.standard_normal(zero.at(k).size))
    H, _ = m.information(m.graph.linearize(m.values), keys, dims)
    bound = m.information.bound_product()
    m.information(m.graph.linearize(m.values.retract(delta)), keys, dims)      # another point
    m6 = 6 * len(loc)
    sol = rng.standard_normal((m6, 5))
    dense = H[:m6, m6:].T @ sol
    scale = np.max(np.abs(dense))
    assert np.max(np.abs(bound(H[:m6, m6:], sol) - dense)) < 1e-12 * scale
    assert np.max(np.abs(m.information.bound_product()(H[:m6, m6:], sol) - dense)) > 1e-6 * scale
