"""The command line: exit status 2 and one located message for bad input, nothing written;
calibrate/simulate round trip; results are deterministic."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from rwhe.cli import main
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate
from rwhe.poses import se3_log
from rwhe.setups import invert

MM = 1e-3


@pytest.fixture
def good(tmp_path):
    """A valid synthetic dataset file (8 captures) and its parsed YAML."""
    ds, truth = simulate("eye_in_hand", n_captures=8, seed=4)
    path = tmp_path / "data.yaml"
    write_dataset(ds, path)
    return path, yaml.safe_load(path.read_text())


def run_bad(tmp_path, doc, capsys, *, raw=None):
    """Write `doc`, run calibrate with --out over an existing good result, return stderr."""
    path = tmp_path / "bad.yaml"
    path.write_text(raw if raw is not None else yaml.safe_dump(doc))
    out = tmp_path / "result.json"
    out.write_text("GOOD")
    code = main(["calibrate", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert out.read_text() == "GOOD", "a bad input must not overwrite a good result"
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err
    return err


def test_missing_key(tmp_path, good, capsys):
    _, doc = good
    del doc["captures"][2]["tool_pose"]
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 2" in err and "tool_pose" in err


def test_wrong_matrix_shape(tmp_path, good, capsys):
    _, doc = good
    doc["captures"][1]["tool_pose"] = doc["captures"][1]["tool_pose"][:3][:2]
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 1" in err and "tool_pose" in err and "shape" in err


def test_non_orthonormal_rotation(tmp_path, good, capsys):
    _, doc = good
    doc["captures"][3]["tool_pose"][0][0] *= 1.1
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 3" in err and "tool_pose" in err and "orthonormal" in err


def test_nan(tmp_path, good, capsys):
    _, doc = good
    doc["captures"][0]["corners"]["uv"][5][1] = float("nan")
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 0" in err and "corners" in err and ("NaN" in err or "finite" in err)


def test_unknown_pose_format(tmp_path, good, capsys):
    _, doc = good
    doc["robot"] = {"pose_format": "xyz_abc"}
    err = run_bad(tmp_path, doc, capsys)
    assert "robot.pose_format" in err and "xyz_abc" in err


def test_unknown_setup(tmp_path, good, capsys):
    _, doc = good
    doc["setup"] = "eye_on_hand"
    err = run_bad(tmp_path, doc, capsys)
    assert "setup" in err and "eye_on_hand" in err and "eye_in_hand" in err


def test_fewer_than_three_captures(tmp_path, good, capsys):
    _, doc = good
    doc["captures"] = doc["captures"][:2]
    err = run_bad(tmp_path, doc, capsys)
    assert "captures" in err and "3" in err


def test_corner_id_not_on_board(tmp_path, good, capsys):
    _, doc = good
    doc["captures"][4]["corners"]["ids"][0] = 999
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 4" in err and "corners.ids" in err and "999" in err


def test_missing_image(tmp_path, good, capsys):
    _, doc = good
    cap = doc["captures"][2]
    del cap["corners"]
    cap["image"] = "images/nothere.png"
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 2" in err and "image" in err and "nothere.png" in err


def test_unreadable_image(tmp_path, good, capsys):
    _, doc = good
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    cap = doc["captures"][1]
    del cap["corners"]
    cap["image"] = "broken.png"
    err = run_bad(tmp_path, doc, capsys)
    assert "capture 1" in err and "image" in err and "broken.png" in err


def test_yaml_that_is_not_yaml(tmp_path, capsys):
    err = run_bad(tmp_path, None, capsys, raw="format: rwhe-dataset/1\ncaptures: [\n")
    assert "line" in err


def test_missing_file(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["calibrate", str(tmp_path / "none.yaml"), "--out", str(out)]) == 2
    assert "none.yaml" in capsys.readouterr().err and not out.exists()


def test_simulate_then_calibrate_recovers_truth(tmp_path, capsys):
    data = tmp_path / "sim.yaml"
    assert main(["simulate", "--setup", "eye_to_hand", "--captures", "12", "--seed", "3", "--noise-free",
                 "--mm", "--pose-format", "xyz_quat_wxyz", "--out", str(data)]) == 0
    out = tmp_path / "r.json"
    assert main(["calibrate", str(data), "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    truth = json.loads(data.with_suffix(".truth.json").read_text())
    assert res["format"] == "rwhe-result/1" and res["setup"] == "eye_to_hand"
    for name in ("T_base_camera", "T_tool_board"):
        e = se3_log(invert(np.array(truth["poses"][name])) @ np.array(res["poses"][name]))
        assert np.linalg.norm(e[:3]) < 1e-6 and np.linalg.norm(e[3:]) < 1e-6, name
    assert len(res["covariance"]["matrix"]) == 12
    assert res["covariance"]["order"] == ["T_base_camera", "T_tool_board"]
    assert len(res["captures"]) == 12 and len(res["iterations"]) >= 1


def test_result_yaml_by_extension(tmp_path, good, capsys):
    path, _ = good
    out = tmp_path / "r.yaml"
    assert main(["calibrate", str(path), "--out", str(out), "--method", "nonlinear"]) == 0
    res = yaml.safe_load(out.read_text())
    assert res["method"] == "nonlinear" and "T_tool_camera" in res["poses"]


def test_two_runs_give_identical_bytes(tmp_path, good, capsys):
    path, _ = good
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["calibrate", str(path), "--out", str(a)]) == 0
    assert main(["calibrate", str(path), "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_degenerate_motion_exit_3(tmp_path, capsys):
    """Rotations about one axis only: a diagnosis naming the undetermined components, exit 3."""
    from rwhe.datasets.synthetic import default_board, one_axis_views
    ds, truth = simulate("eye_in_hand", views=one_axis_views(default_board(), 10), seed=1)
    path = tmp_path / "deg.yaml"
    write_dataset(ds, path)
    out = tmp_path / "r.json"
    assert main(["calibrate", str(path), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "one axis" in err and "undetermined" in err and "T_tool_camera.t" in err
    assert not out.exists()
    assert main(["calibrate", str(path), "--out", str(out), "--force"]) == 3
    res = json.loads(out.read_text())
    assert res["degenerate"] is True
    assert "T_tool_camera.tz" in res["diagnosis"]["undetermined"]


@pytest.mark.parametrize("init", ["andreff", "li"])
def test_one_system_closed_forms_refused_on_pure_rotation_plans(tmp_path, capsys, init):
    """The hemisphere plan's motions are pure rotations (noisy: pitch ~ mm against motions of ~1 m),
    where OpenCV's ANDREFF answers decimetres off and LI raises: exit 3 with the cause and the fix, and
    no result; on jittered views the same --init gives the truth."""
    from rwhe.datasets.synthetic import default_board, hemisphere_plan, jittered_views
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1)
    path = tmp_path / "hemi.yaml"
    write_dataset(ds, path)
    out = tmp_path / "r.json"
    out.write_text("GOOD")
    assert main(["calibrate", str(path), "--method", "linear", "--init", init, "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"init {init}: " in err
    assert "nearly pure rotations" in err and "vary the distance between views" in err
    assert "--init shah, park or tsai" in err
    assert out.read_text() == "GOOD"

    views = jittered_views(hemisphere_plan(default_board().center, 0.45), np.random.default_rng(2))
    ds, truth = simulate("eye_in_hand", views=views[:20], seed=1)
    path = tmp_path / "jit.yaml"
    write_dataset(ds, path)
    assert main(["calibrate", str(path), "--method", "linear", "--init", init, "--out", str(out)]) == 0
    X = np.array(json.loads(out.read_text())["poses"]["T_tool_camera"])
    assert np.linalg.norm(X[:3, 3] - truth.X[:3, 3]) < 5 * MM
