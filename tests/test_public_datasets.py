"""Readers of the public datasets (rwhe.datasets.public) against their NOTES.md.

The conventions are proven by loop consistency: with OpenCV's PARK hand-eye
solution on (tool poses, board poses), the board pose in the base (eye-in-hand)
or in the tool (eye-to-hand) must be the same for every capture.  The spreads
reproduce the figures of each folder's NOTES.md within a factor 1.5; an
inverted or mis-scaled pose gives spreads tens of times larger.  Board poses
come from the files (poses sources) or from our own PnP on the stored or
freshly detected corners (cv2 directly, independent of rwhe.vision.detection), except
the two small koide ChArUco sessions, which go through rwhe.vision.detection.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rwhe.errors import InputError
from rwhe.problem import Corners, Dataset
from rwhe.setups import Setup, invert
from support.shared_data import SHARED_DATASETS, SKIP_REASON

cv2 = pytest.importorskip("cv2")
public = pytest.importorskip("rwhe.datasets.public")


ROOT = SHARED_DATASETS
pytestmark = pytest.mark.skipif(ROOT is None, reason=SKIP_REASON)

# Named tolerances.
FACTOR = 1.5                 # measured spread vs NOTES.md spread
RIGID_TOL = 1e-9             # |R^T R - I| after the readers' projection onto SO(3)


def _path(name: str) -> Path:
    return ROOT / name


# --------------------------------------------------------------------------- oracle


def _pnp(ds: Dataset) -> np.ndarray:
    """T_camera_board of every capture (n, 4, 4): the file's board pose, or PnP on the corners."""
    out = []
    for c in ds.captures:
        if c.board_pose is not None:
            out.append(c.board_pose)
            continue
        obj = ds.board.lookup(c.corners.ids)
        ok, rvec, tvec = cv2.solvePnP(obj, c.corners.uv, ds.camera.K, ds.camera.dist)
        assert ok, c.name
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        out.append(T)
    return np.stack(out)


def _angle_deg(R: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))


def _mean_pose(Ts: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(Ts[:, :3, :3].sum(axis=0))
    out = np.eye(4)
    out[:3, :3] = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    out[:3, 3] = Ts[:, :3, 3].mean(axis=0)
    return out


def _park(ds: Dataset, X: np.ndarray | None = None):
    """(X, Z, translation spread mm, mean rotation spread deg) of the PARK solution.

    eye-in-hand: X = T_tool_camera, Z_i = T_base_tool_i X T_camera_board_i;
    eye-to-hand: X = T_base_camera (OpenCV fed with inv(T_base_tool)),
    Z_i = inv(T_base_tool_i) X T_camera_board_i = T_tool_board.
    Spread: RMS distance of the Z_i translations to their mean, and the mean
    angle of the Z_i rotations to their chordal mean.  A given ``X`` skips PARK.
    """
    A = _pnp(ds)
    G = ds.tool_poses if ds.setup.moving_camera else invert(ds.tool_poses)
    if X is None:
        R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G],
                                    [a[:3, :3] for a in A], [a[:3, 3] for a in A],
                                    method=cv2.CALIB_HAND_EYE_PARK)
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, t.ravel()
    Zs = G @ X @ A
    Z = _mean_pose(Zs)
    t_mm = 1000 * np.sqrt(np.mean(np.sum((Zs[:, :3, 3] - Z[:3, 3]) ** 2, axis=1)))
    r_deg = float(_angle_deg(np.swapaxes(Zs[:, :3, :3], 1, 2) @ Z[:3, :3]).mean())
    return X, Z, float(t_mm), r_deg


