"""Outlier captures: gross robot errors in 10 % of the captures, a bad board pose, a capture whose
corner order is reversed are named, dropped (the default), and the rest solved.
Quick versions of bench/outliers.py's regimes (50 trials there)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rwhe import Noise, solve
from rwhe.cli import main
from rwhe.datasets.synthetic import simulate
from rwhe.estimation.batch import Problem, SolveOptions, flag_outliers
from rwhe.estimation.session import Session, SessionOptions, calibrate_incremental
from rwhe.poses import se3_log
from rwhe.setups import invert
from support import crb
from support import outliers as bench

NOISE = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drop_finds_exactly_the_injected_outliers(setup, seed):
    ds, truth = simulate(setup, n_captures=20, seed=seed, noise=NOISE, outlier_fraction=0.1)
    injected = {ds.captures[i].name for i in truth.outliers}
    flagged = solve(ds, outliers="flag")                  # flag: named, the estimate keeps them
    assert {n for n, _ in flagged.outliers} == injected
    assert all("robot pose inconsistent" in why for _, why in flagged.outliers)
    assert all(c.outlier == (c.name in injected) for c in flagged.captures)
    assert len(flagged.captures) == len(ds)
    dropped = solve(ds, outliers="drop")
    assert {n for n, _ in dropped.outliers} == injected
    assert all(why.startswith("dropped: ") for _, why in dropped.outliers)
    assert len(dropped.captures) == len(ds) - len(injected)
    e = se3_log(invert(truth.X) @ dropped.X)
    assert np.degrees(np.linalg.norm(e[:3])) < 0.1 and np.linalg.norm(e[3:]) < 1e-3
    default = solve(ds)                                   # the default is drop
    assert default.outliers == dropped.outliers and np.abs(default.X - dropped.X).max() < 1e-9


def test_clean_data_flags_nothing():
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=5, noise=NOISE)
    assert solve(ds).outliers == ()


@pytest.mark.parametrize("mode", ["flag", "drop"])
def test_a_noise_model_five_times_too_tight_is_not_an_outlier_problem(mode):
    """Robot errors 0.25 deg / 1 mm under a 0.05 deg / 0.2 mm prior: most captures exceed 6 sigma.
    Flagging (or dropping) most of the data would be wrong: one warning names the noise model
    instead, no capture is marked, and with the noise estimated the warning goes away."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3, noise=true)
    ds = ds.replace(noise=NOISE)
    r = solve(ds, outliers=mode)
    assert r.outliers == () and not any(c.outlier for c in r.captures) and len(r.captures) == 20
    w = [w for w in r.warnings if "disagree with the noise model" in w]
    assert len(w) == 1 and w[0].split(" of ")[1].startswith("20 captures disagree with the noise model by more "
                                                               "than 6 sigma: too many to be outliers")
    assert int(w[0].split(" of ")[0]) > 6
    assert "--estimate-noise" in w[0]
    assert not any(w.startswith("capture ") for w in r.warnings)
    est = solve(ds, outliers=mode, estimate_noise=True)
    assert not any("disagree with the noise model" in w for w in est.warnings)
    assert est.outliers == ()


