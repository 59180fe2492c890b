"""Several cameras and boards in one calibration: the typed data (DESIGN.md, "Several cameras
and boards").

A :class:`MultiDataset` names its cameras (:class:`RigCamera`, each with its intrinsics and
the frame it rides on, ``tool`` or ``base``) and its boards (:class:`RigBoard`, each on
``base`` or ``tool``); every capture (:class:`MultiCapture`) holds one robot reading
``T_base_tool`` and the observations (:class:`Observation`) its cameras made of the boards
at that pose.  Every unknown pose is ``T_<parent>_<name>`` (``T_tool_left``,
``T_base_b0``).  A file with the single ``camera:`` and ``board:`` sections stays a
:class:`rwhe.problem.Dataset` and goes through the single-camera solver unchanged.

Everything is SI (metres, radians, pixels), as in :mod:`rwhe.problem`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import InputError
from rwhe.problem import Board, Camera, Corners, Noise

PARENTS = ("tool", "base")
#: Names a camera or board may not take: they are frames already (``T_tool_tool`` says nothing).
RESERVED_NAMES = ("tool", "base", "camera", "board", "world")

__all__ = ["PARENTS", "RESERVED_NAMES", "RigCamera", "RigBoard", "Observation", "MultiCapture", "MultiDataset",
           "pose_name", "one_camera"]


def pose_name(parent: str, name: str) -> str:
    """``T_<parent>_<name>``: the unknown pose of camera or board ``name`` in its parent frame."""
    return f"T_{parent}_{name}"


def _check_name(name: str, what: str) -> str:
    if not isinstance(name, str) or not name or not name.replace("_", "a").isalnum() or not name[0].isalpha():
        raise InputError(f"a {what} name must be a word (letters, digits, _; a letter first), got {name!r}",
                         field=f"{what}s.name")
    if name in RESERVED_NAMES:
        raise InputError(f"{name!r} is a frame name; a {what} may not be called "
                         f"{', '.join(RESERVED_NAMES)}", field=f"{what}s.name")
    return name


def _check_parent(on: str, what: str, name: str) -> str:
    if on not in PARENTS:
        raise InputError(f"{what} {name}: on must be tool or base, got {on!r}", field=f"{what}s.on")
    return on


@dataclass(frozen=True, eq=False)
class RigCamera:
    """One camera: its ``name``, the frame it rides on (``on``: ``tool`` or ``base``) and its
    intrinsics (:class:`rwhe.problem.Camera`)."""

    name: str
    on: str
    camera: Camera

    def __post_init__(self):
        _check_name(self.name, "camera")
        _check_parent(self.on, "camera", self.name)

    @property
    def pose_name(self) -> str:
        return pose_name(self.on, self.name)


@dataclass(frozen=True, eq=False)
class RigBoard:
    """One calibration object: its ``name``, the frame it is fixed to (``on``: ``base`` or
    ``tool``) and its geometry (:class:`rwhe.problem.Board`)."""

    name: str
    on: str
    board: Board

    def __post_init__(self):
        _check_name(self.name, "board")
        _check_parent(self.on, "board", self.name)

    @property
    def pose_name(self) -> str:
        return pose_name(self.on, self.name)


@dataclass(frozen=True, eq=False)
class Observation:
    """What camera ``camera`` saw of board ``board`` in one capture: its ``corners``, or its
    ``board_pose`` (``T_camera_board``, metres, a 3D sensor's); at most one is set.  ``image``:
    the image file the corners were detected in (kept for reports), or, with neither set, an image
    not detected yet (the reader detects them unless told not to)."""

    camera: str
    board: str
    corners: Corners | None = None
    board_pose: np.ndarray | None = None
    image: str | None = None

    def __post_init__(self):
        if self.corners is not None and self.board_pose is not None:
            raise InputError("an observation holds corners or a board_pose, not both", field="observations")
        if self.corners is None and self.board_pose is None and self.image is None:
            raise InputError("an observation holds corners, a board_pose or an image", field="observations")
        if self.board_pose is not None:
            object.__setattr__(self, "board_pose", np.asarray(self.board_pose, dtype=float))


@dataclass(frozen=True, eq=False)
class MultiCapture:
    """One robot station: the controller's ``T_base_tool`` and every observation made there."""

    tool_pose: np.ndarray
    observations: tuple[Observation, ...]
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "tool_pose", np.asarray(self.tool_pose, dtype=float))
        object.__setattr__(self, "observations", tuple(self.observations))
        seen = set()
        for o in self.observations:
            if (o.camera, o.board) in seen:
                raise InputError(f"camera {o.camera} sees board {o.board} twice in one capture",
                                 capture=self.name or None, field="observations")
            seen.add((o.camera, o.board))


