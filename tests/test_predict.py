"""Results that carry the noise they used; rwhe predict and Calibration.predict."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import rwhe
from rwhe.datasets.synthetic import simulate
from rwhe.estimation.validation import predict, robot_sigmas
from rwhe.result import load_result


def test_result_file_carries_the_noise_and_options_it_used(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3)
    res = rwhe.solve(ds, estimate_noise=True)
    assert res.noise.robot_translation_m == pytest.approx(res.noise_estimated["robot_translation_m"])
    assert res.noise.pixel_px == pytest.approx(res.noise_estimated["pixel_px"])
    assert res.options["estimate_noise"] is True and res.options["method"] == "stochastic"
    res.write(tmp_path / "r.json")
    back = load_result(tmp_path / "r.json")
    for k in ("robot_rotation_rad", "robot_translation_m", "pixel_px", "board_rotation_rad", "board_translation_m"):
        assert getattr(back.noise, k) == pytest.approx(getattr(res.noise, k), rel=1e-12)
    assert back.options == json.loads(json.dumps(res.options))
    np.testing.assert_allclose(robot_sigmas(back), robot_sigmas(res), rtol=1e-12)
    # predicting from the file needs no noise= and equals predicting from the result in memory
    a, b = predict(res, ds.tool_poses[:3]), predict(back, ds.tool_poses[:3])
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-9, atol=1e-18)


def test_old_result_file_without_noise_still_loads(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    d = rwhe.solve(ds).to_dict()
    del d["noise"], d["options"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    back = load_result(tmp_path / "old.json")
    assert back.noise is None and back.options is None
    np.testing.assert_array_equal(robot_sigmas(back, ds.noise), ds.noise.robot_sigmas())


def test_bad_noise_in_a_result_file_names_the_field(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    d = rwhe.solve(ds).to_dict()
    d["noise"]["pixel_px"] = -1
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(rwhe.InputError) as e:
        load_result(tmp_path / "bad.json")
    assert str(e.value) == f"{tmp_path / 'bad.json'}: noise.pixel_px: must be a positive number, got -1"


def test_session_finish_result_carries_the_noise():
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    s = rwhe.Session(ds.setup, camera=ds.camera, board=ds.board, noise=ds.noise)
    for c in ds.captures:
        s.add_capture(c.tool_pose, corners=c.corners, name=c.name)
    res = s.finish()
    np.testing.assert_array_equal(res.noise.robot_sigmas(), ds.noise.robot_sigmas())
    assert res.options is not None


# --------------------------------------------------------------------------- rwhe predict / Calibration.predict

RWHE = [sys.executable, "-m", "rwhe.cli"]


def _robot_file(path, ds, tool_poses=None, drop_key=None, **top):
    """A dataset file of ``ds``'s robot readings alone (no corners)."""
    import yaml

    from rwhe.datasets.format import write_dataset

    if tool_poses is not None:
        ds = ds.replace(captures=tuple(rwhe.Capture(tool_pose=T, name=f"p{i}") for i, T in enumerate(tool_poses)))
    write_dataset(ds, path)
    d = yaml.safe_load(open(path))
    for c in d["captures"]:
        for k in ("corners", "board_pose", "image") + ((drop_key,) if drop_key else ()):
            c.pop(k, None)
    d.update(top)
    with open(path, "w") as f:
        yaml.safe_dump(d, f)
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from rwhe.datasets.format import write_dataset

    tmp = tmp_path_factory.mktemp("pred")
    ds, truth = simulate("eye_in_hand", n_captures=25, seed=11, noise_free=True)
    train = ds.replace(captures=ds.captures[:20])
    write_dataset(train, tmp / "train.yaml")
    r = subprocess.run(RWHE + ["calibrate", str(tmp / "train.yaml"), "--out", str(tmp / "r.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return tmp, ds, truth


def test_predict_cli_round_trip_equals_the_truth_on_noise_free_data(trained):
    from rwhe.setups import camera_board

    tmp, ds, truth = trained
    f = _robot_file(tmp / "robot.yaml", ds.replace(captures=ds.captures[20:]))
    r = subprocess.run(RWHE + ["predict", str(tmp / "r.json"), str(f), "--out", str(tmp / "pred.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp / "pred.json").read_text())
    assert list(doc) == ["format", "camera", "captures"] and doc["format"] == "rwhe-prediction/1"
    assert list(doc["camera"]) == ["K", "dist"]
    np.testing.assert_allclose(doc["camera"]["K"], ds.camera.K)
    assert [c["name"] for c in doc["captures"]] == [c.name for c in ds.captures[20:]]     # capture order
    true = camera_board(ds.setup, truth.tool_poses[20:], truth.X, truth.Z)
    for c, T in zip(doc["captures"], true):
        assert list(c) == ["name", "T_camera_board", "covariance"]
        np.testing.assert_allclose(c["T_camera_board"], T, atol=1e-9, rtol=0)
        P = np.asarray(c["covariance"])
        assert P.shape == (6, 6) and np.all(np.linalg.eigvalsh(P) > 0)
    # the same numbers from the library, through the file
    cal = rwhe.Calibration.load(tmp / "r.json")
    T, P = cal.predict(tool_pose=ds.captures[20].tool_pose)
    np.testing.assert_allclose(T, doc["captures"][0]["T_camera_board"], atol=1e-12)
    np.testing.assert_allclose(P, doc["captures"][0]["covariance"], rtol=1e-9, atol=1e-20)


def test_calibration_predict_from_joints_equals_from_the_tool_pose(trained):
    from rwhe.robot.kinematics import forward

    tmp, ds, truth = trained
    cal = rwhe.Calibration.load(tmp / "r.json")
    q = np.array([[0.1, -1.2, 1.3, -1.6, -1.5, 0.2], [0.3, -1.0, 1.1, -1.7, -1.4, 0.0]])
    T, P = cal.predict(joints=q, kinematics="UR5e")
    T2, P2 = cal.predict(tool_pose=forward("UR5e", q))
    assert T.shape == (2, 4, 4) and P.shape == (2, 6, 6)
    np.testing.assert_array_equal(T, T2)
    np.testing.assert_array_equal(P, P2)
    # the CLI reads joints through the file's kinematics
    d = {"format": "rwhe-dataset/1", "setup": "eye_in_hand", "kinematics": {"model": "UR5e"},
         "units": {"length": "m", "angle": "rad"},
         "captures": [{"name": f"q{i}", "joints": qi.tolist()} for i, qi in enumerate(q)]}
    (tmp / "joints.yaml").write_text(json.dumps(d))
    r = subprocess.run(RWHE + ["predict", str(tmp / "r.json"), str(tmp / "joints.yaml"), "--out",
                               str(tmp / "pj.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp / "pj.json").read_text())
    np.testing.assert_allclose([c["T_camera_board"] for c in doc["captures"]], T, atol=1e-12)
    with pytest.raises(rwhe.InputError, match=r"^kinematics: joints need kinematics"):
        cal.predict(joints=q)
    with pytest.raises(rwhe.InputError, match=r"^tool_pose: give exactly one of tool_pose and joints$"):
        cal.predict()


def test_predict_cli_bad_inputs_one_line_exit_2(trained):
    tmp, ds, truth = trained
    other, _ = simulate("eye_to_hand", n_captures=4, seed=1, noise_free=True)
    f = _robot_file(tmp / "e2h.yaml", other)
    r = subprocess.run(RWHE + ["predict", str(tmp / "r.json"), str(f), "--out", str(tmp / "x.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr == (f"rwhe: error: {f}: setup: the result is eye_in_hand, the dataset eye_to_hand: predict "
                        "with the setup the result was calibrated in\n")
    f = _robot_file(tmp / "notool.yaml", ds.replace(captures=ds.captures[:3]), drop_key="tool_pose")
    r = subprocess.run(RWHE + ["predict", str(tmp / "r.json"), str(f), "--out", str(tmp / "x.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr == f"rwhe: error: {f}: capture 0: tool_pose: missing key 'tool_pose'\n"
    from dataclasses import replace
    caps = list(ds.captures[:6])
    T = caps[2].tool_pose.copy()
    T[:3, 3] *= 1000.0                                      # one reading written in mm in a metre file
    caps[2] = replace(caps[2], tool_pose=T)
    f = _robot_file(tmp / "mm.yaml", ds.replace(captures=tuple(caps)))
    r = subprocess.run(RWHE + ["predict", str(tmp / "r.json"), str(f), "--out", str(tmp / "x.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.startswith(f"rwhe: error: {f}: capture 2: tool_pose: its translation is ")
    assert "it looks written in mm while units.length is m; divide this capture's translation by 1000" in r.stderr
    assert not (tmp / "x.json").exists()


# --------------------------------------------------------------------------- rwhe calibrate --cross-validate

def test_calibrate_cross_validate_prints_and_records_the_held_out_figures(tmp_path):
    from rwhe.datasets.format import write_dataset
    from rwhe.estimation.validation import cross_validate

    ds, _ = simulate("eye_in_hand", n_captures=15, seed=4)
    write_dataset(ds, tmp_path / "d.yaml")
    r = subprocess.run(RWHE + ["calibrate", str(tmp_path / "d.yaml"), "--cross-validate", "--out",
                               str(tmp_path / "r.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cv = json.loads((tmp_path / "r.json").read_text())["cross_validation"]
    assert cv["k"] == 5 and set(cv) == {"k", "seed", "excluded", "random", "blocked"} and cv["excluded"] == []
    lines = r.stdout.splitlines()
    head = lines.index("held-out prediction (5-fold; each capture predicted from its robot pose alone by a solve "
                       "on the others):")
    from rwhe.datasets.format import read_dataset
    back = read_dataset(tmp_path / "d.yaml")
    for j, kind in enumerate(("random", "blocked")):
        ref = cross_validate(back, k=5, folds=kind).summary()
        s = cv[kind]
        assert s["held_out"] == 15 and s["failed"] == []
        for key in ("rms_px", "rms_mm", "rms_deg", "mean_nees_dof"):
            assert s[key] == pytest.approx(ref[key], rel=1e-9), key
        assert lines[head + 2 + j].split() == [kind, "15", f"{ref['rms_px']:.3f}", f"{ref['rms_mm']:.3f}",
                                               f"{ref['rms_deg']:.4f}", f"{ref['mean_nees_dof']:.2f}"]
    assert lines[head + 4].startswith("  largest sigmas: T_tool_camera ")


def test_cross_validate_at_package_level_is_lazy():
    r = subprocess.run([sys.executable, "-c",
                        "import sys, rwhe; assert 'rwhe.estimation.validation' not in sys.modules; "
                        "from rwhe.estimation.validation import cross_validate; "
                        "assert rwhe.cross_validate is cross_validate"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_locate_object_uses_the_robot_noise_the_result_used(tmp_path):
    # a dataset whose robot prior is not rwhe's default: locate-object's default robot noise follows the result
    noise = rwhe.Noise(robot_rotation_rad=math.radians(0.2), robot_translation_m=0.002)
    ds, _ = simulate("eye_in_hand", n_captures=15, seed=2, noise=noise)
    rwhe.solve(ds).write(tmp_path / "r.json")
    cal = rwhe.Calibration.load(tmp_path / "r.json")
    np.testing.assert_allclose(np.sqrt(np.diag(cal.robot_cov_default)), noise.robot_sigmas(), rtol=1e-12)


def test_calibration_predict_needs_the_noise_of_a_result_that_records_none():
    """rwhe predict and Calibration.predict must give the same numbers; for an old result file without
    a noise section the API used rwhe's default noise silently (review)."""
    from dataclasses import replace

    from rwhe.errors import InputError

    ds, _ = simulate("eye_in_hand", n_captures=12, seed=4)
    old = replace(rwhe.solve(ds), noise=None)
    cal = rwhe.Calibration(old)
    with pytest.raises(InputError, match="noise"):
        cal.predict(tool_pose=ds.tool_poses[0])
    T, C = cal.predict(tool_pose=ds.tool_poses[0], noise=ds.noise)
    assert T.shape == (4, 4) and C.shape == (6, 6)
