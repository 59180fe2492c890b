"""``rwhe predict`` and ``rwhe locate-object`` per camera of a several-camera result (issue 18):
the numbers against an independent propagation through the joint covariance, the names in
the documents, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rwhe.cli import main
from rwhe.datasets.multi import write_multi_dataset
from rwhe.datasets.synthetic_multi import stereo_rig
from rwhe.geometry import inverse, make_transform, se3_exp, se3_log, so3_exp
from rwhe.result import load_result
from support import crb_multi


@pytest.fixture(scope="module")
def stereo(tmp_path_factory):
    d = tmp_path_factory.mktemp("stereo")
    ds, truth = stereo_rig(40, n_captures=12)
    p, out = d / "rig.yaml", d / "r.json"
    write_multi_dataset(ds, p)
    assert main(["calibrate", str(p), "--out", str(out), "--no-check", "--outliers", "off"]) == 0
    return ds, truth, p, out, d


def test_predict_per_camera_is_the_joint_covariance_carried_through_the_chain(stereo):
    ds, _, p, out, d = stereo
    pred = d / "pred.json"
    assert main(["predict", str(out), str(p), "--camera-name", "right", "--out", str(pred)]) == 0
    doc = json.loads(pred.read_text())
    assert (doc["camera_name"], doc["board_name"]) == ("right", "b0")
    res = load_result(out)
    X, Z = res.poses["T_tool_right"], res.poses["T_base_b0"]
    names = list(res.poses)
    idx = np.r_[6 * names.index("T_tool_right"):6 * names.index("T_tool_right") + 6, 12:18]
    S = np.zeros((18, 18))
    S[:12, :12] = res.covariance[np.ix_(idx, idx)]
    S[12:, 12:] = np.diag(res.noise.robot_sigmas() ** 2)
    h = 1e-6
    for c, got in zip(ds.captures, doc["captures"]):
        B = c.tool_pose
        T0 = inverse(B @ X) @ Z
        assert np.allclose(got["T_camera_board"], T0, atol=1e-12)
        J = np.zeros((6, 18))
        for k in range(18):                        # numerical Jacobian over (X, Z, B) right tangents
            dd = np.zeros(18)
            dd[k] = h

            def f(e):
                return se3_log(inverse(T0) @ inverse(B @ se3_exp(e[12:]) @ X @ se3_exp(e[:6])) @ Z @ se3_exp(e[6:12]))
            J[:, k] = (f(dd) - f(-dd)) / (2 * h)
        assert np.allclose(got["covariance"], J @ S @ J.T, rtol=1e-5, atol=1e-16)


def test_predict_refuses_without_a_camera_name_and_with_an_unknown_one(stereo, capsys):
    _, _, p, out, d = stereo
    capsys.readouterr()
    assert main(["predict", str(out), str(p), "--out", str(d / "x.json")]) == 2
    assert (f"rwhe: error: {out}: --camera-name: the result has several cameras: give --camera-name, one of left, "
            "right") in capsys.readouterr().err
    assert main(["predict", str(out), str(p), "--camera-name", "middle", "--out", str(d / "x.json")]) == 2
    assert "--camera-name: unknown camera 'middle'; the result's cameras are left, right" in capsys.readouterr().err
    assert main(["predict", str(out), str(p), "--camera-name", "left", "--board-name", "b9",
                 "--out", str(d / "x.json")]) == 2
    assert "--board-name: board 'b9' is not a board on the other frame" in capsys.readouterr().err


def test_locate_object_per_camera(stereo, capsys):
    ds, _, _, out, d = stereo
    res = load_result(out)
    B = ds.captures[3].tool_pose
    T_co = make_transform(so3_exp([0.1, 0.2, 0.0]), [0.02, -0.01, 0.5])
    loc = d / "loc.json"
    argv = ["locate-object", str(out), "--tool-pose", " ".join(map(str, B.ravel())), "--object-pose",
            " ".join(map(str, T_co.ravel())), "--length-unit", "m", "--out", str(loc)]
    for cam in ("left", "right"):
        assert main(argv + ["--camera-name", cam]) == 0
        doc = json.loads(loc.read_text())
        assert doc["camera_name"] == cam and doc["setup"] == "eye_in_hand"
        assert np.allclose(doc["T_base_object"], B @ res.poses[f"T_tool_{cam}"] @ T_co, atol=1e-9)
    capsys.readouterr()
    assert main(argv) == 2
    assert "--camera-name: the result has several cameras" in capsys.readouterr().err


def test_single_camera_results_refuse_a_camera_name(tmp_path, capsys):
    assert main(["simulate", "--setup", "eye_in_hand", "--captures", "6", "--out", str(tmp_path / "one.yaml")]) == 0
    assert main(["calibrate", str(tmp_path / "one.yaml"), "--out", str(tmp_path / "r.json"), "--no-check"]) == 0
    capsys.readouterr()
    assert main(["predict", str(tmp_path / "r.json"), str(tmp_path / "one.yaml"), "--camera-name", "left",
                 "--out", str(tmp_path / "p.json")]) == 2
    assert "--camera-name: the result has one camera" in capsys.readouterr().err


def test_the_mixed_rig_predicts_for_the_camera_on_the_stand(tmp_path):
    ds, _ = crb_multi.scene("mixed", 41, n_captures=10)
    p, out, pred = tmp_path / "m.yaml", tmp_path / "r.json", tmp_path / "p.json"
    write_multi_dataset(ds, p)
    assert main(["calibrate", str(p), "--out", str(out), "--no-check", "--outliers", "off"]) == 0
    # the stand and the board are both on the base: no robot chain; the hand camera predicts
    assert main(["predict", str(out), str(p), "--camera-name", "stand", "--out", str(pred)]) == 2
    assert main(["predict", str(out), str(p), "--camera-name", "hand", "--out", str(pred)]) == 0
    assert json.loads(pred.read_text())["board_name"] == "b0"


# --------------------------------------------------------------------------- the Rerun recording


def test_calibrate_records_every_camera_with_its_frustum_views_and_sigmas(stereo, capsys):
    pytest.importorskip("rerun")
    from test_viz import read_steps

    ds, _, p, _, d = stereo
    rrd = d / "rig.rrd"
    assert main(["calibrate", str(p), "--rrd", str(rrd), "--no-check", "--outliers", "off"]) == 0
    assert f"wrote {rrd}" in capsys.readouterr().out
    e = read_steps(rrd)
    n = len(ds.captures)
    res = load_result(d / "r.json")
    for cam in ("left", "right"):
        ent = f"/world/base/tool/{cam}"
        assert "static" in e[ent] and "static" in e[f"{ent}/image"]                  # pose and frustum
        assert np.allclose(e[ent]["static"][0]["Transform3D:translation"][0], res.poses[f"T_tool_{cam}"][:3, 3])
        views = [i for i, c in enumerate(ds.captures) if any(o.camera == cam for o in c.observations)]
        assert sorted(k for k in e[f"{ent}/image/detected"] if k != "static") == views
        for i in views:
            o = next(o for o in ds.captures[i].observations if o.camera == cam)
            assert len(e[f"{ent}/image/reprojected"][i][0]["Points2D:positions"]) == len(o.corners)
        label = e[f"{ent}/uncertainty"][n][0]["Ellipsoids3D:labels"][0]
        assert label.startswith(f"T_tool_{cam}: sigma rot ")
        tz = e[f"/plots/sigma/T_tool_{cam}/tz"][n][0]["Scalars:scalars"][0]
        assert tz == pytest.approx(1e3 * res.sigmas()[f"T_tool_{cam}"][5], rel=1e-9)
    assert "static" in e["/world/base/b0/points"] and "/world/base/b0/uncertainty" in e
    texts = [r["TextLog:text"][0] for rows in e["/log"].values() for r in rows]
    assert any(t.startswith("T_left_right: t = [") for t in texts)


# --------------------------------------------------------------------------- images in several-camera files


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    return _rendered_rig(tmp_path_factory.mktemp("images"))


def _rendered_rig(tmp_path, n=8):
    """A stereo rig whose observations are rendered images."""
    import cv2
    import yaml

    from rwhe.datasets.multi import multi_dataset_doc
    from rwhe.vision.render import render_board

    ds, truth = stereo_rig(42, n_captures=n)
    doc = multi_dataset_doc(ds)
    board = ds.boards[0].board
    for i, c in enumerate(doc["captures"]):
        for o in c["observations"]:
            cam = ds.camera(o["camera"])
            T = inverse(truth.tool_poses[i] @ truth.poses[cam.pose_name]) @ truth.poses["T_base_b0"]
            img = render_board(board, cam.camera, T, rng=np.random.default_rng(10 * i + len(o["camera"])))
            name = f"{c['name']}_{o['camera']}.png"
            cv2.imwrite(str(tmp_path / name), img)
            del o["corners"]
            o["image"] = name
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return ds, truth, p


def test_image_observations_are_detected_per_camera(rendered):
    from rwhe.datasets.format import read_dataset
    from rwhe.estimation.multi import solve_multi
    from rwhe.rig import MultiDataset

    ds, truth, p = rendered
    back = read_dataset(p)
    assert isinstance(back, MultiDataset) and not back.undetected
    for a, b in zip(ds.captures, back.captures):
        assert [(o.camera, o.board) for o in a.observations] == [(o.camera, o.board) for o in b.observations]
        for o in b.observations:
            assert o.image.endswith(f"{b.name}_{o.camera}.png") and len(o.corners) == 88
    res = solve_multi(back)
    assert res.reprojection_rms_px < 0.5
    e = crb_multi.pose_errors(truth.poses, res.poses)
    assert e @ np.linalg.solve(res.covariance, e) < 60
    undetected = read_dataset(p, detect=False)
    assert len(undetected.undetected) == sum(len(c.observations) for c in ds.captures)
    from rwhe.errors import InputError
    with pytest.raises(InputError) as err:
        solve_multi(undetected)
    assert str(err.value) == (f"{p}: capture 0: observations[0].image: an image not detected yet (read the file "
                              "with detection, the default)")


def test_an_image_without_the_board_drops_that_view_only(rendered, tmp_path, capsys):
    import shutil

    import cv2

    from rwhe.datasets.format import read_dataset
    from rwhe.vision.detection import DetectionWarning

    ds, _, src = rendered
    shutil.copytree(src.parent, tmp_path / "rig")
    p = tmp_path / "rig" / "rig.yaml"
    cv2.imwrite(str(p.parent / "002_right.png"), np.full((960, 1280), 128, np.uint8))
    with pytest.warns(DetectionWarning) as w:
        back = read_dataset(p)
    msgs = [str(x.message) for x in w if issubclass(x.category, DetectionWarning)]
    assert len(msgs) == 1 and "002_right.png: capture 2: observations[1] (camera right): dropped: " in msgs[0]
    assert [o.camera for o in back.captures[2].observations] == ["left"]
    assert sum(len(c.observations) for c in back.captures) == sum(len(c.observations) for c in ds.captures) - 1
    (p.parent / "001_left.png").write_bytes(b"not an image")
    assert main(["calibrate", str(p), "--no-check"]) == 2
    err = capsys.readouterr().err
    assert f"rwhe: error: {p}: capture 1: observations[0].image: camera left: " in err, err


def test_the_recording_shows_each_cameras_images(rendered, tmp_path):
    pytest.importorskip("rerun")
    from test_viz import read_steps

    _, _, p = rendered
    rrd = tmp_path / "img.rrd"
    assert main(["calibrate", str(p), "--rrd", str(rrd), "--no-check", "--outliers", "off"]) == 0
    e = read_steps(rrd)
    for cam in ("left", "right"):
        img = f"/world/base/tool/{cam}/image"
        steps = sorted(k for k in e[img] if k != "static")
        assert steps == list(range(8)), (cam, steps)
        assert any(c.startswith("EncodedImage:") for c in e[img][0][0])


# --------------------------------------------------------------------------- export and exchange per camera


def test_export_writes_every_camera_under_its_own_name(stereo, tmp_path, capsys):
    _, _, _, out, _ = stereo
    res = load_result(out)
    assert main(["export", str(out), "--out", str(tmp_path / "ros")]) == 0
    text = capsys.readouterr().out
    assert "transform: tool0 -> left_optical_frame (camera left, optical frame)" in text
    assert "transform: tool0 -> right_optical_frame (camera right, optical frame)" in text
    for cam in ("left", "right"):
        side = json.loads((tmp_path / "ros" / f"rwhe_hand_eye_{cam}.json").read_text())
        assert side["rwhe_pose"]["name"] == f"T_tool_{cam}" and side["frames"]["child"] == f"{cam}_optical_frame"
        assert np.allclose(side["transform"]["matrix"], res.poses[f"T_tool_{cam}"], atol=1e-12)
        assert np.allclose(side["covariance"]["result_12x12"][0][:6], res.block(f"T_tool_{cam}")[0], atol=1e-18)
    assert main(["export", str(out), "--out", str(tmp_path / "one"), "--camera-name", "right"]) == 0
    assert sorted(p.name for p in (tmp_path / "one").glob("*.json")) == ["rwhe_hand_eye_right.json"]
    capsys.readouterr()
    assert main(["export", str(out), "--out", str(tmp_path / "x"), "--camera-frame-id", "cam"]) == 2
    assert "--camera-frame-id: names one camera's frame: give --camera-name too" in capsys.readouterr().err


def test_convert_writes_one_camera_of_a_several_camera_result(stereo, tmp_path, capsys):
    from rwhe.io.exchange import read_any

    _, _, _, out, _ = stereo
    res = load_result(out)
    dst = tmp_path / "right.yml"
    assert main(["convert", str(out), str(dst), "--camera-name", "right"]) == 0
    ex = read_any(dst)
    assert np.allclose(ex.poses["T_tool_camera"], res.poses["T_tool_right"], atol=1e-12)
    assert np.allclose(ex.camera.K, res.cameras["right"][1].K)
    capsys.readouterr()
    assert main(["convert", str(out), str(dst)]) == 2
    assert ("--camera-name: the result has several cameras: give --camera-name, one of left, right"
            in capsys.readouterr().err)


def test_detect_reports_every_view_and_single_camera_commands_refuse_a_rig(rendered, tmp_path, capsys):
    _, _, p = rendered
    out = tmp_path / "det.json"
    capsys.readouterr()
    assert main(["detect", str(p), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "16 of 16 images detected, 0 skipped" in text and "000_right.png (right on b0)" in text
    d = json.loads(out.read_text())
    assert d["board"] == {"b0": "chessboard"}
    assert [(r["capture"], r["camera"], r["observation"]) for r in d["images"][:2]] == [(0, "left", 0),
                                                                                       (0, "right", 1)]
    assert all(r["image"].endswith(f"{r['name']}_{r['camera']}.png") for r in d["images"])
    assert main(["compare", str(p)]) == 2
    assert (f"rwhe: error: {p}: cameras: rwhe compare works on one camera; this file has several cameras and "
            "boards") in capsys.readouterr().err