def _diff(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(translation difference mm, rotation difference deg) of two poses."""
    return (float(1000 * np.linalg.norm(A[:3, 3] - B[:3, 3])),
            float(_angle_deg(A[:3, :3].T @ B[:3, :3])))


def _with_cv2_corners(ds: Dataset, find) -> Dataset:
    """Captures with corners found by ``find(grey) -> uv`` (ids 0..n-1, OpenCV order)."""
    caps = []
    for c in ds.captures:
        uv = find(cv2.imread(c.image, cv2.IMREAD_GRAYSCALE))
        assert uv is not None, c.image
        caps.append(replace(c, corners=Corners(np.arange(len(uv)), uv)))
    return ds.replace(captures=tuple(caps))


def _circles(grey):
    ok, pts = cv2.findCirclesGrid(255 - grey, (7, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    return pts.reshape(-1, 2) if ok else None


def _chessboard_11x9(grey):
    ok, pts = cv2.findChessboardCorners(grey, (11, 9))
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    return cv2.cornerSubPix(grey, pts, (5, 5), (-1, -1), crit).reshape(-1, 2)


# --------------------------------------------------------------------------- datasets


@functools.lru_cache(maxsize=None)
def _load(key: str) -> Dataset:
    L = {
        "tabb_poses": lambda: public.load_tabb(_path("tabb_ds1"), source="poses"),
        "tabb_corners": lambda: public.load_tabb(_path("tabb_ds1"), source="corners"),
        "tabb_images": lambda: public.load_tabb(_path("tabb_ds1"), detect=False),
        "kuka1_corners": lambda: public.load_kuka(_path("rwhe_calib_kuka_1"), source="corners"),
        "kuka1_images": lambda: public.load_kuka(_path("rwhe_calib_kuka_1"), detect=False),
        "kuka3_corners": lambda: public.load_kuka(_path("rwhe_calib_kuka_3"), source="corners"),
        "kuka3_images": lambda: public.load_kuka(_path("rwhe_calib_kuka_3"), detect=False),
        "koide_a": lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="calib_a",
                                             detect=False),
        "koide_b": lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="calib_b",
                                             detect=False),
        "koide_1006": lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="20231006",
                                                detect=False),
        "koide_0920": lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="20230920",
                                                detect=False),
        "open3dv_eih": lambda: public.load_open3dv(_path("open3dv_xema"), detect=False),
        "open3dv_eth": lambda: public.load_open3dv(_path("open3dv_xema"), setup="eye_to_hand", detect=False),
        "ur5e_poses": lambda: public.load_ur5e_visp(_path("ur5e_visp_jih189"), source="poses"),
        "ur5e_images": lambda: public.load_ur5e_visp(_path("ur5e_visp_jih189"), detect=False),
        "ethz": lambda: public.load_ethz(_path("ethz_robot_arm_real")),
        "camodocal": lambda: public.load_camodocal(_path("camodocal_example_poses")),
    }
    return L[key]()


COUNTS = {  # key: (captures, setup, what each capture carries)
    "tabb_poses": (88, Setup.EYE_IN_HAND, "board_pose"),
    "tabb_corners": (88, Setup.EYE_IN_HAND, "corners"),
    "tabb_images": (88, Setup.EYE_IN_HAND, "image"),
    "kuka1_corners": (30, Setup.EYE_IN_HAND, "corners"),
    "kuka1_images": (13, Setup.EYE_IN_HAND, "image"),
    "kuka3_corners": (29, Setup.EYE_IN_HAND, "corners"),
    "kuka3_images": (13, Setup.EYE_IN_HAND, "image"),
    "koide_a": (22, Setup.EYE_IN_HAND, "image"),
    "koide_b": (19, Setup.EYE_IN_HAND, "image"),
    "koide_1006": (7, Setup.EYE_IN_HAND, "image"),
    "koide_0920": (6, Setup.EYE_IN_HAND, "image"),
    "open3dv_eih": (8, Setup.EYE_IN_HAND, "image"),
    "open3dv_eth": (5, Setup.EYE_TO_HAND, "image"),
    "ur5e_poses": (8, Setup.EYE_IN_HAND, "board_pose"),
    "ur5e_images": (8, Setup.EYE_IN_HAND, "image"),
    "ethz": (60, Setup.EYE_IN_HAND, "board_pose"),
    "camodocal": (42, Setup.EYE_TO_HAND, "board_pose"),
}


@pytest.mark.parametrize("key", sorted(COUNTS))
def test_capture_counts_setup_and_content(key):
    n, setup, carries = COUNTS[key]
    ds = _load(key)
    assert len(ds) == n
    assert ds.setup is setup
    assert Path(ds.source).is_dir()
    for c in ds.captures:
        assert getattr(c, carries) is not None, c.name
        assert c.name
        if c.image is not None:
            assert os.path.isabs(c.image)
            assert Path(c.image).stem == c.name
    if carries == "image":
        assert all(Path(c.image).is_file() for c in ds.captures)
    if carries in ("image", "corners"):
        assert ds.camera is not None and ds.board is not None


@pytest.mark.parametrize("key", sorted(COUNTS))
def test_tool_and_board_poses_are_rigid_and_in_metres(key):
    ds = _load(key)
    B = ds.tool_poses
    R = B[:, :3, :3]
    assert np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() < RIGID_TOL
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(B[:, 3], [0, 0, 0, 1])
    reach = np.linalg.norm(B[:, :3, 3], axis=1)
    # Arms of 0.5-2.5 m reach: tool positions between 0.1 m and 2.5 m from the base.
    assert 0.1 < reach.min() and reach.max() < 2.5, (reach.min(), reach.max())
    for c in ds.captures:
        if c.board_pose is not None:
            T = c.board_pose
            assert np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max() < RIGID_TOL
            assert 0.05 < T[2, 3] < 3.0, (c.name, T[:3, 3])   # in front of the camera, metres


# (key, NOTES.md translation spread mm, rotation spread deg)
LOOP = [
    ("tabb_poses", 7.7, 0.335),
    ("tabb_corners", 7.1, 0.40),       # with Tabb's intrinsics; NOTES' 9.9 / 0.53 used ours
    ("kuka1_corners", 1.7, 0.05),
    ("kuka3_corners", 2.3, 0.068),
    ("ur5e_poses", 17.9, 2.4),
    ("ethz", 3.9, 0.48),
    ("camodocal", 6.8, 2.4),
]


@pytest.mark.parametrize("key,t_mm,r_deg", LOOP)
def test_loop_consistency_reproduces_notes(key, t_mm, r_deg):
    _, _, t, r = _park(_load(key))
    assert t_mm / FACTOR < t < t_mm * FACTOR, t
    assert r_deg / FACTOR < r < r_deg * FACTOR, r


@pytest.mark.parametrize("key,find,t_mm,r_deg", [
    ("open3dv_eih", _circles, 0.7, 0.038),
    ("open3dv_eth", _circles, 0.3, 0.083),
    ("koide_a", _chessboard_11x9, 7.3, 0.64),
])
def test_loop_consistency_with_cv2_detections(key, find, t_mm, r_deg):
    _, _, t, r = _park(_with_cv2_corners(_load(key), find))
    assert t_mm / FACTOR < t < t_mm * FACTOR, t
    assert r_deg / FACTOR < r < r_deg * FACTOR, r


@pytest.mark.parametrize("session,t_mm,r_deg", [("20231006", 8.3, 1.48), ("20230920", 3.2, 1.18)])
def test_koide_charuco_sessions_end_to_end(session, t_mm, r_deg):
    pytest.importorskip("rwhe.vision.detection")
    ds = public.load_koide(_path("koide3_st_handeye_graph_pr8") / "calibration_data" / session)
    assert len(ds) == {"20231006": 7, "20230920": 6}[session] and ds.has_corners
    _, _, t, r = _park(ds)
    assert t_mm / FACTOR < t < t_mm * FACTOR, t
    assert r_deg / FACTOR < r < r_deg * FACTOR, r


@pytest.mark.parametrize("key,find", [
    ("tabb_poses", None), ("kuka1_corners", None), ("camodocal", None), ("open3dv_eih", _circles),
])
def test_inverted_tool_poses_are_far_worse(key, find):
    ds = _load(key) if find is None else _with_cv2_corners(_load(key), find)
    _, _, t_good, _ = _park(ds)
    flipped = ds.replace(captures=tuple(replace(c, tool_pose=invert(c.tool_pose)) for c in ds.captures))
    _, _, t_bad, _ = _park(flipped)
    assert t_bad > 5 * t_good and t_bad > 30.0, (t_good, t_bad)


# --------------------------------------------------------------------------- published and NOTES X


def test_tabb_published_reproduces_tabb_rotation_error_and_fits_the_loop():
    ds = _load("tabb_poses")
    pub = public.tabb_published(_path("tabb_ds1"))
    X, Z = pub["T_tool_camera"], pub["T_base_board"]
    A = np.stack([c.board_pose for c in ds.captures])          # T_cam_world
    B = ds.tool_poses                                          # T_base_tool
    # Tabb: A_i X_t = Z_t B_i with X_t = inv(T_base_board), Z_t = inv(T_tool_camera), B_i = inv(T_base_tool).
    lhs, rhs = A @ invert(Z), invert(X) @ invert(B)
    err = _angle_deg(np.swapaxes(lhs[:, :3, :3], 1, 2) @ rhs[:, :3, :3]).mean()
    assert abs(err - 0.387775) < 0.002, err                    # details.txt: 0.387775
    # The published pair fits our poses better than PARK (Tabb's method is iterative).
    Xp, Zp, t_park, _ = _park(ds)
    _, Zmean, t_pub, r_pub = _park(ds, X=X)
    assert t_pub < t_park and r_pub < 0.5
    assert _diff(Zmean, Z)[0] < 10.0
    # NOTES: the data pins the translation poorly (rotations span about +-15 deg).
    dt, dr = _diff(Xp, X)
    assert dt < 70.0 and dr < 1.0, (dt, dr)
    dt, dr = _diff(Zp, Z)
    assert dt < 70.0 and dr < 1.0, (dt, dr)


def test_tabb_world_frame_is_the_chessboard_turned_90_deg():
    """cali.txt's world frame vs Board.chessboard(6, 8, 0.0285) on the derived corners:
    T_world_board = Rz(+90 deg) with the board origin 7 squares along world x."""
    A_world = _pnp(_load("tabb_poses"))
    A_board = _pnp(_load("tabb_corners"))
    D = invert(A_world) @ A_board                             # T_world_board per view
    expected = np.array([[0, -1, 0, 7 * 0.0285], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    per_view = np.array([_diff(Di, expected) for Di in D])      # single PnP poses at 2 m: noisy tilt
    assert np.all(per_view < [20.0, 3.0]), per_view.max(axis=0)
    assert np.all(np.median(per_view, axis=0) < [1.0, 0.2]), np.median(per_view, axis=0)
    dt, dr = _diff(_mean_pose(D), expected)
    assert dt < 1.0 and dr < 0.2, (dt, dr)


def test_tabb_corners_fit_board_ids():
    ds = _load("tabb_corners")
    assert np.array_equal(ds.board.ids, np.arange(48)) and (ds.board.cols, ds.board.rows) == (6, 8)
    for c in ds.captures[:20]:
        obj = ds.board.lookup(c.corners.ids)
        ok, rvec, tvec = cv2.solvePnP(obj, c.corners.uv, ds.camera.K, ds.camera.dist)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, ds.camera.K, ds.camera.dist)
        assert np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - c.corners.uv) ** 2, axis=1))) < 0.3
        assert tvec[2, 0] > 1.5                                # the board is about 2 m away


def test_ur5e_published_emc_agrees_with_park():
    pub = public.ur5e_published(_path("ur5e_visp_jih189"))["T_tool_camera"]
    X, _, _, _ = _park(_load("ur5e_poses"))
    dt, dr = _diff(X, pub)
    assert dt < 8.0 and dr < 1.0, (dt, dr)                     # NOTES: about 6-7 mm, under 1 deg


@pytest.mark.parametrize("key,find,t_notes,tol_mm", [
    ("kuka1_corners", None, (0.2593, 0.0327, -0.1036), 1.0),
    ("kuka3_corners", None, (0.2524, 0.0332, -0.1037), 1.0),
    ("open3dv_eih", _circles, (0.2205, 0.0688, -0.1777), 1.0),
    ("open3dv_eth", _circles, (0.910, 0.116, 1.351), 2.0),
    ("ethz", None, (-0.0021, -0.0171, 0.0014), 4.0),
])
def test_park_X_matches_notes(key, find, t_notes, tol_mm):
    ds = _load(key) if find is None else _with_cv2_corners(_load(key), find)
    X, _, _, _ = _park(ds)
    assert 1000 * np.linalg.norm(X[:3, 3] - t_notes) < tol_mm, X[:3, 3]


def test_camodocal_tool_board_matches_notes():
    _, Z, _, _ = _park(_load("camodocal"))                      # T_ee_marker
    R_notes = np.array([[-0.9966, 0.0774, 0.0297], [0.0289, -0.0112, 0.9995], [0.0777, 0.9969, 0.0089]])
    assert 1000 * np.linalg.norm(Z[:3, 3] - [0.0135, 0.108, -0.0014]) < 3.0
    assert _angle_deg(Z[:3, :3].T @ R_notes) < 0.5


def test_ethz_time_offset_improves_the_loop():
    _, _, t_zero, _ = _park(public.load_ethz(_path("ethz_robot_arm_real"), time_offset_s=0.0))
    _, _, t_best, _ = _park(_load("ethz"))
    assert t_best < 0.85 * t_zero, (t_best, t_zero)


# --------------------------------------------------------------------------- details


def test_kuka_image_NN_goes_with_pose_line_NN():
    rows = np.loadtxt(_path("rwhe_calib_kuka_1") / "RobotPosesVec.txt")
    images = _load("kuka1_images")
    assert [c.name for c in images.captures] == ["01", "05", "09", "12", "13", "14", "16", "18", "20",
                                                 "22", "24", "27", "29"]
    corners = {c.name: c for c in _load("kuka1_corners").captures}
    for c in images.captures:
        assert np.allclose(c.tool_pose, rows[int(c.name) - 1].reshape(4, 4), atol=1e-6)
        assert np.array_equal(c.tool_pose, corners[c.name].tool_pose)
        assert corners[c.name].image == c.image
    assert corners["02"].image is None                          # not copied


def test_kuka_cameras_are_the_derived_intrinsics():
    assert _load("kuka1_corners").camera.fx == pytest.approx(2057.9748)
    assert _load("kuka3_corners").camera.fx == pytest.approx(2068.0802)
    assert _load("kuka1_corners").board.type == "chessboard"
    assert (_load("kuka3_corners").board.type, _load("kuka3_corners").board.ids.size) == ("charuco", 88)


def test_tabb_sources_share_tool_poses_and_tabb_intrinsics():
    a, b, c = _load("tabb_poses"), _load("tabb_corners"), _load("tabb_images")
    assert np.array_equal(a.tool_poses, b.tool_poses) and np.array_equal(a.tool_poses, c.tool_poses)
    assert a.camera.fx == pytest.approx(1081.59) and a.camera.dist[0] == pytest.approx(-0.223875)
    assert a.board is None                                       # Tabb's world frame is not the board's
    assert [x.name for x in c.captures[:3]] == ["image00", "image01", "image02"]


def test_slerp_halfway_and_shorter_arc():
    from rwhe.datasets import public_more  # the ETH reader's interpolation lives beside it
    q0 = np.array([[0.0, 0, 0, 1]])
    h = np.sqrt(0.5)
    q1 = np.array([[0, 0, h, h]])                                # 90 deg about z, x y z w
    mid = public_more._slerp(q0, q1, np.array([0.5]))
    assert np.allclose(mid, [[0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)]])
    assert np.allclose(np.abs(public_more._slerp(q0, -q1, np.array([0.5]))), np.abs(mid))
    assert np.allclose(public_more._slerp(q0, q0, np.array([0.3])), q0)


@pytest.mark.parametrize("folder,kw,n", [
    ("tabb_ds1", {"source": "poses"}, 88),
    ("rwhe_calib_kuka_3", {"source": "corners"}, 29),
    ("koide3_st_handeye_graph_pr8", {"detect": False}, 22),
    ("koide3_st_handeye_graph_pr8/calibration_data/calib_b", {"detect": False}, 19),
    ("open3dv_xema", {"detect": False}, 8),
    ("open3dv_xema/input_EyeToHand", {"detect": False}, 5),
    ("ur5e_visp_jih189", {"source": "poses"}, 8),
    ("ethz_robot_arm_real", {"n_samples": 20}, 20),
    ("camodocal_example_poses", {}, 42),
])
def test_load_public_dispatches_on_the_folder(folder, kw, n):
    assert len(public.load_public(_path(folder), **kw)) == n


# --------------------------------------------------------------------------- bad input


def test_unknown_folder_names_it(tmp_path):
    with pytest.raises(InputError) as e:
        public.load_public(tmp_path)
    assert str(e.value) == (f"{tmp_path}: not a known public dataset folder (tabb, kuka, koide, open3dv, "
                            "ur5e_visp, ethz, camodocal, franka_fr3, positioner)")


def test_unknown_source_and_session():
    with pytest.raises(InputError) as e:
        public.load_tabb(_path("tabb_ds1"), source="pictures")
    assert str(e.value) == (f"{_path('tabb_ds1')}: source: unknown source 'pictures'; "
                            "expected one of images, corners, poses")
    with pytest.raises(InputError) as e:
        public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="calib_c")
    assert str(e.value) == (f"{_path('koide3_st_handeye_graph_pr8') / 'calibration_data'}: session: unknown "
                            "session 'calib_c'; expected one of calib_a, calib_b, 20231006, 20230920")


def test_bad_robot_matrix_names_file_capture_and_field(tmp_path):
    rng = np.random.default_rng(0)
    M = np.eye(4)
    M[:3, :3] = rng.normal(size=(3, 3))                         # not a rotation
    (tmp_path / "robot_cali.txt").write_text("1\n" + "\n".join(" ".join(map(str, r)) for r in M) + "\n")
    with pytest.raises(InputError) as e:
        public.load_tabb(tmp_path, source="poses")
    assert e.value.file == str(tmp_path / "robot_cali.txt")
    assert (e.value.capture, e.value.field) == (0, "T_hand_base")
    assert e.value.reason.startswith("not a rigid transform")


def test_missing_pose_file_is_named(tmp_path):
    with pytest.raises(InputError) as e:
        public.load_camodocal(tmp_path)
    assert str(e.value) == f"{tmp_path / 'TransformPairsInput.yml'}: missing TransformPairsInput.yml"


# --------------------------------------------------------------------------- slow: full image pipeline


@pytest.mark.slow
@pytest.mark.parametrize("name,call,t_mm,r_deg", [
    ("tabb images", lambda: public.load_tabb(_path("tabb_ds1")), 7.1, 0.40),
    ("kuka_1 images", lambda: public.load_kuka(_path("rwhe_calib_kuka_1")), 1.8, 0.054),
    ("kuka_3 images", lambda: public.load_kuka(_path("rwhe_calib_kuka_3")), 2.5, 0.077),
    ("koide calib_a", lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8")), 7.3, 0.64),
    ("koide calib_b", lambda: public.load_koide(_path("koide3_st_handeye_graph_pr8"), session="calib_b"),
     5.4, 0.39),
    ("open3dv", lambda: public.load_open3dv(_path("open3dv_xema")), 0.7, 0.038),
    ("ur5e images", lambda: public.load_ur5e_visp(_path("ur5e_visp_jih189")), 17.9, 2.4),
])
def test_images_detected_end_to_end(name, call, t_mm, r_deg):
    pytest.importorskip("rwhe.vision.detection")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                          # no view dropped, no symmetry undecided
        ds = call()
    assert ds.has_corners and all(c.corners is not None for c in ds.captures)
    _, _, t, r = _park(ds)
    assert t_mm / FACTOR < t < t_mm * FACTOR, (name, t)
    assert r_deg / FACTOR < r < r_deg * FACTOR, (name, r)
