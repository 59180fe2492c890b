"""The incremental Session: agreement with the batch solve, status before the
unknowns are determined, ISAM2 bookkeeping, and the next best pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rwhe
from rwhe.datasets.synthetic import default_board, hemisphere_plan, one_axis_views, simulate
from rwhe.errors import DegenerateError, InputError
from rwhe.estimation.session import Session, calibrate_incremental, parse_stop_at
from rwhe.poses import se3_log
from rwhe.setups import invert
from support.session import guided_run, random_views
from support.shared_data import SHARED_DATASETS, SKIP_REASON

FINISH_REL = 1e-6       # finish() vs batch: relative translation difference, and rotation (rad)
BEFORE_SIGMA = 0.1      # before finish(): every component within this many batch sigmas


def _replay(ds, **kw):
    s = Session.from_dataset_header(ds, **kw)
    statuses = [s.add_capture(c.tool_pose, corners=c.corners,
                              board_pose=c.board_pose if c.corners is None else None, name=c.name)
                for c in ds.captures]
    return s, statuses


def _deviation(batch, X, Z):
    """(max |component| in batch sigmas, max relative translation diff, max rotation diff rad)."""
    d = np.r_[se3_log(invert(batch.X) @ X), se3_log(invert(batch.Z) @ Z)]
    sig = np.sqrt(np.diag(batch.covariance))
    free = sig > 1e-6                              # held components (SCARA gauge) have sigma ~1e-7
    rel_t = max(np.linalg.norm(X[:3, 3] - batch.X[:3, 3]) / np.linalg.norm(batch.X[:3, 3]),
                np.linalg.norm(Z[:3, 3] - batch.Z[:3, 3]) / np.linalg.norm(batch.Z[:3, 3]))
    rot = max(np.linalg.norm(d[:3]), np.linalg.norm(d[6:9]))
    return float(np.max(np.abs(d[free]) / sig[free])), float(rel_t), float(rot)


def _check_agreement(ds):
    batch = rwhe.solve(ds, robot_errors="independent")          # the session's robot model
    s, statuses = _replay(ds)
    before, _, _ = _deviation(batch, statuses[-1].X, statuses[-1].Z)
    assert before < BEFORE_SIGMA
    res = s.finish()
    _, rel_t, rot = _deviation(batch, res.X, res.Z)
    assert rel_t < FINISH_REL and rot < FINISH_REL
    np.testing.assert_allclose(res.covariance, batch.covariance, rtol=1e-4,
                               atol=1e-6 * np.max(np.abs(batch.covariance)))
    if batch.errors.reprojection_rms_px is not None:
        assert res.errors.reprojection_rms_px == pytest.approx(batch.errors.reprojection_rms_px, rel=1e-6)
    return s, statuses, res


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand", "scara_eye_in_hand", "scara_eye_to_hand"])
def test_replay_agrees_with_batch_synthetic(setup):
    ds, _ = simulate(setup, seed=3)
    s, statuses, res = _check_agreement(ds)
    assert statuses[2].determined and not statuses[1].determined      # starts at the third capture
    assert res.extra["incremental"]["determined_at_capture"] == 3


def test_replay_board_poses_agrees_with_batch():
    ds, _ = simulate("eye_in_hand", seed=4, observe="board_pose")
    _check_agreement(ds)


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
@pytest.mark.parametrize("key", ["tabb_corners", "kuka1_corners"])
def test_replay_agrees_with_batch_real(key):
    from rwhe.datasets import public
    ds = (public.load_tabb(SHARED_DATASETS / "tabb_ds1", source="corners") if key == "tabb_corners"
          else public.load_kuka(SHARED_DATASETS / "rwhe_calib_kuka_1", source="corners"))
    _, statuses, _ = _check_agreement(ds)
    k = [st.determined for st in statuses].index(True)
    assert not any(st.determined for st in statuses[:k]) and all(st.determined for st in statuses[k:])


def test_one_axis_captures_say_so_and_start_on_the_first_second_axis():
    board = default_board()
    views = np.concatenate([one_axis_views(board, 5, rng=np.random.default_rng(5)),
                            hemisphere_plan(board.center, 0.45)[[0, 9, 17]]])
    ds, _ = simulate("eye_in_hand", views=views, seed=5)
    assert len(ds) == 8
    _, statuses = _replay(ds)
    for st in statuses[:5]:
        assert not st.determined and st.X is None and st.covariance is None
    for st in statuses[2:5]:
        assert "share one axis" in st.missing and "add captures that rotate about a second axis" in st.missing
        assert st.undetermined and any(u.startswith("T_tool_camera.t") for u in st.undetermined)
    assert statuses[5].determined and not statuses[5].undetermined     # the first capture with a second axis
    assert statuses[5].covariance.shape == (12, 12) and statuses[-1].determined


def test_only_new_factors_reach_isam_and_pending_is_cleared():
    ds, _ = simulate("eye_in_hand", n_captures=8, seed=6)
    s = Session.from_dataset_header(ds)
    for n, c in enumerate(ds.captures, 1):
        s.add_capture(c.tool_pose, corners=c.corners)
        if s.determined:
            assert s._pending.size() == 0 and s._pending_values.size() == 0
            assert s._isam.getFactorsUnsafe().size() == 2 * n          # robot prior + reprojection per capture
        else:
            assert s._pending.size() == 2 * n


def test_failed_detection_adds_nothing():
    ds, _ = simulate("eye_in_hand", n_captures=5, seed=7)
    s = Session.from_dataset_header(ds)
    for c in ds.captures[:4]:
        s.add_capture(c.tool_pose, corners=c.corners)
    st = s.add_capture(ds.captures[4].tool_pose, image=np.full((960, 1280), 128, np.uint8), name="blank")
    assert not st.accepted and st.n_captures == 4 and st.message == "capture blank: image skipped: board not found"
    assert st.determined and st.X is not None and len(s.captures) == 4


def test_bad_capture_input_names_capture_and_field():
    ds, _ = simulate("eye_in_hand", n_captures=3, seed=8)
    s = Session.from_dataset_header(ds)
    c = ds.captures[0]
    with pytest.raises(InputError, match=r"give exactly one of image, corners, board_pose \(got corners, board_pose\)"):
        s.add_capture(c.tool_pose, corners=c.corners, board_pose=np.eye(4))
    with pytest.raises(InputError) as e:
        s.add_capture(np.eye(3), corners=c.corners)
    assert (e.value.capture, e.value.field) == (0, "tool_pose")
    with pytest.raises(DegenerateError, match="do not determine the unknowns yet"):
        s.finish()


def test_stop_at_parsing_and_done():
    assert parse_stop_at("0.2mm,0.05deg") == pytest.approx((2e-4, math.radians(0.05)))
    assert parse_stop_at("0.1mrad, 50um") == pytest.approx((5e-5, 1e-4))
    with pytest.raises(InputError, match="expected TRANSLATION,ROTATION such as 0.2mm,0.05deg, got '0.2mm'"):
        parse_stop_at("0.2mm")
    ds, _ = simulate("eye_in_hand", n_captures=10, seed=9)
    _, statuses = _replay(ds, stop_at="0.1mm,0.02deg")
    t, r = statuses[-1].worst_sigmas
    done = [st.done for st in statuses]
    assert done[-1] == (t <= 1e-4 and r <= math.radians(0.02))
    _, loose = _replay(ds, stop_at="1m,10deg")
    assert [st.done for st in loose] == [st.determined for st in loose]


def test_calibrate_incremental_equals_batch():
    ds, _ = simulate("eye_to_hand", n_captures=12, seed=10)
    seen = []
    res = calibrate_incremental(ds, rwhe.SolveOptions(), on_status=seen.append)
    batch = rwhe.solve(ds)
    _, rel_t, rot = _deviation(batch, res.X, res.Z)
    assert len(seen) == 12 and rel_t < FINISH_REL and rot < FINISH_REL
    with pytest.raises(InputError, match="--incremental solves the stochastic model"):
        calibrate_incremental(ds, rwhe.SolveOptions(estimate_noise=True))
    # the session's robot model is the independent one: auto is that model, the field is refused by name
    auto = calibrate_incremental(ds, rwhe.SolveOptions(robot_errors="auto"))
    assert np.array_equal(auto.X, res.X) and "robot_errors" not in auto.extra
    with pytest.raises(InputError) as e:
        calibrate_incremental(ds, rwhe.SolveOptions(robot_errors="correlated"))
    assert e.value.field == "robot_errors" and "robot_errors 'correlated' is not available" in str(e.value)


# -- next best pose ----------------------------------------------------------------------

def test_suggest_skips_out_of_view_and_ranks_by_logdet():
    ds, truth = simulate("eye_in_hand", n_captures=6, seed=11)
    s, _ = _replay(ds)
    rng = np.random.default_rng(11)
    views = random_views(ds.board, 20, rng)
    away = views[0].copy()
    away[:3, :3] = away[:3, :3] @ np.diag([1.0, -1.0, -1.0])   # camera turned away from the board
    cands = truth.Z @ np.concatenate([away[None], views]) @ invert(truth.X)
    ranked = s.suggest(cands)
    assert 0 not in [r.index for r in ranked] and len(ranked) >= 15
    lds = [r.logdet for r in ranked]
    assert lds == sorted(lds) and all(r.gain > 0 for r in ranked)
    # the prediction is what adding that capture (noise-free) really gives
    best = ranked[0]
    ds1, _ = simulate("eye_in_hand", views=views[[best.index - 1]], X=truth.X, Z=truth.Z, noise_free=True,
                      noise=ds.noise)
    st = s.add_capture(ds1.captures[0].tool_pose, corners=ds1.captures[0].corners)
    assert -np.linalg.slogdet(np.linalg.inv(st.covariance))[1] == pytest.approx(best.logdet, abs=0.05)


def test_guided_capture_beats_the_hemisphere_plan_quick():
    n, n_plan = guided_run(seed=0)
    assert n <= 0.6 * n_plan


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
def test_symmetric_board_images_are_relabelled_capture_by_capture():
    """koide calib_b: OpenCV flips the 180-degree symmetric board's order in some views; the Session
    relabels each new view against the settled ones and ends where the batch solve does."""
    import warnings

    from rwhe.datasets.public import load_koide

    folder = SHARED_DATASETS / "koide3_st_handeye_graph_pr8"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = load_koide(folder, session="calib_b", detect=False)
        batch = rwhe.solve(load_koide(folder, session="calib_b"), robot_errors="independent")   # the session's
        s = Session(raw.setup, raw.camera, raw.board, raw.noise)
        for c in raw.captures:
            s.add_capture(c.tool_pose, image=c.image, name=c.name)
        res = s.finish()
    assert res.errors.reprojection_rms_px == pytest.approx(batch.errors.reprojection_rms_px, rel=1e-6)
    assert np.abs(res.X - batch.X).max() < 1e-6


def test_finish_names_the_same_outliers_as_the_batch_solve():
    """Gross robot errors in 2 of 20 captures: the plain fit smears them onto good captures, the
    robust fit separates them; finish() names the same set as rwhe.solve."""
    from rwhe import Noise, solve
    from rwhe.estimation.session import calibrate_incremental
    noise = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    for seed in (0, 1):
        ds, truth = simulate("eye_in_hand", n_captures=20, seed=seed, noise=noise, outlier_fraction=0.1)
        injected = {ds.captures[i].name for i in truth.outliers}
        batch = solve(ds)
        inc = calibrate_incremental(ds)
        assert {n for n, _ in batch.outliers} == injected
        assert {n for n, _ in inc.outliers} == injected
        assert [c.outlier for c in inc.captures] == [c.outlier for c in batch.captures]
