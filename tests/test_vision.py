"""The image front end: boards, detection, symmetry resolution, PnP.

Synthetic images are rendered here with a known camera and pose (exact
area-sampled chessboards, 4x4 supersampling, slight blur and noise), so the
projected corners are the ground truth.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from rwhe.errors import InputError
from rwhe.geometry import rotation_angle
from rwhe.problem import Board, Camera, Capture, Corners, Dataset
from rwhe.setups import Setup, invert
from rwhe.vision import detection as V
from support.shared_data import SHARED_DATASETS, needs

DATA = SHARED_DATASETS or Path("/nonexistent")
TABB = DATA / "tabb_ds1"
XEMA = DATA / "open3dv_xema" / "input_EyeInHand"

K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
SIZE = (640, 480)


# ---------------------------------------------------------------------------
# helpers


def rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    R, _ = cv2.Rodrigues(a * math.radians(deg))
    return R


def pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def look_at(eye, target, roll_deg=0.0):
    """T_camera_board of a camera at ``eye`` (board frame, m) looking at ``target``,
    image down ~ board +y, then rolled about the optical axis."""
    z = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    up = np.array([0.0, 1.0, 0.0])
    y = up - up @ z * z
    y /= np.linalg.norm(y)
    R_board_camera = np.stack([np.cross(y, z), y, z], axis=1) @ rot([0, 0, 1], roll_deg)
    return invert(pose(R_board_camera, eye))


def project(T_camera_board, points, K=K):
    p = points @ T_camera_board[:3, :3].T + T_camera_board[:3, 3]
    uv = p @ K.T
    return uv[:, :2] / uv[:, 2:]


def render_chessboard(board, T_camera_board, rng, *, size=SIZE, ss=4, blur=0.6, noise=2.0):
    """Grey image of a chessboard (cols+1 x rows+1 squares, one-square white margin)."""
    w, h = size
    H = K @ np.column_stack([T_camera_board[:3, 0], T_camera_board[:3, 1], T_camera_board[:3, 3]])
    Hinv = np.linalg.inv(H)
    X, Y = np.meshgrid((np.arange(w * ss) + 0.5) / ss - 0.5, (np.arange(h * ss) + 0.5) / ss - 0.5)
    q = np.einsum("ij,jhw->ihw", Hinv, np.stack([X, Y, np.ones_like(X)]))
    x, y = q[0] / q[2], q[1] / q[2]
    s, c, r = board.square, board.cols, board.rows
    inside = (x > -s) & (x < c * s) & (y > -s) & (y < r * s)
    margin = (x > -2 * s) & (x < (c + 1) * s) & (y > -2 * s) & (y < (r + 1) * s)
    black = ((np.floor(x / s) + np.floor(y / s)) % 2 == 0) & inside
    img = np.where(margin & (q[2] > 0), 220.0, 90.0)
    img[black] = 30.0
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def spread(T):
    """RMS translation (m) and rotation (deg) of poses (n, 4, 4) about their mean."""
    t = T[:, :3, 3]
    dt = np.sqrt(np.mean(np.sum((t - t.mean(axis=0)) ** 2, axis=1)))
    U, _, Vt = np.linalg.svd(T[:, :3, :3].sum(axis=0))
    Rm = U @ Vt
    ang = np.arccos(np.clip((np.einsum("ij,nij->n", Rm, T[:, :3, :3]) - 1) / 2, -1, 1))
    return dt, math.degrees(np.sqrt(np.mean(ang ** 2)))


def relabel(corners, perm):
    ids = perm[corners.ids]
    o = np.argsort(ids)
    return Corners(ids[o], corners.uv[o])


def corner_errors(dataset, truth_poses):
    """Per capture RMS (px) between corners and the projection of their ids' truth."""
    return np.array([np.sqrt(np.mean(np.sum((c.corners.uv - project(T, dataset.board.lookup(c.corners.ids))) ** 2,
                                            axis=1))) for c, T in zip(dataset.captures, truth_poses)])


