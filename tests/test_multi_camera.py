"""Several cameras and boards in one graph (issue 18): the model against the truth and against an
independent Cramer-Rao bound, the free gauges, the camera-to-camera covariance, the file format
and ``rwhe calibrate``.  The Monte Carlo acceptance is the slow test at the end
(bench/multi_camera.py prints the same numbers into docs/benchmarks.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from rwhe.cli import main
from rwhe.datasets.format import read_dataset
from rwhe.datasets.multi import multi_dataset_doc, write_multi_dataset
from rwhe.datasets.synthetic_multi import simulate_rig, stereo_rig
from rwhe.errors import InputError
from rwhe.estimation.batch import solve
from rwhe.estimation.multi import FREE_GAUGE, relative_poses, solve_multi
from rwhe.geometry import inverse, make_transform, se3_exp, se3_log, so3_exp
from rwhe.result import load_result
from rwhe.rig import MultiCapture, MultiDataset, RigBoard, RigCamera
from support import crb_multi

EXACT = 1e-9          # rad and m: noise-free data give the truth
COV_RTOL = 0.01


def max_error(truth_poses, poses) -> float:
    return float(np.abs(crb_multi.pose_errors(truth_poses, poses)).max())


@pytest.mark.parametrize("scene", crb_multi.SCENES)
def test_noise_free_data_give_the_truth(scene):
    ds, truth = crb_multi.scene(scene, 4, noise_free=True)
    res = solve_multi(ds)
    assert max_error(truth.poses, res.poses) < EXACT
    assert res.reprojection_rms_px < 1e-9
    assert not res.warnings and not res.held
    if scene == "stereo_apart":                    # no board seen by two cameras in one capture
        assert all(len(c.observations) == 1 for c in ds.captures)


@pytest.mark.parametrize("scene", ["stereo", "mixed"])
def test_covariance_at_truth_equals_an_independent_crb(scene):
    # fisher_crb: its own forward model, finite differences, no factor Jacobian
    ds, truth = crb_multi.scene(scene, 5, n_captures=10, noise_free=True)
    res = solve_multi(ds)
    bound = crb_multi.fisher_crb(ds, truth)
    L = np.linalg.cholesky(np.linalg.inv(bound))
    for cov in (res.covariance, crb_multi.model_crb(ds, truth)):
        ev = np.linalg.eigvalsh(L.T @ cov @ L)
        assert ev.min() > 1 - COV_RTOL and ev.max() < 1 + COV_RTOL, ev


def test_one_camera_rig_is_the_single_camera_model():
    ds, _ = stereo_rig(6, n_captures=12)
    left = crb_multi.single_camera(ds, "left")
    one = MultiDataset(cameras=(ds.camera("left"),), boards=ds.boards, captures=tuple(
        MultiCapture(c.tool_pose, tuple(o for o in c.observations if o.camera == "left"), c.name)
        for c in ds.captures), noise=ds.noise)
    single = solve(left, "stochastic", outliers=None)
    multi = solve_multi(one)
    for a, b in ((single.X, multi.poses["T_tool_left"]), (single.Z, multi.poses["T_base_b0"])):
        assert np.abs(se3_log(inverse(a) @ b)).max() < 1e-7
    assert np.allclose(multi.covariance, single.covariance, rtol=1e-4, atol=1e-14)


def test_relative_pose_covariance_is_the_propagated_joint_one():
    ds, _ = stereo_rig(7, n_captures=10)
    res = solve_multi(ds)
    Ta, Tb = res.poses["T_tool_left"], res.poses["T_tool_right"]
    T = inverse(Ta) @ Tb
    # numerical Jacobian of T_left_right on the two cameras' right tangents
    J = np.zeros((6, 12))
    h = 1e-6
    for k in range(12):
        d = np.zeros(12)
        d[k] = h
        Tp = inverse(Ta @ se3_exp(d[:6])) @ (Tb @ se3_exp(d[6:]))
        Tm = inverse(Ta @ se3_exp(-d[:6])) @ (Tb @ se3_exp(-d[6:]))
        J[:, k] = (se3_log(inverse(T) @ Tp) - se3_log(inverse(T) @ Tm)) / (2 * h)
    S = res.covariance[:12, :12]
    rel = relative_poses(ds, res.poses, res.covariance)
    assert [r.name for r in rel] == ["T_left_right"]
    assert np.allclose(rel[0].pose, T)
    assert np.allclose(rel[0].covariance, J @ S @ J.T, rtol=1e-5, atol=1e-16)


def test_a_set_that_never_meets_the_robot_is_held_and_named():
    # an extra camera on the tool that sees only a board on the tool: free in the tool frame
    ds, truth = stereo_rig(8, n_captures=12, noise_free=True)
    cam = ds.cameras[0].camera
    board = ds.boards[0].board
    T_tool_aux = make_transform(so3_exp([0.0, 0.3, 0.0]), [0.2, 0.0, 0.1])
    T_tool_b1 = T_tool_aux @ make_transform(np.eye(3), [-board.center[0], -board.center[1], 0.4])
    rng = np.random.default_rng(0)
    aux, _ = simulate_rig([(RigCamera("aux", "tool", cam), T_tool_aux)], [(RigBoard("b1", "tool", board), T_tool_b1)],
                          truth.tool_poses, rng=rng, noise_free=True)
    both = MultiDataset(cameras=ds.cameras + aux.cameras, boards=ds.boards + aux.boards, captures=tuple(
        MultiCapture(c.tool_pose, c.observations + a.observations, c.name) for c, a in zip(ds.captures, aux.captures)),
        noise=ds.noise)
    res = solve_multi(both)
    assert res.held == ("T_tool_aux",)
    note = next(n for n in res.notes if n.code == FREE_GAUGE)
    assert str(note) == ("T_tool_aux, T_tool_b1 never see each other through the robot (all ride on the tool): "
                         "their pose in the tool frame is free; T_tool_aux is held at its start (identity) and the "
                         "others are relative to it")
    assert np.allclose(res.poses["T_tool_aux"], np.eye(4), atol=1e-9)
    rel = inverse(res.poses["T_tool_aux"]) @ res.poses["T_tool_b1"]
    assert np.abs(se3_log(inverse(inverse(T_tool_aux) @ T_tool_b1) @ rel)).max() < EXACT
    assert max_error(truth.poses, {k: res.poses[k] for k in truth.poses}) < EXACT
    assert res.covariance is not None and not res.degenerate


def test_a_camera_in_no_observation_is_an_input_error():
    ds, _ = stereo_rig(9, n_captures=5)
    lonely = MultiDataset(cameras=ds.cameras + (RigCamera("spare", "base", ds.cameras[0].camera),), boards=ds.boards,
                          captures=ds.captures, noise=ds.noise)
    with pytest.raises(InputError) as e:
        solve_multi(lonely)
    assert str(e.value) == "cameras: camera spare is in no observation: nothing determines T_base_spare"


def test_noisy_non_overlapping_views_solve_through_the_robot():
    ds, truth = stereo_rig(10, overlap=False)
    res = solve_multi(ds)
    e = crb_multi.pose_errors(truth.poses, res.poses)
    assert e @ np.linalg.solve(res.covariance, e) < 60          # chi2(18): 99.9 % below 42
    assert [r.name for r in res.relative] == ["T_left_right"]


def test_mixed_rig_lists_no_relative_pose_between_frames():
    ds, _ = crb_multi.scene("mixed", 11)
    res = solve_multi(ds)
    assert res.relative == ()
    assert set(res.per_camera_rms_px) == {"hand", "stand"}


# --------------------------------------------------------------------------- the file format


def test_file_round_trip_and_bare_on_key(tmp_path):
    ds, _ = stereo_rig(12, n_captures=6)
    p = tmp_path / "rig.yaml"
    write_multi_dataset(ds, p)
    text = p.read_text().replace("'on':", "on:")              # as a user writes it: YAML 1.1 reads it as true
    assert "'on'" not in text
    p.write_text(text)
    back = read_dataset(p)
    assert isinstance(back, MultiDataset)
    assert back.pose_names == ds.pose_names
    for a, b in zip(ds.captures, back.captures):
        assert np.allclose(a.tool_pose, b.tool_pose, atol=1e-15)
        for oa, ob in zip(a.observations, b.observations):
            assert (oa.camera, oa.board) == (ob.camera, ob.board)
            assert np.array_equal(oa.corners.ids, ob.corners.ids) and np.allclose(oa.corners.uv, ob.corners.uv)


def _doc(**changes):
    ds, _ = stereo_rig(13, n_captures=3)
    d = multi_dataset_doc(ds)
    d.update(changes)
    return d


def _read(tmp_path, doc):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as e:
        read_dataset(p)
    return str(e.value).replace(str(p), "FILE")


def test_bad_files_name_file_capture_and_field(tmp_path):
    d = _doc()
    d["captures"][1]["observations"][0]["camera"] = "middle"
    assert _read(tmp_path, d) == ("FILE: capture 1: observations[0].camera: unknown camera 'middle'; the cameras "
                                  "are left, right")
    d = _doc()
    del d["cameras"][1]["on"]
    assert _read(tmp_path, d) == "FILE: cameras[1].on: missing key 'on' (tool or base; or give setup: for the default)"
    d = _doc()
    d["cameras"][0]["K"] = [[1, 0], [0, 1]]
    assert _read(tmp_path, d).startswith("FILE: cameras[0].K: ")
    d = _doc(camera={"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})
    assert _read(tmp_path, d) == ("FILE: camera: unknown key 'camera' in a several-camera file (a file with cameras: "
                                  "and boards: names them there); expected one of format, setup, units, robot, "
                                  "noise, cameras, boards, captures, description")
    d = _doc()
    d["captures"][2]["observations"][1]["corners"]["uv"][0] = [5000.0, 1.0]
    assert _read(tmp_path, d).startswith("FILE: capture 2: observations[1].corners.uv: corner id ")
    d = _doc()
    d["cameras"][1]["name"] = "tool"
    assert _read(tmp_path, d) == ("FILE: cameras[1].name: 'tool' is a frame name; a camera may not be called tool, "
                                  "base, camera, board, world")
    d = _doc()
    d["captures"][0]["observations"][0] = {"camera": "left", "board": "b0", "image": "x.png"}
    assert _read(tmp_path, d) == (f"FILE: capture 0: observations[0].image: no such image file "
                                  f"'{tmp_path / 'x.png'}'")


def test_setup_gives_the_default_frames(tmp_path):
    d = _doc(setup="eye_in_hand")
    for e in d["cameras"] + d["boards"]:
        del e["on"]
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(d))
    ds = read_dataset(p)
    assert [c.on for c in ds.cameras] == ["tool", "tool"] and ds.boards[0].on == "base"


def test_single_camera_files_are_not_routed_through_the_rig_reader(tmp_path):
    assert main(["simulate", "--setup", "eye_in_hand", "--captures", "6", "--out", str(tmp_path / "one.yaml")]) == 0
    assert not isinstance(read_dataset(tmp_path / "one.yaml"), MultiDataset)


# --------------------------------------------------------------------------- rwhe calibrate


def test_calibrate_writes_every_camera(tmp_path, capsys):
    ds, truth = crb_multi.scene("cell", 14, noise_free=True)
    p, out = tmp_path / "cell.yaml", tmp_path / "r.json"
    write_multi_dataset(ds, p)
    assert main(["calibrate", str(p), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "T_cam0_cam1:" in text and "reprojection RMS:" in text
    d = json.loads(out.read_text())
    assert d["formulation"] == "multi_camera"
    assert d["covariance"]["order"] == ["T_base_cam0", "T_base_cam1", "T_base_cam2", "T_tool_b0"]
    assert np.asarray(d["covariance"]["matrix"]).shape == (24, 24)
    assert sorted(d["relative"]) == ["T_cam0_cam1", "T_cam0_cam2", "T_cam1_cam2"]
    res = load_result(out)
    assert max_error(truth.poses, res.poses) < 1e-8
    T = inverse(truth.poses["T_base_cam0"]) @ truth.poses["T_base_cam2"]
    assert np.allclose(res.relative[1].pose, T, atol=1e-8) and res.relative[1].covariance.shape == (6, 6)


def test_calibrate_split_check_says_why_a_small_rig_is_not_split(tmp_path, capsys):
    ds, _ = stereo_rig(15, n_captures=4)
    p = tmp_path / "rig.yaml"
    write_multi_dataset(ds, p)
    assert main(["calibrate", str(p), "--split-check", "--no-check"]) == 0      # it was refused (exit 2)
    assert "  skipped: 4 captures: a split needs 6 per half" in capsys.readouterr().out


# --------------------------------------------------------------------------- Monte Carlo (slow)


@pytest.mark.slow
def test_slow_acceptance():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import multi_camera

    trials = crb_multi.run_trials(crb_multi.SCENES, 100, workers=2)
    problems = []
    for s in crb_multi.SCENES:
        summary = crb_multi.summarise([t for t in trials if t.scene == s])
        problems += crb_multi.checks(summary, multi_camera.RATIO_MAX, multi_camera.nees_range(100, summary.dof),
                                     multi_camera.RELATIVE_GAIN)
    assert not problems, problems



@pytest.mark.parametrize("scene", ["stereo", "cell"])
def test_refined_intrinsics_come_back_from_a_wrong_start(scene, tmp_path):
    from dataclasses import replace

    from rwhe.estimation.options import SolveOptions
    from rwhe.problem import Camera

    ds, truth = crb_multi.scene(scene, 16, noise_free=True)
    true_k = {c.name: c.camera.intrinsics_vector() for c in ds.cameras}
    off = np.array([6.0, -4.0, 3.0, -2.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    wrong = ds.replace(cameras=tuple(replace(c, camera=Camera.from_vector(true_k[c.name] + (j + 1) * off,
                                                                          c.camera.image_size))
                                     for j, c in enumerate(ds.cameras)))
    fixed = solve_multi(wrong)
    assert fixed.reprojection_rms_px > 0.1                       # the wrong intrinsics do not fit
    res = solve_multi(wrong, options=SolveOptions(outliers=None, refine_intrinsics=True))
    assert res.intrinsics_refined and res.reprojection_rms_px < 1e-6
    for name, (_, cam) in res.cameras.items():
        assert np.abs(cam.intrinsics_vector() - true_k[name]).max() < 1e-6
        assert res.intrinsics_sigma[name].shape == (9,) and np.all(res.intrinsics_sigma[name][:4] > 0)
    assert max_error(truth.poses, res.poses) < 1e-8
    res.write(tmp_path / "r.json")
    back = load_result(tmp_path / "r.json")
    assert back.intrinsics_refined and np.allclose(back.intrinsics_sigma["cam0" if scene == "cell" else "left"],
                                                   res.intrinsics_sigma["cam0" if scene == "cell" else "left"])
    assert np.allclose(back.cameras[ds.cameras[0].name][1].K, res.cameras[ds.cameras[0].name][1].K)


def test_too_few_views_through_the_robot_to_start_is_named():
    from rwhe.errors import DegenerateError

    ds, _ = stereo_rig(17, n_captures=4, overlap=False)        # two views per camera
    with pytest.raises(DegenerateError) as e:
        solve_multi(ds)
    assert str(e.value) == ("T_base_b0, T_tool_left, T_tool_right: no camera sees a board through the robot in 3 "
                            "captures or more: no closed form can start them")


def test_cameras_that_never_share_a_board_are_each_determined_through_the_robot():
    # left sees only b0, right only b1 (both boards on the base): two sets, each with its own closed form
    ds, truth = stereo_rig(18, noise_free=True)
    Z = truth.poses["T_base_b0"]
    boards = [(ds.boards[0], Z), (RigBoard("b1", "base", ds.boards[0].board),
                                  Z @ make_transform(so3_exp([0.0, 0.0, 0.05]), [0.1, 0.0, 0.0]))]
    two, t2 = simulate_rig([(c, truth.poses[c.pose_name]) for c in ds.cameras], boards, truth.tool_poses,
                           rng=np.random.default_rng(1), noise_free=True,
                           keep=lambda i, c, b: (c, b) in (("left", "b0"), ("right", "b1")))
    res = solve_multi(two)
    assert res.start_methods == {"T_tool_left": "shah", "T_base_b0": "shah", "T_tool_right": "shah",
                                 "T_base_b1": "shah"}
    assert not res.warnings and not res.held and res.covariance is not None
    assert max_error(t2.poses, res.poses) < EXACT
    assert res.relative[0].name == "T_left_right" and res.relative[0].covariance is not None
