"""The dataset file's ``kinematics`` section: every input form of a robot's kinematics, read into
the one internal :class:`rwhe.robot.chain.Chain` (docs/kinematics.md, docs/dataset-format.md).

Exactly one form per section, with ``flange_to_tool`` (a pose in ``robot.pose_format``,
after the form's own flange) and ``joint_unit`` (revolute joint values; default
``units.angle``) for all of them::

    kinematics: {model: UR5e}                      # built-in: UR3e ... UR10, FR3, Panda
    kinematics: {dh: [[a, alpha, d, theta], ...], convention: modified}   # units.length / units.angle
    kinematics: {ur_calibration: my_robot_calibration.yaml}   # ur_calibration's kinematics YAML
    kinematics: {ur_calibration: calibration.conf, model: UR5e}   # the controller's deltas
    kinematics: {urdf: robot.urdf, base: base_link, tool: tool0}
    kinematics: {poe: {screws: [[wx, wy, wz, vx, vy, vz], ...], home: POSE}}   # v in units.length
    kinematics: {chain: result.json}               # a result's kinematics.chain (or the mapping inline)
    kinematics: {file: kinematics.yaml}            # a file with its own units and kinematics sections

Files named here resolve against the dataset file; their errors name them.  Universal
Robots' files, URDFs and chains are in metres and radians whatever ``units`` says.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rwhe.datasets.fields import describe
from rwhe.errors import InputError
from rwhe.robot.chain import Chain, from_dh
from rwhe.robot.forms import KinematicsForm

KINEMATICS_KEYS = ("model", "dh", "convention", "ur_calibration", "urdf", "base", "tool", "poe", "chain", "file",
                   "flange_to_tool", "joint_unit")
FORM_KEYS = ("dh", "ur_calibration", "urdf", "poe", "chain", "file")
DH_KEYS = ("a", "alpha", "d", "theta", "type")
POE_KEYS = ("screws", "home")
ONE_FORM = ("give exactly one of model (e.g. UR5e, FR3), dh (a table of joints), ur_calibration, urdf, poe, "
            "chain or file")


def _file(s, v: Any, field: str) -> Path:
    if not isinstance(v, str) or not v.strip():
        raise s.error(f"expected a file path, got {describe(v)}", field=field)
    p = Path(v).expanduser()
    p = p if p.is_absolute() else s.base_dir / p
    if not p.is_file():
        raise s.error(f"no such file {str(p)!r}", field=field)
    return p


def _with_tool(chain: Chain, T: np.ndarray, name: str | None = None) -> Chain:
    return Chain(chain.joints, chain.T_flange_tool @ T, name or chain.name)


def read_kinematics_section(s, k: Any, *, nested: bool = False):
    """``(chain, dh_table or None, form)`` of a ``kinematics`` section; ``s`` is the file's
    :class:`rwhe.datasets.sections.Sections` (units, pose format; sets ``s.joint_unit``).
    Every error names the file (the dataset file, or the file the section names) and field."""
    try:
        return _read(s, k, nested)
    except InputError as e:
        raise e.located(file=s.source) from None


def _read(s, k: Any, nested: bool):
    from rwhe.robot import kinematics as kin

    s.mapping(k, "kinematics")
    s.keys(k, KINEMATICS_KEYS, "kinematics.")
    forms = [f for f in FORM_KEYS if k.get(f) is not None]
    model = k.get("model")
    if len(forms) > 1 or (not forms and model is None) or (model is not None and forms not in ([], ["ur_calibration"])):
        raise s.error(ONE_FORM, field="kinematics")
    unit = k.get("joint_unit", s.angle_unit)
    if not isinstance(unit, str) or unit not in kin.JOINT_UNITS:
        raise s.error(f"unknown joint unit {unit!r}; expected deg or rad", field="kinematics.joint_unit")
    s.joint_unit = unit
    T = np.eye(4)
    if k.get("flange_to_tool") is not None:
        T = s.pose(k["flange_to_tool"], "kinematics.flange_to_tool", None)
    for key in ("base", "tool"):
        if k.get(key) is not None and forms != ["urdf"]:
            raise s.error(f"{key} names a URDF link: only with urdf", field=f"kinematics.{key}")
        if k.get(key) is not None and not isinstance(k[key], str):
            raise s.error(f"expected a link name, got {describe(k[key])}", field=f"kinematics.{key}")
    if k.get("convention") is not None and forms not in ([], ["dh"]):
        raise s.error("convention belongs to dh or model", field="kinematics.convention")
    if model is not None and (not isinstance(model, str) or model.lower() not in {m.lower() for m in kin.MODELS}):
        raise s.error(f"unknown robot model {model!r}; expected one of {', '.join(kin.MODELS)}",
                      field="kinematics.model")
    if not forms:
        table = kin.robot(model, T)
        if k.get("convention") not in (None, table.convention):
            raise s.error(f"built-in model {table.name} uses the {table.convention} convention, got "
                          f"{k['convention']!r}", field="kinematics.convention")
        return from_dh(table), table, KinematicsForm("model", model=table.name, table=table, flange_to_tool=T)
    form = forms[0]
    if form == "dh":
        table = _dh_table(s, k, T)
        return from_dh(table), table, KinematicsForm("dh", table=table, flange_to_tool=T)
    if form == "ur_calibration":
        return _ur(s, k, model, T)
    if form == "urdf":
        from rwhe.robot.urdf import read_urdf

        p = _file(s, k["urdf"], "kinematics.urdf")
        chain = read_urdf(p, k.get("base"), k.get("tool"))
        return _with_tool(chain, T), None, KinematicsForm("urdf", path=str(p), base=k.get("base"),
                                                          tool=k.get("tool"), flange_to_tool=T)
    if form == "poe":
        return _with_tool(_poe(s, k["poe"]), T), None, KinematicsForm("poe", flange_to_tool=T)
    if form == "chain":
        return _with_tool(_chain(s, k["chain"]), T), None, KinematicsForm("chain", flange_to_tool=T)
    if nested:
        raise s.error("a kinematics file may not name another one", field="kinematics.file")
    from rwhe.io.documents import read_document

    p = _file(s, k["file"], "kinematics.file")
    chain, table, inner = read_kinematics_document(type(s)(str(p), p.parent), read_document(p))
    table = None if table is None else kin.Kinematics(table.joints, table.convention, table.T_flange_tool @ T,
                                                      table.name)
    return _with_tool(chain, T), table, KinematicsForm(inner.kind, inner.path, inner.model, inner.base,
                                                        inner.tool, table, inner.flange_to_tool @ T)


def _dh_table(s, k: dict, T: np.ndarray):
    from rwhe.robot import kinematics as kin

    convention = k.get("convention", "standard")
    if convention not in kin.CONVENTIONS:
        raise s.error(f"unknown convention {convention!r}; expected standard or modified",
                      field="kinematics.convention")
    dh = k["dh"]
    if not isinstance(dh, list) or not dh:
        raise s.error(f"expected a non-empty list of joints, got {describe(dh)}", field="kinematics.dh")
    joints = []
    for j, row in enumerate(dh):
        f = f"kinematics.dh.{j}"
        if isinstance(row, list):
            v = s.array(row, (4,), f)
            row = dict(zip(("a", "alpha", "d", "theta"), v.tolist()))
        s.mapping(row, f)
        s.keys(row, DH_KEYS, f + ".")
        for key in ("a", "alpha", "d"):
            if row.get(key) is None:
                raise s.error(f"missing key {key!r} (a DH row needs a, alpha, d; theta and type "
                              "are optional)", field=f"{f}.{key}")
        jtype = row.get("type", "revolute")
        if jtype not in kin.JOINT_TYPES:
            raise s.error(f"unknown joint type {jtype!r}; expected revolute or prismatic", field=f"{f}.type")
        for key in ("a", "d"):
            s.length_bound(abs(s.number(row[key], f"{f}.{key}")) * s.length, f"{f}.{key}")
        joints.append(kin.Joint(a=s.number(row["a"], f"{f}.a") * s.length,
                                alpha=s.number(row["alpha"], f"{f}.alpha") * s.angle,
                                d=s.number(row["d"], f"{f}.d") * s.length,
                                theta=s.number(row.get("theta", 0), f"{f}.theta") * s.angle,
                                type=jtype))
    return kin.Kinematics(tuple(joints), convention, T)


def _ur(s, k: dict, model, T: np.ndarray):
    from rwhe.io.atomic import read_text
    from rwhe.robot import ur
    from rwhe.robot.kinematics import Kinematics

    p = _file(s, k["ur_calibration"], "kinematics.ur_calibration")
    text = read_text(p, 1 << 20, "UR calibration")
    if "[mounting]" in text or "delta_theta" in text:
        if model is None:
            raise s.error(f"calibration.conf holds deltas to a model's nominal table: give model, one of "
                          f"{', '.join(ur.UR_MODELS)}", field="kinematics.model")
        base = ur.calibrated_dh(model, ur.parse_calibration_conf(text, source=str(p)))
        table = Kinematics(base.joints, "standard", T, base.name)
        return from_dh(table), table, KinematicsForm("ur_conf", path=str(p), model=base.name, table=table,
                                                     flange_to_tool=T)
    from rwhe.io.documents import parse_document

    chain = ur.ur_yaml_chain(parse_document(text, str(p)), source=str(p))
    if model is not None and model.lower() not in {m.lower() for m in ur.UR_MODELS}:
        raise s.error(f"a Universal Robots kinematics file is for a UR model, got {model!r}",
                      field="kinematics.model")
    return _with_tool(chain, T, model), None, KinematicsForm("ur_yaml", path=str(p), model=model, flange_to_tool=T)


def _poe(s, v: Any) -> Chain:
    from rwhe.robot.poe import chain_from_poe

    s.mapping(v, "kinematics.poe")
    s.keys(v, POE_KEYS, "kinematics.poe.")
    S = s.array(s.get(v, "screws", "kinematics.poe.screws"), (-1, 6), "kinematics.poe.screws").copy()
    revolute = np.linalg.norm(S[:, :3], axis=1) > 0.5
    S[revolute, 3:] *= s.length                 # v = -w x p is a length; a prismatic v is a direction
    home = s.pose(s.get(v, "home", "kinematics.poe.home"), "kinematics.poe.home", None)
    try:
        return chain_from_poe(S, home)
    except InputError as e:
        raise e.located(file=s.source) from None


def _chain(s, v: Any) -> Chain:
    from rwhe.io.documents import read_document

    source = s.source
    if isinstance(v, str):
        p = _file(s, v, "kinematics.chain")
        doc, source = read_document(p), str(p)
        if isinstance(doc, dict) and isinstance(doc.get("kinematics"), dict):
            doc = doc["kinematics"]
        if isinstance(doc, dict) and isinstance(doc.get("chain"), dict):
            doc = doc["chain"]
        v = doc
    if not isinstance(v, dict) or not isinstance(v.get("chain"), list):
        raise InputError("expected a chain: {chain: [{origin, axis, offset, type}, ...], flange_to_tool}",
                         file=source, field="kinematics.chain")
    try:
        return Chain.from_dict(v)
    except InputError as e:
        raise e.located(file=source) from None
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"not a chain ({type(e).__name__}: {e})", file=source, field="kinematics.chain") from None


def read_kinematics_document(s, doc: Any):
    """``(chain, dh_table or None, form)`` of a parsed file holding ``units`` (optional), ``robot``
    (optional) and ``kinematics`` sections (what ``rwhe convert`` writes for dh, mdh, poe, chain);
    ``s`` is a fresh :class:`rwhe.datasets.sections.Sections` of that file
    (:func:`rwhe.datasets.sections.read_kinematics_file` reads one from its path)."""
    if not isinstance(doc, dict) or doc.get("kinematics") is None:
        raise s.error("not a kinematics file: expected a 'kinematics' section", field="kinematics")
    s.read_units(doc.get("units"))
    robot = doc.get("robot") or {}
    s.mapping(robot, "robot")
    s.keys(robot, ("pose_format", "euler_order"), "robot.")
    s.read_pose_format(robot)
    return read_kinematics_section(s, doc["kinematics"], nested=True)


__all__ = ["DH_KEYS", "FORM_KEYS", "KINEMATICS_KEYS", "ONE_FORM", "POE_KEYS", "read_kinematics_document",
           "read_kinematics_section"]
