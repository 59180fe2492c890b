"""ROS out: the camera's pose as files ROS loads (``rwhe export``, ``rwhe convert --to ...``).

Formats (:data:`ROS_FORMATS`; docs/ros.md):

* ``easy_handeye2``: its ``.calib`` YAML, exactly the keys of its message
  ``easy_handeye2_msgs/HandeyeCalibration`` (``parameters``: six strings;
  ``transform``: ``geometry_msgs/Transform``), nothing more: its loader fills
  the message with ``set_message_fields``, which rejects unknown keys.
* ``easy_handeye``: easy_handeye's ROS 1 YAML (``parameters`` with
  ``namespace``, ``eye_on_hand`` and four frames; ``transformation`` as
  ``x y z qx qy qz qw``).
* ``ros2_launch``: a ROS 2 Python launch file running tf2_ros'
  ``static_transform_publisher`` with the named flags (``--x .. --qw``,
  ``--frame-id``, ``--child-frame-id``).
* ``urdf``: a fixed-joint snippet, ``<origin xyz rpy>`` in URDF's convention
  (rpy: roll about the parent's fixed x, then pitch about y, then yaw about z:
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``).
* ``ros_sidecar``: JSON with the transform, its 6x6 covariance in the
  exported child frame, the result's 12x12, the held-out accuracy (where the
  result holds one) and what every frame means.

What is exported is the camera's pose in its robot frame: ``T_tool_camera``
(eye-in-hand: parent the tool frame, easy_handeye's ``robot_effector_frame``)
or ``T_base_camera`` (eye-to-hand: parent the base frame).  rwhe's camera is
the optical frame (z forward, x right, y down).  ``camera_frame="link"``
exports the pose of REP-103's camera body frame (x forward, y left, z up)
instead: ``T_parent_link = T_parent_optical @ T_optical_link`` with
``R_link_optical = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]`` (rpy -pi/2, 0, -pi/2,
the transform camera drivers publish from ``camera_link`` to its optical frame).
Every output names the choice.
"""

from __future__ import annotations

import ast
import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.geometry import make_transform
from rwhe.io.atomic import write_atomic
from rwhe.io.documents import read_document
from rwhe.poses import matrix_to_euler, matrix_to_quat, quat_to_matrix
from rwhe.setups import Setup

__all__ = [
    "CALIB_MESSAGE",
    "ROS_FORMATS",
    "R_LINK_OPTICAL",
    "SUFFIXES",
    "RosFrames",
    "check_calib",
    "export_all",
    "exported_transform",
    "read_calib",
    "read_easy_handeye",
    "read_launch",
    "read_ros_exchange",
    "read_urdf",
    "write_ros",
    "write_ros_exchange",
]

ROS_FORMATS: tuple[str, ...] = ("easy_handeye2", "easy_handeye", "ros2_launch", "urdf", "ros_sidecar")
SUFFIXES = {"easy_handeye2": ".calib", "easy_handeye": ".yaml", "ros2_launch": ".launch.py", "urdf": ".urdf",
            "ros_sidecar": ".json"}
CAMERA_FRAMES = ("optical", "link")

#: REP-103: the optical frame's axes in the camera body frame (camera_link).
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: easy_handeye2_msgs/HandeyeCalibration as nested field -> ROS type (its .msg files).
CALIB_MESSAGE = {
    "parameters": {"name": "string", "calibration_type": "string", "robot_base_frame": "string",
                   "robot_effector_frame": "string", "tracking_base_frame": "string",
                   "tracking_marker_frame": "string"},
    "transform": {"translation": {"x": "float64", "y": "float64", "z": "float64"},
                  "rotation": {"x": "float64", "y": "float64", "z": "float64", "w": "float64"}},
}