@dataclass(frozen=True, eq=False)
class MultiDataset:
    """A calibration of several cameras and boards against one robot.

    ``cameras`` and ``boards`` in the file's order (the order of the result's poses and
    covariance: cameras first); ``noise``: the robot, pixel and board-pose sigmas, shared by
    every camera.  ``source``, ``units``, ``pose_format`` and ``euler_order`` remember the
    file, as :class:`rwhe.problem.Dataset` does.
    """

    cameras: tuple[RigCamera, ...]
    boards: tuple[RigBoard, ...]
    captures: tuple[MultiCapture, ...]
    noise: Noise = Noise()
    source: str | None = None
    units: tuple[str, str] = ("m", "deg")
    pose_format: str = "matrix"
    euler_order: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "boards", tuple(self.boards))
        object.__setattr__(self, "captures", tuple(self.captures))
        if not self.cameras or not self.boards:
            raise InputError("at least one camera and one board are needed", field="cameras")
        names = [c.name for c in self.cameras] + [b.name for b in self.boards]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"the name {dup[0]!r} is given twice (cameras and boards share one namespace)",
                             field="cameras")
        cams, boards = set(names[:len(self.cameras)]), set(names[len(self.cameras):])
        for i, c in enumerate(self.captures):
            for k, o in enumerate(c.observations):
                if o.camera not in cams:
                    raise InputError(f"unknown camera {o.camera!r}; the cameras are {', '.join(sorted(cams))}",
                                     capture=i, field=f"observations[{k}].camera")
                if o.board not in boards:
                    raise InputError(f"unknown board {o.board!r}; the boards are {', '.join(sorted(boards))}",
                                     capture=i, field=f"observations[{k}].board")

    def replace(self, **changes) -> "MultiDataset":
        return replace(self, **changes)

    def camera(self, name: str) -> RigCamera:
        return next(c for c in self.cameras if c.name == name)

    def board(self, name: str) -> RigBoard:
        return next(b for b in self.boards if b.name == name)

    @property
    def tool_poses(self) -> np.ndarray:
        """Reported ``T_base_tool`` of every capture, (n, 4, 4)."""
        return np.stack([c.tool_pose for c in self.captures])

    @property
    def pose_names(self) -> tuple[str, ...]:
        """Every unknown pose, cameras then boards: ``T_tool_left``, ..., ``T_base_b0``."""
        return tuple(c.pose_name for c in self.cameras) + tuple(b.pose_name for b in self.boards)

    @property
    def undetected(self) -> list[tuple[int, int]]:
        """``(capture index, observation index)`` of every image observation without corners."""
        return [(i, k) for i, c in enumerate(self.captures) for k, o in enumerate(c.observations)
                if o.corners is None and o.board_pose is None]

    @property
    def has_corners(self) -> bool:
        return any(o.corners is not None for c in self.captures for o in c.observations)

    @property
    def has_board_poses(self) -> bool:
        return any(o.board_pose is not None for c in self.captures for o in c.observations)

    def through_robot_pairs(self) -> list[tuple[str, str]]:
        """``(camera, board)`` of every pair with views whose camera and board ride on different
        frames (the pairs a single-camera calibration could solve), in file order."""
        return [(c.name, b.name) for c in self.cameras for b in self.boards
                if c.on != b.on and self.observations(c.name, b.name)]

    def pair_dataset(self, camera: str, board: str):
        """The single-camera :class:`rwhe.problem.Dataset` of one camera's views of one board
        through the robot (eye-in-hand: the camera on the tool, eye-to-hand: on the base), with
        this file's noise, units and pose format; InputError where both ride on one frame."""
        from rwhe.problem import Capture, Dataset
        from rwhe.setups import Setup

        rc, rb = self.camera(camera), self.board(board)
        if rc.on == rb.on:
            raise InputError(f"camera {camera} and board {board} both ride on the {rc.on}: no single-camera setup "
                             "relates them through the robot", field="cameras")
        caps = tuple(Capture(tool_pose=self.captures[i].tool_pose, corners=o.corners, board_pose=o.board_pose,
                             name=self.captures[i].name) for i, o in self.observations(camera, board))
        return Dataset(setup=Setup.EYE_IN_HAND if rc.on == "tool" else Setup.EYE_TO_HAND, captures=caps,
                       camera=rc.camera, board=rb.board, noise=self.noise, source=self.source, units=self.units,
                       pose_format=self.pose_format, euler_order=self.euler_order)

    def observations(self, camera: str, board: str) -> list[tuple[int, Observation]]:
        """``(capture index, observation)`` of every view camera ``camera`` had of board ``board``."""
        return [(i, o) for i, c in enumerate(self.captures) for o in c.observations
                if o.camera == camera and o.board == board]

    def __len__(self) -> int:
        return len(self.captures)


def one_camera(dataset, command: str, *, field: str = "cameras"):
    """``dataset`` where it is a single-camera one; InputError (exit 2 on the command line) naming
    ``command`` where it holds several cameras (a command or option with no several-camera form yet)."""
    if isinstance(dataset, MultiDataset):
        raise InputError(f"{command} works on one camera; this file has several cameras and boards "
                         "(docs/multi-camera.md lists the commands that take them)", file=dataset.source, field=field)
    return dataset
