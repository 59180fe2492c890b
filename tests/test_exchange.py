"""Exchange formats: every writer round-trips through its reader to 1e-9, the readers
read the real files in ../shared/datasets, bad files name the file and the field."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
import pytest

from rwhe.errors import InputError
from rwhe.io import exchange as E
from rwhe.poses import euler_to_matrix, halcon_to_matrix, se3_exp
from rwhe.problem import Camera
from rwhe.result import CaptureResult, Errors, Result, load_result
from rwhe.setups import Setup, invert
from support.shared_data import SHARED_DATASETS, SKIP_REASON

DATA = SHARED_DATASETS if SHARED_DATASETS is not None else Path("/nonexistent/shared/datasets")
needs_shared = pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
VISP = DATA / "ur5e_visp_jih189"
CAMODOCAL = DATA / "camodocal_example_poses"
ETHZ = DATA / "ethz_robot_arm_real"
TOL = 1e-9


def _poses(rng, n):
    return se3_exp(np.c_[rng.uniform(-3, 3, (n, 3)), rng.uniform(-1, 1, (n, 3))])


def _camera(dist=(-0.1, 0.02, 0.001, -0.002, 0.003)):
    return Camera(K=np.array([[801.3, 0, 641.2], [0, 799.7, 479.9], [0, 0, 1.0]]), dist=np.array(dist),
                  image_size=(1280, 960))


def _same_camera(a: Camera, b: Camera, tol=TOL):
    assert np.max(np.abs(a.K - b.K)) < tol * np.abs(a.K).max()
    assert np.max(np.abs(a.dist5 - b.dist5)) < tol
    assert a.image_size == b.image_size


def _result(setup=Setup.EYE_IN_HAND, seed=0, camera=True) -> Result:
    rng = np.random.default_rng(seed)
    X, Z, *tools = _poses(rng, 5)
    caps = tuple(CaptureResult(name=f"c{i}", T_base_tool_corrected=T) for i, T in enumerate(tools))
    return Result(setup=setup, method="stochastic", X=X, Z=Z, covariance=None, errors=Errors(1e-3, 0.1, 2e-3, 0.2),
                  captures=caps, iterations=(1.0,), init_method="park", camera_refined=_camera() if camera else None)


# --------------------------------------------------------------------------- thesis

def test_thesis_json_round_trip_and_frames(tmp_path):
    T = _poses(np.random.default_rng(1), 1)[0]
    E.write_thesis_json(tmp_path / "c.json", T, _camera())
    doc = json.loads((tmp_path / "c.json").read_text())
    assert np.shape(doc["translation_vec"]) == (3, 1) and np.shape(doc["rotation_mat"]) == (3, 3)
    ex = E.read_thesis_json(tmp_path / "c.json")
    assert ex.setup is Setup.EYE_IN_HAND
    assert np.max(np.abs(ex.poses["T_tool_camera"] - T)) < TOL
    _same_camera(ex.camera, Camera(K=_camera().K, dist=_camera().dist, image_size=None))


def test_thesis_json_reads_its_table_3_result_and_six_distortion_values(tmp_path):
    # The thesis's own hand-eye result (its matrix (3)), 4 printed digits: camera -> grip, metres.
    R = [[0.1028, 0.1571, 0.9822], [0.1918, -0.9720, 0.1353], [0.9760, 0.1744, -0.1301]]
    doc = {"camera_mat": [[3000, 0, 1920], [0, 3000, 1080], [0, 0, 1]], "distortion_vec": [[0.1, -0.2, 0, 0, 0.05, 0]],
           "rotation_mat": R, "translation_vec": [0.0251, 0.0161, 0.0448]}
    (tmp_path / "t.json").write_text(json.dumps(doc))
    ex = E.read_thesis_json(tmp_path / "t.json")
    T = ex.poses["T_tool_camera"]
    assert np.allclose(T[:3, 3], [0.0251, 0.0161, 0.0448]) and np.max(np.abs(T[:3, :3] - R)) < 2e-3
    assert ex.camera.dist.tolist() == [0.1, -0.2, 0, 0, 0.05, 0, 0, 0]


def test_thesis_json_errors(tmp_path):
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"camera_mat": np.eye(3).tolist(), "distortion_vec": [0] * 5,
                             "rotation_mat": np.eye(3).tolist()}))
    with pytest.raises(InputError) as e:
        E.read_thesis_json(f)
    assert str(e.value) == f"{f}: translation_vec: missing key 'translation_vec'"
    f.write_text(json.dumps({"camera_mat": np.eye(3).tolist(), "distortion_vec": [0] * 5,
                             "rotation_mat": [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "translation_vec": [0, 0, 0]}))
    with pytest.raises(InputError) as e:
        E.read_thesis_json(f)
    assert e.value.file == str(f) and e.value.field == "rotation_mat" and "determinant" in e.value.reason


def test_thesis_pose_file_convention_and_round_trip(tmp_path):
    # Figure 3.2's first line: x y z (mm) Yaw Pitch Roll (deg) = Rz(yaw) Ry(pitch) Rx(roll), Equation (9).
    line = "567.987517264901 0.0380750719599591 177.850935037031 -179.985603946761 79.6364998474734 -7.99038001528443"
    (tmp_path / "p.txt").write_text("# poses\n" + line + "\n\n")
    T = E.read_thesis_poses(tmp_path / "p.txt")[0]
    a, b, c = np.deg2rad([-179.985603946761, 79.6364998474734, -7.99038001528443])
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    eq9 = np.array([[ca * cb, ca * sb * sc - cc * sa, ca * cc * sb + sa * sc],     # (1, 3): the printed
                    [cb * sa, ca * cc + sa * sb * sc, cc * sa * sb - ca * sc],     # "- sin a sin g" is a typo
                    [-sb, cb * sc, cb * cc]])
    assert np.max(np.abs(T[:3, :3] - eq9)) < 1e-12
    assert np.allclose(T[:3, 3], [0.567987517264901, 0.0000380750719599591, 0.177850935037031], atol=1e-15)
    Ts = _poses(np.random.default_rng(2), 20)
    E.write_thesis_poses(tmp_path / "q.txt", Ts)
    assert np.max(np.abs(E.read_thesis_poses(tmp_path / "q.txt") - Ts)) < TOL


def test_thesis_pose_file_errors(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("1 2 3 4 5 6\n1 2 3 4 5\n")
    with pytest.raises(InputError) as e:
        E.read_thesis_poses(f)
    assert str(e.value).startswith(f"{f}: capture 1: line 2: expected 6 numbers")
    f.write_text("1 2 3 4 5 x\n")
    with pytest.raises(InputError, match="line 1: expected 6 numbers 'x y z Yaw Pitch Roll'"):
        E.read_thesis_poses(f)


# --------------------------------------------------------------------------- HALCON

@pytest.mark.parametrize("code", [0, 2, 4, 8, 10, 12])
def test_halcon_pose_round_trip(tmp_path, code):
    for i, T in enumerate(_poses(np.random.default_rng(code), 10)):
        E.write_halcon_pose(tmp_path / f"p{i}.dat", T, code)
        assert np.max(np.abs(E.read_halcon_pose(tmp_path / f"p{i}.dat") - T)) < TOL


def test_halcon_pose_reads_the_documented_example(tmp_path):
    # The file write_pose's reference page prints.
    (tmp_path / "pose.dat").write_text("# 3D POSE PARAMETERS: rotation and translation\n\n# Used representation type:\n"
                                       "f 0\n\n# Rotation angles [deg] or Rodriguez vector:\n"
                                       "r -17.8134 1.83816 0.288092\n"
                                       "\n# Translation vector (x y z [m]):\nt 0.280164 0.150644 1.7554\n")
    T = E.read_halcon_pose(tmp_path / "pose.dat")
    assert np.array_equal(T, halcon_to_matrix([0.280164, 0.150644, 1.7554, -17.8134, 1.83816, 0.288092, 0]))
    assert np.allclose(T[:3, :3], euler_to_matrix(np.deg2rad([-17.8134, 1.83816, 0.288092]), "XYZ"))


def test_halcon_pose_errors(tmp_path):
    f = tmp_path / "p.dat"
    f.write_text("f 0\nr 1 2 3\n")
    with pytest.raises(InputError) as e:
        E.read_halcon_pose(f)
    assert str(e.value) == f"{f}: t: missing line 't'"
    f.write_text("f 1\nr 1 2 3\nt 0 0 0\n")
    with pytest.raises(InputError) as e:
        E.read_halcon_pose(f)
    assert e.value.field == "f" and "unsupported HALCON pose type code 1" in e.value.reason


def test_halcon_names():
    assert E.name_from_halcon("tool_in_cam_pose") == "T_camera_tool"
    assert E.name_from_halcon("obj_in_base_pose") == "T_base_board"
    assert E.halcon_name("T_tool_board") == "obj_in_tool_pose"
    assert E.name_from_halcon("robot_pose_03") is None


def test_halcon_cam_par_round_trip_and_conversion(tmp_path):
    for par in (["area_scan_division", 0.0123, -731.5, 4.65e-6, 4.66e-6, 655.3, 490.1, 1280, 960],
                ["area_scan_polynomial", 0.016, 10.0, -2e5, 3e9, 0.1, -0.2, 5e-6, 5e-6, 320.5, 240.5, 640, 480]):
        E.write_halcon_cam_par(tmp_path / "c.dat", par)
        back = E.read_halcon_cam_par(tmp_path / "c.dat")
        assert back[0] == par[0] and back[-2:] == par[-2:]
        assert np.max(np.abs(np.array(back[1:]) - par[1:]) / np.abs(par[1:])) < TOL
    cam = _camera(dist=(0, 0, 0, 0, 0))
    par, err = E.camera_to_halcon_cam_par(cam, sx=3.45e-6)
    assert err == 0.0 and par[2] == 0.0
    back, err = E.halcon_cam_par_to_camera(par)
    assert err == 0.0
    _same_camera(back, cam)


def test_halcon_division_model_fit_is_reported():
    # A modest barrel distortion of HALCON's division model, fitted by OpenCV's k1 k2 k3.
    par = ["area_scan_division", 0.008, -2000.0, 5e-6, 5e-6, 640.0, 480.0, 1280, 960]
    cam, err = E.halcon_cam_par_to_camera(par)
    # kappa < 0 and k1 < 0 are both barrel; to first order k1 = kappa * Focus^2 (normalised radius).
    assert abs(cam.dist[0] - (-2000.0 * 0.008 ** 2)) < 0.005 and 0 < err < 0.05
    back, err2 = E.camera_to_halcon_cam_par(cam, sx=5e-6)
    assert abs(back[2] - par[2]) / abs(par[2]) < 0.01 and err2 < 0.1


def test_halcon_cam_par_errors(tmp_path):
    f = tmp_path / "c.dat"
    E.write_halcon_cam_par(f, ["area_scan_division", 0.0123, 0.0, 4.65e-6, 4.66e-6, 655.3, 490.1, 1280, 960])
    f.write_text(f.read_text().replace("Cy:cy:", "Cz:cz:"))
    with pytest.raises(InputError) as e:
        E.read_halcon_cam_par(f)
    assert str(e.value) == f"{f}: Cy: missing parameter Cy"
    with pytest.raises(InputError, match="no skew"):
        E.camera_to_halcon_cam_par(Camera(K=np.array([[800, 1, 640], [0, 800, 480], [0, 0, 1.0]]), dist=np.zeros(5),
                                          image_size=(1280, 960)))


# --------------------------------------------------------------------------- OpenCV FileStorage

@pytest.mark.parametrize("ext", [".yml", ".xml"])
def test_opencv_round_trip(tmp_path, ext):
    rng = np.random.default_rng(3)
    X, Z = _poses(rng, 2)
    ex = E.Exchange(poses={"T_base_camera": X, "T_tool_board": Z}, camera=_camera(), setup=Setup.EYE_TO_HAND)
    E.write_opencv(tmp_path / f"c{ext}", ex)
    nodes = E.read_opencv_nodes(tmp_path / f"c{ext}")
    assert {"camera_matrix", "distortion_coefficients", "image_width", "image_height", "R_cam2base",
            "t_cam2base"} <= set(nodes)
    back = E.read_opencv(tmp_path / f"c{ext}")
    assert back.setup is Setup.EYE_TO_HAND
    for name in ("T_base_camera", "T_tool_board"):
        assert np.max(np.abs(back.poses[name] - ex.poses[name])) < TOL
    _same_camera(back.camera, ex.camera)


def test_opencv_reads_the_calibration_sample_layout(tmp_path):
    (tmp_path / "camera.yml").write_text(
        "%YAML:1.0\n---\nimage_width: 1920\nimage_height: 1080\ncamera_matrix: !!opencv-matrix\n   rows: 3\n"
        "   cols: 3\n   dt: d\n   data: [ 1.37e+03, 0., 9.46e+02, 0., 1.371e+03, 5.41e+02, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        "   data: [ 9.5e-02, 1.5e-01, 6.2e-04, -4.7e-03, -8.3e-01 ]\nR_cam2gripper: !!opencv-matrix\n"
        "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 0., -1., 0., 1., 0., 0., 0., 0., 1. ]\n"
        "t_cam2gripper: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0.01, 0.02, 0.1 ]\n")
    assert E.detect_format(tmp_path / "camera.yml") == "opencv"
    ex = E.read_opencv(tmp_path / "camera.yml")
    assert ex.camera.image_size == (1920, 1080) and ex.camera.K[0, 2] == 946.0 and ex.camera.dist[4] == -0.83
    assert np.array_equal(ex.poses["T_tool_camera"][:3, 3], [0.01, 0.02, 0.1])
    assert ex.implied_setup() is Setup.EYE_IN_HAND


@needs_shared
def test_opencv_reads_camodocal_files():
    ex = E.read_opencv(CAMODOCAL / "CalibratedTransform.yml")
    published = [[-0.980706, 0.184082, 0.065804, 0.007846], [0.049926, -0.089601, 0.994726, 0.083532],
                 [0.189007, 0.978818, 0.078682, -0.008718]]
    assert np.max(np.abs(ex.poses["T_tool_board"][:3] - published)) < 1e-6
    pairs = E.read_opencv(CAMODOCAL / "TransformPairsInput.yml")
    assert pairs.tool_poses.shape == (42, 4, 4)
    assert np.allclose(pairs.tool_poses[0][0], [0.63848318753984534, 0.76753379672568189, 0.056842678621069898,
                                                0.61211838349307879], atol=1e-6)


def test_opencv_errors(tmp_path):
    f = tmp_path / "bad.yml"
    f.write_text("%YAML:1.0\ncamera_matrix: [1, 2\n")
    with pytest.raises(InputError) as e:
        E.read_opencv(f)
    assert e.value.file == str(f) and e.value.reason.startswith("not an OpenCV FileStorage file")
    f.write_text("%YAML:1.0\n---\nR_cam2gripper: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                 "   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n")
    with pytest.raises(InputError) as e:
        E.read_opencv(f)
    assert str(e.value) == f"{f}: t_cam2gripper: R_cam2gripper without t_cam2gripper"


# --------------------------------------------------------------------------- ViSP

def test_visp_pose_round_trip(tmp_path):
    Ts = _poses(np.random.default_rng(4), 12)
    E.write_visp_poses(tmp_path, Ts, "cPo")
    back = E.read_visp_poses(tmp_path, "cPo")
    assert sorted(back) == list(range(1, 13))
    assert max(np.max(np.abs(back[i + 1] - T)) for i, T in enumerate(Ts)) < TOL


@needs_shared
def test_visp_reads_the_ur5e_files():
    fPe = E.read_visp_poses(VISP, "fPe")
    assert len(fPe) == 8
    assert np.allclose(fPe[1][:3, 3], [-0.34359858641, -0.0740759863834, 0.890877765151], atol=1e-15)
    cPo = E.read_visp_poses(VISP / "calibration" / "build", "cPo")
    assert len(cPo) == 8
    eMc = E.read_visp_pose(VISP / "calibration" / "build" / "eMc.yaml")       # printed with 6 digits
    assert np.max(np.abs(eMc - np.loadtxt(VISP / "calibration" / "build" / "eMc.txt"))) < 1e-6
    cam = E.read_visp_camera(VISP / "camera.xml")
    assert cam.K.tolist() == [[2751.97286, 0, 1327.83812], [0, 2744.59375, 942.308965], [0, 0, 1]]
    assert cam.image_size == (2592, 1944) and not np.any(cam.dist)
    ex = E.read_any(VISP)
    assert ex.tool_poses.shape == (8, 4, 4) and np.array_equal(ex.poses["T_tool_camera"], eMc)


def test_visp_camera_round_trip(tmp_path):
    for dist in ((0, 0, 0, 0, 0), (-0.08, 0, 0, 0, 0)):
        cam = _camera(dist)
        err = E.write_visp_camera(tmp_path / "camera.xml", cam)
        assert (err == 0) == (dist[0] == 0)
        _same_camera(E.read_visp_camera(tmp_path / "camera.xml"), cam)
    with pytest.raises(InputError, match="k2 p1 p2 k3 must be 0"):
        E.write_visp_camera(tmp_path / "c.xml", _camera())


def test_visp_errors(tmp_path):
    f = tmp_path / "pose_fPe_1.yaml"
    f.write_text("rows: 7\ncols: 1\ndata:\n  - [0]\n")
    with pytest.raises(InputError) as e:
        E.read_visp_pose(f)
    assert str(e.value) == f"{f}: rows: expected rows: 6, cols: 1, got rows: 7, cols: 1"
    f.write_text("rows: 6\ncols: 1\ndata: [1, 2, 3]\n")
    with pytest.raises(InputError) as e:
        E.read_visp_pose(f)
    assert e.value.field == "data" and "expected 6 numbers" in e.value.reason
    (tmp_path / "camera.xml").write_text("<root><camera><model><type>perspectiveProjWithoutDistortion</type>"
                                         "<px>x</px></model></camera></root>")
    with pytest.raises(InputError) as e:
        E.read_visp_camera(tmp_path / "camera.xml")
    assert e.value.field == "camera.model.px"


@needs_shared
def test_aslam_camera_reads_the_ethz_file():
    cam = E.read_aslam_camera(ETHZ / "sr300_color.yaml")
    assert cam.K[0, 0] == 610.90567088 and cam.image_size == (640, 480)
    assert cam.dist.tolist() == [0.12031771, -0.24956934, -0.00176342, -0.0018577, 0]


# --------------------------------------------------------------------------- camera section and convert

def test_camera_yaml_round_trip(tmp_path):
    E.write_camera_yaml(tmp_path / "cam.yaml", _camera())
    assert E.detect_format(tmp_path / "cam.yaml") == "camera"
    _same_camera(E.read_camera_yaml(tmp_path / "cam.yaml"), _camera())


def _convert(*argv) -> int:
    parser = argparse.ArgumentParser()
    from rwhe.cli.convert import register
    register(parser.add_subparsers())
    args = parser.parse_args(["convert", *map(str, argv)])
    return args.func(args)


@pytest.mark.parametrize("setup", [Setup.EYE_IN_HAND, Setup.EYE_TO_HAND])
@pytest.mark.parametrize("target,to", [("out.yml", None), ("out.xml", None), ("halcon", "halcon"),
                                       ("out.json", "thesis_json"), ("visp", "visp")])
def test_convert_result_and_back(tmp_path, setup, target, to):
    if to in ("thesis_json", "visp") and setup is Setup.EYE_TO_HAND:
        pytest.skip("thesis JSON and ViSP eMc are eye-in-hand")
    res = _result(setup)
    res.write(tmp_path / "r.json")
    opts = ["--to", to] if to else []
    assert _convert(tmp_path / "r.json", tmp_path / target, *opts) == 0
    back = E.read_any(tmp_path / target)
    for name, T in res.poses.items():
        if to in ("thesis_json", "visp") and name != "T_tool_camera":
            continue
        assert np.max(np.abs(back.pose(name) - T)) < TOL, name
    cam = res.camera_refined
    if to == "visp":                     # ViSP holds k1 only: camera.xml is skipped with a note
        assert back.camera is None
    elif to == "halcon":                 # K exact, the distortion fitted by HALCON's Kappa
        assert np.max(np.abs(back.camera.K - cam.K)) < TOL * 1e3 and back.camera.image_size == cam.image_size
    else:
        _same_camera(back.camera, cam if to != "thesis_json" else Camera(K=cam.K, dist=cam.dist))
    if to not in ("thesis_json", "visp"):            # both unknowns: back to a result
        assert _convert(tmp_path / target, tmp_path / "r2.json", "--setup", setup.value) == 0
        r2 = load_result(tmp_path / "r2.json")
        assert r2.method == "imported" and r2.setup is setup
        assert np.max(np.abs(r2.X - res.X)) < TOL and np.max(np.abs(r2.Z - res.Z)) < TOL


def test_convert_single_poses_tool_poses_and_cameras(tmp_path, capsys):
    res = _result()
    res.write(tmp_path / "r.json")
    _convert(tmp_path / "r.json", tmp_path / "tool_in_cam_pose.dat")
    assert np.max(np.abs(E.read_halcon_pose(tmp_path / "tool_in_cam_pose.dat") - invert(res.X))) < TOL
    _convert(tmp_path / "tool_in_cam_pose.dat", tmp_path / "eMc.yaml")          # HALCON -> ViSP
    assert np.max(np.abs(E.read_visp_pose(tmp_path / "eMc.yaml") - res.X)) < TOL
    _convert(tmp_path / "r.json", tmp_path / "poses.txt")                        # corrected tool poses
    tools = np.array([c.T_base_tool_corrected for c in res.captures])
    assert np.max(np.abs(E.read_thesis_poses(tmp_path / "poses.txt") - tools)) < TOL
    assert "wrote" in capsys.readouterr().out


@needs_shared
def test_convert_visp_camera_and_folder(tmp_path, capsys):
    _convert(VISP / "camera.xml", tmp_path / "cam.yaml", "--to", "camera")
    _same_camera(E.read_camera_yaml(tmp_path / "cam.yaml"), E.read_visp_camera(VISP / "camera.xml"))
    _convert(tmp_path / "cam.yaml", tmp_path / "campar.dat", "--to", "halcon_campar")
    cam, err = E.halcon_cam_par_to_camera(E.read_halcon_cam_par(tmp_path / "campar.dat"))
    assert err == 0
    _same_camera(cam, E.read_visp_camera(VISP / "camera.xml"))
    # ViSP's published eMc with its camera into the thesis JSON
    _convert(VISP, tmp_path / "thesis.json", "--to", "thesis_json")
    assert np.max(np.abs(E.read_thesis_json(tmp_path / "thesis.json").poses["T_tool_camera"]
                         - E.read_visp_pose(VISP / "calibration" / "build" / "eMc.yaml"))) < TOL
    assert "wrote" in capsys.readouterr().out


def test_convert_errors(tmp_path):
    res = _result()
    res.write(tmp_path / "r.json")
    with pytest.raises(InputError) as e:
        E.convert(tmp_path / "r.json", tmp_path / "x.dat")
    assert e.value.field == "--to" and e.value.reason.startswith("cannot tell the output format from the name")
    E.write_visp_pose(tmp_path / "eMc.yaml", res.X)
    with pytest.raises(InputError) as e:
        E.convert(tmp_path / "eMc.yaml", tmp_path / "r2.json")
    assert e.value.field == "T_base_board" and "needs both T_tool_camera and T_base_board" in e.value.reason
    assert not (tmp_path / "r2.json").exists()
    _result(camera=False).write(tmp_path / "nocam.json")
    with pytest.raises(InputError, match="needs camera intrinsics and the source has none; give --camera FILE"):
        E.convert(tmp_path / "nocam.json", tmp_path / "t.json", to="thesis_json")


@needs_shared
def test_convert_takes_the_camera_from_another_file(tmp_path):
    _result(camera=False).write(tmp_path / "nocam.json")
    E.convert(tmp_path / "nocam.json", tmp_path / "t.json", to="thesis_json", camera=str(VISP / "camera.xml"))
    assert E.read_thesis_json(tmp_path / "t.json").camera.K[0, 0] == 2751.97286


def test_no_test_module_reads_the_shared_datasets_past_shared_data():
    """A plain clone (no ../shared) must skip, not fail: every test finds the data through support.shared_data."""
    here = Path(__file__).resolve().parent
    joined = '"shared"' + ' / "datasets"'
    literal = re.compile(r"""Path\(\s*["'](?!/nonexistent)[^"']*shared/datasets""")
    direct = [p.name for p in sorted(here.glob("test_*.py"))
              if joined in p.read_text() or literal.search(p.read_text())]
    assert direct == [], "these find the public datasets themselves, not through support.shared_data"


def test_convert_to_urdf_writes_the_camera_mount_of_a_result_without_kinematics(tmp_path):
    # "urdf" is also a kinematics form: a result with no calibrated chain still gets its camera's fixed joint
    res = _result(Setup.EYE_IN_HAND)
    res.write(tmp_path / "r.json")
    assert _convert(tmp_path / "r.json", tmp_path / "cam.urdf", "--to", "urdf") == 0
    text = (tmp_path / "cam.urdf").read_text()
    assert '<joint name="rwhe_hand_eye_joint" type="fixed">' in text
