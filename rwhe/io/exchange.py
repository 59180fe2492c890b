"""Exchange formats: the files of the tools users come from, read and written.

Every reader returns SI values in rwhe's own frames (``T_a_b`` = pose of
``b`` in ``a``, metres, radians, pixels) and converts its source's
convention in exactly one place, with a comment saying what the source
means.  Every writer is the inverse of its reader: ``read(write(x)) == x``
to rounding (numbers are written with 17 significant digits).  Bad files
raise :class:`~rwhe.errors.InputError` naming the file and the field.

Formats (``FORMATS``; docs/exchange.md has the full description):

* ``rwhe``: an ``rwhe-result/1`` file (:mod:`rwhe.result`).
* ``camera``: a YAML file with the dataset file's ``camera:`` section.
* ``thesis_json`` / ``thesis_poses``: the robotic-cell thesis (CTU): its JSON
  (``camera_mat``, ``distortion_vec``, ``rotation_mat``, ``translation_vec`` =
  K, OpenCV distortion, ``T_tool_camera`` in metres) and its robot pose text
  file (``x y z Yaw Pitch Roll`` per line, mm and deg, intrinsic ZYX).
* ``halcon`` (a folder), ``halcon_pose`` (one ``write_pose`` file),
  ``halcon_campar`` (one ``write_cam_par`` file).
* ``opencv``: OpenCV ``FileStorage`` YAML/XML: ``camera_matrix``,
  ``distortion_coefficients``, ``image_width``, ``image_height`` as OpenCV's
  calibration sample writes them, and the hand-eye poses.
* ``visp`` (a folder), ``visp_pose`` (one ``vpPoseVector`` YAML),
  ``visp_camera`` (ViSP's ``camera.xml``).
* ``aslam_camera`` (read only): the camera YAML of ETH's hand_eye_calibration.

This module is the facade: the formats live one per module in
:mod:`rwhe.io.formats` (``content`` holds :class:`Exchange`; ``camera_yaml``,
``thesis``, ``halcon`` with ``halcon_camera``, ``opencv``, ``visp``,
``aslam``); here are the format choice (:func:`detect_format`,
:func:`output_format`), :func:`read_any`, :func:`write_any`, :func:`convert`
and what ``rwhe convert`` (:mod:`rwhe.cli.convert`) runs.  Every public name of the formats is
importable from here as before.

``import rwhe.io.exchange`` is light: cv2 is imported inside the OpenCV functions.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.io.formats.aslam import read_aslam_camera
from rwhe.io.formats.camera_yaml import read_camera_file, read_camera_yaml, write_camera_yaml
from rwhe.io.formats.content import Exchange, inverse_name, load_structured, located, read_file_text
from rwhe.io.formats.halcon import (
    HALCON_RESULT_NAMES,
    camera_to_halcon_cam_par,
    halcon_cam_par_to_camera,
    halcon_name,
    name_from_halcon,
    read_halcon_cam_par,
    read_halcon_folder,
    read_halcon_pose,
    write_halcon_cam_par,
    write_halcon_folder,
    write_halcon_pose,
)
from rwhe.io.formats.halcon_camera import DEFAULT_SX
from rwhe.io.formats.opencv import read_opencv, read_opencv_camera, read_opencv_nodes, write_opencv
from rwhe.io.formats.thesis import read_thesis_json, read_thesis_poses, write_thesis_json, write_thesis_poses
from rwhe.io.formats.visp import (
    read_visp_camera,
    read_visp_folder,
    read_visp_pose,
    read_visp_poses,
    write_visp_camera,
    write_visp_folder,
    write_visp_pose,
    write_visp_poses,
)
from rwhe.io.ros_export import ROS_FORMATS, read_ros_exchange, write_ros_exchange
from rwhe.problem import Camera
from rwhe.setups import Setup

__all__ = [
    "FORMATS", "Exchange", "read_any", "write_any", "detect_format", "output_format", "convert",
    "exchange_from_result", "result_from_exchange",
    "read_camera_yaml", "write_camera_yaml", "read_camera_file",
    "read_thesis_json", "write_thesis_json", "read_thesis_poses", "write_thesis_poses",
    "read_halcon_pose", "write_halcon_pose", "read_halcon_cam_par", "write_halcon_cam_par",
    "halcon_cam_par_to_camera", "camera_to_halcon_cam_par", "halcon_name", "name_from_halcon",
    "read_halcon_folder", "write_halcon_folder", "HALCON_RESULT_NAMES",
    "read_opencv_nodes", "read_opencv_camera", "read_opencv", "write_opencv",
    "read_visp_pose", "write_visp_pose", "read_visp_poses", "write_visp_poses",
    "read_visp_camera", "write_visp_camera", "read_visp_folder", "write_visp_folder",
    "read_aslam_camera",
]

#: Format names of ``rwhe convert --from/--to``; ``aslam_camera`` is read only.
FORMATS: tuple[str, ...] = ("rwhe", "camera", "thesis_json", "thesis_poses", "halcon", "halcon_pose",
                            "halcon_campar", "opencv", "visp", "visp_pose", "visp_camera", "aslam_camera") + ROS_FORMATS


def exchange_from_result(result, source: str | None = None) -> Exchange:
    """The content of an :class:`rwhe.result.Result`: both unknowns, refined camera, corrected tool poses."""
    tools = np.array([c.T_base_tool_corrected for c in result.captures]) if result.captures else None
    return Exchange(poses=dict(result.poses), camera=result.camera_refined, setup=result.setup,
                    tool_poses=tools, source=source or result.source, result=result)


def result_from_exchange(ex: Exchange, setup: str | Setup | None = None):
    """An :class:`rwhe.result.Result` from imported content (method ``imported``).

    Needs both unknowns of the setup.  An imported result has no covariance
    and no error figures (they are written as null); a warning says where it
    came from.
    """
    from rwhe.result import Errors, Result

    if ex.result is not None and setup is None:
        return ex.result
    s = Setup.parse(setup) if setup is not None else ex.implied_setup()
    if s is None:
        raise InputError("the file names no setup and no pose that implies one; give --setup", file=ex.source,
                         field="setup")
    X, Z = ex.pose(s.camera_name), ex.pose(s.board_name)
    missing = [n for n, T in ((s.camera_name, X), (s.board_name, Z)) if T is None]
    if missing:
        have = ", ".join(sorted(ex.poses)) or "no pose"
        raise InputError(f"an rwhe-result/1 file needs both {s.camera_name} and {s.board_name} ({s.value}); "
                         f"the source holds {have}; write a single-pose format instead", file=ex.source,
                         field=missing[0])
    nan = float("nan")
    return Result(setup=s, method="imported", X=X, Z=Z, covariance=None, errors=Errors(nan, nan, nan, nan),
                  captures=(), iterations=(), init_method="", camera_refined=ex.camera,
                  warnings=(f"imported from {ex.source}: no covariance, no error figures",) + ex.notes,
                  source=ex.source)


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def detect_format(path) -> str:
    """The format of an existing file or folder, from its content (see docs/exchange.md)."""
    p = Path(path)
    if p.is_dir():
        if any(name_from_halcon(f.stem) for f in p.glob("*.dat")) or (p / "campar.dat").exists():
            return "halcon"
        if list(p.glob("pose_fPe_*.yaml")) or list(p.rglob("eMc.yaml")) or (p / "camera.xml").exists():
            return "visp"
        raise InputError("a folder with neither HALCON (*_in_*_pose.dat) nor ViSP (eMc.yaml, pose_fPe_*.yaml) "
                         "files", file=str(p))
    head = read_file_text(p, "file")[:4096]
    stripped = head.lstrip()
    if stripped.startswith("%YAML:") or "!!opencv-matrix" in head or "<opencv_storage>" in head:
        return "opencv"
    if stripped.startswith("<"):
        return "visp_camera" if "<camera>" in head else "opencv"
    if "ParGroup" in head:
        return "halcon_campar"
    lines = [ln.split("#", 1)[0].split() for ln in head.splitlines()]
    keys = {ln[0] for ln in lines if ln}
    if {"f", "r", "t"} <= keys and keys <= {"f", "r", "t"}:
        return "halcon_pose"
    if lines and all(len(ln) == 6 and all(_is_float(x) for x in ln) for ln in lines if ln) and any(lines):
        return "thesis_poses"
    doc = load_structured(p, "file")
    if isinstance(doc, dict):
        if doc.get("format") == "rwhe-result/1":
            return "rwhe"
        if "camera_mat" in doc:
            return "thesis_json"
        if "data" in doc and doc.get("rows") == 6:
            return "visp_pose"
        if isinstance(doc.get("camera"), dict):
            return "camera"
        if "intrinsics" in doc:
            return "aslam_camera"
    raise InputError("unknown file format; give --from (one of " + ", ".join(FORMATS) + ")", file=str(p))


def output_format(path) -> str:
    """The format implied by an output name, where it is unambiguous; else InputError asking for --to."""
    p = Path(path)
    name, ext = p.name, p.suffix.lower()
    if name_from_halcon(p.stem) and ext == ".dat":
        return "halcon_pose"
    if re.match(r"^(eMc|pose_\w+_\d+)\.yaml$", name):
        return "visp_pose"
    if ext in (".json", ".yaml"):
        return "rwhe"
    if ext in (".yml", ".xml"):
        return "opencv"
    if ext == ".txt":
        return "thesis_poses"
    raise InputError("cannot tell the output format from the name; give --to (one of "
                     + ", ".join(f for f in FORMATS if f != "aslam_camera") + ")", file=str(p), field="--to")


def _single_pose_name(path, fmt: str, pose: str | None) -> str | None:
    if pose:
        return pose
    stem = Path(path).stem
    if fmt == "halcon_pose":
        return name_from_halcon(stem)
    m = re.match(r"^(?:pose_)?([a-z])([MP])([a-z])(?:_\d+)?$", stem)
    if fmt == "visp_pose" and m:  # ViSP aMb: b in a; e end effector, f/base, c camera, o object
        frames = {"e": "tool", "f": "base", "c": "camera", "o": "board", "w": "world"}
        a, b = frames.get(m.group(1)), frames.get(m.group(3))
        return f"T_{a}_{b}" if a and b else None
    return None


def _one_camera(result, camera_name: str | None, src: str):
    """One camera's single-camera result of a several-camera result; any other result as it is."""
    from rwhe.result.multi import MultiResult

    if not isinstance(result, MultiResult):
        if camera_name is not None:
            raise InputError("the result has one camera: --camera-name is for several-camera results", file=src,
                             field="--camera-name")
        return result
    if camera_name is None:
        raise InputError(f"the result has several cameras: give --camera-name, one of {', '.join(result.cameras)}",
                         file=src, field="--camera-name")
    return result.pair_result(camera_name)