def eye_in_hand_views(rolls, rng, setup=Setup.EYE_IN_HAND, board=None):
    """Known X, Z and robot poses: camera poses looking at the board from ~0.5 m."""
    board = board or Board.chessboard(7, 5, 0.03)
    X = pose(rot([0.3, -0.2, 1], 25), [0.03, -0.05, 0.1])           # T_tool_camera | T_base_camera
    Z = pose(rot([1, 0.4, 0.2], 160), [0.6, 0.1, -0.05])            # T_base_board  | T_tool_board
    A = []
    for roll in rolls:
        eye = board.center + np.r_[rng.uniform(-0.15, 0.15, 2), -rng.uniform(0.4, 0.55)]
        A.append(look_at(eye, board.center + np.r_[rng.uniform(-0.02, 0.02, 2), 0], roll + rng.normal(0, 4)))
    A = np.stack(A)
    B = Z @ invert(A) @ invert(X) if setup == Setup.EYE_IN_HAND else X @ A @ invert(Z)
    return board, A, B


# ---------------------------------------------------------------------------
# boards


def test_make_board_follows_opencv_points():
    ch = V.make_board("charuco", cols=5, rows=4, square=0.04, marker=0.03, dictionary="DICT_5X5_100")
    assert ch.ids.tolist() == list(range(12))
    np.testing.assert_allclose(ch.points[[0, 1, 4]], [[0.04, 0.04, 0], [0.08, 0.04, 0], [0.04, 0.08, 0]])
    grid = V.make_board("aruco_grid", cols=3, rows=2, marker=0.04, separation=0.01, dictionary="DICT_4X4_50")
    assert grid.ids[:5].tolist() == [0, 1, 2, 3, 4] and grid.ids.size == 24
    np.testing.assert_allclose(grid.points[4:8, :2], [[0.05, 0], [0.09, 0], [0.09, 0.04], [0.05, 0.04]])
    assert isinstance(V.opencv_board(grid), cv2.aruco.GridBoard)
    circ = V.make_board("circles", cols=7, rows=11, spacing=0.02, asymmetric=True)
    np.testing.assert_allclose(circ.lookup([0, 7, 8, 76]), [[0, 0, 0], [0.01, 0.01, 0], [0.03, 0.01, 0],
                                                            [0.12, 0.1, 0]])
    assert V.make_board("chessboard", cols=6, rows=8, square=0.0285).points[7].tolist() == [0.0285, 0.0285, 0]
    with pytest.raises(InputError, match="^board.dictionary: unknown ArUco dictionary 'DICT_9X9'"):
        V.make_board("charuco", cols=5, rows=4, square=0.04, marker=0.03, dictionary="DICT_9X9")
    with pytest.raises(InputError, match=r"^board.marker: marker 0.05 must be smaller than square 0.04$"):
        V.make_board("charuco", cols=5, rows=4, square=0.04, marker=0.05, dictionary="DICT_5X5_100")


def test_aruco_grid_corner_ids_and_pixels():
    board = V.make_board("aruco_grid", cols=3, rows=2, marker=0.04, separation=0.01, dictionary="DICT_4X4_50")
    img = V.opencv_board(board).generateImage((320, 220), marginSize=20)     # 0.5 mm per pixel
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    rep = V.detect(img, board)
    assert rep.found and rep.corners.ids.tolist() == list(range(24))
    truth = 20 + board.lookup(rep.corners.ids)[:, :2] / 0.0005 - 0.5
    assert np.abs(rep.corners.uv - truth).max() < 0.3


# ---------------------------------------------------------------------------
# (a) chessboard accuracy on a rendered view


