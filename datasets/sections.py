"""The sections of the ``rwhe-dataset/1`` file: units, robot pose format, camera, board, noise,
kinematics and the captures, each read into SI (see :mod:`rwhe.datasets.format` for the file).

:class:`Sections` is the parsing state of one file (a :class:`rwhe.datasets.fields.Fields`)
with a reader per section; :func:`read_camera_section` is the one reader of a ``camera:``
section wherever one appears (dataset files, camera files, ``--camera`` mappings).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from rwhe import poses
from rwhe.datasets.fields import MAX_ID, Fields, describe
from rwhe.errors import InputError
from rwhe.problem import MAX_PIXELS, Board, Camera, Capture, Corners, Noise
from rwhe.units import FILE_ANGLE_UNITS as ANGLE_UNITS
from rwhe.units import FILE_LENGTH_UNITS as LENGTH_UNITS

MAX_GRID = 1000  # board cols and rows
# Corners may lie this far outside the image area [-0.5, w - 0.5] x [-0.5, h - 0.5]
# (pixel origin at the centre of the top-left pixel) before they are refused.
UV_MARGIN_PX = 0.5
MIN_BOARD_LENGTH_M = 1e-5              # a board square, marker, spacing: 10 um
MAX_JOINT_RAD = 20 * math.pi          # a revolute joint: ten turns
OBSERVATIONS = ("corners", "image", "board_pose")
CAMERA_KEYS = ("K", "dist", "image_size")
# Per board type: required keys, optional keys; lengths are scaled by units.length.
BOARD_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "chessboard": (("cols", "rows", "square"), ()),
    "points": (("points",), ()),
    "charuco": (("cols", "rows", "square", "marker", "dictionary"), ("legacy",)),
    "aruco_grid": (("cols", "rows", "marker", "separation", "dictionary"), ()),
    "circles": (("cols", "rows", "spacing"), ("asymmetric",)),
}
BOARD_LENGTHS = ("square", "marker", "separation", "spacing")


class Sections(Fields):
    """The parsing state of one dataset file with a reader per section (errors name file, capture, field)."""

    def read_units(self, u: Any) -> None:
        if u is None:
            return
        self.mapping(u, "units")
        self.keys(u, ("length", "angle"), "units.")
        length, angle = u.get("length", "m"), u.get("angle", "deg")
        if not isinstance(length, str) or length not in LENGTH_UNITS:
            raise self.error(f"unknown length unit {length!r}; expected one of "
                             f"{', '.join(LENGTH_UNITS)}", field="units.length")
        if not isinstance(angle, str) or angle not in ANGLE_UNITS:
            raise self.error(f"unknown angle unit {angle!r}; expected one of "
                             f"{', '.join(ANGLE_UNITS)}", field="units.angle")
        self.length_unit, self.angle_unit = length, angle
        self.length, self.angle = LENGTH_UNITS[length], ANGLE_UNITS[angle]

    def read_pose_format(self, robot: dict) -> None:
        fmt = robot.get("pose_format", "matrix")
        if not isinstance(fmt, str) or fmt not in poses.POSE_FORMATS:
            raise self.error(f"unknown pose format {fmt!r}; expected one of "
                             f"{', '.join(poses.POSE_FORMATS)}", field="robot.pose_format")
        self.pose_format = fmt
        if fmt == "xyz_euler":
            order = self.get(robot, "euler_order", "robot.euler_order")
            if not isinstance(order, str) or order not in poses.EULER_ORDERS:
                raise self.error(f"unknown Euler order {order!r}; expected one of "
                                 f"{', '.join(poses.EULER_ORDERS)}", field="robot.euler_order")
            self.euler_order = order

    def read_camera(self, cam: Any) -> Camera | None:
        """The intrinsics; None where the section gives only image_size (to be calibrated)."""
        self.mapping(cam, "camera")
        self.keys(cam, CAMERA_KEYS, "camera.")
        if "K" not in cam and "dist" not in cam:
            self.image_size = self.read_image_size(cam)
            if self.image_size is None:
                raise self.error("missing key 'K' (or give only image_size to calibrate the camera from "
                                 "these captures)", field="camera.K")
            return None
        K = self.array(self.get(cam, "K", "camera.K"), (3, 3), "camera.K")
        dist = self.array(cam.get("dist", [0, 0, 0, 0, 0]), (-1,), "camera.dist")
        size = self.image_size = self.read_image_size(cam)
        try:
            return Camera(K=K, dist=dist, image_size=size)
        except InputError as e:
            raise e.located(file=self.source) from None

    def read_image_size(self, cam: dict) -> tuple[int, int] | None:
        if cam.get("image_size") is None:
            return None
        raw = cam["image_size"]
        if not isinstance(raw, list) or len(raw) != 2:
            raise self.error(f"expected [width, height], got {describe(raw)}"
                             + (f" of length {len(raw)}" if isinstance(raw, list) else ""),
                             field="camera.image_size")
        return tuple(self.integer(v, "camera.image_size", minimum=1, maximum=int(MAX_PIXELS)) for v in raw)

    def read_board(self, b: Any) -> Board:
        self.mapping(b, "board")
        btype = self.get(b, "type", "board.type")
        if not isinstance(btype, str) or btype not in BOARD_KEYS:
            raise self.error(f"unknown board type {btype!r}; expected one of "
                             f"{', '.join(BOARD_KEYS)}", field="board.type")
        required, optional = BOARD_KEYS[btype]
        self.keys(b, ("type",) + required + optional, "board.")
        for k in required:
            if b.get(k) is None:
                raise self.error(f"missing key {k!r} (a {btype} board needs "
                                 f"{', '.join(required)})", field=f"board.{k}")
        geo: dict[str, Any] = {}
        for k in required + optional:
            if b.get(k) is None:
                continue
            v, f = b[k], f"board.{k}"
            if k in ("cols", "rows"):
                geo[k] = self.integer(v, f, minimum=1, maximum=MAX_GRID)
            elif k in BOARD_LENGTHS:
                geo[k] = self.number(v, f, positive=True) * self.length
                self.length_bound(geo[k], f)
                if geo[k] < MIN_BOARD_LENGTH_M:
                    raise self.error(f"a length of {geo[k] / self.length:.6g} {self.length_unit} is below "
                                     f"{MIN_BOARD_LENGTH_M / self.length:g} {self.length_unit} (10 um)", field=f)
            elif k == "dictionary":
                if not isinstance(v, str):
                    raise self.error(f"expected a dictionary name such as DICT_4X4_50, got "
                                     f"{describe(v)}", field=f)
                geo[k] = v
            elif k in ("legacy", "asymmetric"):
                if not isinstance(v, bool):
                    raise self.error(f"expected true or false, got {describe(v)}", field=f)
                geo[k] = v
            elif k == "points":
                geo[k] = self.read_points(v)
        try:
            if btype == "chessboard":
                return Board.chessboard(geo["cols"], geo["rows"], geo["square"])
            if btype == "points":
                ids = sorted(geo["points"])
                return Board("points", np.array(ids), np.array([geo["points"][i] for i in ids]))
            from rwhe.vision.detection import make_board
            return make_board(btype, **geo)
        except InputError as e:
            raise e.located(file=self.source, field="board") from None

    def read_points(self, v: Any) -> dict[int, np.ndarray]:
        self.mapping(v, "board.points")
        if not v:
            raise self.error("the board has no points", field="board.points")
        out: dict[int, np.ndarray] = {}
        for k, xyz in v.items():
            i = k
            if isinstance(k, str) and re.fullmatch(r"[+-]?[0-9]+", k.strip()):
                i = int(k)
            if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i <= MAX_ID:
                raise self.error(f"point ids must be integers from 0 to {MAX_ID}, got {describe(k)}",
                                 field="board.points")
            if i in out:
                raise self.error(f"duplicate point id {i}", field="board.points")
            out[i] = self.array(xyz, (3,), f"board.points.{i}") * self.length
            self.length_bound(float(np.max(np.abs(out[i]))), f"board.points.{i}", what="coordinate")
        return out

    def read_noise(self, n: Any) -> Noise:
        if n is None:
            return Noise()
        self.mapping(n, "noise")
        self.keys(n, ("robot", "pixel", "board_pose", "joints"), "noise.")
        kw: dict[str, float] = {}
        for key, prefix in (("robot", "robot"), ("board_pose", "board")):
            sub = n.get(key)
            if sub is None:
                continue
            self.mapping(sub, f"noise.{key}")
            self.keys(sub, ("rotation", "translation"), f"noise.{key}.")
            if sub.get("rotation") is not None:
                kw[f"{prefix}_rotation_rad"] = self.number(
                    sub["rotation"], f"noise.{key}.rotation", positive=True) * self.angle
                if kw[f"{prefix}_rotation_rad"] > math.pi:
                    raise self.error(f"a rotation sigma above 180 deg is meaningless, got {sub['rotation']!r}",
                                     field=f"noise.{key}.rotation")
                self.sigma_bound(kw[f"{prefix}_rotation_rad"], "rotation", f"noise.{key}.rotation")
            if sub.get("translation") is not None:
                kw[f"{prefix}_translation_m"] = self.number(
                    sub["translation"], f"noise.{key}.translation", positive=True) * self.length
                self.sigma_bound(kw[f"{prefix}_translation_m"], "translation", f"noise.{key}.translation")
        if n.get("pixel") is not None:
            kw["pixel_px"] = self.number(n["pixel"], "noise.pixel", positive=True)
            self.sigma_bound(kw["pixel_px"], "pixel", "noise.pixel")
        if n.get("joints") is not None:
            kw.update(self.read_joint_noise(n["joints"]))
        try:
            return Noise(**kw)
        except InputError as e:  # a sigma that underflows to 0 after unit conversion
            raise e.located(file=self.source) from None

    def read_joint_noise(self, j: Any) -> dict[str, float]:
        """``noise.joints``: the joint readings' sigma (kinematic calibration), a revolute sigma in
        ``units.angle``, or ``{revolute: angle, prismatic: length}`` (default 0.01 deg, 0.01 mm)."""
        scalar = not isinstance(j, dict)
        if scalar:
            j = {"revolute": j}
        self.mapping(j, "noise.joints")
        self.keys(j, ("revolute", "prismatic"), "noise.joints.")
        kw = {}
        for key, name, scale, kind in (("revolute", "joint_rad", self.angle, "rotation"),
                                       ("prismatic", "joint_m", self.length, "translation")):
            if j.get(key) is not None:
                f = "noise.joints" + ("" if scalar else f".{key}")
                kw[name] = self.number(j[key], f, positive=True) * scale
                self.sigma_bound(kw[name], kind, f)
        return kw

    def observation(self, c: dict, i: int, robot_only: bool = False) -> str:
        if c.get("tool_pose") is not None and c.get("joints") is not None:
            raise self.error("give tool_pose or joints, not both", capture=i, field="joints")
        if c.get("joints") is not None and self.kinematics is None:
            raise self.error("joints need a 'kinematics' section (a model such as UR5e, or a DH table)",
                             capture=i, field="joints")
        if c.get("tool_pose") is None and c.get("joints") is None:
            raise self.error("missing key 'tool_pose'" + (" (or 'joints')" if self.kinematics else ""),
                             capture=i, field="tool_pose")
        if robot_only:
            return "robot"
        given = [k for k in OBSERVATIONS if c.get(k) is not None]
        if len(given) != 1:
            what = "none" if not given else " and ".join(given)
            raise self.error(f"needs exactly one of corners, image, board_pose; got {what}",
                             capture=i, field=given[1] if given else "corners | image | board_pose")
        return given[0]

    def pose(self, v: Any, field: str, capture: int) -> np.ndarray:
        """4x4 ``T_a_b`` in metres from ``v`` written in the file's pose format and units."""
        a = self.array(v, None, field, capture)  # the layout is checked by to_matrix
        try:
            with np.errstate(all="ignore"):  # huge values fail the checks
                T = poses.to_matrix(a, self.pose_format, euler_order=self.euler_order,
                                    length_unit=self.length_unit, angle_unit=self.angle_unit,
                                    field=field)
                T = poses.check_transform(T, field=field, capture=capture, file=self.source)
        except InputError as e:
            raise e.located(file=self.source, capture=capture, field=field) from None
        self.length_bound(float(np.max(np.abs(T[:3, 3]))), field, capture, "translation")
        return T

    def read_kinematics(self, k: Any) -> None:
        """The ``kinematics`` section, any of its forms (:mod:`rwhe.datasets.kinematics_section`):
        sets ``kinematics`` (the :class:`rwhe.robot.chain.Chain`), ``kinematics_table`` (the DH
        table where the form is one: tool poses through it, as before the chain) and
        ``kinematics_form`` (what ``rwhe convert`` writes back)."""
        from rwhe.datasets.kinematics_section import read_kinematics_section

        self.kinematics, self.kinematics_table, self.kinematics_form = read_kinematics_section(self, k)

    def joints(self, v: Any, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``T_base_tool`` (4, 4, metres) of one capture's joint values through the kinematics, and
        the joint values in SI (revolute rad, prismatic m)."""
        kin = self.kinematics
        q = self.array(v, (-1,), "joints", i)
        if q.size != kin.dof:
            raise self.error(f"expected {kin.dof} joint values (one per joint of the kinematics), got {q.size}",
                             capture=i, field="joints")
        q = q.copy()
        prismatic = np.array([j.type == "prismatic" for j in kin.joints])
        q[prismatic] *= self.length
        if np.any(prismatic):
            self.length_bound(float(np.max(np.abs(q[prismatic]))), "joints", i, "joint value")
        from rwhe.robot.kinematics import JOINT_UNITS
        turns = np.abs(q[~prismatic]) * JOINT_UNITS[self.joint_unit]
        if turns.size and turns.max() > MAX_JOINT_RAD:
            k = int(np.flatnonzero(~prismatic)[np.argmax(turns)])
            raise self.error(f"joint {k} at {q[k]:.6g} {self.joint_unit} is beyond ten turns", capture=i,
                             field="joints")
        q_si = q.copy()
        q_si[~prismatic] *= JOINT_UNITS[self.joint_unit]
        if self.kinematics_table is not None:
            return self.kinematics_table.forward(q, self.joint_unit), q_si
        return kin.forward(q_si), q_si

    def read_capture(self, c: dict, i: int, kind: str, camera: Camera | None,
                     board: Board | None) -> Capture:
        name = c.get("name", str(i))
        if isinstance(name, int) and not isinstance(name, bool):
            name = str(name)
        if not isinstance(name, str) or not name:
            raise self.error(f"expected a non-empty string, got {describe(name)}", capture=i,
                             field="name")
        q = None
        if c.get("tool_pose") is not None:
            tool = self.pose(c["tool_pose"], "tool_pose", i)
        else:
            tool, q = self.joints(c["joints"], i)
        if kind == "board_pose":
            return Capture(tool_pose=tool, board_pose=self.pose(c["board_pose"], "board_pose", i),
                           name=name, joints=q)
        if kind == "image":
            return Capture(tool_pose=tool, image=self.image(c["image"], i), name=name, joints=q)
        if kind == "robot":
            return Capture(tool_pose=tool, name=name, joints=q)
        assert board is not None
        return Capture(tool_pose=tool, corners=self.corners(c["corners"], i, camera, board),
                       name=name, joints=q)

    def image(self, v: Any, i: int) -> str:
        if not isinstance(v, str) or not v.strip():
            raise self.error(f"expected an image path, got {describe(v)}", capture=i, field="image")
        p = Path(v).expanduser()
        p = p if p.is_absolute() else self.base_dir / p
        if p.exists() and not p.is_file():      # a FIFO would block the read below for ever
            kind = "a directory" if p.is_dir() else "a FIFO (named pipe)" if p.is_fifo() else "a device or socket"
            raise self.error(f"cannot read image file {str(p)!r}: not a regular file ({kind})", capture=i,
                             field="image")
        try:
            with open(p, "rb") as f:
                f.read(1)
        except FileNotFoundError:
            raise self.error(f"no such image file {str(p)!r}", capture=i, field="image") from None
        except OSError as e:
            raise self.error(f"cannot read image file {str(p)!r}: {e.strerror or e}",
                             capture=i, field="image") from None
        return str(p)

    def corners(self, v: Any, i: int, camera: Camera | None, board: Board) -> Corners:
        self.mapping(v, "corners", i)
        self.keys(v, ("ids", "uv"), "corners.", capture=i)
        raw_ids = self.get(v, "ids", "corners.ids", i)
        if not isinstance(raw_ids, list) or not raw_ids:
            raise self.error(f"expected a non-empty list of corner ids, got {describe(raw_ids)}",
                             capture=i, field="corners.ids")
        ids = _plain_ids(raw_ids)
        if ids is None:                 # not all plain ints in range: each checked, the first bad one named
            ids = np.array([self.integer(k, "corners.ids", i) for k in raw_ids], dtype=np.int64)
        uv = self.array(self.get(v, "uv", "corners.uv", i), (-1, 2), "corners.uv", i)
        if uv.shape[0] != ids.size:
            raise self.error(f"{ids.size} ids but {uv.shape[0]} uv rows", capture=i,
                             field="corners.uv")
        on = board.has_ids(ids)
        if not np.all(on):
            raise self.error(f"corner id {int(ids[~on][0])} is not on the board", capture=i,
                             field="corners.ids")
        size = camera.image_size if camera is not None else self.image_size
        if size is None:
            size = (int(MAX_PIXELS), int(MAX_PIXELS))       # no image size: bound the numbers at least
        if size is not None:
            w, h = size
            lo, hi = -0.5 - UV_MARGIN_PX, np.array([w, h]) - 0.5 + UV_MARGIN_PX
            out = np.flatnonzero(np.any((uv < lo) | (uv > hi), axis=1))
            if out.size:
                k = out[0]
                raise self.error(f"corner id {int(ids[k])} at ({uv[k, 0]:g}, {uv[k, 1]:g}) is "
                                 f"outside the {w}x{h} image", capture=i, field="corners.uv")
        try:
            return Corners(ids=ids, uv=uv)
        except InputError as e:
            raise e.located(file=self.source, capture=i) from None


def _plain_ids(raw: list) -> np.ndarray | None:
    """The ids (int64) where every one is an int (not a bool) from 0 to MAX_ID, as
    :meth:`rwhe.datasets.fields.Fields.integer` accepts them one by one; else None."""
    if not set(map(type, raw)) <= {int}:
        return None
    try:
        ids = np.array(raw, dtype=np.int64)
    except OverflowError:
        return None
    return ids if ids.min() >= 0 and ids.max() <= MAX_ID else None


def read_camera_section(section: Any, *, source: str | None, base_dir: Path | str = ".",
                        need_intrinsics: bool = True) -> Camera | None:
    """The one reader of a ``camera:`` section (``K`` 3x3, ``dist``, ``image_size``; pixels).

    ``source`` names the file in errors, fields are ``camera.K`` ...
    Without ``need_intrinsics`` a section holding only ``image_size`` gives None
    (intrinsics to be calibrated from the captures).
    """
    s = Sections(source, Path(base_dir))
    cam = s.read_camera(section)
    if cam is None and need_intrinsics:
        raise s.error("missing key 'K' (the camera intrinsics: K 3x3, dist, image_size)", field="camera.K")
    return cam


def read_kinematics_file(path):
    """``(chain, dh_table or None, form)`` of a kinematics file: ``units``, ``robot`` and ``kinematics``
    sections as in a dataset file (:func:`rwhe.datasets.kinematics_section.read_kinematics_document`)."""
    from rwhe.datasets.kinematics_section import read_kinematics_document
    from rwhe.io.documents import read_document

    p = Path(path)
    return read_kinematics_document(Sections(str(p), p.parent), read_document(p))


def __getattr__(name: str):
    """``DH_KEYS`` and ``KINEMATICS_KEYS``, re-exported from :mod:`rwhe.datasets.kinematics_section`
    when first asked for: that module imports the robot chain, which a file without kinematics
    does not need (a few ms of every command's start)."""
    if name in ("DH_KEYS", "KINEMATICS_KEYS"):
        from rwhe.datasets import kinematics_section
        return getattr(kinematics_section, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Sections", "read_camera_section", "read_kinematics_file", "BOARD_KEYS", "BOARD_LENGTHS", "CAMERA_KEYS",
           "OBSERVATIONS", "MAX_GRID", "UV_MARGIN_PX", "MIN_BOARD_LENGTH_M",
           "MAX_JOINT_RAD", "LENGTH_UNITS", "ANGLE_UNITS"]
