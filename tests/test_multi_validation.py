"""Held-out prediction with several cameras (issue 18, ``--cross-validate``): a one-camera rig
gives the single-camera cross-validation row by row; with two cameras every view through the
robot is scored per camera from its capture's robot reading alone; the command prints and writes
it."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from test_multi_options import one_camera

from rwhe.cli import main
from rwhe.datasets.multi import write_multi_dataset
from rwhe.datasets.synthetic_multi import fixed_cell, mixed_rig, stereo_rig
from rwhe.estimation.batch import solve
from rwhe.estimation.multi import solve_multi
from rwhe.estimation.multi_validation import multi_cross_validate, multi_held_out_errors
from rwhe.estimation.options import SolveOptions
from rwhe.estimation.validation import cross_validate
from rwhe.problem import Corners

PLAIN = SolveOptions(outliers=None)


@pytest.mark.parametrize("kind", ["random", "blocked"])
def test_a_one_camera_rig_gives_the_single_camera_cross_validation(kind):
    one, single_ds, _ = one_camera(40, n=15)
    a = cross_validate(single_ds, PLAIN, k=5, folds=kind)
    b = multi_cross_validate(one, PLAIN, k=5, folds=kind)
    assert len(a.rows) == len(b.rows) == 15 and not b.failed
    for r, s in zip(a.rows, b.rows):
        assert (r.index, r.name, r.fold, r.n_corners) == (s.index, s.name, s.fold, s.n_corners)
        assert (s.camera, s.board) == ("left", "b0")
        for f in ("reprojection_rms_px", "board_error_mm", "rotation_error_deg", "nees_dof"):
            assert getattr(s, f) == pytest.approx(getattr(r, f), rel=1e-9, abs=1e-12), f
    sa, sb = a.summary(), b.summary()
    for f in ("rms_px", "rms_mm", "rms_deg", "mean_nees_dof"):
        assert sb[f] == pytest.approx(sa[f], rel=1e-9) and sb["per_camera"]["left"][f] == pytest.approx(sa[f], rel=1e-9)


def test_noise_free_views_are_predicted_exactly_and_every_view_through_the_robot_is_scored():
    ds, _ = stereo_rig(41, n_captures=12, overlap=False, noise_free=True)
    cv = multi_cross_validate(ds, PLAIN, k=4, folds="blocked")
    assert len(cv.rows) == 12 and {r.camera for r in cv.rows} == {"left", "right"}      # one view per capture
    assert max(r.reprojection_rms_px for r in cv.rows) < 1e-6
    assert max(r.board_error_mm for r in cv.rows) < 1e-6
    s = cv.summary()
    assert s["held_out"] == s["held_out_captures"] == 12
    assert s["per_camera"]["left"]["held_out"] == s["per_camera"]["right"]["held_out"] == 6


def test_a_held_out_view_is_predicted_from_the_robot_reading_not_from_its_own_corners():
    ds, _ = stereo_rig(42, n_captures=14)
    i = 5
    train = ds.replace(captures=tuple(c for j, c in enumerate(ds.captures) if j != i))
    res = solve_multi(train, options=PLAIN)
    clean = {r.camera: r for r in multi_held_out_errors(res, ds, [i])}
    caps = list(ds.captures)
    obs = [replace(o, corners=Corners(o.corners.ids, o.corners.uv + [6.0, -8.0])) if o.camera == "right" else o
           for o in caps[i].observations]
    caps[i] = replace(caps[i], observations=tuple(obs))
    moved = {r.camera: r for r in multi_held_out_errors(res, ds.replace(captures=tuple(caps)), [i])}
    assert moved["left"] == clean["left"]                        # the other view: the same numbers
    assert clean["right"].reprojection_rms_px < 3.0
    assert moved["right"].reprojection_rms_px == pytest.approx(10.0, abs=clean["right"].reprojection_rms_px)


def test_the_sigmas_predict_the_held_out_errors_of_each_camera():
    nees = {"stereo": [], "cell": []}
    for seed in range(4):
        for scene, make in (("stereo", stereo_rig), ("cell", fixed_cell)):
            ds, _ = make(50 + seed, n_captures=20)
            s = multi_cross_validate(ds, PLAIN, k=5, folds="random", seed=seed).summary()
            nees[scene] += [v["mean_nees_dof"] for v in s["per_camera"].values()]
    for scene, v in nees.items():
        assert 0.6 < np.mean(v) < 1.5, (scene, v)                # honest sigmas: about 1 per camera
    ds, _ = stereo_rig(50, n_captures=20)
    tight = ds.replace(noise=replace(ds.noise, pixel_px=ds.noise.pixel_px / 3,
                                     robot_rotation_rad=ds.noise.robot_rotation_rad / 3,
                                     robot_translation_m=ds.noise.robot_translation_m / 3))
    s = multi_cross_validate(tight, PLAIN, k=5, folds="random").summary()
    assert min(v["mean_nees_dof"] for v in s["per_camera"].values()) > 3.0     # sigmas 3x too small: about 9


def test_a_view_on_one_frame_is_not_scored():
    ds, _ = mixed_rig(43, n_captures=10)       # the stand's camera and the board both on the base
    cv = multi_cross_validate(ds, PLAIN, k=2)
    assert {r.camera for r in cv.rows} == {"hand"} and len(cv.rows) == 10
    assert cv.summary()["per_camera"]["stand"]["held_out"] == 0


def calibrate(tmp_path, capsys, seed: int, n: int, flag: str) -> tuple[str, dict]:
    """``rwhe calibrate`` of a stereo rig with ``flag``: (what it printed, the result file)."""
    p = tmp_path / "rig.yaml"
    write_multi_dataset(stereo_rig(seed, n_captures=n)[0], p)
    out = tmp_path / "r.json"
    assert main(["calibrate", str(p), "--out", str(out), flag, "--no-check"]) == 0
    return capsys.readouterr().out, json.loads(out.read_text())


def test_calibrate_cross_validates_several_cameras(tmp_path, capsys):
    text, d = calibrate(tmp_path, capsys, 44, 12, "--cross-validate")
    assert "held-out prediction (5-fold; each view through the robot predicted" in text
    assert "  random       left   12 views" in text and "  blocked     right   12 views" in text
    cv = d["cross_validation"]
    assert cv["k"] == 5 and cv["random"]["held_out"] == 24 and cv["blocked"]["held_out_captures"] == 12
    assert set(cv["blocked"]["per_camera"]) == {"left", "right"} and cv["random"]["failed"] == []
    assert 0.0 < cv["random"]["rms_mm"] < 5.0


# --------------------------------------------------------------------------- the split check


def test_a_one_camera_rig_split_check_compares_the_single_camera_halves():
    """A rig's halves are compared by their poses (every camera and board): on a one-camera rig the
    chi-square of the two single-camera solves' (X, Z) difference under their summed covariance."""
    from rwhe.checks.consistency import halves, split_check
    from rwhe.geometry import inverse, se3_log
    one, single_ds, _ = one_camera(45, n=14)
    b = split_check(one, PLAIN, solve=solve_multi)
    assert [t.name for t in b.tests] == ["base x", "base y", "base z", "interleaved"]
    for (name, mask), t in zip(halves(single_ds), b.tests):
        h = [solve(single_ds.replace(captures=tuple(c for c, k in zip(single_ds.captures, m) if k)), options=PLAIN)
             for m in (mask, ~mask)]
        d = np.concatenate([se3_log(inverse(h[0].X) @ h[1].X), se3_log(inverse(h[0].Z) @ h[1].Z)])
        chi2 = float(d @ np.linalg.solve(h[0].covariance + h[1].covariance, d))
        assert t.name == name and t.sizes == (int(mask.sum()), int((~mask).sum()))
        assert t.components[0] == "T_tool_left.rx" and len(t.components) == 12
        assert t.chi2 == pytest.approx(chi2, rel=1e-4)