def test_outliers_found_with_the_noise_estimated_from_a_prior_too_tight():
    """The injected outliers are named (flag) and dropped (drop) when the prior is 5x too tight
    and the noise is estimated: the robust fit judges by the estimated noise, not the prior."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1, noise=true, outlier_fraction=0.1)
    ds = ds.replace(noise=NOISE)
    injected = {ds.captures[i].name for i in truth.outliers}
    flagged = solve(ds, outliers="flag", estimate_noise=True)
    assert {n for n, _ in flagged.outliers} == injected
    dropped = solve(ds, outliers="drop", estimate_noise=True)
    assert {n for n, _ in dropped.outliers} == injected
    assert len(dropped.captures) == 18


def nees12(truth, res) -> float:
    e = crb.estimation_error(truth.X, truth.Z, res.X, res.Z)
    return float(e @ np.linalg.solve(res.covariance, e)) / 12


@pytest.mark.parametrize("seed", [0, 1])
def test_the_default_result_leaves_out_what_it_names(seed):
    """Issue 12.1: the default (formerly flag) named the gross outliers at hundreds of sigma and
    kept them: X off by 4-8 mm with 0.15 mm sigmas, NEES/12 in the hundreds. The default now drops
    them; its sigmas fit its error (chi-square(12)/12 < 3 has p > 0.999)."""
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=seed, noise=NOISE, outlier_fraction=0.1)
    res = solve(ds)
    assert SolveOptions().outliers == "drop" and SessionOptions().outliers == "drop"
    assert len(res.captures) == 18 and {n for n, _ in res.outliers} == {ds.captures[i].name for i in truth.outliers}
    assert nees12(truth, res) < 3.0
    assert np.linalg.norm(res.X[:3, 3] - truth.X[:3, 3]) < 1e-3


def test_flag_mode_says_first_that_the_estimate_includes_the_outliers():
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=0, noise=NOISE, outlier_fraction=0.1)
    names = sorted(ds.captures[i].name for i in truth.outliers)
    # (the independent model: auto's field takes up much of the outliers' error, X 5.6 mm off but NEES/12 0.8)
    res = solve(ds, outliers="flag", robot_errors="independent")
    assert len(res.captures) == 20 and nees12(truth, res) > 100        # contaminated, as it says:
    assert res.warnings[0] == (
        f"the estimate and its covariance INCLUDE the 2 capture(s) named as outliers ({', '.join(names)}): the "
        "estimate may be biased and its sigmas do not account for that; solve with outliers='drop' "
        "(--outliers drop, the default) to leave them out")


def test_the_cli_default_drops(tmp_path, capsys):
    import json
    data, out = tmp_path / "d.yaml", tmp_path / "r.json"
    assert main(["simulate", "--captures", "20", "--seed", "0", "--outliers", "0.1", "--out", str(data)]) == 0
    assert main(["calibrate", str(data), "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert len(r["outliers"]) == 2 and all(o["reason"].startswith("dropped: ") for o in r["outliers"])
    assert len(r["captures"]) == 18
    assert main(["calibrate", str(data), "--outliers", "flag", "--out", str(out)]) == 0
    assert len(json.loads(out.read_text())["captures"]) == 20
    cap = capsys.readouterr()
    assert "INCLUDE the 2 capture(s) named as outliers" in cap.out + cap.err


@pytest.mark.parametrize("shift", ["z negated", "5 cm"])
def test_the_flag_test_whitens_the_board_pose_residual(shift):
    """Issue 12.2: the stochastic test looked only at the robot prior and the corners, so a bad
    board pose (a 3D sensor's) was never named. At the truth, one board pose off by 5 cm (50 sigma
    of its 1 mm) or with z negated is named by its own whitened residual; the others are not."""
    ds, truth = simulate("eye_in_hand", n_captures=25, seed=4, noise=NOISE, observe="board_pose")
    A = ds.captures[7].board_pose.copy()
    if shift == "z negated":
        A[2, 3] = -A[2, 3]
    else:
        A[:3, 3] += [0.03, 0.04, 0.0]
    caps = list(ds.captures)
    caps[7] = replace(caps[7], board_pose=A)
    ds = ds.replace(captures=tuple(caps))
    pb = Problem(ds, SolveOptions(), [], None, np.stack([c.board_pose for c in ds.captures]), [], "")
    out = flag_outliers(pb, truth.X, truth.Z, truth.tool_poses)
    assert [i for i, _ in out] == [7]
    assert out[0][1].startswith("board pose inconsistent with the rest (")
    mm = float(out[0][1].split(" deg, ")[1].split(" mm")[0])
    assert mm == pytest.approx(50.0 if shift == "5 cm" else 2e3 * abs(A[2, 3]), rel=0.05)


@pytest.mark.parametrize("method", ["stochastic", "nonlinear"])
@pytest.mark.parametrize("regime", ["board pose z negated", "board pose shifted 5 cm"])
def test_a_bad_board_pose_is_dropped(regime, method):
    """Issue 12.2: one of 25 board poses with z negated gave X 50-130 mm off with 0.45 mm sigmas,
    no warning, with drop too; a 5 cm shift biased X by millimetres silently."""
    for seed in (0, 1):
        ds, truth, injected, _ = bench.contaminated(regime, "eye_in_hand", seed)
        res = solve(ds, method)
        assert [n for n, _ in res.outliers] == [ds.captures[injected[0]].name]
        assert len(res.captures) == 24
        assert nees12(truth, res) < 3.0


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_a_capture_with_its_corner_order_reversed_is_dropped(setup):
    """Issue 12.3: one capture's corners listed in reverse order made every capture disagree (the
    noise-model warning, nothing flagged, drop no help). The robust fit's capture kernel stops it
    pulling the fit, the capture is named by its corners, and the default drops it."""
    for seed in (0, 1):
        ds, truth, injected, _ = bench.contaminated("corner order reversed", setup, seed)
        res = solve(ds)
        assert [n for n, _ in res.outliers] == [ds.captures[injected[0]].name]
        assert res.outliers[0][1].startswith("dropped: board detection inconsistent (corner RMS ")
        assert not any("disagree with the noise model" in w for w in res.warnings)
        assert nees12(truth, res) < 3.0


def test_the_capture_kernel_leaves_good_captures_their_full_weight():
    from rwhe.estimation.batch import capture_kernel, corner_chi2_limit
    for corners in (4, 20, 88):
        n = 2 * corners
        k = capture_kernel(n, 6.0)
        tau = math.sqrt(corner_chi2_limit(n, 6.0))
        assert k.weight(math.sqrt(n + 5 * math.sqrt(2 * n))) == 1.0 and k.weight(tau * (1 - 1e-9)) == 1.0
        assert k.weight(10 * tau) == pytest.approx(0.01)
        assert k.loss(tau) == pytest.approx(0.5 * tau * tau)


def test_flag_and_drop_name_the_same_captures():
    """Issue 12.7: three moderate robot errors (0.1-0.3 deg, 1-3 mm) smeared by the plain fit
    below 6 sigma: flag (robust test only when the plain fit had suspects) named none, drop
    (robust test always) named all three. One decision now serves both modes."""
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=2, noise=NOISE, outlier_fraction=0.15,
                         outlier_rotation_deg=(0.1, 0.3), outlier_translation_m=(0.001, 0.003))
    injected = {ds.captures[i].name for i in truth.outliers}
    flagged = {n for n, _ in solve(ds, outliers="flag").outliers}
    dropped = {n for n, _ in solve(ds, outliers="drop").outliers}
    assert flagged == dropped == injected


def test_session_finish_applies_the_same_default_as_the_batch_solve():
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1, noise=NOISE, outlier_fraction=0.1)
    batch, inc = solve(ds), calibrate_incremental(ds)
    assert len(inc.captures) == len(batch.captures) == 18
    assert inc.outliers == batch.outliers and np.abs(inc.X - batch.X).max() < 1e-6
    flag = calibrate_incremental(ds, SolveOptions(outliers="flag"))
    assert len(flag.captures) == 20 and flag.warnings[0].startswith("the estimate and its covariance INCLUDE")
    assert flag.outliers == solve(ds, outliers="flag").outliers
    session = Session.from_dataset_header(ds)             # Session's own default, without the replay helper
    for c in ds.captures:
        session.add_capture(c.tool_pose, corners=c.corners, name=c.name)
    res = session.finish()
    assert len(res.captures) == 18 and res.outliers == batch.outliers
    assert np.abs(res.X - batch.X).max() < 1e-6


@pytest.mark.parametrize("regime", bench.REGIMES)
def test_bench_regimes_quick(regime):
    """A few seeds of each bench regime under the default options: the named set is the injected
    one, every block within 2x its clean-data bound (1.5x over 50 trials in the bench; a few trials
    scatter more), and NEES within the 99 % interval of the trials' mean."""
    rows = [bench.trial((s, k, regime)) for s in bench.SETUPS for k in (0, 1)]
    for s in bench.summarise(rows).values():
        assert s["exact"] == 1.0
        assert max(s["ratios"]) < 2.0
        lo, hi = bench.nees_range(s["n"])
        assert lo <= s["nees"] <= hi


