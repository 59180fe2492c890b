"""Reader and writer of the ``rwhe-dataset/1`` file (YAML), see docs/dataset-format.md.

The file holds one calibration problem: the setup, the camera, the board,
optional noise sigmas and the captures.  :func:`read_dataset` turns it into a
:class:`rwhe.problem.Dataset` (everything SI: metres, radians, pixels);
:func:`write_dataset` writes one back.

Units (``units: {length: m|mm, angle: deg|rad}``, default ``m`` and ``deg``):

- ``length`` applies to every length: the translation of ``tool_pose`` and
  ``board_pose``, the board geometry (``square``, ``marker``, ``separation``,
  ``spacing``, the ``points`` coordinates) and ``noise.*.translation``;
- ``angle`` applies to every angle: the three Euler angles of ``xyz_euler``,
  the magnitude of the rotation vector of ``xyz_rotvec`` (so a rotvec of
  length 90 in a ``deg`` file is a quarter turn) and ``noise.*.rotation``;
- rotation matrices and quaternions carry no unit; pixels are pixels.

Joint angles: a capture may give ``joints: [...]`` in place of ``tool_pose``
where the file has a ``kinematics`` section, either ``{model: UR5e}`` (the
built-in tables of :mod:`rwhe.robot.kinematics`) or ``{dh: [{a, alpha, d, theta,
type}, ...], convention: standard|modified}``, each with an optional
``flange_to_tool`` pose (``robot.pose_format``) and ``joint_unit: deg|rad``
(default ``units.angle``; prismatic joints are in ``units.length``).  The
reader turns the joints into ``T_base_tool`` by forward kinematics.

Captures are numbered from 0 in the order of the file: ``capture 2`` in a
message is the third entry of ``captures:``.  A capture's ``name`` defaults
to that index as a string.

Noise defaults (those of :class:`rwhe.problem.Noise`): robot rotation 0.05 deg,
robot translation 0.5 mm, pixel 0.5 px, board_pose rotation 0.1 deg,
board_pose translation 1 mm (each per axis, one standard deviation).

Parsing is :func:`rwhe.io.documents.read_document` (safe, bounded: files over
64 MiB, nesting deeper than 32, alias bombs and duplicate keys are refused);
the sections are read by :class:`rwhe.datasets.sections.Sections`, the
writer is :mod:`rwhe.datasets.writer`.  Every problem with the input is an
:class:`rwhe.errors.InputError` naming the file, the capture and the field.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from rwhe.datasets.fields import MAX_ID, MAX_LENGTH_M, describe  # noqa: F401  (the file's bounds, named here too)
from rwhe.datasets.parse import CAPTURE_KEYS, FORMULATIONS, PAIR_SELECTIONS, TOP_KEYS, parse_dataset  # noqa: F401
from rwhe.datasets.sections import (  # noqa: F401
    ANGLE_UNITS,
    BOARD_KEYS,
    LENGTH_UNITS,
    MAX_GRID,
    MAX_JOINT_RAD,
    MIN_BOARD_LENGTH_M,
    UV_MARGIN_PX,
)
from rwhe.datasets.writer import FORMAT, dataset_doc, write_dataset  # noqa: F401  (the writer, same module path)
from rwhe.io import documents
from rwhe.problem import Dataset

MAX_BYTES = 64 * 1024 * 1024

# --------------------------------------------------------------------------- reading


def read_dataset(path: str | os.PathLike, *, detect: bool = True, log=None, robot_only: bool = False) -> Dataset:
    """Read an ``rwhe-dataset/1`` file, or a folder holding one or a public dataset.

    A capture folder (one with ``journal.jsonl``, written by a
    :class:`rwhe.Session`) is read by :func:`rwhe.io.journal.read_folder` (the
    journal wins over a ``dataset.yaml`` that lags behind it; a corrupt image
    is skipped with a warning).  Another folder with ``dataset.yaml`` reads
    that file; any other folder goes to :func:`rwhe.datasets.public.load_public`.
    With ``detect`` the images of image captures are run through
    :func:`rwhe.vision.detection.detect_captures`; without it they stay
    ``Capture(image=path, corners=None)``.  ``log`` (a callable taking one
    line) receives the detection summary (how many came from the cache).
    ``robot_only`` reads only the robot readings (``rwhe predict``): see :func:`parse_dataset`.
    """
    if robot_only and Path(path).is_dir():      # a folder: its captures without detecting their images
        return read_dataset_document(path, detect=False)[0]
    if robot_only:
        return parse_dataset(read_document(path), source=str(path), base_dir=Path(path).resolve().parent,
                             robot_only=True)
    return read_dataset_document(path, detect=detect, log=log)[0]


def read_dataset_document(path: str | os.PathLike, *, detect: bool = True, log=None
                          ) -> tuple[Dataset, dict | None]:
    """:func:`read_dataset`, also returning the parsed YAML document (None for
    a capture journal or a public dataset folder), so that a caller that needs
    the file's raw numbers too (the convention check) does not parse it again."""
    p = Path(path)
    if p.is_dir():
        if (p / "journal.jsonl").is_file():
            from rwhe.io.journal import read_folder
            return read_folder(p, detect=detect), None
        if (p / "dataset.yaml").is_file():
            return read_dataset_document(p / "dataset.yaml", detect=detect, log=log)
        from rwhe.datasets.public import load_public  # ImportError propagates as it is
        return load_public(p, detect=detect), None
    file = str(p)
    doc = read_document(p)
    return parse_dataset(doc, source=file, base_dir=p.resolve().parent, detect=detect, log=log), doc


def read_document(path: str | os.PathLike) -> Any:
    """The parsed YAML document of a dataset file (at most :data:`MAX_BYTES`), through
    :func:`rwhe.io.documents.read_document`."""
    return documents.read_document(path, max_bytes=MAX_BYTES)


__all__ = ["FORMAT", "MAX_BYTES", "read_dataset", "read_dataset_document", "read_document", "parse_dataset",
           "write_dataset", "dataset_doc"]