def read_any(path, fmt: str | None = None, *, pose: str | None = None, camera_name: str | None = None) -> Exchange:
    """Read ``path`` in ``fmt`` (detected from the content when None) into an :class:`Exchange`.

    Single-pose files (``halcon_pose``, ``visp_pose``) take their pose name
    from ``pose`` or from the file name (``tool_in_cam_pose.dat``, ``eMc.yaml``).
    A several-camera result is read for one camera, ``camera_name``
    (:meth:`rwhe.result.multi.MultiResult.pair_result`); InputError without it.
    """
    from rwhe.result import load_result

    fmt = fmt or detect_format(path)
    src = str(path)
    if fmt == "rwhe":
        return exchange_from_result(_one_camera(load_result(path), camera_name, src), src)
    if camera_name is not None:
        raise InputError("--camera-name picks a camera of a several-camera rwhe result; this input is "
                         f"{fmt}", file=src, field="--camera-name")
    if fmt == "camera":
        return Exchange(camera=read_camera_yaml(path), source=src)
    if fmt == "thesis_json":
        return read_thesis_json(path)
    if fmt == "thesis_poses":
        return Exchange(tool_poses=read_thesis_poses(path), source=src)
    if fmt == "halcon":
        return read_halcon_folder(path)
    if fmt == "halcon_campar":
        cam, err = halcon_cam_par_to_camera(located(read_halcon_cam_par, path))
        notes = (f"division model fitted by OpenCV k1 k2 k3, max error {err:.3g} px",) if err else ()
        return Exchange(camera=cam, source=src, notes=notes)
    if fmt in ("halcon_pose", "visp_pose"):
        T = read_halcon_pose(path) if fmt == "halcon_pose" else read_visp_pose(path)
        name = _single_pose_name(path, fmt, pose)
        if name is None:
            raise InputError("cannot tell which pose this file holds from its name; give --pose T_a_b", file=src,
                             field="--pose")
        inverse_name(name)
        if name == "T_base_tool":
            return Exchange(tool_poses=T[None], source=src)
        return Exchange(poses={name: T}, source=src)
    if fmt == "opencv":
        return read_opencv(path)
    if fmt == "visp":
        return read_visp_folder(path)
    if fmt == "visp_camera":
        return Exchange(camera=read_visp_camera(path), source=src)
    if fmt == "aslam_camera":
        return Exchange(camera=read_aslam_camera(path), source=src)
    if fmt in ROS_FORMATS:                      # docs/ros.md
        return read_ros_exchange(path, fmt)
    raise InputError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}", field="--from")