def test_chessboard_rendered_subpixel_accuracy():
    rng = np.random.default_rng(1)
    board = Board.chessboard(7, 5, 0.03)
    T = look_at(board.center + [0.12, -0.08, -0.45], board.center, roll_deg=8)
    rep = V.detect(cv2.cvtColor(render_chessboard(board, T, rng, ss=3), cv2.COLOR_GRAY2BGR), board)
    assert rep.found and rep.refined and rep.reason == "" and rep.n_corners == 35 and rep.image is None
    assert rep.corners.ids.tolist() == list(range(35))
    err = np.linalg.norm(rep.corners.uv - project(T, board.points), axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.1, np.sqrt(np.mean(err ** 2))


def test_canonical_order_is_right_handed_with_id0_top_left():
    board = Board.chessboard(4, 3, 1.0)
    uv = project(look_at(board.center + [0, 0, -5], board.center), board.points)
    for perm in (np.arange(12), np.arange(12)[::-1], np.arange(12).reshape(3, 4)[:, ::-1].ravel(),
                 np.arange(12).reshape(3, 4)[::-1].ravel()):
        np.testing.assert_allclose(V.canonical_grid(uv[perm], 4, 3), uv)


# ---------------------------------------------------------------------------
# (b) symmetric-board ambiguity over several views


def test_resolve_symmetry_recovers_rendered_rotated_views(tmp_path):
    rng = np.random.default_rng(2)
    rolls = [0, 10, -10, 180, 5, -5, 15, 0, 170, -15]                  # views 3 and 8 seen upside down
    board, A, B = eye_in_hand_views(rolls, rng)
    caps = []
    for i, (T, Tb) in enumerate(zip(A, B)):
        cv2.imwrite(str(tmp_path / f"v{i}.png"), render_chessboard(board, T, rng, ss=2))
        caps.append(Capture(Tb, image=f"v{i}.png"))
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=Camera(K, np.zeros(5), SIZE), board=board,
                 source=str(tmp_path / "dataset.yaml"))
    raw, _ = V.detect_captures(ds, resolve=False)
    err_raw = corner_errors(raw, A)
    assert np.flatnonzero(err_raw > 1).tolist() == [3, 8]             # canonical order is wrong there
    perms = V.grid_perms(7, 5)
    scrambled = [1, 4, 8]                                                # relabel some more by 180 deg
    raw = raw.replace(captures=[Capture(c.tool_pose, relabel(c.corners, perms[1]), image=c.image)
                                if i in scrambled else c for i, c in enumerate(raw.captures)])
    fixed, flipped = V.resolve_symmetry(raw)
    assert flipped == [1, 3, 4]
    err = corner_errors(fixed, A)
    assert err.max() < 0.15, err
    # detect_captures resolves by itself
    direct, reports = V.detect_captures(ds)
    assert all(r.found for r in reports) and corner_errors(direct, A).max() < 0.15


