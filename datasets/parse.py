"""The ``rwhe-dataset/1`` document, parsed: :func:`parse_dataset` builds a :class:`rwhe.problem.Dataset`
from the plain data of a dataset file (see :mod:`rwhe.datasets.format` for the file and its units).

The sections are read by :class:`rwhe.datasets.sections.Sections`; a capture
folder's journal (:mod:`rwhe.io.journal`) parses its records here too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rwhe.datasets.fields import describe
from rwhe.datasets.sections import Sections
from rwhe.datasets.writer import FORMAT
from rwhe.errors import InputError
from rwhe.problem import Dataset
from rwhe.setups import Setup

TOP_KEYS = ("format", "setup", "formulation", "pairs", "units", "camera", "board", "robot", "noise",
            "kinematics", "captures", "description")
# ``formulation``: fixed_target (default; AX=ZB, both unknowns) or motion_pairs (AX=XB between
# capture pairs, X alone: rwhe.estimation.motion_pairs), with ``pairs`` the pair selection.
FORMULATIONS = ("fixed_target", "motion_pairs")
PAIR_SELECTIONS = ("consecutive", "all", "spread")
CAPTURE_KEYS = ("name", "tool_pose", "corners", "image", "board_pose", "joints")


def parse_dataset(doc: Any, *, source: str, base_dir: Path, detect: bool = True,
                  min_captures: int = 3, bad_images: str = "error", log=None, robot_only: bool = False) -> Dataset:
    """Build a :class:`Dataset` from a parsed document (a dict as ``yaml.safe_load`` gives).

    ``source`` names the file in messages; relative image paths resolve against
    ``base_dir``.  See the module docstring for units and conventions.
    ``min_captures``: fewer captures are an input error (a capture journal
    being resumed may hold fewer than a solve needs).  ``bad_images`` goes to
    :func:`rwhe.vision.detection.detect_captures` ("error": an undecodable image is an
    input error; "skip": dropped with a warning naming it).  Detections are
    cached beside the file (:mod:`rwhe.vision.cache`); ``log`` receives
    the detection summary line.  ``robot_only``: each capture's tool_pose (or
    joints) alone, any corners, image or board pose ignored and not checked,
    at least one capture (robot readings to predict at: ``rwhe predict``).
    """
    ctx = Sections(source, Path(base_dir))
    if isinstance(doc, dict) and ("cameras" in doc or "boards" in doc):   # several cameras: datasets/multi.py
        from rwhe.datasets.multi import parse_multi_dataset
        return parse_multi_dataset(doc, ctx, min_captures=min_captures, robot_only=robot_only, detect=detect,
                                   bad_images=bad_images, log=log)
    if robot_only:
        min_captures, detect = 1, False
    if not isinstance(doc, dict):
        raise ctx.error(f"the top level must be a mapping, got {describe(doc)}", field="document")
    ctx.keys(doc, TOP_KEYS, "")
    fmt = ctx.get(doc, "format")
    if fmt != FORMAT:
        raise ctx.error(f"expected {FORMAT!r}, got {fmt!r}", field="format")
    setup_value = ctx.get(doc, "setup")
    try:
        setup = Setup.parse(setup_value)
    except InputError as e:
        raise e.located(file=source, field="setup") from None

    formulation = doc.get("formulation", "fixed_target")
    if formulation not in FORMULATIONS:
        raise ctx.error(f"unknown formulation {formulation!r}; expected one of {', '.join(FORMULATIONS)}",
                        field="formulation")
    pairs = doc.get("pairs")
    if pairs is not None and formulation != "motion_pairs":
        raise ctx.error("pairs needs formulation: motion_pairs", field="pairs")
    if pairs is not None and pairs not in PAIR_SELECTIONS:
        raise ctx.error(f"unknown pair selection {pairs!r}; expected one of {', '.join(PAIR_SELECTIONS)}",
                        field="pairs")

    ctx.read_units(doc.get("units"))
    robot = doc.get("robot") or {}
    ctx.mapping(robot, "robot")
    ctx.keys(robot, ("pose_format", "euler_order"), "robot.")
    ctx.read_pose_format(robot)
    if doc.get("kinematics") is not None:
        ctx.read_kinematics(doc["kinematics"])

    raw_caps = ctx.get(doc, "captures")
    if not isinstance(raw_caps, list):
        raise ctx.error(f"must be a list, got {describe(raw_caps)}", field="captures")
    if len(raw_caps) < min_captures:
        raise ctx.error(f"at least {min_captures} captures are needed, got {len(raw_caps)}",
                        field="captures")
    for i, c in enumerate(raw_caps):
        if not isinstance(c, dict):
            raise ctx.error(f"a capture must be a mapping, got {describe(c)}", capture=i,
                            field="captures")
        ctx.keys(c, CAPTURE_KEYS, "", capture=i)
    kinds = [ctx.observation(c, i, robot_only) for i, c in enumerate(raw_caps)]
    needs_camera = any(k in ("corners", "image") for k in kinds)

    camera = ctx.read_camera(doc["camera"]) if doc.get("camera") is not None else None
    if needs_camera and camera is None and "corners" in kinds and ctx.image_size is None:
        raise ctx.error("missing key 'camera': give the intrinsics, or at least camera.image_size to have "
                        "them calibrated from these captures", field="camera")
    board = ctx.read_board(doc["board"]) if doc.get("board") is not None else None
    if needs_camera and board is None:
        raise ctx.error("missing key 'board' (required where captures carry corners or images)",
                        field="board")
    noise = ctx.read_noise(doc.get("noise"))

    captures, names = [], set()
    for i, (c, kind) in enumerate(zip(raw_caps, kinds)):
        cap = ctx.read_capture(c, i, kind, camera, board)
        if cap.name in names:
            raise ctx.error(f"duplicate capture name {cap.name!r}", capture=i, field="name")
        names.add(cap.name)
        captures.append(cap)

    ds = Dataset(setup=setup, captures=tuple(captures), camera=camera, board=board, noise=noise,
                 source=source, units=(ctx.length_unit, ctx.angle_unit),
                 pose_format=ctx.pose_format, euler_order=ctx.euler_order, image_size=ctx.image_size,
                 kinematics=ctx.kinematics)
    if formulation == "motion_pairs" and not robot_only:
        from rwhe.estimation.motion_data import as_motion_pairs
        ds = as_motion_pairs(ds, pairs or "consecutive")
    if detect and "image" in kinds:
        from rwhe.vision.detection import detect_captures
        # without intrinsics the symmetric-board relabelling waits for the calibrated camera
        skip = {} if bad_images == "error" else {"bad_images": bad_images}   # "error" is the default
        ds, _ = detect_captures(ds, resolve=camera is not None, log=log, **skip)
    if detect and camera is None and needs_camera:
        from rwhe.vision.intrinsics import with_estimated_camera
        ds = with_estimated_camera(ds)
    return ds


__all__ = ["TOP_KEYS", "CAPTURE_KEYS", "FORMULATIONS", "PAIR_SELECTIONS", "parse_dataset"]