def test_the_split_check_of_a_rig_tests_every_pose_and_finds_a_field_the_interleaved_split_does_not():
    from rwhe.checks.consistency import split_check
    ds, _ = stereo_rig(46, n_captures=24)
    ok = split_check(ds, PLAIN, solve=solve_multi)
    assert len(ok.tests) == 4 and len(ok.tests[0].components) == 18 and ok.warning() == ""
    # a robot whose readings are 0.5 mm off along x, one way on each side of the median x (a systematic error
    # that depends on where the robot is): the halves split along x disagree (chi2 81 against 46), the
    # interleaved ones, which share it, do not (25)
    caps = []
    x0 = np.median(ds.tool_poses[:, 0, 3])
    for c in ds.captures:
        T = c.tool_pose.copy()
        T[0, 3] += 0.0005 if T[0, 3] > x0 else -0.0005
        caps.append(replace(c, tool_pose=T))
    bad = split_check(ds.replace(captures=tuple(caps)), PLAIN, solve=solve_multi)
    by = {t.name: t for t in bad.tests}
    assert not by["base x"].consistent and by["interleaved"].consistent
    assert bad.warning().startswith("the halves of the workspace disagree beyond their sigmas when split at the "
                                    "median base x")


def test_the_split_check_leaves_a_held_gauge_out():
    """A camera on the tool that sees only a board on the tool is held (free gauge): its 6
    components of zero covariance are left out, as held components are; the rest is tested."""
    from rwhe.checks.consistency import split_check
    from rwhe.datasets.synthetic_multi import simulate_rig
    from rwhe.geometry import make_transform, so3_exp
    from rwhe.rig import MultiCapture, MultiDataset, RigBoard, RigCamera

    ds, truth = stereo_rig(47, n_captures=14)
    cam, board = ds.cameras[0].camera, ds.boards[0].board
    T_tool_aux = make_transform(so3_exp([0.0, 0.3, 0.0]), [0.2, 0.0, 0.1])
    T_tool_b1 = T_tool_aux @ make_transform(np.eye(3), [-board.center[0], -board.center[1], 0.4])
    aux, _ = simulate_rig([(RigCamera("aux", "tool", cam), T_tool_aux)], [(RigBoard("b1", "tool", board), T_tool_b1)],
                          truth.tool_poses, rng=np.random.default_rng(0))
    both = MultiDataset(cameras=ds.cameras + aux.cameras, boards=ds.boards + aux.boards, captures=tuple(
        MultiCapture(c.tool_pose, c.observations + a.observations, c.name) for c, a in zip(ds.captures, aux.captures)),
        noise=ds.noise)
    res = split_check(both, PLAIN, solve=solve_multi)
    assert len(res.tests) == 4 and not res.skipped
    for t in res.tests:
        assert len(t.components) == 24 and not any(c.startswith("T_tool_aux.") for c in t.components)
        assert "T_tool_b1.tz" in t.components and np.all(np.isfinite(t.z))


