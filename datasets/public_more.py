"""Readers of the public datasets whose robots report poses their own way: koide3/st_handeye_graph,
Open3DV, the UR5e ViSP set, ETH ASL's hand_eye_calibration, camodocal's example, and the two sets
with joint angles (the FR3 of PhilNad/robot-arm-kinematic-calibration, industrial_calibration's
two-axis positioner), whose captures keep their ``joints`` and the dataset its nominal chain
(the others and the dispatch: :mod:`rwhe.datasets.public`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rwhe.datasets.public_common import (
    NOISE,
    check_source,
    detect_images,
    floats,
    image_size,
    make_board,
    require,
    rigid,
)
from rwhe.errors import InputError
from rwhe.io.documents import read_document
from rwhe.poses import to_matrix
from rwhe.problem import Board, Camera, Capture, Dataset
from rwhe.setups import Setup, invert

# --------------------------------------------------------------------------
# koide3/st_handeye_graph pull request 8
# --------------------------------------------------------------------------

KOIDE_SESSIONS = ("calib_a", "calib_b", "20231006", "20230920")


def _ros_camera_info(path: Path) -> Camera:
    info = read_document(require(path, "camera_info.yaml"))
    try:
        return Camera(K=np.reshape(info["camera_matrix"]["data"], (3, 3)),
                      dist=info["distortion_coefficients"]["data"],
                      image_size=(info["image_width"], info["image_height"]))
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"not a ROS camera_info file ({e})", file=str(path)) from None


def load_koide(folder, *, session: str = "calib_a", detect: bool = True) -> Dataset:
    """koide3/st_handeye_graph PR 8 sessions: eye-in-hand, images + 4x4 T_base_tool (m).

    ``folder`` is the dataset folder, its calibration_data/, or a session
    folder (then ``session`` is taken from its name).  Boards:
    calib_a / calib_b: chessboard 9x11 inner corners (OpenCV pattern size
    (11, 9)), 20.2 mm, 180-degree symmetric; 20231006: ChArUco 5x7 squares,
    24/18 mm, DICT_4X4_250; 20230920: ChArUco 7x10, 24/18 mm, DICT_4X4_250,
    legacy pattern.  Intrinsics: camera_info.yaml for the chessboard sessions,
    20231006_camera_info.yaml for both ChArUco sessions.
    """
    folder = Path(folder).resolve()
    if (folder / "calibration_data").is_dir():
        folder = folder / "calibration_data"
    if folder.name in KOIDE_SESSIONS:
        folder, session = folder.parent, folder.name
    if session not in KOIDE_SESSIONS:
        raise InputError(f"unknown session {session!r}; expected one of {', '.join(KOIDE_SESSIONS)}",
                         file=str(folder), field="session")
    sdir = require(folder / session, f"session folder {session}")
    if session.startswith("calib"):
        camera = _ros_camera_info(folder / "camera_info.yaml")
        board = Board.chessboard(11, 9, 0.0202)
    else:
        camera = _ros_camera_info(folder / "20231006_camera_info.yaml")
        cols, rows = (5, 7) if session == "20231006" else (7, 10)
        board = make_board("charuco", cols=cols, rows=rows, square=0.024, marker=0.018,
                            dictionary="DICT_4X4_250", legacy=session == "20230920")
    caps = []
    for img in sorted(sdir.glob("[0-9][0-9][0-9]_image.jpg")):
        stem = img.name[:3]
        pose = sdir / f"{stem}_pose.csv" if (sdir / f"{stem}_pose.csv").exists() else sdir / f"{stem}.csv"
        v = floats(require(pose, "pose file"))
        if v.size != 16:
            raise InputError(f"expected a 4x4 matrix, got {v.size} numbers", file=str(pose))
        # The pose csv is T_base_tool in metres (the repo inverts it to "world2hand"): used as given.
        caps.append(Capture(tool_pose=rigid(v.reshape(4, 4), file=pose, capture=stem),
                            image=str(img), name=img.stem))
    if not caps:
        raise InputError("no NNN_image.jpg files", file=str(sdir))
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board, noise=NOISE["koide"],
                 source=str(sdir))
    return detect_images(ds) if detect else ds


# --------------------------------------------------------------------------
# Open3DV EyeInHand_calibration sample data
# --------------------------------------------------------------------------

def load_open3dv(folder, *, setup: str = "eye_in_hand", detect: bool = True) -> Dataset:
    """Open3DV (Xema structured-light camera) samples, eye-in-hand (8) or eye-to-hand (5).

    ``folder`` is the dataset folder or one of its input_EyeInHand /
    input_EyeToHand folders (then ``setup`` follows the folder).  Robot pose
    posN.txt: Rx Ry Rz (deg, extrinsic xyz, R = Rz Ry Rx) then X Y Z (mm), the
    pose T_base_tool.  Board: asymmetric circle grid, OpenCV pattern size
    (7, 11), white dots on dark; centre pitch d = 20 mm (eye-in-hand) or
    40 mm (eye-to-hand) within a row, rows d/2 apart, odd rows shifted by d/2
    (make_board's ``spacing`` is d).  Intrinsics: param.txt camera 1.
    """
    folder = Path(folder).resolve()
    if folder.name == "input_EyeInHand":
        folder, setup = folder.parent, "eye_in_hand"
    elif folder.name == "input_EyeToHand":
        folder, setup = folder.parent, "eye_to_hand"
    st = Setup.parse(setup)
    if st not in (Setup.EYE_IN_HAND, Setup.EYE_TO_HAND):
        raise InputError(f"open3dv has eye_in_hand and eye_to_hand data, not {setup}",
                         file=str(folder), field="setup")
    sdir = folder / ("input_EyeInHand" if st is Setup.EYE_IN_HAND else "input_EyeToHand")
    ppath = require(sdir / "param.txt", "param.txt")
    p = floats(ppath)
    if p.size < 14:
        raise InputError(f"expected at least 14 values (K, k1 k2 p1 p2 k3), got {p.size}", file=str(ppath))
    images = sorted(sdir.glob("pos*.bmp"), key=lambda f: int(f.stem[3:]))
    if not images:
        raise InputError("no posN.bmp images", file=str(sdir))
    camera = Camera(K=p[:9].reshape(3, 3), dist=p[9:14], image_size=image_size(images[0]))
    d = 0.020 if st is Setup.EYE_IN_HAND else 0.040
    board = make_board("circles", cols=7, rows=11, spacing=d, asymmetric=True)
    caps = []
    for img in images:
        tpath = require(img.with_suffix(".txt"), "robot pose file")
        v = floats(tpath)
        if v.size != 6:
            raise InputError(f"expected Rx Ry Rz X Y Z, got {v.size} numbers", file=str(tpath))
        # posN.txt: Rx Ry Rz (deg, extrinsic x-y-z Euler) then X Y Z (mm); the pose is T_base_tool.
        T = to_matrix(np.r_[v[3:6], v[0:3]], "xyz_euler", euler_order="xyz",
                       length_unit="mm", angle_unit="deg")
        caps.append(Capture(tool_pose=rigid(T, file=tpath, capture=img.stem), image=str(img), name=img.stem))
    ds = Dataset(st, caps, camera=camera, board=board, noise=NOISE["open3dv"], source=str(sdir))
    return detect_images(ds) if detect else ds


# --------------------------------------------------------------------------
# jih189/Ur5e-eye-hand-calibration (ViSP)
# --------------------------------------------------------------------------

def _visp_pose(path: Path, capture=None, field="pose") -> np.ndarray:
    """A ViSP vpPoseVector YAML file -> 4x4 (rwhe.io.formats.visp's reader), errors located at the capture."""
    from rwhe.io.formats.visp import read_visp_pose

    try:
        return read_visp_pose(require(path, "ViSP pose file"))
    except InputError as e:
        raise InputError(e.reason, file=str(path), capture=capture, field=field) from None


def _visp_camera(path: Path) -> Camera:
    from rwhe.io.formats.visp import read_visp_camera

    return read_visp_camera(require(path, "ViSP camera.xml"))


def load_ur5e_visp(folder, *, source: str = "images", detect: bool = True) -> Dataset:
    """UR5e eye-in-hand with ViSP pose files, 8 captures (noisy).

    ``source``: ``"images"`` (image-i.jpg, chessboard 8x6 inner corners,
    25 mm, upright: ``Board.chessboard(8, 6, 0.025)``) or ``"poses"``
    (calibration/build/pose_cPo_i.yaml = T_camera_board, which ViSP computed
    with a slightly different hard-coded K).  Robot: pose_fPe_i.yaml =
    T_base_ee.  Camera: camera.xml, no distortion.
    """
    folder = Path(folder).resolve()
    check_source(source, ("images", "poses"), folder)
    camera = _visp_camera(folder / "camera.xml")
    board = Board.chessboard(8, 6, 0.025)
    files = sorted(folder.glob("pose_fPe_*.yaml"), key=lambda f: int(f.stem.split("_")[-1]))
    if not files:
        raise InputError("no pose_fPe_i.yaml files", file=str(folder))
    caps = []
    for f in files:
        i = int(f.stem.split("_")[-1])
        img = folder / f"image-{i}.jpg"
        # pose_fPe_i: ViSP fMe, the end effector in the robot base = T_base_tool.
        tool = _visp_pose(f, capture=i, field="fPe")
        if source == "poses":
            # pose_cPo_i: ViSP cMo, the object (board) in the camera = T_camera_board.
            board_pose = _visp_pose(folder / "calibration" / "build" / f"pose_cPo_{i}.yaml", i, "cPo")
            caps.append(Capture(tool_pose=tool, board_pose=board_pose, image=str(img), name=img.stem))
        else:
            caps.append(Capture(tool_pose=tool, image=str(require(img, "image")), name=img.stem))
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board, noise=NOISE["ur5e"],
                 source=str(folder))
    return detect_images(ds) if detect and source == "images" else ds


def ur5e_published(folder) -> dict[str, np.ndarray]:
    """The repository's published eMc (calibration/build/eMc.txt) as ``T_tool_camera`` (m)."""
    path = require(Path(folder).resolve() / "calibration" / "build" / "eMc.txt", "eMc.txt")
    v = floats(path)
    if v.size != 16:
        raise InputError(f"expected a 4x4 matrix, got {v.size} numbers", file=str(path))
    # ViSP eMc: the camera in the end-effector frame = T_tool_camera.
    return {"T_tool_camera": rigid(v.reshape(4, 4), file=path, field="eMc")}


# --------------------------------------------------------------------------
# ETH ASL hand_eye_calibration, robot_arm_w_color_camera_real
# --------------------------------------------------------------------------

def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (n, 4) at fractions s (n,)."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)  # shorter arc
    theta = 2.0 * np.arctan2(np.linalg.norm(q1 - q0, axis=1), np.linalg.norm(q1 + q0, axis=1))
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1 - s, np.sin((1 - s) * theta) / safe)
    w1 = np.where(small, s, np.sin(s * theta) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _read_stamped(path: Path) -> np.ndarray:
    try:
        a = np.loadtxt(require(path, "pose stream"), delimiter=",", ndmin=2)
    except ValueError as e:
        raise InputError(f"expected rows t, x, y, z, qx, qy, qz, qw ({e})", file=str(path)) from None
    if a.shape[1] != 8 or not np.all(np.diff(a[:, 0]) > 0):
        raise InputError("expected 8 columns t x y z qx qy qz qw with increasing t", file=str(path))
    return a


def load_ethz(folder, *, time_offset_s: float = -0.02, n_samples: int = 60) -> Dataset:
    """ETH ASL robot_arm_w_color_camera_real: eye-in-hand, poses only.

    Two unsynchronised streams, rows ``t x y z qx qy qz qw`` (s, m, Hamilton
    quaternion x y z w): the hand in the base T_B_H (50 Hz) and the eye
    (IR camera) in the target T_W_E (30 Hz).  ``n_samples`` eye samples
    spread evenly over the run are kept; the hand pose is interpolated at
    ``t_eye + time_offset_s`` (slerp rotation, linear translation).
    Captures: tool_pose = T_B_H, board_pose = inv(T_W_E) = T_camera_board.
    No images and no camera.
    """
    folder = Path(folder).resolve()
    hand = _read_stamped(folder / "robot_arm_complete_bag_color_and_ir_base_link_sr300_hinge.csv")
    eye = _read_stamped(folder / "robot_arm_complete_bag_color_and_ir_target_ir.csv")
    if n_samples < 3:
        raise InputError(f"n_samples must be at least 3, got {n_samples}", field="n_samples")
    t = eye[:, 0] + time_offset_s
    inside = np.flatnonzero((t >= hand[0, 0]) & (t <= hand[-1, 0]))
    if inside.size < n_samples:
        raise InputError(f"only {inside.size} eye samples overlap the hand stream", file=str(folder))
    pick = inside[np.unique(np.linspace(0, inside.size - 1, n_samples).round().astype(int))]
    j = np.clip(np.searchsorted(hand[:, 0], t[pick]) - 1, 0, len(hand) - 2)
    s = (t[pick] - hand[j, 0]) / (hand[j + 1, 0] - hand[j, 0])
    p = (1 - s)[:, None] * hand[j, 1:4] + s[:, None] * hand[j + 1, 1:4]
    q = _slerp(hand[j, 4:8], hand[j + 1, 4:8], s)
    caps = []
    for k, (e, pk, qk) in enumerate(zip(eye[pick], p, q)):
        # Both streams are x y z (m) + quaternion x y z w; hand = T_B_H = T_base_tool,
        # eye = T_W_E (camera in target), so the board pose is its inverse.
        T_B_H = to_matrix(np.r_[pk, qk], "xyz_quat_xyzw")
        T_W_E = to_matrix(e[1:8], "xyz_quat_xyzw")
        caps.append(Capture(tool_pose=T_B_H, board_pose=invert(T_W_E), name=f"eye{pick[k]:04d}"))
    return Dataset(Setup.EYE_IN_HAND, caps, noise=NOISE["ethz"], source=str(folder))


# --------------------------------------------------------------------------
# jhu-lcsr/handeye_calib_camodocal example
# --------------------------------------------------------------------------

def load_camodocal(folder) -> Dataset:
    """handeye_calib_camodocal example pairs: eye-to-hand, poses only, 42 pairs.

    TransformPairsInput.yml (OpenCV FileStorage): T1_i = T_base_ee (the tool
    pose), T2_i = T_cam_marker (the board pose; the AR marker rides on the
    end effector).  Metres.  No images and no camera.
    """
    import cv2  # FileStorage reads the !!opencv-matrix YAML
    path = require(Path(folder).resolve() / "TransformPairsInput.yml", "TransformPairsInput.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        n = int(fs.getNode("frameCount").real())
        caps = []
        for i in range(n):
            T1, T2 = fs.getNode(f"T1_{i}").mat(), fs.getNode(f"T2_{i}").mat()
            if T1 is None or T2 is None:
                raise InputError(f"missing T1_{i} or T2_{i}", file=str(path), capture=i)
            # T1 = T_base_ee = T_base_tool; T2 = T_cam_marker = T_camera_board: both as given.
            caps.append(Capture(tool_pose=rigid(T1, file=path, capture=i, field=f"T1_{i}"),
                                board_pose=rigid(T2, file=path, capture=i, field=f"T2_{i}"),
                                name=f"pair{i:02d}"))
    finally:
        fs.release()
    return Dataset(Setup.EYE_TO_HAND, caps, noise=NOISE["camodocal"], source=str(path.parent))


# --------------------------------------------------------------------------
# The two sets with joint angles
# --------------------------------------------------------------------------

def _csv_table(path: Path, columns: int) -> tuple[list[str], np.ndarray]:
    """A header line and rows ``capture, v1 ... v{columns}`` of numbers: (capture names, values)."""
    lines = [ln for ln in require(path, path.name).read_text().splitlines() if ln.strip()]
    names, rows = [], []
    for n, ln in enumerate(lines[1:], 2):
        cells = ln.split(",")
        if len(cells) != columns + 1:
            raise InputError(f"line {n}: expected {columns + 1} columns, got {len(cells)}", file=str(path))
        try:
            rows.append([float(v) for v in cells[1:]])
        except ValueError:
            raise InputError(f"line {n}: not a number", file=str(path)) from None
        names.append(cells[0].strip())
    if not rows or not np.all(np.isfinite(rows)):
        raise InputError("no rows, or NaN / inf", file=str(path))
    return names, np.array(rows)


def load_franka_fr3(folder) -> Dataset:
    """franka_fr3_philnad: Franka Research 3, eye-in-hand, 114 captures, poses only (no images).

    ``joint_positions.csv``: the seven measured joint angles (rad) per capture;
    ``camera_poses.csv``: the top three rows of ``T_board_camera`` (the camera in the board
    frame, FrankaReal.py's ``X_C_B``), row-major, metres: inverted here to
    ``T_camera_board``.  The tool frame is the flange (``link8``): tool poses are the nominal
    FR3 chain (Franka's modified-DH table, :func:`rwhe.robot.kinematics.robot`) at the joints,
    and ``Dataset.kinematics`` is that chain.  The controller's ``tcp_poses.csv`` is that same
    forward kinematics turned by +45 deg about the flange z (NOTES.md), so it is not read.
    """
    from rwhe.robot.chain import from_dh
    from rwhe.robot.kinematics import robot

    folder = Path(folder).resolve()
    names, q = _csv_table(folder / "joint_positions.csv", 7)
    cam_names, M = _csv_table(folder / "camera_poses.csv", 12)
    if cam_names != names:
        raise InputError(f"{len(cam_names)} camera poses for {len(names)} joint readings, or other capture "
                         "names", file=str(folder / "camera_poses.csv"))
    chain = from_dh(robot("FR3"))
    tool = chain.forward(q)
    caps = []
    for i, (name, row) in enumerate(zip(names, M)):
        T_board_camera = rigid(np.vstack([row.reshape(3, 4), [0, 0, 0, 1.0]]), file=folder / "camera_poses.csv",
                               capture=name, field="camera_pose")
        caps.append(Capture(tool_pose=tool[i], board_pose=invert(T_board_camera), name=f"{int(name):03d}"
                            if name.isdigit() else name, joints=q[i]))
    return Dataset(Setup.EYE_IN_HAND, caps, source=str(folder), kinematics=chain)


def positioner_chain(folder):
    """The nominal chain of industrial_calibration's two-axis positioner (``nominal_kinematics.yaml``,
    ``target_chain``): its classical DH rows ``TransZ(d) RotZ(theta + q) TransX(r) RotX(alpha)``
    (= standard DH with a = r; ``type`` 1 revolute, 0 linear) after ``base_transform`` (x y z,
    qw qx qy qz), which becomes the first joint's origin."""
    from rwhe.poses import quat_to_matrix
    from rwhe.robot.chain import Chain, ChainJoint, from_dh
    from rwhe.robot.kinematics import Joint, Kinematics

    path = require(Path(folder).resolve() / "nominal_kinematics.yaml", "nominal_kinematics.yaml")
    try:
        kin = read_document(path)["target_chain"]
        b = kin["base_transform"]
        base = np.eye(4)
        base[:3, :3] = quat_to_matrix([b["qw"], b["qx"], b["qy"], b["qz"]], "wxyz")
        base[:3, 3] = [b["x"], b["y"], b["z"]]
        rows = tuple(Joint(a=j["r"], alpha=j["alpha"], d=j["d"], theta=j["theta"],
                           type="revolute" if j["type"] == 1 else "prismatic") for j in kin["dh_transforms"])
    except (KeyError, TypeError) as e:
        raise InputError(f"not the target_chain of a DHChain ({type(e).__name__}: {e})", file=str(path),
                         field="target_chain") from None
    chain = from_dh(Kinematics(rows, "standard"))
    j0 = chain.joints[0]
    first = ChainJoint(base @ j0.origin, j0.axis, j0.offset, j0.type, kin["dh_transforms"][0].get("joint_name"))
    rest = tuple(ChainJoint(j.origin, j.axis, j.offset, j.type, d.get("joint_name"))
                 for j, d in zip(chain.joints[1:], kin["dh_transforms"][1:]))
    return Chain((first,) + rest, chain.T_flange_tool, "two-axis positioner")


def load_positioner(folder) -> Dataset:
    """positioner_industrial_calibration: a two-axis part positioner carrying the target, seen by
    a static 6-DOF sensor: eye-to-hand, 205 captures, poses only.

    ``measurements.yaml`` (entries in timestamp order): ``target_joints`` (rad) and ``pose``
    (x y z in m, qw qx qy qz) = the upstream ``camera_to_target``, i.e. ``T_camera_target`` =
    the board pose as given.  The "robot" is the positioner: tool poses are
    :func:`positioner_chain` at the joints, and ``Dataset.kinematics`` is that chain.
    """
    from rwhe.poses import quat_to_matrix

    folder = Path(folder).resolve()
    chain = positioner_chain(folder)
    path = require(folder / "measurements.yaml", "measurements.yaml")
    meas = read_document(path)
    if not isinstance(meas, dict) or not meas:
        raise InputError("expected a mapping of timestamped measurements", file=str(path))
    caps = []
    for key in sorted(meas):
        m = meas[key]
        try:
            q = np.array(m["target_joints"], dtype=float)
            p = m["pose"]
            A = np.eye(4)
            A[:3, :3] = quat_to_matrix([p["qw"], p["qx"], p["qy"], p["qz"]], "wxyz")
            A[:3, 3] = [p["x"], p["y"], p["z"]]
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"expected target_joints and pose {{x, y, z, qw, qx, qy, qz}} ({e})", file=str(path),
                             capture=str(key)) from None
        if q.shape != (chain.dof,):
            raise InputError(f"expected {chain.dof} joint values, got {q.size}", file=str(path), capture=str(key),
                             field="target_joints")
        caps.append(Capture(tool_pose=chain.forward(q), board_pose=A, name=str(key), joints=q))
    return Dataset(Setup.EYE_TO_HAND, caps, source=str(folder), kinematics=chain)


__all__ = ["KOIDE_SESSIONS", "load_koide", "load_open3dv", "load_ur5e_visp", "ur5e_published", "load_ethz",
           "load_camodocal", "load_franka_fr3", "load_positioner", "positioner_chain"]
