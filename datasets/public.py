"""Readers for the public calibration datasets under ``shared/datasets/``.

Every reader returns a :class:`rwhe.problem.Dataset` in SI units (metres,
radians, pixels) whose captures carry ``T_base_tool`` tool poses.  Each
source's own pose convention is converted in exactly one place, next to a
comment saying what the source file means.  The folder NOTES.md files are the
authority for these conventions; ``docs/datasets.md`` summarises them and the
consistency figures the tests measure.

Image captures keep the absolute image path; with ``detect=True`` the images
go through :func:`rwhe.vision.detection.detect_captures` (OpenCV, imported lazily) so
the returned captures carry corners.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from rwhe.datasets.public_common import (  # noqa: F401
    MM,
    NOISE,
    check_source,
    detect_images,
    floats,
    image_size,
    make_board,
    require,
    rigid,
)
from rwhe.datasets.public_more import (  # noqa: F401
    KOIDE_SESSIONS,
    load_camodocal,
    load_ethz,
    load_franka_fr3,
    load_koide,
    load_open3dv,
    load_positioner,
    load_ur5e_visp,
    ur5e_published,
)
from rwhe.errors import InputError
from rwhe.io.documents import read_document
from rwhe.problem import Board, Camera, Capture, Corners, Dataset
from rwhe.setups import Setup, invert

__all__ = [
    "load_public", "load_tabb", "tabb_published", "load_kuka", "load_koide",
    "load_open3dv", "load_ur5e_visp", "ur5e_published", "load_ethz", "load_camodocal", "load_franka_fr3",
    "load_positioner",
]


# --------------------------------------------------------------------------
# Tabb & Ahmad Yousef, dataset 1
# --------------------------------------------------------------------------

def _tabb_cali(folder: Path) -> tuple[Camera, list[np.ndarray]]:
    """Tabb's intrinsics and camera poses A_i from cali.txt (poses in metres)."""
    path = require(folder / "cali.txt", "Tabb's cali.txt")
    lines = path.read_text().split("\n")
    n = int(lines[0].split()[0])
    rows = [ln.split() for ln in lines[1:] if ln.strip()]
    if len(rows) != n:
        raise InputError(f"header says {n} cameras but {len(rows)} lines follow", file=str(path))
    poses, K, dist = [], None, None
    for i, row in enumerate(rows):
        v = np.array(row[1:], dtype=float)
        if v.size != 29:
            raise InputError(f"expected name + 29 numbers, got {v.size}", file=str(path), capture=i)
        K, dist = v[0:9].reshape(3, 3), v[21:26]  # distortion k1 k2 p1 p2 k3 (then three zeros)
        # cali.txt R, t (mm) are Tabb's A_i = T_cam_world: the world (board) frame in the camera.
        A = np.eye(4)
        A[:3, :3] = v[9:18].reshape(3, 3)
        A[:3, 3] = v[18:21] * MM
        poses.append(rigid(A, file=path, capture=i, field="A_i"))
    return Camera(K=K, dist=dist, image_size=(640, 480)), poses


