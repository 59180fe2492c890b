"""rwhe.compat.halcon: HALCON's operators reproduce rwhe.solve on the same input.

The reference datasets here are built by hand from the same numbers the
HALCON-style calls receive (points, pixels, robot poses through
halcon_to_matrix), then solved with rwhe.solve; poses must agree to 1e-9
(matrix entries, metres).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rwhe import Board, Camera, Capture, Corners, Dataset, solve
from rwhe.compat import halcon as H
from rwhe.datasets.synthetic import simulate
from rwhe.errors import InputError
from rwhe.poses import halcon_to_matrix, matrix_to_halcon
from rwhe.setups import Setup, invert

TOL = 1e-9
CAMERA = Camera(K=[[1000, 0, 640], [0, 1000, 480], [0, 0, 1]], dist=[0, 0, 0, 0, 0], image_size=(1280, 960))


@pytest.fixture(scope="module")
def moving():
    ds, truth = simulate("eye_in_hand", n_captures=12, seed=21, camera=CAMERA)
    return ds, truth, H.to_halcon_tuples(ds, code=2)


def _reference(t, setup: Setup) -> Dataset:
    """The dataset the tuples describe, built independently of the module."""
    pts = np.c_[t["X"], t["Y"], t["Z"]]
    robot = np.array(t["RobotPoses"]).reshape(-1, 7)
    uniq, inv = np.unique(pts, axis=0, return_inverse=True)
    caps, s = [], 0
    for i, n in enumerate(t["NumPoints"]):
        B = halcon_to_matrix(robot[i])
        uv = np.c_[t["Col"][s:s + n], t["Row"][s:s + n]]
        caps.append(Capture(tool_pose=invert(B) if setup.moving_camera else B,
                            corners=Corners(inv.reshape(-1)[s:s + n], uv), name=str(i)))
        s += n
    f, sx, sy, cx, cy = (t["CameraParam"][k] for k in (1, 3, 4, 5, 6))
    cam = Camera(K=[[f / sx, 0, cx], [0, f / sy, cy], [0, 0, 1]], dist=np.zeros(5), image_size=(1280, 960))
    return Dataset(setup=setup, captures=tuple(caps), camera=cam, board=Board("points", np.arange(len(uniq)), uniq))


def _call(t, method, quality, **kw):
    return H.hand_eye_calibration(t["X"], t["Y"], t["Z"], t["Row"], t["Col"], t["NumPoints"], t["RobotPoses"],
                                  t["CameraParam"], method, quality, **kw)


@pytest.mark.parametrize("method", ["linear", "nonlinear", "stochastic"])
def test_hand_eye_calibration_reproduces_solve(moving, method):
    ds, truth, t = moving
    cam_pose, cal_pose, quality = _call(t, method, "error_pose")
    # HALCON's model, each reading's own noise, whatever rwhe's default (auto) would choose
    ref = solve(_reference(t, Setup.EYE_IN_HAND), method, robot_errors="independent")
    assert len(cam_pose) == 7 and len(cal_pose) == 7 and cam_pose[6] == 2 and cal_pose[6] == 2
    np.testing.assert_allclose(halcon_to_matrix(cam_pose), invert(ref.X), atol=TOL)   # tool_in_cam
    np.testing.assert_allclose(halcon_to_matrix(cal_pose), ref.Z, atol=TOL)           # obj_in_base
    e = ref.errors
    np.testing.assert_allclose(quality, [e.translation_rms, e.rotation_rms_deg, e.translation_max,
                                         e.rotation_max_deg], rtol=1e-6, atol=1e-12)
    assert np.linalg.norm(ref.X[:3, 3] - truth.X[:3, 3]) < 2e-3


def test_hand_eye_calibration_is_halcons_model_where_rwhe_would_take_a_field():
    """A robot with a smooth error field: rwhe's default (auto) takes the field; the HALCON operator solves
    HALCON's model, each reading's own noise, as rwhe does with robot_errors="independent"."""
    from rwhe.datasets.synthetic import with_error_field

    ds, truth = simulate("eye_in_hand", n_captures=30, seed=5, camera=CAMERA)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.01, tilt_deg=0.3)
    t = H.to_halcon_tuples(ds, code=2)
    cam_pose, _, _ = _call(t, "stochastic", "error_pose")
    ref = _reference(t, Setup.EYE_IN_HAND)
    default, independent = solve(ref, "stochastic"), solve(ref, "stochastic", robot_errors="independent")
    assert default.extra["robot_errors"]["model"] == "correlated"
    np.testing.assert_allclose(halcon_to_matrix(cam_pose), invert(independent.X), atol=TOL)
    assert np.abs(halcon_to_matrix(cam_pose) - invert(default.X)).max() > 1e-4


def test_quality_types_and_units(moving):
    ds, truth, t = moving
    _, cal_pose, q = _call(t, "stochastic", ["error_pose", "standard_deviation", "covariance"])
    assert len(q) == 4 + 12 + 144
    sd, C = np.array(q[4:16]), np.array(q[16:]).reshape(12, 12)
    np.testing.assert_allclose(C, C.T, atol=1e-18)
    np.testing.assert_allclose(np.sqrt(np.diag(C)), sd, rtol=1e-12)
    ref = solve(_reference(t, Setup.EYE_IN_HAND), "stochastic")
    # CalibrationPose = T_base_board: its tx, ty, tz sigmas are the parent-frame translation sigmas
    np.testing.assert_allclose(sd[6:9], ref.sigmas("parent")["T_base_board"][3:], rtol=1e-5)
    # and its angles (deg) are of the order of the rotation sigmas (rad -> deg)
    rot = np.degrees(ref.sigmas()["T_base_board"][:3])
    assert 0.2 < np.linalg.norm(sd[9:12]) / np.linalg.norm(rot) < 5.0
    # CameraPose = inv(T_tool_camera): its translation sigmas follow T_camera_tool's parent (camera) frame
    X = ref.X
    Cx = ref.covariance[:6, :6]
    # inv(X Exp(xi)) = Exp(-xi) inv(X): translation of inv moves by -(v + w x t_inv) in camera axes
    t_inv = invert(X)[:3, 3]
    J = np.c_[np.array([[0, -t_inv[2], t_inv[1]], [t_inv[2], 0, -t_inv[0]], [-t_inv[1], t_inv[0], 0]]), -np.eye(3)]
    np.testing.assert_allclose(sd[:3], np.sqrt(np.diag(J @ Cx @ J.T)), rtol=1e-5)


def test_stationary_camera(moving):
    ds, truth = simulate("eye_to_hand", n_captures=12, seed=5, camera=CAMERA)
    t = H.to_halcon_tuples(ds)
    cam_pose, cal_pose, _ = _call(t, "nonlinear", "error_pose", moving_camera=False)
    ref = solve(_reference(t, Setup.EYE_TO_HAND), "nonlinear")
    np.testing.assert_allclose(halcon_to_matrix(cam_pose), invert(ref.X), atol=TOL)   # base_in_cam
    np.testing.assert_allclose(halcon_to_matrix(cal_pose), ref.Z, atol=TOL)           # obj_in_tool
    assert cam_pose[6] == 0


def test_division_model_points_are_undistorted_exactly():
    kappa, f, sx, sy, cx, cy = -800.0, 0.008, 5e-6, 5.1e-6, 630.0, 470.0
    hc = H.camera_from_halcon(["area_scan_division", f, kappa, sx, sy, cx, cy, 1280, 960])
    np.testing.assert_allclose(hc.camera.K, [[f / sx, 0, cx], [0, f / sy, cy], [0, 0, 1]])
    rng = np.random.default_rng(2)
    uv = rng.uniform([0, 0], [1280, 960], size=(50, 2))                # undistorted pixels
    u, v = (uv[:, 0] - cx) * sx, (uv[:, 1] - cy) * sy
    r2 = u ** 2 + v ** 2
    s = 2.0 / (1.0 + np.sqrt(1.0 - 4.0 * kappa * r2))                   # HALCON's distortion (inverse map)
    col, row = u * s / sx + cx, v * s / sy + cy
    np.testing.assert_allclose(hc.pixels(row, col), uv, atol=1e-9)
    legacy = H.camera_from_halcon([f, kappa, sx, sy, cx, cy, 1280, 960])
    np.testing.assert_allclose(legacy.pixels(row, col), uv, atol=1e-9)


@pytest.mark.parametrize("param, message", [
    (["area_scan_telecentric_division", 0, 0, 1e-5, 1e-5, 0, 0, 10, 10],
     "CameraParam: HALCON camera type 'area_scan_telecentric_division' is not supported"),
    (["area_scan_polynomial", 0.008, 10.0, 0, 0, 0, 0, 5e-6, 5e-6, 640, 480, 1280, 960],
     "CameraParam: HALCON's polynomial model maps distorted image points to undistorted ones"),
    ([0.0, 0, 1e-5, 1e-5, 640, 480, 1280, 960], "CameraParam: Focus 0 is a telecentric camera"),
    ([0.008, 0, 1e-5, 1e-5, 640], "CameraParam: expected a camera parameter tuple of 8 (division) or 12"),
])
def test_camera_errors(param, message):
    with pytest.raises(InputError, match="^" + re.escape(message)):
        H.camera_from_halcon(param)


def test_argument_errors(moving):
    ds, truth, t = moving
    with pytest.raises(InputError, match=r"^QualityType: Method 'linear' gives only QualityType 'error_pose'$"):
        _call(t, "linear", "covariance")
    with pytest.raises(InputError, match=r"^Method: unknown Method 'fast'; expected one of linear, nonlinear, "
                                         r"stochastic$"):
        _call(t, "fast", "error_pose")
    bad = dict(t, Row=t["Row"][:-1])
    with pytest.raises(InputError, match=r"^Row: \d+ values, but NumPoints adds up to \d+$"):
        _call(bad, "nonlinear", "error_pose")
    bad = dict(t, RobotPoses=t["RobotPoses"][:-7])
    with pytest.raises(InputError, match=r"^RobotPoses: 11 robot poses for 12 images$"):
        _call(bad, "nonlinear", "error_pose")


# --------------------------------------------------------------------------- CalibData

def _fill(ds, setup_name, method, code=0):
    cd = H.create_calib_data(setup_name, 1, 1, noise=ds.noise)
    H.set_calib_data_cam_param(cd, 0, [], H.camera_to_halcon(ds.camera))
    H.set_calib_data_calib_object(cd, 0, ds.board.points.T.reshape(-1))
    H.set_calib_data(cd, "model", "general", "optimization_method", method)
    for i, c in enumerate(ds.captures):
        H.set_calib_data_observ_points(cd, 0, 0, i, c.corners.uv[:, 1], c.corners.uv[:, 0], c.corners.ids)
        H.set_calib_data(cd, "tool", i, "tool_in_base_pose", matrix_to_halcon(c.tool_pose, code))
    return cd


@pytest.mark.parametrize("method", ["nonlinear", "stochastic"])
def test_calib_data_moving_camera(moving, method):
    ds, truth, _ = moving
    cd = _fill(ds, "hand_eye_moving_camera", method, code=2)
    errors = H.calibrate_hand_eye(cd)
    # the same input, through halcon_to_matrix as the data model receives it
    f, sx, sy, cx, cy, w, h = (H.camera_to_halcon(ds.camera)[k] for k in (1, 3, 4, 5, 6, 7, 8))
    cam = Camera(K=[[f / sx, 0, cx], [0, f / sy, cy], [0, 0, 1]], dist=np.zeros(5), image_size=(w, h))
    ref_ds = ds.replace(camera=cam, captures=tuple(
        Capture(tool_pose=halcon_to_matrix(matrix_to_halcon(c.tool_pose, 2)), corners=c.corners, name=c.name)
        for c in ds.captures))
    ref = solve(ref_ds, method)
    tic = H.get_calib_data(cd, "model", "general", "tool_in_cam_pose")
    oib = H.get_calib_data(cd, "model", "general", "obj_in_base_pose")
    assert tic[6] == 2 and oib[6] == 2
    np.testing.assert_allclose(halcon_to_matrix(tic), invert(ref.X), atol=TOL)
    np.testing.assert_allclose(halcon_to_matrix(oib), ref.Z, atol=TOL)
    e = ref.errors
    np.testing.assert_allclose(errors, [e.translation_rms, e.rotation_rms_deg, e.translation_max,
                                        e.rotation_max_deg], rtol=1e-6, atol=1e-12)
    assert H.get_calib_data(cd, "model", "general", "hand_eye_calib_error") == errors
    cam_err = H.get_calib_data(cd, "model", "general", "camera_calib_error")[0]
    assert 0.1 < cam_err < 0.6                                         # simulated pixel sigma 0.3
    if method == "stochastic":
        corr = H.get_calib_data(cd, "model", "general", "hand_eye_calib_error_corrected_tool")
        assert corr[0] < errors[0]
        rms = H.get_calib_data(cd, "model", "general", "camera_calib_error_corrected_tool")[0]
        assert rms == pytest.approx(ref.errors.reprojection_rms_px, rel=1e-9)
    else:
        with pytest.raises(InputError, match=r"item 'hand_eye_calib_error_corrected_tool' is not available"):
            H.get_calib_data(cd, "model", "general", "hand_eye_calib_error_corrected_tool")
    with pytest.raises(InputError, match=r"^DataName: 'base_in_cam_pose' belongs to the stationary camera "
                                         r"setups$"):
        H.get_calib_data(cd, "model", "general", "base_in_cam_pose")


def test_calib_data_stationary_camera_and_pose_observations():
    ds, truth = simulate("eye_to_hand", n_captures=10, seed=9, observe="board_pose")
    cd = H.create_calib_data("hand_eye_stationary_camera", 1, 1, noise=ds.noise)
    for i, c in enumerate(ds.captures):
        H.set_calib_data_observ_pose(cd, 0, 0, i, matrix_to_halcon(c.board_pose))
        H.set_calib_data(cd, "tool", i, "tool_in_base_pose", matrix_to_halcon(c.tool_pose))
    H.calibrate_hand_eye(cd)
    ref = solve(ds.replace(captures=tuple(
        Capture(tool_pose=halcon_to_matrix(matrix_to_halcon(c.tool_pose)),
                board_pose=halcon_to_matrix(matrix_to_halcon(c.board_pose)), name=c.name)
        for c in ds.captures)), "nonlinear")
    np.testing.assert_allclose(halcon_to_matrix(H.get_calib_data(cd, "model", "general", "base_in_cam_pose")),
                               invert(ref.X), atol=TOL)
    np.testing.assert_allclose(halcon_to_matrix(H.get_calib_data(cd, "model", "general", "obj_in_tool_pose")),
                               ref.Z, atol=TOL)


def test_calib_data_errors():
    with pytest.raises(InputError, match=r"^CalibSetup: unsupported CalibSetup 'calibration_object'"):
        H.create_calib_data("calibration_object", 1, 1)
    cd = H.create_calib_data("hand_eye_moving_camera", 1, 1)
    with pytest.raises(InputError, match=r"^DataName: unsupported item \('model', 'general', 'foo'\)"):
        H.set_calib_data(cd, "model", "general", "foo", 1)
    with pytest.raises(InputError, match=r"^tool_in_cam_pose: no result yet: call calibrate_hand_eye first$"):
        H.get_calib_data(cd, "model", "general", "tool_in_cam_pose")
    H.set_calib_data_observ_pose(cd, 0, 0, 0, [0, 0, 0.5, 0, 0, 0, 0])
    with pytest.raises(InputError, match=r"^capture 0: tool_in_base_pose: pose 0 has an observation but no "
                                         r"'tool_in_base_pose'$"):
        H.calibrate_hand_eye(cd)
    with pytest.raises(InputError, match=r"^CalibObjDescr: calibration plate description files"):
        H.set_calib_data_calib_object(cd, 0, "plate.cpd")


def test_docs_example_runs(capsys):
    text = (Path(__file__).resolve().parents[1] / "docs" / "halcon.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], "docs/halcon.md", "exec"), {})
    out = capsys.readouterr().out
    assert "tool_in_cam_pose" in out and "translation error" in out
