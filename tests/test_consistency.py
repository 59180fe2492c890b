"""Split-half consistency (rwhe.checks.consistency.split_check, rwhe calibrate --split-check).

Each half predicts the other half's board poses; under the model the joint chi-square of those errors
follows its law (NEES/dof near 1) and stays below the limit, both for independent robot errors with the
independent model and for a Gaussian-process error field with the field model; a calibration whose model
is wrong (a smooth error field it lacks, robot sigmas too small) fails.  Motion pairs (no board pose)
compare the halves' X.  Tabb's data fail spatially and pass interleaved.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rwhe.checks.consistency import chi2_threshold, split_check
from rwhe.checks.split_prediction import cross_prediction
from rwhe.cli import main
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.batch import SolveOptions, solve
from rwhe.geometry import se3_exp
from support.shared_data import SHARED_DATASETS, SKIP_REASON


def gp_field(ds, rng, amplitude: float = 10.0, length: float = 1.0):
    """``ds`` whose readings also carry a draw of the field model's own prior: per tangent component
    a Gaussian process over the tool position, squared-exponential kernel of standard deviation
    ``amplitude`` robot sigmas and length ``length`` workspace radii (rwhe.estimation.robot_field)."""
    B = ds.tool_poses
    p = B[:, :3, 3]
    radius = np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, 1)))
    d2 = np.sum((p[:, None] - p[None]) ** 2, -1)
    L = np.linalg.cholesky(np.exp(-0.5 * d2 / (length * radius) ** 2) + 1e-9 * np.eye(len(p)))
    f = (L @ rng.normal(size=(len(p), 6))) * amplitude * ds.noise.robot_sigmas()
    caps = tuple(c.__class__(**{**c.__dict__, "tool_pose": Bi @ se3_exp(-fi)}) for c, Bi, fi in zip(ds.captures, B, f))
    return ds.replace(captures=caps)


def test_chi2_threshold_matches_the_exact_quantiles():
    # exact upper quantiles at p = 0.001 / 3 (scipy.stats.chi2.ppf): 12 dof 35.92, 6 dof 25.06;
    # Wilson-Hilferty errs on the safe side by about 1 %
    assert 0 < chi2_threshold(12) - 35.92 < 0.4
    assert 0 < chi2_threshold(6) - 25.06 < 0.4


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_independent_errors_pass(setup):
    nees = []
    for seed in range(3):
        ds, _ = simulate(setup, n_captures=40, seed=seed)
        rep = split_check(ds)
        assert [t.name for t in rep.tests] == ["base x", "base y", "base z", "interleaved"]
        assert all(t.sizes == (20, 20) and t.kind == "prediction" and t.dof == 240 and len(t.components) == 40
                   for t in rep.tests)
        assert rep.warning() == "", rep.format()
        nees += [t.chi2 / t.dof for t in rep.tests]
    # chi-square with 240 dof per split: NEES/dof mean 1, sd of one about 0.09 (the directions share data)
    assert 0.85 < np.mean(nees) < 1.15, nees


def test_robot_sigmas_too_small_fail():
    """The same independent data, solved with robot sigmas a third of those that made them: the
    predictions' covariance is too small and every split, the interleaved control too, disagrees."""
    from dataclasses import replace
    ds, _ = simulate("eye_in_hand", n_captures=40, seed=0)
    tight = ds.replace(noise=replace(ds.noise, robot_rotation_rad=ds.noise.robot_rotation_rad / 3,
                                     robot_translation_m=ds.noise.robot_translation_m / 3))
    rep = split_check(tight)
    assert all(not t.consistent for t in rep.tests), rep.format()
    assert "the interleaved halves disagree too" in rep.warning()


def test_cross_prediction_counts_a_shared_offset_once():
    """The predictions share the error of X: on noise-free captures, a result whose X is off by ``d``
    gives a joint chi-square of at most ``d' C^-1 d`` (``G' (G C G' + D)^-1 G <= C^-1``), however many
    captures it predicts (here each held-out capture five times), where the captures' own
    chi-squares, summed, count the offset once per capture and pass that bound."""
    from dataclasses import replace
    ds, _ = simulate("eye_in_hand", n_captures=40, seed=1, noise_free=True)
    res = solve(ds.replace(captures=ds.captures[:20]))
    held = list(range(20, 40)) * 5
    base = cross_prediction(res, ds, held)
    assert base.dof == 600 and len(base.names) == 100 and base.chi2 < 1e-6
    d = np.zeros(12)
    d[3] = 5.0 * np.sqrt(res.covariance[3, 3])           # T_tool_camera.tx, 5 of its sigmas
    off = cross_prediction(replace(res, X=res.X @ se3_exp(d[:6])), ds, held)
    bound = float(d @ np.linalg.solve(res.covariance, d))
    assert 0.3 * bound < off.chi2 <= 1.01 * bound, (off.chi2, bound)
    assert 6 * np.sum(off.nees_dof) > 2 * bound, (6 * np.sum(off.nees_dof), bound)


