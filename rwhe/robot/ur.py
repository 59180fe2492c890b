"""Universal Robots' per-robot calibration files, read into and written from a :class:`Chain`.

Two files carry a UR arm's factory calibration:

- the ``kinematics:`` YAML of ``ur_description`` / ``ur_calibration`` (what the ROS driver's
  calibration tool writes, ``my_robot_calibration.yaml``): for the six segments ``shoulder``,
  ``upper_arm``, ``forearm``, ``wrist_1``, ``wrist_2``, ``wrist_3`` the origin ``x y z`` (m)
  and ``roll pitch yaw`` (rad, URDF's fixed-axis convention ``Rz(yaw) Ry(pitch) Rx(roll)``)
  of joints ``shoulder_pan_joint`` ... ``wrist_3_joint``, each turning about its own z, and a
  ``hash``.  In ur_description's ``ur_macro.xacro`` they chain ``base_link_inertia`` to
  ``wrist_3_link``; ``base_link_inertia`` is the controller's ``Base`` frame (``base_link``
  turned by pi about z, like ROS-Industrial's ``base``) and ``wrist_3_link`` its tool flange
  (``tool0`` has the same pose), so this chain's base and flange are the controller's, as for
  the built-in DH tables.
- the controller's ``calibration.conf`` (``/root/.urcontrol/``): under ``[mounting]``,
  ``delta_theta``, ``delta_a``, ``delta_d``, ``delta_alpha`` (six each, rad and m) added to
  the model's nominal standard DH table (``a + delta_a`` ...).  The file does not name the
  model, so it is read with one (:data:`rwhe.robot.kinematics.MODELS`).

The YAML's ``hash`` is what the ROS driver compares with the controller's own calibration;
a chain rwhe calibrated is not the controller's, so :func:`write_ur_yaml` writes a new hash
of its own values (``calib_`` and 19-20 digits, the driver's form) and the driver will say
that the file does not match the controller's calibration, which is true.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.robot.chain import Chain, ChainJoint, from_dh
from rwhe.robot.frames import fold_tool, pose_to_xyz_rpy, with_axes, xyz_rpy_to_pose
from rwhe.robot.kinematics import MODEL_CONVENTION, MODELS, Joint, Kinematics

SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
SEGMENT_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
DELTA_KEYS = ("delta_theta", "delta_a", "delta_d", "delta_alpha")
UR_MODELS = tuple(m for m in MODELS if m not in MODEL_CONVENTION)


def _number(v, file, field) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise InputError(f"expected a finite number, got {v!r}", file=file, field=field)
    return float(v)


def ur_yaml_chain(doc, *, source: str | None = None) -> Chain:
    """The :class:`Chain` of a parsed ``kinematics:`` YAML document (see the module docstring)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("kinematics"), dict):
        raise InputError("not a Universal Robots kinematics file: expected a top-level 'kinematics' mapping "
                         "(shoulder, upper_arm, forearm, wrist_1, wrist_2, wrist_3, hash)", file=source,
                         field="kinematics")
    k = doc["kinematics"]
    unknown = sorted(set(k) - set(SEGMENTS) - {"hash"})
    if unknown:
        raise InputError(f"unknown key {unknown[0]!r}; expected {', '.join(SEGMENTS)}, hash", file=source,
                         field=f"kinematics.{unknown[0]}")
    joints = []
    for seg, name in zip(SEGMENTS, JOINT_NAMES):
        s = k.get(seg)
        if not isinstance(s, dict):
            raise InputError(f"missing segment {seg!r} (x y z roll pitch yaw)", file=source,
                             field=f"kinematics.{seg}")
        for key in SEGMENT_KEYS:
            if key not in s:
                raise InputError(f"missing key {key!r}", file=source, field=f"kinematics.{seg}.{key}")
        v = [_number(s[key], source, f"kinematics.{seg}.{key}") for key in SEGMENT_KEYS]
        joints.append(ChainJoint(xyz_rpy_to_pose(v[:3], v[3:]), name=name))
    return Chain(tuple(joints))


def read_ur_yaml(path) -> Chain:
    """Read a ``ur_calibration`` / ``ur_description`` kinematics YAML file into a :class:`Chain`."""
    from rwhe.io.documents import read_document

    return ur_yaml_chain(read_document(Path(path)), source=str(path))


