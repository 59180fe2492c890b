"""Several cameras and boards in an ``rwhe-dataset/1`` file (DESIGN.md, "Several cameras and
boards"; docs/multi-camera.md): the reader :func:`parse_multi_dataset` and the writer
:func:`write_multi_dataset`.

A file with ``cameras:`` or ``boards:`` is read here (the reader of the single-camera file,
:func:`rwhe.datasets.format.parse_dataset`, hands it over with its parsing state, so units,
pose formats, noise, camera and board sections read exactly as there); every other file is
untouched.  The file::

    format: rwhe-dataset/1
    units: {length: m, angle: deg}
    cameras:
      - {name: left,  on: tool, image_size: [1280, 960], K: [[...]], dist: [...]}
      - {name: right, on: tool, image_size: [1280, 960], K: [[...]], dist: [...]}
    boards:
      - {name: b0, on: base, type: chessboard, cols: 9, rows: 6, square: 0.03}
    captures:
      - tool_pose: [[...4x4...]]
        observations:
          - {camera: left,  board: b0, corners: {ids: [...], uv: [...]}}
          - {camera: right, board: b0, board_pose: [...]}

``setup`` is optional: where given (eye_in_hand or eye_to_hand) it is the default ``on`` of the
cameras and boards.  An observation may be an ``image`` (a path, relative to the file's folder),
detected through the single-camera front end (:mod:`rwhe.datasets.multi_detect`).  Not yet with
several cameras: ``joints`` with a ``kinematics`` section, SCARA setups, intrinsics to be
calibrated.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from rwhe.errors import InputError
from rwhe.rig import MultiCapture, MultiDataset, Observation, RigBoard, RigCamera

__all__ = ["TOP_KEYS", "parse_multi_dataset", "is_multi_document", "multi_dataset_doc", "write_multi_dataset"]

TOP_KEYS = ("format", "setup", "units", "robot", "noise", "cameras", "boards", "captures", "description")
CAPTURE_KEYS = ("name", "tool_pose", "observations")
OBSERVATION_KEYS = ("camera", "board", "corners", "image", "board_pose")


def is_multi_document(doc: Any) -> bool:
    """Whether a parsed dataset document describes several cameras or boards."""
    return isinstance(doc, dict) and ("cameras" in doc or "boards" in doc)


def _within(ctx, prefix: str, fn, *args, capture: int | None = None):
    """``fn(*args)`` with the field of any InputError it raises put under ``prefix``."""
    try:
        return fn(*args)
    except InputError as e:
        field = e.field or ""
        for head in ("cameras.", "boards.", "camera.", "board.", "camera", "board"):
            if field.startswith(head):
                field = field[len(head):].lstrip(".")
                break
        raise InputError(e.reason, file=ctx.source, capture=e.capture if e.capture is not None else capture,
                         field=f"{prefix}.{field}" if field else prefix) from None


def _named(ctx, entry: Any, what: str, k: int, default_on: str | None):
    ctx.mapping(entry, f"{what}s[{k}]")
    rest = dict(entry)
    name = rest.pop("name", None)
    # YAML 1.1 (PyYAML) reads a bare ``on`` as the boolean true, so ``{on: tool}`` arrives keyed True
    on_true = rest.pop(True, None)
    on = rest.pop("on", on_true if on_true is not None else default_on)
    if not isinstance(name, str) or not name:
        raise ctx.error(f"expected a name (a word), got {name!r}", field=f"{what}s[{k}].name")
    if on is None:
        raise ctx.error("missing key 'on' (tool or base; or give setup: for the default)",
                        field=f"{what}s[{k}].on")
    return name, on, rest


def _entries(ctx, doc: dict, key: str) -> list:
    v = ctx.get(doc, key)
    if not isinstance(v, list) or not v:
        raise ctx.error(f"must be a non-empty list of named {key}", field=key)
    return v


def parse_multi_dataset(doc: dict, ctx, *, min_captures: int = 3, robot_only: bool = False, detect: bool = True,
                        bad_images: str = "error", log=None) -> MultiDataset:
    """The :class:`rwhe.rig.MultiDataset` of a parsed several-camera document; ``ctx`` is the
    single-camera reader's parsing state (its file, units, pose format and section readers).
    ``robot_only`` (``rwhe predict``): every capture's tool_pose alone, its observations ignored
    and not checked (the captures hold none), at least one capture.  ``detect``: image
    observations are detected (:func:`rwhe.datasets.multi_detect.detect_multi`, with
    ``bad_images`` and ``log`` as :func:`rwhe.datasets.format.parse_dataset`'s); without it they
    stay undetected (``MultiDataset.undetected``)."""
    from rwhe.setups import Setup

    if robot_only:
        min_captures = 1
    for k in doc:
        if k not in TOP_KEYS:
            extra = " (a file with cameras: and boards: names them there)" if k in ("camera", "board") else ""
            raise ctx.error(f"unknown key {k!r} in a several-camera file{extra}; expected one of "
                            f"{', '.join(TOP_KEYS)}", field=k)
    fmt = ctx.get(doc, "format")
    if fmt != "rwhe-dataset/1":
        raise ctx.error(f"expected 'rwhe-dataset/1', got {fmt!r}", field="format")
    cam_on = board_on = None
    if doc.get("setup") is not None:
        try:
            setup = Setup.parse(doc["setup"])
        except InputError as e:
            raise e.located(file=ctx.source, field="setup") from None
        if setup.scara:
            raise ctx.error("SCARA setups are not available with several cameras yet", field="setup")
        cam_on, board_on = ("tool", "base") if setup.moving_camera else ("base", "tool")
    ctx.read_units(doc.get("units"))
    robot = doc.get("robot") or {}
    ctx.mapping(robot, "robot")
    ctx.keys(robot, ("pose_format", "euler_order"), "robot.")
    ctx.read_pose_format(robot)
    noise = ctx.read_noise(doc.get("noise"))

    cameras, boards = [], []
    for k, entry in enumerate(_entries(ctx, doc, "cameras")):
        name, on, rest = _named(ctx, entry, "camera", k, cam_on)
        cam = _within(ctx, f"cameras[{k}]", ctx.read_camera, rest)
        if cam is None:
            raise ctx.error("give the intrinsics (K, dist): calibrating them is not available with several "
                            "cameras yet", field=f"cameras[{k}].K")
        cameras.append(_within(ctx, f"cameras[{k}]", RigCamera, name, on, cam))
    for k, entry in enumerate(_entries(ctx, doc, "boards")):
        name, on, rest = _named(ctx, entry, "board", k, board_on)
        board = _within(ctx, f"boards[{k}]", ctx.read_board, rest)
        boards.append(_within(ctx, f"boards[{k}]", RigBoard, name, on, board))
    cam_by, board_by = {c.name: c for c in cameras}, {b.name: b for b in boards}

    raw = ctx.get(doc, "captures")
    if not isinstance(raw, list):
        raise ctx.error("must be a list", field="captures")
    if len(raw) < min_captures:
        raise ctx.error(f"at least {min_captures} captures are needed, got {len(raw)}", field="captures")
    captures, names = [], set()
    for i, c in enumerate(raw):
        if not isinstance(c, dict):
            raise ctx.error("a capture must be a mapping", capture=i, field="captures")
        ctx.keys(c, CAPTURE_KEYS, "", capture=i)
        name = c.get("name", str(i))
        name = str(name) if isinstance(name, int) and not isinstance(name, bool) else name
        if not isinstance(name, str) or not name:
            raise ctx.error(f"expected a non-empty string, got {name!r}", capture=i, field="name")
        if name in names:
            raise ctx.error(f"duplicate capture name {name!r}", capture=i, field="name")
        names.add(name)
        tool = ctx.pose(ctx.get(c, "tool_pose", capture=i), "tool_pose", i)
        if robot_only:
            captures.append(MultiCapture(tool, (), name))
            continue
        raw_obs = ctx.get(c, "observations", capture=i)
        if not isinstance(raw_obs, list):
            raise ctx.error("must be a list of {camera, board, corners | board_pose}", capture=i,
                            field="observations")
        obs = [_observation(ctx, o, i, k, cam_by, board_by) for k, o in enumerate(raw_obs)]
        captures.append(_within(ctx, "observations", MultiCapture, tool, tuple(obs), name, capture=i))
    try:
        ds = MultiDataset(cameras=tuple(cameras), boards=tuple(boards), captures=tuple(captures), noise=noise,
                          source=ctx.source, units=(ctx.length_unit, ctx.angle_unit), pose_format=ctx.pose_format,
                          euler_order=ctx.euler_order)
    except InputError as e:
        raise e.located(file=ctx.source) from None
    if detect and ds.undetected:
        from rwhe.datasets.multi_detect import detect_multi
        ds = detect_multi(ds, bad_images=bad_images, log=log)
    return ds


def _observation(ctx, o: Any, i: int, k: int, cam_by: dict, board_by: dict) -> Observation:
    f = f"observations[{k}]"
    ctx.mapping(o, f, i)
    ctx.keys(o, OBSERVATION_KEYS, f"{f}.", capture=i)
    cam, board = ctx.get(o, "camera", f"{f}.camera", i), ctx.get(o, "board", f"{f}.board", i)
    if cam not in cam_by:
        raise ctx.error(f"unknown camera {cam!r}; the cameras are {', '.join(cam_by)}", capture=i, field=f"{f}.camera")
    if board not in board_by:
        raise ctx.error(f"unknown board {board!r}; the boards are {', '.join(board_by)}", capture=i,
                        field=f"{f}.board")
    given = [key for key in ("corners", "image", "board_pose") if o.get(key) is not None]
    if len(given) != 1:
        raise ctx.error(f"needs exactly one of corners, image, board_pose; got {' and '.join(given) or 'none'}",
                        capture=i, field=f"{f}.{given[1] if given else 'corners'}")
    if given[0] == "image":
        return Observation(cam, board, image=_within(ctx, f, ctx.image, o["image"], i, capture=i))
    if given[0] == "board_pose":
        return Observation(cam, board, board_pose=ctx.pose(o["board_pose"], f"{f}.board_pose", i))
    corners = _within(ctx, f, ctx.corners, o["corners"], i, cam_by[cam].camera, board_by[board].board, capture=i)
    return Observation(cam, board, corners=corners)


def multi_dataset_doc(ds: MultiDataset) -> dict:
    """The file form of ``ds`` (metres, matrices)."""
    def cam(c):
        d = {"name": c.name, "on": c.on, "K": c.camera.K.tolist(), "dist": c.camera.dist.tolist()}
        if c.camera.image_size:
            d["image_size"] = list(c.camera.image_size)
        return d

    def board(b):
        g = b.board
        if g.type == "chessboard":
            geo = {"type": "chessboard", "cols": g.cols, "rows": g.rows, "square": g.square}
        else:
            geo = {"type": "points", "points": {int(k): p.tolist() for k, p in zip(g.ids, g.points)}}
        return {"name": b.name, "on": b.on, **geo}

    def obs(o):
        d = {"camera": o.camera, "board": o.board}
        if o.corners is None and o.board_pose is None:
            d["image"] = o.image
        elif o.corners is not None:
            d["corners"] = {"ids": o.corners.ids.tolist(), "uv": o.corners.uv.tolist()}
        else:
            d["board_pose"] = np.asarray(o.board_pose).tolist()
        return d

    n = ds.noise
    return {"format": "rwhe-dataset/1", "units": {"length": "m", "angle": "rad"},
            "noise": {"robot": {"rotation": n.robot_rotation_rad, "translation": n.robot_translation_m},
                      "pixel": n.pixel_px,
                      "board_pose": {"rotation": n.board_rotation_rad, "translation": n.board_translation_m}},
            "cameras": [cam(c) for c in ds.cameras], "boards": [board(b) for b in ds.boards],
            "captures": [{"name": c.name, "tool_pose": c.tool_pose.tolist(),
                          "observations": [obs(o) for o in c.observations]} for c in ds.captures]}


def write_multi_dataset(ds: MultiDataset, path: str | os.PathLike) -> None:
    """Write ``ds`` as an ``rwhe-dataset/1`` file (YAML, atomically)."""
    import yaml

    from rwhe.io.atomic import write_atomic

    write_atomic(Path(path), yaml.safe_dump(multi_dataset_doc(ds), sort_keys=False, default_flow_style=None))