def test_a_gaussian_process_field_fails_without_the_field():
    """Data with a field drawn from the field model's own prior: the independent model's halves do not
    predict each other (its sigmas know nothing of the field), the interleaved control neither."""
    ds, _ = simulate("eye_in_hand", n_captures=40, seed=2)
    rep = split_check(gp_field(ds, np.random.default_rng(2)), SolveOptions(robot_errors="independent"))
    assert all(not t.consistent for t in rep.tests), rep.format()


@pytest.mark.slow
@pytest.mark.parametrize("kind, features", [
    pytest.param("rff", 40, marks=pytest.mark.xfail(strict=True, reason=(
        "40 random Fourier features (rwhe.estimation.field_basis.FEATURES) understate the field's posterior "
        "covariance: NEES/dof 1.26, 1.32, 0.98, 1.47 on these data (docs/benchmarks.md, 'The split check as "
        "prediction')"))),
    ("rff", 200),
    ("exact", 0)])
def test_a_gaussian_process_field_passes_with_the_field(kind, features, monkeypatch):
    """The same kind of data, 60 captures, solved with the field model: its halves predict each other as
    their sigmas say, where the basis carries the Gaussian process's posterior covariance: the exact
    kernel's basis with the process's variance its weights do not carry added to each prediction (the
    default), or 200 random features; with 40 random features it fails (the reduced-rank basis's
    variance starvation, which this check exposes)."""
    from rwhe.estimation import field_basis
    monkeypatch.setattr(field_basis, "BASIS", kind)
    monkeypatch.setattr(field_basis.make_basis, "__defaults__",
                        (features or field_basis.FEATURES,) + field_basis.make_basis.__defaults__[1:])
    ds, _ = simulate("eye_in_hand", n_captures=60, seed=2)
    rep = split_check(gp_field(ds, np.random.default_rng(2)), SolveOptions(robot_errors="correlated"))
    assert all(t.consistent for t in rep.tests), rep.format()
    assert 0.6 < np.mean([t.chi2 / t.dof for t in rep.tests]) < 1.25, rep.format()


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_a_smooth_error_field_makes_the_halves_disagree(setup):
    ds, truth = simulate(setup, n_captures=40, seed=4)
    rep = split_check(with_error_field(ds, truth, np.random.default_rng(4)))
    assert any(not t.consistent for t in rep.spatial), rep.format()
    w = rep.warning()
    assert w.startswith("the halves of the workspace disagree beyond their sigmas when split at the median base ")
    assert w.endswith(": each half predicts the other's board poses worse than its sigmas say: the result "
                      "depends on where the robot was, so the reported covariance understates the uncertainty")


def test_too_few_captures_are_skipped_with_the_reason():
    ds, _ = simulate("eye_in_hand", n_captures=10, seed=0)
    rep = split_check(ds)
    assert rep.tests == () and rep.skipped == ("10 captures: a split needs 6 per half",)
    assert rep.warning() == ""


def test_cli_split_check_prints_the_table_and_writes_it(tmp_path, capsys):
    ds, truth = simulate("eye_in_hand", n_captures=40, seed=4)
    path = tmp_path / "field.yaml"
    write_dataset(with_error_field(ds, truth, np.random.default_rng(4)), path)
    out = tmp_path / "r.json"
    assert main(["calibrate", str(path), "--split-check", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert ("split check (two halves of the captures, each solved alone; each half predicting the other's board "
            "poses; chi2 of the errors):") in text
    assert "DISAGREE" in text and "warning: the halves of the workspace disagree" in text
    d = json.loads(out.read_text())
    assert [t["split"] for t in d["split_check"]["tests"]] == ["base x", "base y", "base z", "interleaved"]
    assert any("halves of the workspace disagree" in w for w in d["warnings"])


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
def test_tabb_halves_disagree_and_the_interleaved_control_agrees():
    import warnings

    from rwhe.datasets import public
    from rwhe.estimation.batch import SolveOptions
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = public.load_tabb(SHARED_DATASETS / "tabb_ds1", source="poses")
    # the independent model's sigmas, which the split check finds optimistic here (auto's field: its halves'
    # fields cannot be solved on Tabb's board poses, docs/benchmarks.md)
    rep = split_check(ds, SolveOptions(estimate_noise=True, robot_errors="independent"))
    by = {t.name: t for t in rep.tests}
    assert not by["base y"].consistent and by["interleaved"].consistent, rep.format()


def test_scara_leaves_out_its_held_component_and_motion_pairs_compare_x_alone():
    from rwhe.estimation.motion_pairs import as_motion_pairs
    ds, _ = simulate("scara_eye_in_hand", n_captures=30, seed=1)
    rep = split_check(ds)                     # its held component: nothing to predict from, nothing to test
    assert len(rep.tests) == 4 and all(t.kind == "prediction" and t.dof == 180 for t in rep.tests)
    assert rep.warning() == "", rep.format()
    assert all(abs(t.limit - chi2_threshold(180)) < 1e-12 for t in rep.tests)
    ds, _ = simulate("eye_in_hand", n_captures=30, seed=1)
    rep = split_check(as_motion_pairs(ds))
    assert all(t.components == tuple(f"T_tool_camera.{c}" for c in ("rx", "ry", "rz", "tx", "ty", "tz"))
               for t in rep.tests)
    assert rep.warning() == ""