def ur_hash(values) -> str:
    """``calib_`` and a 64-bit decimal digest of the numbers written (the driver's hash form)."""
    text = ",".join(repr(float(v)) for v in values)
    return "calib_" + str(int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big"))


def ur_yaml_document(chain: Chain) -> tuple[dict, list[str]]:
    """The ``kinematics:`` document of a six-joint revolute chain, and notes (what it cannot hold)."""
    if chain.dof != 6 or any(j.type != "revolute" for j in chain.joints):
        raise InputError(f"a Universal Robots kinematics file holds six revolute joints; this chain has "
                         f"{chain.dof} ({', '.join(j.type for j in chain.joints)})", field="kinematics.chain")
    c = fold_tool(with_axes(chain), np.eye(4))
    if c is None:
        raise InputError("a Universal Robots kinematics file ends at the flange (wrist_3_link, which turns with "
                         "joint 6): this chain's flange_to_tool is not a turn about and a shift along joint 6's "
                         "axis; give the rest as the TCP, or write URDF", field="kinematics.flange_to_tool")
    out, values = {}, []
    for seg, j in zip(SEGMENTS, c.joints):
        xyz, rpy = pose_to_xyz_rpy(j.origin)
        out[seg] = dict(zip(SEGMENT_KEYS, xyz + rpy))
        values += xyz + rpy
    out["hash"] = ur_hash(values)
    return {"kinematics": out}, []


def write_ur_yaml(path, chain: Chain) -> list[str]:
    """Write ``chain`` as a UR kinematics YAML file; returns notes."""
    from rwhe.io.atomic import write_atomic
    from rwhe.io.documents import dump_yaml

    doc, notes = ur_yaml_document(chain)
    write_atomic(Path(path), dump_yaml(doc))
    return notes


# --------------------------------------------------------------------------- calibration.conf

def _model(model) -> str:
    names = {m.lower(): m for m in UR_MODELS}
    key = names.get(str(model).lower()) if isinstance(model, str) else None
    if key is None:
        raise InputError(f"calibration.conf holds deltas to a model's nominal table: give the model, one of "
                         f"{', '.join(UR_MODELS)} (got {model!r})", field="kinematics.model")
    return key


def parse_calibration_conf(text: str, *, source: str | None = None) -> dict[str, list[float]]:
    """The four delta lists (six numbers each) of a ``calibration.conf`` text."""
    section, found = None, {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"\[(\w+)\]", line)
        if m:
            section = m.group(1)
            continue
        key, eq, value = line.partition("=")
        key = key.strip()
        if section == "mounting" and eq and key in DELTA_KEYS:
            inner = value.strip()
            if not (inner.startswith("[") and inner.endswith("]")):
                raise InputError(f"line {n}: expected [v1, ..., v6]", file=source, field=key)
            try:
                vals = [float(v) for v in inner[1:-1].split(",") if v.strip()]
            except ValueError:
                raise InputError(f"line {n}: not a list of numbers", file=source, field=key) from None
            if len(vals) != 6 or not np.all(np.isfinite(vals)):
                raise InputError(f"line {n}: expected six finite numbers, got {len(vals)}", file=source, field=key)
            found[key] = vals
    missing = [k for k in DELTA_KEYS if k not in found]
    if missing:
        raise InputError(f"no {missing[0]} in a [mounting] section (a calibration.conf has delta_theta, "
                         "delta_a, delta_d, delta_alpha)", file=source, field=missing[0])
    return found


def calibrated_dh(model: str, deltas: dict[str, list[float]]) -> Kinematics:
    """The model's nominal standard DH table plus the deltas (``theta + delta_theta`` ...)."""
    key = _model(model)
    rows = tuple(Joint(r.a + da, r.alpha + dal, r.d + dd, r.theta + dt)
                 for r, dt, da, dd, dal in zip(MODELS[key], *(deltas[k] for k in DELTA_KEYS)))
    return Kinematics(rows, "standard", np.eye(4), key)


def read_calibration_conf(path, model: str) -> Kinematics:
    """Read a controller ``calibration.conf`` for ``model`` (e.g. ``UR5e``) into its DH table."""
    from rwhe.io.atomic import read_text

    key = _model(model)
    return calibrated_dh(key, parse_calibration_conf(read_text(Path(path), 1 << 20, "calibration"),
                                                     source=str(path)))


def calibration_conf_text(chain: Chain, model: str) -> str:
    """A ``[mounting]`` section with the deltas of ``chain`` (standard-DH expressible) to ``model``'s table."""
    from rwhe.robot.dh import dh_of_chain

    key = _model(model)
    nominal = Kinematics(MODELS[key], "standard", np.eye(4), key)
    kin = dh_of_chain(chain, "standard", like=nominal)
    if np.abs(kin.T_flange_tool - np.eye(4)).max() > 1e-9:
        raise InputError("the chain's flange is not the last DH frame of a calibration.conf (its flange_to_tool "
                         "would be lost); write it as a UR kinematics YAML or URDF", field="kinematics.chain")
    cols = {"delta_theta": [r.theta - n.theta for r, n in zip(kin.joints, nominal.joints)],
            "delta_a": [r.a - n.a for r, n in zip(kin.joints, nominal.joints)],
            "delta_d": [r.d - n.d for r, n in zip(kin.joints, nominal.joints)],
            "delta_alpha": [r.alpha - n.alpha for r, n in zip(kin.joints, nominal.joints)]}
    lines = ["[mounting]"] + [f"delta_{k[6:]} = [ " + ", ".join(repr(float(v)) for v in cols[k]) + "]"
                              for k in DELTA_KEYS]
    return "\n".join(lines) + "\n"


def calibration_conf_chain(path, model: str) -> Chain:
    """:func:`read_calibration_conf` as a :class:`Chain`."""
    return from_dh(read_calibration_conf(path, model))


__all__ = ["DELTA_KEYS", "JOINT_NAMES", "SEGMENTS", "SEGMENT_KEYS", "UR_MODELS", "calibrated_dh",
           "calibration_conf_chain", "calibration_conf_text", "parse_calibration_conf", "read_calibration_conf",
           "read_ur_yaml", "ur_hash", "ur_yaml_chain", "ur_yaml_document", "write_ur_yaml"]