def _need_camera(ex: Exchange, fmt: str) -> Camera:
    if ex.camera is None:
        raise InputError(f"{fmt} needs camera intrinsics and the source has none; give --camera FILE",
                         file=ex.source, field="camera")
    return ex.camera


def write_any(path, ex: Exchange, fmt: str | None = None, *, pose: str | None = None,
              setup: str | None = None, halcon_code: int = 0, sx: float = DEFAULT_SX) -> list[str]:
    """Write ``ex`` to ``path`` in ``fmt`` (from the name when None); returns notes for the user."""
    fmt = fmt or output_format(path)
    notes: list[str] = list(ex.notes)
    if setup is not None:
        ex = replace(ex, setup=Setup.parse(setup))
    s = ex.implied_setup()
    if fmt == "rwhe":
        result_from_exchange(ex, setup).write(path)
    elif fmt == "camera":
        write_camera_yaml(path, _need_camera(ex, fmt))
    elif fmt == "thesis_json":
        X = ex.pose("T_tool_camera")
        if X is None:
            raise InputError("the thesis JSON holds T_tool_camera (eye-in-hand); the source has none",
                             file=ex.source, field="rotation_mat")
        write_thesis_json(path, X, _need_camera(ex, fmt))
    elif fmt == "thesis_poses":
        if ex.tool_poses is None or len(ex.tool_poses) == 0:
            raise InputError("the source holds no robot tool poses", file=ex.source, field="captures")
        write_thesis_poses(path, ex.tool_poses)
    elif fmt == "halcon":
        notes += write_halcon_folder(path, ex, code=halcon_code, sx=sx)
    elif fmt == "halcon_campar":
        par, err = camera_to_halcon_cam_par(_need_camera(ex, fmt), sx)
        write_halcon_cam_par(path, par)
        if err:
            notes.append(f"OpenCV distortion fitted by HALCON's Kappa, max error {err:.3g} px")
    elif fmt in ("halcon_pose", "visp_pose"):
        name = _single_pose_name(path, fmt, pose)
        if name is None:
            if s is None:
                raise InputError("which pose? give --pose T_a_b", file=str(path), field="--pose")
            # the camera pose, in the direction each tool names it (HALCON: tool_in_cam_pose ...)
            name = (name_from_halcon(HALCON_RESULT_NAMES[s.moving_camera][0]) if fmt == "halcon_pose"
                    else s.camera_name)
        T = ex.pose(name)
        if T is None and name == "T_base_tool" and ex.tool_poses is not None and len(ex.tool_poses) == 1:
            T = ex.tool_poses[0]
        if T is None:
            raise InputError(f"the source holds no {name} (it has {', '.join(sorted(ex.poses)) or 'no pose'})",
                             file=ex.source, field="--pose")
        (write_halcon_pose(path, T, halcon_code) if fmt == "halcon_pose" else write_visp_pose(path, T))
        notes.append(f"wrote {name}" + (f" as {halcon_name(name)}" if fmt == "halcon_pose" else ""))
    elif fmt == "opencv":
        write_opencv(path, ex)
    elif fmt == "visp":
        notes += write_visp_folder(path, ex)
    elif fmt == "visp_camera":
        err = write_visp_camera(path, _need_camera(ex, fmt))
        if err:
            notes.append(f"kdu fitted, max error {err:.3g} px")
    elif fmt in ROS_FORMATS:                    # docs/ros.md
        notes.append(write_ros_exchange(path, ex, fmt))
    else:
        raise InputError(f"cannot write format {fmt!r}; expected one of "
                         + ", ".join(f for f in FORMATS if f != "aslam_camera"), field="--to")
    return notes


def convert(src, dst, *, to: str | None = None, from_: str | None = None, pose: str | None = None,
            setup: str | None = None, camera: str | None = None, halcon_code: int = 0,
            sx: float = DEFAULT_SX, camera_name: str | None = None) -> list[str]:
    """Read ``src`` and write ``dst`` (formats from ``from_``/``to`` or detected); returns notes.

    ``camera`` names a further file (any camera format) whose intrinsics fill
    in where ``src`` has none; ``camera_name`` the camera of a several-camera result to write.
    """
    for f, opt in ((to, "--to"), (from_, "--from")):
        if f is not None and f not in FORMATS:
            raise InputError(f"unknown format {f!r}; expected one of {', '.join(FORMATS)}", field=opt)
    fmt_out = to or output_format(dst)           # fail on the output name before reading anything
    ex = read_any(src, from_, pose=pose, camera_name=camera_name)
    if camera is not None:
        extra = read_any(camera)
        if extra.camera is None:
            raise InputError("holds no camera intrinsics", file=str(camera), field="--camera")
        ex = replace(ex, camera=ex.camera or extra.camera)
    return write_any(dst, ex, fmt_out, pose=pose, setup=setup, halcon_code=halcon_code, sx=sx)