@dataclass(frozen=True)
class RosFrames:
    """The tf frame names written.  ``camera`` defaults by the camera-frame choice."""

    base: str = "base_link"
    tool: str = "tool0"
    camera: str | None = None
    board: str = "calibration_board"
    name: str = "rwhe_hand_eye"

    def camera_name(self, camera_frame: str) -> str:
        return self.camera or ("camera_color_optical_frame" if camera_frame == "optical" else "camera_link")


def _check_choice(camera_frame: str) -> None:
    if camera_frame not in CAMERA_FRAMES:
        raise InputError(f"unknown camera frame {camera_frame!r}; expected optical or link", field="--camera-frame")


def exported_transform(T_parent_camera: np.ndarray, camera_frame: str = "optical") -> np.ndarray:
    """The transform written: rwhe's ``T_parent_camera`` (optical), or ``T_parent_link`` for ``link``."""
    _check_choice(camera_frame)
    T = np.asarray(T_parent_camera, float)
    if camera_frame == "optical":
        return T.copy()
    T_optical_link = make_transform(R_LINK_OPTICAL.T, np.zeros(3))
    return T @ T_optical_link


def _num(x: float) -> str:
    return repr(float(x))


def _xyz_quat(T: np.ndarray) -> tuple[list[float], list[float]]:
    q = matrix_to_quat(T[:3, :3], "xyzw")
    if q[3] < 0:
        q = -q
    return [float(v) for v in T[:3, 3]], [float(v) for v in q]


def _meaning(setup: Setup, parent: str, child: str, camera_frame: str) -> str:
    what = "optical frame (z forward, x right, y down)" if camera_frame == "optical" else \
        "camera body frame, REP-103 (x forward, y left, z up)"
    unknown = "T_tool_camera" if setup.moving_camera else "T_base_camera"
    return (f"pose of {child} ({what}) in {parent}: rwhe's {unknown}"
            + ("" if camera_frame == "optical" else " times T_optical_link"))


def _yaml(doc) -> str:
    import yaml

    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


def write_ros(path, fmt: str, T_parent_camera: np.ndarray, setup: Setup | str, *, camera_frame: str = "optical",
              frames: RosFrames = RosFrames(), result=None) -> str:
    """Write one ROS format; returns a note naming what was written."""
    setup = Setup.parse(setup)
    _check_choice(camera_frame)
    T = exported_transform(T_parent_camera, camera_frame)
    parent = frames.tool if setup.moving_camera else frames.base
    child = frames.camera_name(camera_frame)
    xyz, q = _xyz_quat(T)
    meaning = _meaning(setup, parent, child, camera_frame)
    if fmt == "easy_handeye2":
        doc = {"parameters": {"name": frames.name,
                              "calibration_type": "eye_in_hand" if setup.moving_camera else "eye_on_base",
                              "robot_base_frame": frames.base, "robot_effector_frame": frames.tool,
                              "tracking_base_frame": child, "tracking_marker_frame": frames.board},
               "transform": {"translation": dict(zip("xyz", xyz)), "rotation": dict(zip("xyzw", q))}}
        text = _yaml(doc)                  # no comment lines: the file is the message, nothing more
    elif fmt == "easy_handeye":
        doc = {"parameters": {"namespace": f"/{frames.name}", "eye_on_hand": bool(setup.moving_camera),
                              "robot_base_frame": frames.base, "robot_effector_frame": frames.tool,
                              "tracking_base_frame": child, "tracking_marker_frame": frames.board},
               "transformation": {**dict(zip("xyz", xyz)), **dict(zip(("qx", "qy", "qz", "qw"), q))}}
        text = f"# written by rwhe: {meaning}\n" + _yaml(doc)
    elif fmt == "ros2_launch":
        args = []
        for flag, v in zip(("--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw"), xyz + q):
            args += [flag, _num(v)]
        args += ["--frame-id", parent, "--child-frame-id", child]
        text = (f'"""Written by rwhe: the static transform of the hand-eye calibration.\n\n{meaning}.\n"""\n\n'
                "from launch import LaunchDescription\nfrom launch_ros.actions import Node\n\n\n"
                "def generate_launch_description():\n    return LaunchDescription([\n        Node(\n"
                '            package="tf2_ros",\n            executable="static_transform_publisher",\n'
                f"            name={frames.name!r},\n            arguments={args!r},\n        ),\n    ])\n")
    elif fmt == "urdf":
        rpy = matrix_to_euler(T[:3, :3], "xyz")        # extrinsic x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)
        text = (f"<!-- written by rwhe: {meaning}. URDF origin: xyz in metres, rpy = roll, pitch, yaw about the "
                f"parent's fixed x, y, z axes. -->\n"
                + ("" if camera_frame == "optical" else
                   f"<!-- {child} -> optical frame: rpy=\"{-math.pi / 2!r} 0 {-math.pi / 2!r}\" (REP-103), "
                   "as the camera's own URDF or driver provides -->\n")
                + f'<joint name="{frames.name}_joint" type="fixed">\n  <parent link="{parent}"/>\n'
                f'  <child link="{child}"/>\n'
                f'  <origin xyz="{" ".join(_num(v) for v in xyz)}" rpy="{" ".join(_num(v) for v in rpy)}"/>\n'
                "</joint>\n")
    elif fmt == "ros_sidecar":
        text = json.dumps(_sidecar(T_parent_camera, T, setup, parent, child, camera_frame, meaning, frames, result),
                          indent=1, allow_nan=False) + "\n"
    else:
        raise InputError(f"unknown ROS format {fmt!r}; expected one of {', '.join(ROS_FORMATS)}", field="--to")
    write_atomic(Path(path), text)
    return f"wrote {fmt}: {meaning}"