def test_calibrate_split_checks_several_cameras(tmp_path, capsys):
    text, d = calibrate(tmp_path, capsys, 48, 14, "--split-check")
    assert "split check (two halves of the captures, each solved alone; chi2 of their difference):" in text
    tests = d["split_check"]["tests"]
    assert [t["split"] for t in tests] == ["base x", "base y", "base z", "interleaved"]
    assert all(len(t["difference_sigma"]) == 18 for t in tests)


def test_export_writes_each_cameras_held_out_accuracy_into_its_sidecar(tmp_path, capsys):
    from rwhe.estimation.multi_validation import multi_cross_validation_summary

    ds, _ = stereo_rig(49, n_captures=10)
    p, out = tmp_path / "rig.yaml", tmp_path / "r.json"
    write_multi_dataset(ds, p)
    assert main(["calibrate", str(p), "--out", str(out), "--no-check", "--outliers", "off"]) == 0
    assert main(["export", str(out), "--out", str(tmp_path / "ros"), "--dataset", str(p)]) == 0
    cv = multi_cross_validation_summary(ds, SolveOptions())
    for cam in ("left", "right"):
        side = json.loads((tmp_path / "ros" / f"rwhe_hand_eye_{cam}.json").read_text())["held_out_accuracy"]
        assert side["camera"] == cam and side["k"] == 5
        for kind in ("random", "blocked"):
            want = cv[kind]["per_camera"][cam]
            assert side[kind]["held_out"] == want["held_out"] == 10
            assert side[kind]["rms_mm"] == pytest.approx(want["rms_mm"], rel=1e-9)
    assert main(["calibrate", str(p), "--out", str(out), "--no-check", "--cross-validate"]) == 0
    assert main(["export", str(out), "--out", str(tmp_path / "ros2")]) == 0     # from the result's own entry
    side = json.loads((tmp_path / "ros2" / "rwhe_hand_eye_right.json").read_text())["held_out_accuracy"]
    assert side["blocked"]["rms_mm"] == pytest.approx(cv["blocked"]["per_camera"]["right"]["rms_mm"], rel=1e-9)
    capsys.readouterr()
    one = tmp_path / "one.yaml"
    from rwhe.datasets.writer import write_dataset
    write_dataset(ds.pair_dataset("left", "b0"), one)
    assert main(["export", str(out), "--out", str(tmp_path / "x"), "--dataset", str(one)]) == 2
    assert "--dataset: the result has several cameras: give the several-camera dataset" in capsys.readouterr().err