@pytest.mark.parametrize("setup", [Setup.EYE_IN_HAND, Setup.EYE_TO_HAND])
def test_resolve_symmetry_square_board_all_four_turns(setup):
    rng = np.random.default_rng(3)
    board = Board.chessboard(6, 6, 0.025)
    _, A, B = eye_in_hand_views(rng.uniform(-20, 20, 12), rng, setup=setup, board=board)
    cam = Camera(K, np.zeros(5), SIZE)
    perms = V.grid_perms(6, 6)
    turns = np.r_[0, 0, 0, 0, 0, 0, 1, 2, 3, 1, 2, 3]
    caps = [Capture(Tb, relabel(Corners(board.ids, project(T, board.points) + rng.normal(0, 0.2, (36, 2))),
                                perms[g])) for T, Tb, g in zip(A, B, turns)]
    fixed, flipped, info = V.resolve_symmetry(Dataset(setup, caps, camera=cam, board=board), details=True)
    assert flipped == list(range(6, 12)) and info.undecided == ()
    assert [(t // 90 + g) % 4 for t, g in zip(info.turns_deg, turns)] == [0] * 12
    assert min(info.margin_deg) > 20
    assert corner_errors(fixed, A).max() < 1.0


def test_resolve_symmetry_keeps_undecided_views():
    rng = np.random.default_rng(8)
    board, A, B = eye_in_hand_views([0, 5, 10], rng)
    caps = [Capture(Tb, Corners(board.ids, project(T, board.points))) for T, Tb in zip(A, B)]
    caps[2] = Capture(B[2], relabel(caps[2].corners, V.grid_perms(7, 5)[1]))
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=Camera(K, np.zeros(5), SIZE), board=board)
    assert V.resolve_symmetry(ds)[1] == [2]
    with pytest.warns(V.SymmetryWarning, match="undecided for captures 0, 2 .*kept the detected order"):
        same, flipped, info = V.resolve_symmetry(ds, min_margin_deg=1000, details=True)
    assert flipped == [] and info.undecided == (0, 2)


def test_resolve_symmetry_needs_camera_and_leaves_asymmetric_boards():
    rng = np.random.default_rng(4)
    board, A, B = eye_in_hand_views([0, 5, 10], rng)
    caps = [Capture(Tb, Corners(board.ids, project(T, board.points))) for T, Tb in zip(A, B)]
    with pytest.raises(InputError, match="^camera: a camera .K, dist. is needed"):
        V.resolve_symmetry(Dataset(Setup.EYE_IN_HAND, caps, board=board))
    pts = Board.from_points({i: p for i, p in enumerate(board.points)})
    same, flipped = V.resolve_symmetry(Dataset(Setup.EYE_IN_HAND, caps, board=pts))
    assert flipped == [] and same.captures == tuple(caps)


# ---------------------------------------------------------------------------
# PnP


def test_solve_pnp_recovers_pose_and_fails_clearly():
    rng = np.random.default_rng(5)
    board, A, _ = eye_in_hand_views([0, 30, -30], rng)
    cam = Camera(K, [0.01, -0.02, 0, 0, 0], SIZE)
    for T in A:
        uv, _ = cv2.projectPoints(board.points, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, cam.dist)
        est = V.solve_pnp(Corners(board.ids, uv.reshape(-1, 2)), board, cam)
        assert np.linalg.norm(est[:3, 3] - T[:3, 3]) < 1e-6
        assert np.degrees(rotation_angle(est[:3, :3].T @ T[:3, :3])) < 1e-5
    with pytest.raises(V.PnPError, match="^PnP needs at least 4 corners, got 3$"):
        V.solve_pnp(Corners([0, 1, 2], np.zeros((3, 2))), board, cam)
    ds = Dataset(Setup.EYE_IN_HAND, [Capture(np.eye(4), Corners(board.ids, project(A[0], board.points))),
                                     Capture(np.eye(4), board_pose=A[1])], camera=cam, board=board)
    poses = V.pnp_poses(ds)
    assert poses.shape == (2, 4, 4) and np.allclose(poses[1], A[1])


def test_solve_pnp_computes_each_pose_once_per_process(monkeypatch):
    """The convention check and the solve ask for the same PnP (rwhe calibrate): the second is the
    first's pose, a copy, while any change of pixels, intrinsics or mode computes anew."""
    from rwhe.vision import pnp

    rng = np.random.default_rng(7)
    board, A, _ = eye_in_hand_views([0, 30], rng)
    cam = Camera(K, [0.01, -0.02, 0, 0, 0], SIZE)
    uv, _ = cv2.projectPoints(board.points, cv2.Rodrigues(A[0][:3, :3])[0], A[0][:3, 3], K, cam.dist)
    corners = Corners(board.ids, uv.reshape(-1, 2) + rng.normal(0, 0.2, (len(board.ids), 2)))
    calls = []
    real = cv2.solvePnP
    monkeypatch.setattr(pnp.cv2, "solvePnP", lambda *a, **k: calls.append(1) or real(*a, **k))
    pnp.clear_pnp_memo()
    first = V.solve_pnp(corners, board, cam, fast=True)
    n = len(calls)
    assert n >= 1
    again = V.solve_pnp(Corners(board.ids, corners.uv.copy()), board, cam, fast=True)
    assert len(calls) == n and np.array_equal(again, first) and again is not first
    again[0, 3] = 99.0                                 # the caller's copy: the memo keeps its own
    assert np.array_equal(V.solve_pnp(corners, board, cam, fast=True), first)
    V.solve_pnp(corners, board, cam)                   # the other mode
    assert len(calls) > n
    n = len(calls)
    moved = Corners(board.ids, corners.uv + np.array([0.5, 0.0]))
    V.solve_pnp(moved, board, cam, fast=True)
    V.solve_pnp(corners, board, Camera(K * [[1.01], [1.0], [1.0]], cam.dist, SIZE), fast=True)
    assert len(calls) == n + 2
    pnp.clear_pnp_memo()
    assert np.array_equal(V.solve_pnp(corners, board, cam, fast=True), first) and len(calls) > n + 2



# ---------------------------------------------------------------------------
# (c) the real Tabb dataset


def tabb_dataset(every=5):
    blocks = np.loadtxt(TABB / "robot_cali.txt", skiprows=1).reshape(-1, 4, 4)
    T_base_tool = invert(blocks)                 # the file holds T_hand_base in mm
    T_base_tool[:, :3, 3] /= 1000.0
    cam = Camera([[1081.59, 0, 317.249], [0, 1083.49, 245.791], [0, 0, 1]],
                 [-0.223875, 0.164635, 0.000135341, 0.000967829, -0.0108216], (640, 480))
    idx = list(range(0, 88, every))
    caps = [Capture(T_base_tool[i], image=str(TABB / f"image{i:02d}.png"), name=str(i)) for i in idx]
    return Dataset(Setup.EYE_IN_HAND, caps, camera=cam, board=Board.chessboard(6, 8, 0.0285)), idx


def park_spread(ds):
    A = V.pnp_poses(ds)
    B = ds.tool_poses
    R, t = cv2.calibrateHandEye(B[:, :3, :3], B[:, :3, 3], A[:, :3, :3], A[:, :3, 3],
                                method=cv2.CALIB_HAND_EYE_PARK)
    return spread(B @ pose(R, t.ravel()) @ A)


@needs("tabb_ds1")
def test_tabb_detection_and_symmetry():
    ds, idx = tabb_dataset()
    out, reports = V.detect_captures(ds)
    assert len(out) == len(idx) and all(r.found and r.n_corners == 48 for r in reports)
    ref = json.loads((TABB / "derived" / "corners_all_images.json").read_text())["views"]
    diff = [np.sqrt(np.mean(np.sum((c.corners.uv - np.array(ref[i]["corners_px"])) ** 2, axis=1)))
            for c, i in zip(out.captures, idx)]
    assert max(diff) < 0.1, max(diff)
    dt, dr = park_spread(out)
    assert dt < 0.015 and dr < 0.7, (dt, dr)
    # flip some views by 180 deg: the loop breaks, resolve_symmetry restores it
    perm = V.grid_perms(6, 8)[1]
    bad = [2, 7, 11, 16]
    broken = out.replace(captures=[replace_corners(c, relabel(c.corners, perm)) if i in bad else c
                                   for i, c in enumerate(out.captures)])
    assert park_spread(broken)[0] > 5 * dt
    fixed, flipped = V.resolve_symmetry(broken)
    assert flipped == bad
    assert np.allclose(park_spread(fixed), (dt, dr))


def replace_corners(capture, corners):
    return Capture(capture.tool_pose, corners, image=capture.image, name=capture.name)


# ---------------------------------------------------------------------------
# (d) ChArUco, half outside the image


def test_charuco_partial_view_ids():
    rng = np.random.default_rng(6)
    board = V.make_board("charuco", cols=8, rows=6, square=0.03, marker=0.022, dictionary="DICT_5X5_100")
    ppsq, margin, ss = 80, 40, 3
    tex = V.opencv_board(board).generateImage((8 * ppsq + 2 * margin, 6 * ppsq + 2 * margin), marginSize=margin)
    s = board.square / ppsq                     # texture pixel -> board metres (pixel centres at k)
    M = np.array([[s, 0, (0.5 - margin) * s], [0, s, (0.5 - margin) * s], [0, 0, 1]])
    centre = np.array([0.12, 0.09, 0])
    T = look_at(centre + [0.05, 0.03, -0.36], centre, roll_deg=12)
    T[:3, 3] += T[:3, :3] @ [0.1, 0, 0]         # shift the board: its right part leaves the image
    H = K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ M
    S = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]])
    big = cv2.warpPerspective(tex, S @ H, (SIZE[0] * ss, SIZE[1] * ss), flags=cv2.INTER_LINEAR, borderValue=120)
    img = cv2.resize(big, SIZE, interpolation=cv2.INTER_AREA).astype(float)
    img = np.clip(cv2.GaussianBlur(img, (0, 0), 0.5) + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    truth = project(T, board.points)
    visible = (truth[:, 0] > 10) & (truth[:, 0] < SIZE[0] - 10) & (truth[:, 1] > 10) & (truth[:, 1] < SIZE[1] - 10)
    assert 10 <= visible.sum() <= 0.7 * len(board.ids)
    rep = V.detect(img, board)
    # corners next to a cut-off marker are not interpolated: not all visible ones come back
    assert rep.found and rep.n_corners >= max(10, 0.6 * visible.sum())
    assert visible[rep.corners.ids].all()
    err = np.linalg.norm(rep.corners.uv - truth[rep.corners.ids], axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.1 and err.max() < 0.2, err


# ---------------------------------------------------------------------------
# (e) circle grid, real images


@needs("open3dv_xema/input_EyeInHand")
def test_circles_open3dv_eye_in_hand():
    p = np.loadtxt(XEMA / "param.txt")
    cam = Camera(p[:9].reshape(3, 3), p[9:14], (1920, 1200))
    board = V.make_board("circles", cols=7, rows=11, spacing=0.02, asymmetric=True)
    rms = []
    for i in range(8):
        rep = V.detect(XEMA / f"pos{i}.bmp", board, camera=cam)
        assert rep.found and rep.n_corners == 77, rep.reason
        T = V.solve_pnp(rep.corners, board, cam)
        uv, _ = cv2.projectPoints(board.points, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], cam.K, cam.dist)
        rms.append(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - rep.corners.uv) ** 2, axis=1))))
    assert max(rms) < 0.1, rms                  # the layout matches OpenCV's order