def _covariance_in(C6: np.ndarray, camera_frame: str) -> np.ndarray:
    """The camera pose's 6x6 (T <- T Exp(xi), xi = [w, v]) re-expressed for the exported child frame:
    T_link = T_optical C with C a pure rotation, so xi_link = Ad(C^-1) xi = [Rc^T w, Rc^T v]."""
    if camera_frame == "optical":
        return C6
    Rc = R_LINK_OPTICAL.T                       # rotation of T_optical_link
    A = np.kron(np.eye(2), Rc.T)
    return A @ C6 @ A.T


def _sidecar(T_cam, T, setup, parent, child, camera_frame, meaning, frames, result) -> dict:
    xyz, q = _xyz_quat(T)
    doc = {"format": "rwhe-ros-export/1", "setup": setup.value, "camera_frame": camera_frame,
           "frames": {"parent": parent, "child": child, "base": frames.base, "tool": frames.tool,
                      "board": frames.board},
           "meaning": meaning,
           "rep103": {"R_link_optical": R_LINK_OPTICAL.tolist(),
                      "note": "optical: z forward, x right, y down; link: x forward, y left, z up"},
           "transform": {"matrix": T.tolist(), "xyz_m": xyz, "quat_xyzw": q},
           "rwhe_pose": {"name": setup.camera_name, "matrix": np.asarray(T_cam, float).tolist()},
           "covariance": None, "held_out_accuracy": None}
    if result is not None and result.covariance is not None:
        C = np.asarray(result.covariance, float)
        C6 = _covariance_in(C[:6, :6], camera_frame)
        doc["covariance"] = {
            "exported_6x6": C6.tolist(),
            "exported_order": ["rx", "ry", "rz (rad)", "tx", "ty", "tz (m)"],
            "exported_tangent": f"T_{parent}_{child} <- T @ Exp(xi): rotation, then translation along {child}'s axes",
            "sigmas": {"rotation_deg": [math.degrees(math.sqrt(max(v, 0.0))) for v in np.diag(C6)[:3]],
                       "translation_mm": [1e3 * math.sqrt(max(v, 0.0)) for v in np.diag(C6)[3:]]},
            "result_12x12": C.tolist(), "result_order": list(result.covariance_order),
            "result_tangent": "gtsam Pose3 local coordinates [rx, ry, rz (rad), tx, ty, tz (m)] per pose, camera first",
        }
        doc["board_pose"] = {"name": setup.board_name, "matrix": np.asarray(result.Z, float).tolist()}
    multi = (result.extra or {}).get("multi_camera") if result is not None else None
    if multi:                       # one camera of a several-camera result: its own pose names
        doc["multi_camera"] = dict(multi)
        doc["rwhe_pose"]["name"] = f"T_{setup.camera_name.split('_')[1]}_{multi['camera']}"
        if "board_pose" in doc:
            doc["board_pose"]["name"] = f"T_{setup.board_name.split('_')[1]}_{multi['board']}"
    cv = (result.extra or {}).get("cross_validation") if result is not None else None
    if cv:
        doc["held_out_accuracy"] = cv
    else:
        doc["held_out_accuracy_note"] = ("not in the result: run rwhe calibrate --cross-validate, or rwhe export "
                                         "--dataset DATASET, for the held-out prediction errors")
    return doc