@pytest.mark.slow
@pytest.mark.parametrize("regime", bench.REGIMES)
def test_bench_regimes(regime):
    """20 seeds per setup. With the noise estimated (prior 5x too tight) the sigmas come out about
    10 % small: NEES/12 measured 1.24 (50 trials) and 1.28 (these 20) eye-to-hand, so its upper
    limit here is 1.35, a known shortfall (not yet explained), not the honest-covariance range."""
    rows = [bench.trial((s, k, regime)) for s in bench.SETUPS for k in range(20)]
    for s in bench.summarise(rows).values():
        assert s["exact"] >= 0.95 and max(s["ratios"]) <= 1.5
        lo, hi = bench.nees_range(s["n"])
        assert lo <= s["nees"] <= (1.35 if regime == "prior 5x too tight" else hi)


def test_a_recording_of_a_dropped_result_shows_the_kept_captures(tmp_path):
    """With drop the default, ``--rrd`` records a result with fewer captures than the dataset:
    each step must show its own capture (it paired capture i of the dataset with capture i of
    the result, so the dropped captures were shown and the last ones lost)."""
    rr = pytest.importorskip("rerun")
    from rwhe.viz import record_result
    ds, truth = simulate("eye_in_hand", n_captures=12, seed=0, noise=NOISE, outlier_fraction=0.1)
    res = solve(ds)
    assert len(res.captures) == 11
    record_result(res, ds, tmp_path / "r.rrd")
    tools = {ch.entity_path.rsplit("/", 1)[1] for ch in rr.chunk.RrdReader(str(tmp_path / "r.rrd")).stream()
             if ch.entity_path.startswith("/world/base/tools/")}
    assert tools == {c.name for c in res.captures}