def load_tabb(folder, *, source: str = "images", detect: bool = True) -> Dataset:
    """Tabb & Ahmad Yousef RWHE Dataset 1: eye-in-hand, 88 captures.

    ``source``: ``"images"`` (image00..87.png, detected with ``detect``),
    ``"corners"`` (our OpenCV detections in derived/corners_all_images.json),
    or ``"poses"`` (Tabb's camera poses A_i from cali.txt as board poses; their
    board frame is Tabb's world frame, rotated 90 degrees about z from the
    chessboard frame below and offset by about (0.18, 0.017, -0.039) m, so
    ``board`` is None there).  The camera is Tabb's own calibration (cali.txt)
    for every source.  Board: 8x6 inner corners, 28.5 mm, portrait: OpenCV
    pattern size (6, 8), i.e. ``Board.chessboard(6, 8, 0.0285)``; it is
    180-degree symmetric.
    """
    folder = Path(folder).resolve()
    check_source(source, ("images", "corners", "poses"), folder)
    path = require(folder / "robot_cali.txt", "robot_cali.txt")
    v = floats(path)
    n = int(v[0])
    if v.size != 1 + 16 * n:
        raise InputError(f"header says {n} matrices but {(v.size - 1) / 16:g} follow", file=str(path))
    # robot_cali.txt holds Tabb's B_i = T_hand_base (base coordinates into the hand), mm:
    # invert to get T_base_tool, and scale to metres.
    tool = []
    for i, M in enumerate(v[1:].reshape(n, 4, 4)):
        M = M.copy()
        M[:3, 3] *= MM
        tool.append(invert(rigid(M, file=path, capture=i, field="T_hand_base")))

    camera, A = _tabb_cali(folder)
    if len(A) != n:
        raise InputError(f"{len(A)} camera poses for {n} robot poses", file=str(folder / "cali.txt"))
    board = Board.chessboard(6, 8, 0.0285)
    names = [f"image{i:02d}" for i in range(n)]
    image = [str(folder / f"{s}.png") for s in names]

    if source == "poses":
        caps = [Capture(tool_pose=tool[i], board_pose=A[i], image=image[i], name=names[i]) for i in range(n)]
        return Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=None,
                       noise=NOISE["tabb"], source=str(folder))
    if source == "corners":
        jpath = require(folder / "derived" / "corners_all_images.json", "derived corners")
        views = read_document(jpath)["views"]
        caps = []
        for view in views:
            i = int(view["pose_index"])
            uv = np.asarray(view["corners_px"], dtype=float)
            # Row-major over 8 rows x 6 cols from the image's top-left: ids of Board.chessboard(6, 8).
            if uv.shape != (48, 2):
                raise InputError(f"expected 48 corners, got {uv.shape}", file=str(jpath), capture=i,
                                 field="corners_px")
            caps.append(Capture(tool_pose=tool[i], corners=Corners(np.arange(48), uv),
                                image=image[i], name=names[i]))
        return Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board,
                       noise=NOISE["tabb"], source=str(folder))
    caps = [Capture(tool_pose=tool[i], image=image[i], name=names[i]) for i in range(n)]
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board, noise=NOISE["tabb"],
                 source=str(folder))
    return detect_images(ds) if detect else ds


def tabb_published(folder) -> dict[str, np.ndarray]:
    """Tabb's published result (rwhe_AA_RPI/transformations.txt) in our names, metres.

    Tabb solves A_i X = Z B_i with A_i = T_cam_world, B_i = T_hand_base,
    X = T_world_base and Z = T_cam_hand.  Returned:
    ``T_tool_camera`` = inv(Z) and ``T_base_board`` = inv(X), where "board"
    is **Tabb's world frame** (the frame of ``load_tabb(source="poses")``
    board poses), not the frame of ``Board.chessboard(6, 8, 0.0285)``.
    """
    path = require(Path(folder).resolve() / "rwhe_AA_RPI" / "transformations.txt",
                    "Tabb's transformations.txt")
    blocks = re.split(r"^\s*[XZ][^\n]*$", path.read_text(), flags=re.M)
    mats = [np.array(b.split(), dtype=float) for b in blocks if b.strip()]
    if len(mats) != 2 or any(m.size != 16 for m in mats):
        raise InputError("expected an X and a Z block of 16 numbers each", file=str(path))
    X, Z = (m.reshape(4, 4) for m in mats)
    X[:3, 3] *= MM
    Z[:3, 3] *= MM
    # X = T_world_base, Z = T_cam_hand (Tabb's A X = Z B).
    return {"T_tool_camera": invert(rigid(Z, file=path, field="Z")),
            "T_base_board": invert(rigid(X, file=path, field="X"))}


# --------------------------------------------------------------------------
# Ali et al. 2019, KUKA datasets 1 and 3
# --------------------------------------------------------------------------

def _kuka_board(folder: Path) -> Board:
    files = [p for p in (folder / "squaresize.txt", folder / "sqauresize.txt") if p.exists()]
    if not files:
        raise InputError("missing squaresize.txt (kuka_3 spells it sqauresize.txt)", file=str(folder))
    m = re.match(r"\s*([\d.]+)\s*mm", files[0].read_text())
    if not m:
        raise InputError("expected a size like '20mm'", file=str(files[0]))
    square_mm = float(m.group(1))
    if square_mm == 20:  # kuka_1: 29x18 squares, not symmetric
        return Board.chessboard(28, 17, 0.020)
    if square_mm == 60:  # kuka_3: calib.io ChArUco, marker size estimated from the images
        return make_board("charuco", cols=12, rows=9, square=0.060, marker=0.045,
                           dictionary="DICT_5X5_100")
    raise InputError(f"unknown KUKA board with {square_mm:g} mm squares", file=str(files[0]))


