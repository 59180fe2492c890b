"""The typed data a calibration works on: camera, board, captures, noise.

Everything in memory is SI: metres, radians, pixels.  Files may use other
units (``units:`` in the dataset file); readers convert once, on the way in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from rwhe.errors import InputError
from rwhe.setups import Setup

if TYPE_CHECKING:
    from rwhe.robot.chain import Chain

MAX_PIXELS = 1e7        # focal lengths, principal point, image sides (px)
MAX_DIST = 1e6          # distortion coefficients
# Sigmas a dataset file may state, per kind (SI); estimated sigmas are kept inside them too.
SIGMA_BOUNDS = {"translation": (1e-7, 10.0),        # m: 0.1 um .. 10 m
                "rotation": (1e-7, math.pi),        # rad: 2e-5 deg .. 180 deg
                "pixel": (1e-4, 1e3)}               # px


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole camera with OpenCV distortion.

    ``K`` is 3x3 (fx, fy, cx, cy in pixels, pixel origin at the centre of the
    top-left pixel, as OpenCV); ``dist`` is k1 k2 p1 p2 [k3 ...] in OpenCV
    order; ``image_size`` is (width, height) in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int] | None = None

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float)
        d = np.asarray(self.dist, dtype=float).reshape(-1)
        if K.shape != (3, 3):
            raise InputError(f"K must be 3x3, got shape {K.shape}", field="camera.K")
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError("K must be finite with fx, fy > 0", field="camera.K")
        if np.max(np.abs(K[2] - (0.0, 0.0, 1.0))) > 1e-9 or K[1, 0] != 0:
            raise InputError(f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows 2-3 "
                             f"{K[1].tolist()}, {K[2].tolist()}", field="camera.K")
        if max(K[0, 0], K[1, 1], abs(K[0, 1]), abs(K[0, 2]), abs(K[1, 2])) > MAX_PIXELS:
            raise InputError(f"K holds a value beyond {MAX_PIXELS:g} px: {K[:2].tolist()}", field="camera.K")
        if np.max(np.abs(d), initial=0.0) > MAX_DIST:
            raise InputError(f"dist holds a value beyond {MAX_DIST:g}: {d.tolist()}", field="camera.dist")
        if d.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise InputError(f"dist must hold 4, 5, 8, 12 or 14 finite values, got {d.size}",
                             field="camera.dist")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", d)
        if self.image_size is not None:
            w, h = (int(v) for v in self.image_size)
            if w <= 0 or h <= 0 or max(w, h) > MAX_PIXELS:
                raise InputError(f"image_size must be positive and at most {MAX_PIXELS:g}, got "
                                 f"{self.image_size}", field="camera.image_size")
            object.__setattr__(self, "image_size", (w, h))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def dist5(self) -> np.ndarray:
        """k1 k2 p1 p2 k3: the terms the reprojection factor models."""
        d = np.zeros(5)
        n = min(5, self.dist.size)
        d[:n] = self.dist[:n]
        if self.dist.size > 5 and np.any(self.dist[5:] != 0):
            raise InputError("only k1 k2 p1 p2 k3 are modelled; higher terms must be 0",
                             field="camera.dist")
        return d

    def intrinsics_vector(self) -> np.ndarray:
        """[fx, fy, cx, cy, k1, k2, p1, p2, k3]."""
        return np.concatenate([[self.fx, self.fy, self.cx, self.cy], self.dist5])

    @staticmethod
    def from_vector(v: np.ndarray, image_size=None) -> "Camera":
        v = np.asarray(v, dtype=float)
        K = np.array([[v[0], 0, v[2]], [0, v[1], v[3]], [0, 0, 1.0]])
        return Camera(K=K, dist=v[4:9].copy(), image_size=image_size)


BOARD_TYPES = ("chessboard", "charuco", "aruco_grid", "circles", "points")


@dataclass(frozen=True, eq=False)
class Board:
    """A calibration object: 3D points in the board frame, by integer id.

    ``ids`` (N,) and ``points`` (N, 3) in metres.  The geometry fields are
    those of the dataset file (``cols``, ``rows``, ``square``, ...); unused
    ones stay None.
    """

    type: str
    ids: np.ndarray
    points: np.ndarray
    cols: int | None = None
    rows: int | None = None
    square: float | None = None
    marker: float | None = None
    separation: float | None = None
    spacing: float | None = None
    asymmetric: bool | None = None
    dictionary: str | None = None
    legacy: bool | None = None
    _index: tuple = field(default=(), repr=False)
    _dense: bool = field(default=False, repr=False)     # ids are 0..N-1 in order: row = id

    def __post_init__(self):
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        pts = np.asarray(self.points, dtype=float).reshape(-1, 3)
        if ids.size != pts.shape[0]:
            raise InputError(f"{ids.size} ids but {pts.shape[0]} points", field="board.points")
        if ids.size == 0:
            raise InputError("the board has no points", field="board")
        if len(set(ids.tolist())) != ids.size:
            raise InputError("duplicate point ids", field="board.points")
        if not np.all(np.isfinite(pts)):
            raise InputError("board points must be finite", field="board.points")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "points", pts)
        order = np.argsort(ids, kind="stable")
        object.__setattr__(self, "_index", (ids[order], order))     # sorted ids and where they sit
        object.__setattr__(self, "_dense", bool(np.array_equal(ids, np.arange(ids.size))))

    @staticmethod
    def chessboard(cols: int, rows: int, square: float) -> "Board":
        """Inner-corner grid: id = row * cols + col at (col * square, row * square, 0)."""
        cols, rows = int(cols), int(rows)
        if cols < 2 or rows < 2:
            raise InputError(f"a chessboard needs at least 2x2 inner corners, got {cols}x{rows}",
                             field="board")
        if not (square > 0 and math.isfinite(square)):
            raise InputError(f"square must be a positive length, got {square}", field="board.square")
        r, c = np.divmod(np.arange(cols * rows), cols)
        pts = np.stack([c * square, r * square, np.zeros_like(c, dtype=float)], axis=1)
        return Board("chessboard", np.arange(cols * rows), pts, cols=cols, rows=rows,
                     square=float(square))

    @staticmethod
    def from_points(points: dict) -> "Board":
        ids = sorted(int(k) for k in points)
        pts = np.array([points[k] if k in points else points[str(k)] for k in ids], dtype=float)
        return Board("points", np.array(ids), pts)

    def _positions(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row of each id in ``points`` (vectorised) and whether the id is on the board."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        sorted_ids, order = self._index
        k = np.searchsorted(sorted_ids, ids)           # never below 0; past the end for ids above the last
        np.minimum(k, len(sorted_ids) - 1, out=k)       # (np.clip's wrapper cost more than the search)
        return order[k], sorted_ids[k] == ids

    def lookup(self, ids: np.ndarray) -> np.ndarray:
        """Board points (n, 3) of the given ids; raises InputError on unknown ids."""
        if self._dense:                 # a grid's ids 0..N-1: each id is its row (no search)
            ids = np.asarray(ids, dtype=np.int64).reshape(-1)
            if ids.size and ids.min() >= 0 and ids.max() < len(self.points):
                return self.points[ids]
        rows, ok = self._positions(ids)
        if not ok.all():
            bad = int(np.asarray(ids).reshape(-1)[~ok][0])
            raise InputError(f"corner id {bad} is not on the board", field="corners.ids")
        return self.points[rows]

    def has_ids(self, ids: np.ndarray) -> np.ndarray:
        return self._positions(ids)[1]

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (self.points.min(axis=0) + self.points.max(axis=0))


@dataclass(frozen=True, eq=False)
class Corners:
    """Detected board points of one image: ``ids`` (n,) and pixels ``uv`` (n, 2)."""

    ids: np.ndarray
    uv: np.ndarray

    def __post_init__(self):
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        uv = np.asarray(self.uv, dtype=float)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise InputError(f"uv must have shape (n, 2), got {uv.shape}", field="corners.uv")
        if uv.shape[0] != ids.size:
            raise InputError(f"{ids.size} ids but {uv.shape[0]} uv rows", field="corners")
        if not np.all(np.isfinite(uv)):
            raise InputError("uv must be finite", field="corners.uv")
        if len(set(ids.tolist())) != ids.size:
            raise InputError("duplicate corner ids", field="corners.ids")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "uv", uv)

    def __len__(self) -> int:
        return int(self.ids.size)


@dataclass(frozen=True, eq=False)
class Capture:
    """One robot station: the controller's ``T_base_tool`` and what the camera saw.

    Exactly one of ``corners`` / ``board_pose`` is set once images are detected
    (``image`` keeps the source path for reports).  ``board_pose`` is
    ``T_camera_board`` in metres.  ``joints`` (dof,), when the file gave joint
    angles, are the readings in SI (revolute rad, prismatic m); ``tool_pose`` is
    then their forward kinematics through the dataset's nominal ``kinematics``.
    """

    tool_pose: np.ndarray
    corners: Corners | None = None
    board_pose: np.ndarray | None = None
    image: str | None = None
    name: str = ""
    joints: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "tool_pose", np.asarray(self.tool_pose, dtype=float))
        if self.joints is not None:
            object.__setattr__(self, "joints", np.asarray(self.joints, dtype=float).reshape(-1))
        if self.board_pose is not None:
            object.__setattr__(self, "board_pose", np.asarray(self.board_pose, dtype=float))


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the measurement models.

    Robot: ``T_base_tool_reported = T_base_tool_true * Exp([w, v])`` with
    ``w ~ N(0, robot_rotation_rad^2 I3)`` and ``v ~ N(0, robot_translation_m^2 I3)``
    (GTSAM Pose3 local coordinates: rotation first).  Corners: each pixel
    coordinate ``N(0, pixel_px^2)``.  Board poses (3D sensors): the same form
    as the robot's with the ``board_*`` sigmas.  Joint readings (kinematic calibration,
    ``SolveOptions.calibrate_kinematics``): each reading ``q_read = q_true + N(0, sigma^2)``
    with ``joint_rad`` for revolute joints and ``joint_m`` for prismatic ones (file
    ``noise.joints``; default 0.01 deg and 0.01 mm).
    """

    robot_rotation_rad: float = math.radians(0.05)
    robot_translation_m: float = 0.0005
    pixel_px: float = 0.5
    board_rotation_rad: float = math.radians(0.1)
    board_translation_m: float = 0.001
    joint_rad: float = math.radians(0.01)
    joint_m: float = 1e-5

    def __post_init__(self):
        for name in ("robot_rotation_rad", "robot_translation_m", "pixel_px",
                     "board_rotation_rad", "board_translation_m", "joint_rad", "joint_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"must be a positive finite number, got {v!r}", field=f"noise.{name}")
            if name.endswith("_rad") and v > math.pi:
                raise InputError(f"a rotation sigma above pi rad (180 deg) is meaningless, got {v!r}",
                                 field=f"noise.{name}")

    def robot_sigmas(self) -> np.ndarray:
        """[rx, ry, rz (rad), tx, ty, tz (m)] of the robot pose prior."""
        return np.r_[np.full(3, self.robot_rotation_rad), np.full(3, self.robot_translation_m)]

    def board_sigmas(self) -> np.ndarray:
        """[rx, ry, rz (rad), tx, ty, tz (m)] of a board-pose observation."""
        return np.r_[np.full(3, self.board_rotation_rad), np.full(3, self.board_translation_m)]


@dataclass(frozen=True, eq=False)
class Dataset:
    """A calibration problem: setup, camera, board, noise and captures.

    ``source`` is the file it came from, for messages.  ``units``,
    ``pose_format`` and ``euler_order`` remember how the file wrote its poses
    so that a writer can write it back the same way.  Without intrinsics
    (``camera=None``) a dataset with corners gets them from its own captures
    (:func:`rwhe.vision.intrinsics.with_estimated_camera`; ``camera_estimated``),
    and the stochastic solve then refines them with everything else.
    ``kinematics`` (a :class:`rwhe.robot.chain.Chain`) is the robot's nominal
    chain when the captures carry ``joints``.
    """

    setup: Setup
    captures: tuple[Capture, ...]
    camera: Camera | None = None
    board: Board | None = None
    noise: Noise = Noise()
    source: str | None = None
    units: tuple[str, str] = ("m", "deg")
    pose_format: str = "matrix"
    euler_order: str | None = None
    image_size: tuple[int, int] | None = None   # known size when the intrinsics are not
    camera_estimated: bool = False              # camera calibrated from these captures (Zhang)
    kinematics: Chain | None = None             # the nominal chain of the captures' joints

    def __post_init__(self):
        object.__setattr__(self, "setup", Setup.parse(self.setup))
        object.__setattr__(self, "captures", tuple(self.captures))

    def replace(self, **changes) -> "Dataset":
        return replace(self, **changes)

    @property
    def tool_poses(self) -> np.ndarray:
        """Reported ``T_base_tool`` of every capture, (n, 4, 4)."""
        return np.stack([c.tool_pose for c in self.captures])

    @property
    def has_corners(self) -> bool:
        return any(c.corners is not None for c in self.captures)

    @property
    def has_board_poses(self) -> bool:
        return any(c.board_pose is not None for c in self.captures)

    def __len__(self) -> int:
        return len(self.captures)