# ---------------------------------------------------------------------------
# bad images


def test_unreadable_images(tmp_path):
    board = Board.chessboard(7, 5, 0.03)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    rep = V.detect(junk, board)
    assert (rep.found, rep.corners, rep.reason, rep.image) == (False, None, "image could not be decoded", str(junk))
    assert V.detect(tmp_path / "missing.png", board).reason.startswith("image could not be read")
    with pytest.raises(InputError, match=f"^{junk}: image: image could not be decoded$"):
        V.read_image(junk)
    rep = V.detect(np.full((480, 640), 128, np.uint8), board)
    assert (rep.found, rep.reason) == (False, "board not found")
    rep = V.detect(np.zeros((100, 200), np.uint8), board, camera=Camera(K, np.zeros(5), SIZE))
    assert rep.reason == "image is 200x100 but the camera's image_size is 640x480"
    rng = np.random.default_rng(7)
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), render_chessboard(board, look_at(board.center + [0, 0, -0.45], board.center), rng, ss=2))
    ds = Dataset(Setup.EYE_IN_HAND, [Capture(np.eye(4), image=str(junk)), Capture(np.eye(4), image="good.png")],
                 camera=Camera(K, np.zeros(5), SIZE), board=board, source=str(tmp_path / "d.yaml"))
    with pytest.raises(InputError, match=f"d.yaml: capture 0: image: image could not be decoded: {junk}$"):
        V.detect_captures(ds)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out, reports = V.detect_captures(ds, bad_images="skip")
    assert [str(w.message) for w in caught if w.category is V.DetectionWarning] == \
        [f"{junk}: capture 0: dropped: image could not be decoded"]
    assert len(out) == 1 and len(out.captures[0].corners) == 35
    assert [r.found for r in reports] == [False, True]