def load_kuka(folder, *, source: str = "images", detect: bool = True) -> Dataset:
    """Ali et al. (2019) rwhe_calib_kuka_1 (chessboard 28x17 inner, 20 mm) or
    rwhe_calib_kuka_3 (ChArUco 12x9 squares, 60 mm, 45 mm markers, DICT_5X5_100).

    ``source``: ``"images"`` (the 13 images present; NN.png goes with pose
    line NN, 1-based) or ``"corners"`` (derived/corners_all_images.json: all
    30 resp. 29 captures).  The camera is **our** OpenCV calibration from
    derived/summary.json (the source gives no intrinsics).  Eye-in-hand.
    """
    folder = Path(folder).resolve()
    check_source(source, ("images", "corners"), folder)
    path = require(folder / "RobotPosesVec.txt", "RobotPosesVec.txt")
    rows = np.loadtxt(path, ndmin=2)
    if rows.shape[1] != 16:
        raise InputError(f"expected 16 values per line, got {rows.shape[1]}", file=str(path))
    # Each line is a row-major 4x4 T_base_tool in metres: used as given.
    tool = [rigid(r.reshape(4, 4), file=path, capture=i + 1) for i, r in enumerate(rows)]

    spath = require(folder / "derived" / "summary.json", "derived/summary.json (our intrinsics)")
    summary = read_document(spath)
    intr = summary["intrinsics_opencv"]
    camera = Camera(K=intr["K"], dist=intr["dist_k1k2p1p2k3"], image_size=tuple(summary["image_size_wh"]))
    board = _kuka_board(folder)

    if source == "corners":
        jpath = require(folder / "derived" / "corners_all_images.json", "derived corners")
        caps = []
        for view in read_document(jpath)["views"]:
            i = int(view["pose_row"])
            uv = np.asarray(view["corners_px"], dtype=float)
            # chessboard: row-major from the board corner nearest the image top-left, the ids of
            # Board.chessboard(28, 17); ChArUco: OpenCV's own charuco corner ids.
            ids = np.asarray(view["charuco_ids"]) if "charuco_ids" in view else np.arange(len(uv))
            img = folder / view["image"]
            caps.append(Capture(tool_pose=tool[i], corners=Corners(ids, uv),
                                image=str(img) if img.exists() else None, name=Path(view["image"]).stem))
        return Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board, noise=NOISE["kuka"],
                       source=str(folder))
    caps = []
    for img in sorted(folder.glob("[0-9][0-9].png")):
        i = int(img.stem) - 1
        if not 0 <= i < len(tool):
            raise InputError(f"no pose line {i + 1} for this image", file=str(img))
        caps.append(Capture(tool_pose=tool[i], image=str(img), name=img.stem))
    ds = Dataset(Setup.EYE_IN_HAND, caps, camera=camera, board=board, noise=NOISE["kuka"],
                 source=str(folder))
    return detect_images(ds) if detect else ds


# --------------------------------------------------------------------------
# Dispatch
# --------------------------------------------------------------------------

def load_public(folder, **kw) -> Dataset:
    """Read any of the public dataset folders, recognised by their files.

    Keyword arguments go to the matching reader (``source=``, ``session=``,
    ``setup=``, ``detect=``, ...); ``detect`` is ignored by the pose-only
    readers (ethz, camodocal).
    """
    f = Path(folder).resolve()
    if (f / "robot_cali.txt").exists():
        return load_tabb(f, **kw)
    if (f / "RobotPosesVec.txt").exists():
        return load_kuka(f, **kw)
    if ((f / "calibration_data").is_dir() or (f / "camera_info.yaml").exists()
            or (f.name in KOIDE_SESSIONS and (f.parent / "camera_info.yaml").exists())):
        return load_koide(f, **kw)
    if (f / "input_EyeInHand").is_dir() or f.name in ("input_EyeInHand", "input_EyeToHand"):
        return load_open3dv(f, **kw)
    if any(f.glob("pose_fPe_*.yaml")):
        return load_ur5e_visp(f, **kw)
    pose_only = {k: v for k, v in kw.items() if k != "detect"}  # nothing to detect there
    if any(f.glob("*_sr300_hinge.csv")):
        return load_ethz(f, **pose_only)
    if (f / "TransformPairsInput.yml").exists():
        return load_camodocal(f, **pose_only)
    if (f / "joint_positions.csv").exists() and (f / "camera_poses.csv").exists():
        return load_franka_fr3(f, **pose_only)
    if (f / "measurements.yaml").exists() and (f / "nominal_kinematics.yaml").exists():
        return load_positioner(f, **pose_only)
    raise InputError("not a known public dataset folder (tabb, kuka, koide, open3dv, ur5e_visp, "
                     "ethz, camodocal, franka_fr3, positioner)", file=str(f))