def test_compare_scores_a_result_that_dropped_captures():
    """rwhe compare's graph rows drop outliers now (the default): their own reprojection RMS is
    over the kept captures with their corrected poses (it indexed the corrected poses by the
    dataset's capture numbers: IndexError)."""
    from rwhe.checks.compare import compare
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=0, noise=NOISE, outlier_fraction=0.1)
    row = next(r for r in compare(ds, methods=["stochastic"]).rows if r.name == "stochastic")
    assert row.reprojection_rms_px_own == pytest.approx(solve(ds).errors.reprojection_rms_px, rel=1e-6)


def test_a_systematic_error_is_kept_and_a_gross_reading_inside_it_dropped():
    """Readings that fail the independent-noise model as their neighbours' do are a kinematic error,
    not outliers: kept, with one warning naming them (dropping them made Tabb's held-out prediction
    worse). A gross error in one reading inside the same field (4 deg, 3.7 cm) is still dropped."""
    from dataclasses import replace as dc_replace

    from rwhe.datasets.synthetic import with_error_field
    from rwhe.poses import se3_exp

    ds, truth = simulate("eye_in_hand", n_captures=40, seed=1)
    field = with_error_field(ds, truth, np.random.default_rng(1))
    caps = list(field.captures)
    kick = se3_exp(np.r_[np.radians([4, -3, 2]), 0.02, -0.03, 0.01])
    caps[5] = dc_replace(caps[5], tool_pose=caps[5].tool_pose @ kick)
    r = solve(field.replace(captures=tuple(caps)))
    assert [n for n, _ in r.outliers] == [caps[5].name] and len(r.captures) == 39
    kept = [w for w in r.warnings if "disagree with the noise model as their neighbours' do" in w]
    assert len(kept) == 1 and kept[0].startswith("8 robot reading(s)") and "not outliers, so they are kept" in kept[0]
    assert not any(w.startswith(f"capture {c.name} dropped") for c in caps if c is not caps[5] for w in r.warnings)
    same = solve(field.replace(captures=tuple(caps)), outliers="flag")
    assert [n for n, _ in same.outliers] == [caps[5].name]