def export_all(result, folder, *, camera_frame: str = "optical", frames: RosFrames = RosFrames(),
               formats: tuple[str, ...] = ROS_FORMATS) -> list[str]:
    """Write every format into ``folder`` as ``NAME.calib``, ``NAME.yaml``, ... ; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        p = folder / f"{frames.name}{SUFFIXES[fmt]}"
        write_ros(p, fmt, result.X, result.setup, camera_frame=camera_frame, frames=frames, result=result)
        out.append(str(p))
    return out


def write_ros_exchange(path, ex, fmt: str, *, camera_frame: str = "optical", frames: RosFrames = RosFrames()) -> str:
    """``rwhe convert --to FORMAT``: the camera pose of an :class:`rwhe.io.exchange.Exchange`."""
    setup = ex.implied_setup()
    T = ex.pose(setup.camera_name) if setup is not None else None
    if T is None:
        raise InputError(f"{fmt} holds the camera's pose (T_tool_camera or T_base_camera); the source has "
                         f"{', '.join(sorted(ex.poses)) or 'no pose'}", file=ex.source, field="--to")
    return write_ros(path, fmt, T, setup, camera_frame=camera_frame, frames=frames, result=ex.result)


def read_ros_exchange(path, fmt: str):
    """``rwhe convert --from FORMAT``: an Exchange holding the camera pose of a ROS file (optical frame
    assumed: a camera_link pose is turned back by REP-103's rotation only where the sidecar says link)."""
    from rwhe.io.formats.content import Exchange

    if fmt == "easy_handeye2":
        par, T = read_calib(path)
        moving = par["calibration_type"] == "eye_in_hand"
    elif fmt == "easy_handeye":
        par, T = read_easy_handeye(path)
        moving = bool(par.get("eye_on_hand", True))
    elif fmt == "ros_sidecar":
        doc = read_document(path)
        try:
            T, moving = np.array(doc["rwhe_pose"]["matrix"], float), doc["setup"] in ("eye_in_hand",
                                                                                      "scara_eye_in_hand")
        except (ValueError, KeyError, TypeError) as e:
            raise InputError(f"not an rwhe-ros-export/1 sidecar: {e}", file=str(path)) from None
    else:
        _, _, T = read_launch(path) if fmt == "ros2_launch" else read_urdf(path)
        moving = None
    setup = None if moving is None else (Setup.EYE_IN_HAND if moving else Setup.EYE_TO_HAND)
    name = (setup or Setup.EYE_IN_HAND).camera_name
    return Exchange(poses={name: T}, setup=setup, source=str(path),
                    notes=(f"{fmt}: read as {name} (the camera's optical frame assumed)",))


# --------------------------------------------------------------------------- readers (the round trip)

def _load_yaml(path) -> dict:
    doc = read_document(path)                  # the package's one loader (rwhe.io.documents)
    if not isinstance(doc, dict):
        raise InputError("not a YAML mapping", file=str(path))
    return doc


def check_calib(doc, spec=CALIB_MESSAGE, where: str = "", file: str | None = None) -> None:
    """Check ``doc`` against easy_handeye2's message: exactly its keys, strings and floats."""
    if not isinstance(doc, dict):
        raise InputError("expected a mapping", file=file, field=where or "calib")
    extra, missing = set(doc) - set(spec), set(spec) - set(doc)
    if extra or missing:
        raise InputError(f"keys differ from easy_handeye2's message: unknown {sorted(extra)}, missing "
                         f"{sorted(missing)}", file=file, field=where or "calib")
    for k, t in spec.items():
        f = f"{where}.{k}" if where else k
        v = doc[k]
        if isinstance(t, dict):
            check_calib(v, t, f, file)
        elif t == "string" and not isinstance(v, str):
            raise InputError(f"must be a string, got {type(v).__name__}", file=file, field=f)
        elif t == "float64" and (isinstance(v, bool) or not isinstance(v, float)):
            raise InputError(f"must be a float, got {type(v).__name__}", file=file, field=f)


def read_calib(path) -> tuple[dict, np.ndarray]:
    """An easy_handeye2 ``.calib``: (parameters, T parent->child), checked by :func:`check_calib`."""
    doc = _load_yaml(path)
    check_calib(doc, file=str(path))
    tr, rot = doc["transform"]["translation"], doc["transform"]["rotation"]
    q = np.array([rot["x"], rot["y"], rot["z"], rot["w"]])
    return doc["parameters"], make_transform(quat_to_matrix(q / np.linalg.norm(q), "xyzw"),
                                             [tr["x"], tr["y"], tr["z"]])


def read_easy_handeye(path) -> tuple[dict, np.ndarray]:
    doc = _load_yaml(path)
    tr = doc.get("transformation")
    if not isinstance(tr, dict) or set(tr) != {"x", "y", "z", "qx", "qy", "qz", "qw"}:
        raise InputError("transformation must hold x y z qx qy qz qw", file=str(path), field="transformation")
    q = np.array([tr["qx"], tr["qy"], tr["qz"], tr["qw"]], float)
    return doc.get("parameters", {}), make_transform(quat_to_matrix(q / np.linalg.norm(q), "xyzw"),
                                                     [tr["x"], tr["y"], tr["z"]])


def read_launch(path) -> tuple[str, str, np.ndarray]:
    """(frame_id, child_frame_id, T) of the static_transform_publisher in a launch file we wrote."""
    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    args = None
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "arguments":
            args = ast.literal_eval(node.value)
    if not args:
        raise InputError("no arguments=[...] of a static_transform_publisher", file=str(path), field="arguments")
    flags = dict(zip(args[::2], args[1::2]))
    v = {k: float(flags[f"--{k}"]) for k in ("x", "y", "z", "qx", "qy", "qz", "qw")}
    q = np.array([v["qx"], v["qy"], v["qz"], v["qw"]])
    return flags["--frame-id"], flags["--child-frame-id"], make_transform(
        quat_to_matrix(q / np.linalg.norm(q), "xyzw"), [v["x"], v["y"], v["z"]])


def read_urdf(path) -> tuple[str, str, np.ndarray]:
    """(parent, child, T) of the fixed joint, composing ``rpy`` as URDF does: Rz(yaw) Ry(pitch) Rx(roll)."""
    text = re.sub(r"<!--.*?-->", "", Path(path).read_text(encoding="utf-8"), flags=re.DOTALL)
    j = ET.fromstring(text)
    o = j.find("origin")
    xyz = [float(v) for v in o.get("xyz").split()]
    r, p, y = (float(v) for v in o.get("rpy").split())
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return j.find("parent").get("link"), j.find("child").get("link"), make_transform(Rz @ Ry @ Rx, xyz)
