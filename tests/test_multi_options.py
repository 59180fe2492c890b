"""The single-camera solve options on several cameras (issue 18): each method, the robust loss,
the noise estimate, held components and the outlier test.  A one-camera rig must give the
single-camera solver's answer for every option (the same model); with two cameras the options
must do what they say against the truth; what several cameras cannot do is refused by name."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from rwhe.cli import main
from rwhe.datasets.multi import write_multi_dataset
from rwhe.datasets.synthetic_multi import stereo_rig
from rwhe.errors import InputError
from rwhe.estimation.batch import solve
from rwhe.estimation.multi import LINEAR_COVARIANCE, solve_multi
from rwhe.estimation.options import SolveOptions
from rwhe.geometry import inverse, make_transform, se3_log, so3_exp
from rwhe.problem import Corners, Noise
from rwhe.result import load_result
from rwhe.rig import MultiCapture, MultiDataset, Observation
from support import crb_multi


def one_camera(seed: int, n: int = 12, **kw):
    """A one-camera rig (left of a stereo rig) and the same data as a single-camera dataset."""
    ds, truth = stereo_rig(seed, n_captures=n, **kw)
    one = MultiDataset(cameras=(ds.camera("left"),), boards=ds.boards, captures=tuple(
        MultiCapture(c.tool_pose, tuple(o for o in c.observations if o.camera == "left"), c.name)
        for c in ds.captures), noise=ds.noise)
    return one, one.pair_dataset("left", "b0"), truth


def same_poses(single, multi, tol=1e-7):
    for a, b in ((single.X, multi.poses["T_tool_left"]), (single.Z, multi.poses["T_base_b0"])):
        assert np.abs(se3_log(inverse(a) @ b)).max() < tol


def errors(truth, res) -> np.ndarray:
    return crb_multi.pose_errors({k: truth.poses[k] for k in res.poses}, res.poses)


# --------------------------------------------------------------------------- one camera: the single-camera answer


@pytest.mark.parametrize("opts", [
    dict(method="linear"),
    dict(method="nonlinear"),
    dict(robust="huber"),
    dict(robust="cauchy", robust_threshold=2.0),
    dict(fix=(("T_tool_camera.tz", 0.081), ("T_base_board.rx", None))),
])
def test_a_one_camera_rig_gives_the_single_camera_answer(opts):
    one, single_ds, _ = one_camera(20)
    multi_fix = tuple((k.replace("T_tool_camera", "T_tool_left").replace("T_base_board", "T_base_b0"), v)
                      for k, v in opts.get("fix", ()))
    # several cameras have the independent robot model only: the single camera's too (auto takes a field for
    # the fixed tz's misfit, a systematic error of the chain)
    single = solve(single_ds, options=SolveOptions(outliers=None, robot_errors="independent", **opts))
    multi = solve_multi(one, options=SolveOptions(outliers=None, **{**opts, "fix": multi_fix}))
    same_poses(single, multi)
    assert multi.method == opts.get("method", "stochastic")
    if opts.get("method") != "linear":               # the single linear covariance is the propagated closed form
        assert np.allclose(multi.covariance, single.covariance, rtol=1e-4, atol=1e-14)
    if "fix" in opts:
        assert multi.fixed == ("T_tool_left.tz", "T_base_b0.rx")
        assert abs(multi.poses["T_tool_left"][2, 3] - 0.081) < 1e-9


def test_a_one_camera_rig_estimates_the_single_camera_noise():
    one, single_ds, _ = one_camera(21, n=15)
    wrong = Noise(robot_rotation_rad=math.radians(0.3), robot_translation_m=0.001, pixel_px=1.5)
    single = solve(single_ds.replace(noise=wrong), options=SolveOptions(outliers=None, estimate_noise=True))
    multi = solve_multi(one.replace(noise=wrong), options=SolveOptions(outliers=None, estimate_noise=True))
    same_poses(single, multi, 1e-6)
    for k in ("robot_rotation_deg", "robot_translation_m", "pixel_px", "rounds"):
        assert multi.noise_estimated[k] == pytest.approx(single.noise_estimated[k], rel=1e-4), k


def test_a_one_camera_rig_drops_the_single_camera_outlier():
    one, single_ds, _ = one_camera(22, n=14)
    bad = make_transform(so3_exp([0.0, 0.0, math.radians(3.0)]), [0.01, 0.0, 0.0])
    caps = list(one.captures)
    caps[5] = replace(caps[5], tool_pose=caps[5].tool_pose @ bad)
    one = one.replace(captures=tuple(caps))
    single = solve(one.pair_dataset("left", "b0"), options=SolveOptions())
    multi = solve_multi(one, options=SolveOptions())
    assert [o.name for o in single.outliers] == [o.name for o in multi.outliers] == ["005"]
    assert multi.outliers[0].dropped and multi.outliers[0].codes == single.outliers[0].codes
    same_poses(single, multi, 1e-7)


# --------------------------------------------------------------------------- two cameras against the truth


def test_linear_is_the_closed_form_start_and_says_so():
    ds, truth = stereo_rig(23, n_captures=10, noise_free=True)
    res = solve_multi(ds, options=SolveOptions(method="linear", outliers=None))
    assert res.method == "linear"
    for k, T in res.poses.items():
        assert np.array_equal(T, res.start_poses[k])
    assert np.abs(errors(truth, res)).max() < 1e-8
    assert LINEAR_COVARIANCE in [n.code for n in res.notes]
    assert res.covariance is not None and res.relative[0].covariance is not None


def test_nonlinear_holds_the_robot_at_its_readings():
    ds, truth = stereo_rig(24)
    res = solve_multi(ds, options=SolveOptions(method="nonlinear", outliers=None))
    assert all(np.array_equal(c.T_base_tool_corrected, d.tool_pose) for c, d in zip(res.captures, ds.captures))
    e = errors(truth, res)
    assert e @ np.linalg.solve(res.covariance, e) < 60           # chi2(18): 99.9 % below 42
    exact = solve_multi(stereo_rig(24, noise_free=True)[0], options=SolveOptions(method="nonlinear", outliers=None))
    assert np.abs(errors(truth, exact)).max() < 1e-8


def test_robust_loss_resists_bad_corners_of_one_camera():
    ds, truth = stereo_rig(25)
    caps = list(ds.captures)
    for i in (3, 8):                       # half the right camera's corners 25 px off in two captures
        obs = list(caps[i].observations)
        k = next(j for j, o in enumerate(obs) if o.camera == "right")
        uv = obs[k].corners.uv.copy()
        uv[::2] += 25.0
        obs[k] = Observation("right", "b0", corners=Corners(obs[k].corners.ids, uv))
        caps[i] = replace(caps[i], observations=tuple(obs))
    bad = ds.replace(captures=tuple(caps))
    plain = solve_multi(bad, options=SolveOptions(outliers=None))
    robust = solve_multi(bad, options=SolveOptions(outliers=None, robust="cauchy"))
    ep, er = errors(truth, plain), errors(truth, robust)
    assert er @ np.linalg.solve(robust.covariance, er) < 60
    assert ep @ np.linalg.solve(plain.covariance, ep) > 10 * (er @ np.linalg.solve(robust.covariance, er))


def test_estimated_noise_comes_back_from_wrong_priors():
    ds, _ = stereo_rig(26, n_captures=25)
    wrong = ds.replace(noise=Noise(robot_rotation_rad=math.radians(0.5), robot_translation_m=0.002, pixel_px=2.0))
    res = solve_multi(wrong, options=SolveOptions(outliers=None, estimate_noise=True))
    est = res.noise_estimated
    assert est["pixel_px"] == pytest.approx(0.3, rel=0.1)               # DEFAULT_NOISE of the generator
    assert est["robot_rotation_deg"] == pytest.approx(0.05, rel=0.5)
    assert est["robot_translation_m"] == pytest.approx(0.0002, rel=0.5)
    assert res.noise.pixel_px == est["pixel_px"]
    assert (f"noise estimated: robot {est['robot_rotation_deg']:.4g} deg / {1e3 * est['robot_translation_m']:.4g} mm, "
            f"pixel {est['pixel_px']:.3g} px ({est['rounds']} rounds)") in res.format()


def test_fix_holds_a_component_of_one_camera_by_either_name():
    ds, truth = stereo_rig(27)
    tz = float(truth.poses["T_tool_right"][2, 3])
    for name in ("T_tool_right.tz", "right.tz"):
        res = solve_multi(ds, options=SolveOptions(outliers=None, fix=((name, tz),)))
        assert res.fixed == ("T_tool_right.tz",)
        assert abs(res.poses["T_tool_right"][2, 3] - tz) < 1e-9
        for pose, small in (("T_tool_right", True), ("T_tool_left", False)):     # tz in the parent frame
            R = res.poses[pose][:3, :3]
            s_tz = math.sqrt((R @ res.block(pose)[3:, 3:] @ R.T)[2, 2])
            assert (s_tz < 1e-6) == small, (pose, s_tz)


def test_bad_fix_names_are_refused():
    ds, _ = stereo_rig(28, n_captures=4)
    with pytest.raises(InputError) as e:
        solve_multi(ds, options=SolveOptions(outliers=None, fix=(("middle.tz", 0.1),)))
    assert str(e.value) == ("fix: cannot fix 'middle.tz': expected POSE.COMPONENT with POSE one of T_tool_left, "
                            "T_tool_right, T_base_b0 (or a camera's or board's name) and COMPONENT one of rx, ry, "
                            "rz, tx, ty, tz")
    with pytest.raises(InputError) as e:
        solve_multi(ds, options=SolveOptions(outliers=None, fix=(("left.tz", 0.1), ("T_tool_left.tz", None))))
    assert str(e.value) == "fix: T_tool_left.tz is fixed twice"


def _corrupted(seed=29):
    ds, truth = stereo_rig(seed)
    caps = list(ds.captures)
    caps[4] = replace(caps[4], tool_pose=caps[4].tool_pose @ make_transform(so3_exp([0.05, 0.0, 0.0]), [0, 0, 0]))
    obs = list(caps[11].observations)
    k = next(j for j, o in enumerate(obs) if o.camera == "right")
    obs[k] = Observation("right", "b0", corners=Corners(obs[k].corners.ids, obs[k].corners.uv + [12.0, -9.0]))
    caps[11] = replace(caps[11], observations=tuple(obs))
    return ds.replace(captures=tuple(caps)), truth


def test_outliers_are_named_by_capture_and_view_and_dropped():
    bad, truth = _corrupted()
    res = solve_multi(bad, options=SolveOptions())                       # the default: drop
    assert [(o.name, o.codes, o.dropped) for o in res.outliers] == [("004", ("robot_pose",), True),
                                                                     ("011", ("board_detection",), True)]
    assert "right on b0: board detection inconsistent" in res.outliers[1].reason
    assert len(res.captures) == len(bad.captures) - 2
    e = errors(truth, res)
    assert e @ np.linalg.solve(res.covariance, e) < 60


def test_flagged_outliers_stay_in_and_the_result_says_so(tmp_path):
    bad, _ = _corrupted()
    res = solve_multi(bad, options=SolveOptions(outliers="flag"))
    assert [o.name for o in res.outliers] == ["004", "011"] and not res.outliers[0].dropped
    assert len(res.captures) == len(bad.captures)
    assert [c.name for c in res.captures if c.outlier] == ["004", "011"]
    assert res.notes[0].code == "outliers_included"
    res.write(tmp_path / "r.json")
    back = load_result(tmp_path / "r.json")
    assert [(o.name, o.codes) for o in back.outliers] == [(o.name, o.codes) for o in res.outliers]
    assert [c.name for c in back.captures if c.outlier] == ["004", "011"]


def test_auto_is_the_independent_model_with_several_cameras():
    ds, _ = stereo_rig(30, n_captures=6)
    auto = solve_multi(ds, options=SolveOptions(outliers=None, robot_errors="auto"))
    ind = solve_multi(ds, options=SolveOptions(outliers=None))
    assert np.array_equal(auto.poses["T_tool_left"], ind.poses["T_tool_left"])


def test_what_several_cameras_cannot_do_is_refused_by_name():
    ds, _ = stereo_rig(30, n_captures=4)
    cases = [
        (dict(robot_errors="correlated"), "robot_errors: robot_errors='correlated' is not available with several "
                                          "cameras yet (the robot error field of docs/robot-errors.md is a "
                                          "single-camera model); use independent"),
        (dict(method="linear", refine_intrinsics=True), "refine_intrinsics: refine_intrinsics needs the stochastic "
                                                        "method, not 'linear'"),
        (dict(method="nonlinear", robust="huber"), "robust: robust needs the stochastic method, not 'nonlinear'"),
        (dict(method="nonlinear", estimate_noise=True), "estimate_noise: estimate_noise needs the stochastic method, "
                                                        "not 'nonlinear'"),
        (dict(start=(("T_tool_camera", np.eye(4)),)), "start: unknown start pose 'T_tool_camera'; expected one of "
                                                      "T_tool_left, T_tool_right, T_base_b0"),
    ]
    for kw, msg in cases:
        with pytest.raises(InputError) as e:
            solve_multi(ds, options=SolveOptions(outliers=None, **kw))
        assert str(e.value) == msg


# --------------------------------------------------------------------------- the command line


def test_calibrate_takes_the_solve_options(tmp_path, capsys):
    bad, truth = _corrupted(31)
    p = tmp_path / "rig.yaml"
    write_multi_dataset(bad, p)
    out = tmp_path / "r.json"
    assert main(["calibrate", str(p), "--out", str(out), "--estimate-noise", "--robust", "huber",
                 "--fix", "T_tool_left.tz=80mm", "--no-check"]) == 0
    d = json.loads(out.read_text())
    assert [o["name"] for o in d["outliers"]] == ["004", "011"] and d["outliers"][0]["dropped"]
    assert d["fixed"] == ["T_tool_left.tz"] and abs(d["poses"]["T_tool_left"][2][3] - 0.08) < 1e-9
    assert d["options"]["robust"] == "huber" and "pixel_px" in d["noise_estimated"]
    assert main(["calibrate", str(p), "--out", str(out), "--method", "linear", "--no-check"]) == 0
    assert json.loads(out.read_text())["method"] == "linear"
    capsys.readouterr()
    for argv, msg in ((["--robot-errors", "correlated"], "--robot-errors: robot_errors='correlated' is not available"),
                      (["--method", "nonlinear", "--robust", "huber"], "--robust: robust needs the stochastic"),
                      (["--fix", "middle.tz=1mm"], "--fix: cannot fix 'middle.tz'"),
                      (["--calibrate-kinematics"], "--calibrate-kinematics: calibrate_kinematics is not available")):
        assert main(["calibrate", str(p), "--no-check"] + argv) == 2, argv
        err = capsys.readouterr().err
        assert f"rwhe: error: {p}: {msg}" in err, err


# --------------------------------------------------------------------------- rwhe check per camera


def test_check_tests_each_camera_and_names_it(tmp_path, capsys):
    import yaml

    from rwhe.datasets.multi import multi_dataset_doc
    from rwhe.datasets.synthetic_multi import mixed_rig

    ds, _ = mixed_rig(32, n_captures=12)
    good = tmp_path / "good.yaml"
    write_multi_dataset(ds, good)
    assert main(["check", str(good)]) == 0
    out = capsys.readouterr().out
    assert "== camera hand, board b0 (eye_in_hand" in out
    assert out.count("the declared conventions explain this camera's data best") == 1
    assert ("note: camera stand and board b0 both ride on the base: their views never meet the robot readings, "
            "nothing to test") in out
    ds, _ = crb_multi.scene("cell", 32, n_captures=12)
    doc = multi_dataset_doc(ds)
    for c in doc["captures"]:                               # the file holds T_tool_base: every camera says so
        c["tool_pose"] = inverse(np.asarray(c["tool_pose"])).tolist()
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    assert main(["check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert [f"== camera cam{k}, board b0 (eye_to_hand" in out for k in range(3)] == [True] * 3
    assert out.count("WARNING:") == 3                                            # one per camera
    main(["calibrate", str(bad), "--outliers", "off"])
    err = capsys.readouterr().err
    for k in range(3):
        assert f"rwhe: warning: convention check: camera cam{k}, board b0: " in err


# --------------------------------------------------------------------------- the incremental session


def test_the_session_says_what_is_missing_then_agrees_with_the_batch_solve():
    from rwhe.estimation.multi_session import MultiSession

    ds, _ = crb_multi.scene("mixed", 33, n_captures=12)
    first = ds.captures[0]
    given = ds.replace(captures=(replace(first, observations=tuple(o for o in first.observations
                                                                   if o.camera == "hand")),) + ds.captures[1:])
    ref = solve_multi(given)                       # the batch solve of what the session is given
    s = MultiSession.from_dataset_header(ds)
    statuses = [s.add_capture(c.tool_pose, c.observations, name=c.name) for c in given.captures]
    assert not statuses[0].determined and statuses[0].missing == "not seen yet: camera stand"
    assert statuses[1].missing == "2 captures: at least 3 are needed"
    k = [t.determined for t in statuses].index(True)
    assert k >= 2 and all(t.determined for t in statuses[k:])
    last = statuses[-1]                            # ISAM2 after the last capture: near the batch optimum
    assert list(last.poses) == list(ref.poses)
    sig = ref.sigmas()
    for n, T in ref.poses.items():
        assert np.all(np.abs(se3_log(inverse(T) @ last.poses[n])) < 0.1 * sig[n]), n
    L = np.linalg.cholesky(np.linalg.inv(ref.covariance))            # whitened by the batch covariance
    ev = np.linalg.eigvalsh(L.T @ last.covariance @ L)
    assert ev.min() > 0.95 and ev.max() < 1.05, ev
    res = s.finish()                               # the batch solve from there: the batch optimum
    for n, T in ref.poses.items():
        assert np.abs(se3_log(inverse(T) @ res.poses[n])).max() < 1e-8
    assert res.extra["incremental"] == {"captures": 12, "determined_at_capture": k + 1}
    assert res.start_methods == ref.start_methods


def test_calibrate_incremental_on_several_cameras(tmp_path, capsys):
    bad, _ = _corrupted(34)
    p, out = tmp_path / "rig.yaml", tmp_path / "r.json"
    write_multi_dataset(bad, p)
    assert main(["calibrate", str(p), "--incremental", "--stop-at", "1mm,0.1deg", "--out", str(out),
                 "--no-check"]) == 0
    text = capsys.readouterr().out
    assert "stop-at 1 mm, 0.1 deg: met after capture " in text
    d = json.loads(out.read_text())
    assert d["incremental"]["dropped"] == ["004", "011"] and [o["name"] for o in d["outliers"]] == ["004", "011"]
    batch = solve_multi(bad, options=SolveOptions())
    for n, T in batch.poses.items():
        assert np.abs(se3_log(inverse(T) @ np.asarray(d["poses"][n]))).max() < 1e-8


def test_the_session_ranks_the_next_pose_by_the_covariance_it_would_give():
    from rwhe.estimation.multi_session import MultiSession

    ds, truth = crb_multi.scene("stereo", 35, n_captures=14)
    s = MultiSession.from_dataset_header(ds)
    for c in ds.captures[:8]:
        s.add_capture(c.tool_pose, c.observations, name=c.name)
    away = ds.captures[0].tool_pose @ make_transform(so3_exp([math.pi, 0.0, 0.0]), [0, 0, 0])   # cameras turned away
    cands = np.stack([c.tool_pose for c in ds.captures[8:]] + [away])
    ranked = s.suggest(cands)
    assert sorted(r.index for r in ranked) == list(range(6))                           # not the one seeing nothing
    assert all(r.gain > 0 for r in ranked) and [r.logdet for r in ranked] == sorted(r.logdet for r in ranked)
    best = ranked[0]
    views = s.predicted_views(best.T_base_tool)
    assert {v.camera for v in views} == {"left", "right"}
    st = s.add_capture(best.T_base_tool, views, name="best")            # what it predicted, then measured
    assert float(np.linalg.slogdet(st.covariance)[1]) == pytest.approx(best.logdet, abs=0.01)


def test_incremental_refuses_what_the_session_cannot_do(tmp_path, capsys):
    ds, _ = stereo_rig(36, n_captures=5)
    p = tmp_path / "rig.yaml"
    write_multi_dataset(ds, p)
    for flag in ("--estimate-noise", "--refine-intrinsics"):
        assert main(["calibrate", str(p), "--incremental", flag, "--no-check", "--outliers", "off"]) == 2
        assert (f"rwhe: error: {p}: --incremental: the session solves the stochastic model with fixed intrinsics "
                "and noise: method, estimate_noise and refine_intrinsics are not available") in capsys.readouterr().err