def test_the_result_records_the_outlier_option_it_was_solved_with():
    """The inner solves run without the test; the result must still say drop or flag (review of 12.1)."""
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=1, noise=NOISE, outlier_fraction=0.1)
    assert solve(ds).options["outliers"] == "drop"
    assert solve(ds, outliers="flag").options["outliers"] == "flag"
    assert calibrate_incremental(ds).options["outliers"] == "drop"


def test_incremental_keeps_what_the_outlier_test_says_of_the_whole_set():
    """A prior five times too tight: the batch result warns that the noise model does not fit; the
    incremental replay (which drops through the batch test) must say it too, not swallow it."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3, noise=true)
    ds = ds.replace(noise=NOISE)
    batch = [w for w in solve(ds).warnings if "disagree with the noise model" in w]
    inc = [w for w in calibrate_incremental(ds).warnings if "disagree with the noise model" in w]
    assert len(batch) == 1 and inc == batch


def test_linear_says_when_its_sigmas_are_the_nonlinear_models():
    ds, _ = simulate("eye_in_hand", n_captures=8, seed=2, noise=NOISE)
    held = solve(ds, method="linear", fix={"T_tool_camera.tz": None})
    assert any("not of the closed form itself (held components)" in w for w in held.warnings)
    assert not any("not of the closed form itself" in w for w in solve(ds, method="linear").warnings)


def test_the_drop_reuses_the_noise_estimates_fit_of_the_kept_captures(monkeypatch):
    """With ``estimate_noise`` the outlier test already solves the captures without its suspects;
    when those are the ones dropped, that result is the answer: one full fit fewer (issue 16), and
    exactly the numbers of solving the kept captures again."""
    import rwhe.estimation.fit as fit_module

    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1, noise=NOISE, outlier_fraction=0.1)
    fits = []
    real = fit_module.solve_stochastic
    monkeypatch.setattr(fit_module, "solve_stochastic",
                        lambda pb, **kw: fits.append(len(pb.dataset.captures)) or real(pb, **kw))
    res = solve(ds, estimate_noise=True)
    dropped = {i for i, c in enumerate(ds.captures) if c.name in {n for n, _ in res.outliers}}
    assert dropped == set(truth.outliers) and dropped
    assert fits == [20, 20 - len(dropped)]        # all captures, then the clean ones: no third fit
    kept = ds.replace(captures=tuple(c for i, c in enumerate(ds.captures) if i not in dropped))
    again = solve(kept, estimate_noise=True, outliers=None)
    assert np.array_equal(res.X, again.X) and np.array_equal(res.Z, again.Z)
    assert np.array_equal(res.covariance, again.covariance)
    assert res.noise_estimated == again.noise_estimated


def test_the_robust_fit_starts_from_the_plain_fit_the_result_reuses(monkeypatch):
    """Without estimate_noise too, the outlier test fits plainly first and the robust fit starts from its
    X and Z (fewer iterations than from the closed form); with nothing named that plain fit is the
    result, made once."""
    import rwhe.estimation.outliers as O

    ds, _ = simulate("eye_in_hand", n_captures=15, seed=4)
    monkeypatch.setattr(O, "SCREEN", False)     # the robust fit runs (clean data: the deletion screen would skip it)
    starts, plain_fits = [], []
    real_flags, real_fit = O.robust_flags, O.fit
    monkeypatch.setattr(O, "robust_flags", lambda pb, shared=None, start=None, **kw: starts.append(start)
                        or real_flags(pb, shared, start, **kw))
    monkeypatch.setattr(O, "fit", lambda pb, **kw: plain_fits.append(pb) or real_fit(pb, **kw))
    res = solve(ds)
    assert res.outliers == () and len(plain_fits) == 1 and len(starts) == 1
    assert starts[0] is not None and np.array_equal(starts[0].X, res.X) and np.array_equal(starts[0].Z, res.Z)
    assert np.array_equal(solve(ds, outliers=None).X, res.X)
