"""A URDF chain from a base link to a tool link, read into and written from a :class:`Chain`.

Our own small reader on :mod:`xml.etree.ElementTree` (a serial chain needs only the
``<joint>`` elements); a file with a DOCTYPE or entity declarations is refused, so nothing
expands or fetches.  A xacro file (``${...}``, the xacro namespace) must be run through xacro
first.  Per the URDF specification: ``<origin xyz rpy>`` is the child link's frame in the
parent link's, ``Trans(xyz) @ Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z), default
zero; ``<axis xyz>`` the joint axis in the child frame, default ``1 0 0``; revolute and
continuous joints turn about it (rad), prismatic ones slide along it (m); fixed joints fold
into the next joint's origin, and those after the last moving joint into
``T_flange_tool``.  Floating and planar joints, and mimic joints (driven by another), have
no place in a chain and are refused.

:func:`urdf_text` writes a chain back: into a given URDF (the template) it rewrites the
``<origin>`` of the chain's moving joints, keeping every other element, the fixed joints and
the axes (offsets fold into the origins).  Where the chain's ``flange_to_tool`` differs from the
URDF's fixed joints after the last moving one, the difference folds into that joint's origin if
it turns with the joint, else the first of those fixed joints is rewritten too (and said).
Without a template it writes a minimal URDF of the chain alone.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.robot.chain import Chain, ChainJoint
from rwhe.robot.frames import fold_tool, pose_to_xyz_rpy, with_axes, xyz_rpy_to_pose

MAX_BYTES = 32 << 20
MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>``: its element, name, type, links, origin (4, 4) and axis."""

    element: ET.Element
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray


def _floats(el: ET.Element | None, attr: str, default, source, field) -> np.ndarray:
    if el is None or el.get(attr) is None:
        return np.array(default, dtype=float)
    try:
        v = np.array([float(x) for x in el.get(attr).split()])
    except ValueError:
        raise InputError(f"expected three numbers, got {el.get(attr)!r}", file=source, field=field) from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"expected three finite numbers, got {el.get(attr)!r}", file=source, field=field)
    return v


def parse_urdf(text: str, *, source: str | None = None) -> tuple[ET.Element, dict[str, UrdfJoint]]:
    """The root element and the joints by child link of a URDF text."""
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.IGNORECASE):
        raise InputError("a URDF with a DOCTYPE or entity declarations is refused (nothing is expanded)",
                         file=source, field="urdf")
    if "${" in text or "xmlns:xacro" in text:
        raise InputError("a xacro file: run `xacro FILE > robot.urdf` first", file=source, field="urdf")
    try:
        root = ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    except ET.ParseError as e:
        raise InputError(f"not well-formed XML ({e})", file=source, field="urdf") from None
    if root.tag != "robot":
        raise InputError(f"not a URDF: the root element is <{root.tag}>, expected <robot>", file=source,
                         field="urdf")
    by_child: dict[str, UrdfJoint] = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name", ""), el.get("type", "")
        f = f"joint {name}"
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise InputError("needs <parent link> and <child link>", file=source, field=f)
        o = el.find("origin")
        xyz = _floats(o, "xyz", (0, 0, 0), source, f + " origin xyz")
        rpy = _floats(o, "rpy", (0, 0, 0), source, f + " origin rpy")
        axis = _floats(el.find("axis"), "xyz", (1, 0, 0), source, f + " axis xyz")
        by_child[child.get("link")] = UrdfJoint(el, name, jtype, parent.get("link"), child.get("link"),
                                                xyz_rpy_to_pose(xyz, rpy), axis)
    return root, by_child


def _path(by_child: dict[str, UrdfJoint], base: str | None, tool: str | None, source) -> list[UrdfJoint]:
    """The joints from ``base`` down to ``tool`` (defaults: the root link and the only leaf)."""
    children, parents = set(by_child), {j.parent for j in by_child.values()}
    if base is None:
        roots = sorted(parents - children)
        if len(roots) != 1:
            raise InputError(f"give the base link (the URDF has {len(roots)} root links: {', '.join(roots)})",
                             file=source, field="base")
        base = roots[0]
    if tool is None:
        leaves = sorted(children - parents)
        if len(leaves) != 1:
            raise InputError(f"give the tool link (the URDF has {len(leaves)} leaf links: "
                             f"{', '.join(leaves[:8])})", file=source, field="tool")
        tool = leaves[0]
    links = children | parents
    for what, link in (("base", base), ("tool", tool)):
        if link not in links:
            raise InputError(f"no link {link!r} in the URDF", file=source, field=what)
    path, link = [], tool
    while link != base:
        j = by_child.get(link)
        if j is None:
            raise InputError(f"link {tool!r} is not below link {base!r}", file=source, field="tool")
        path.append(j)
        link = j.parent
        if len(path) > len(by_child):
            raise InputError("the joints form a loop", file=source, field="urdf")
    return path[::-1]


def urdf_chain(text: str, base: str | None = None, tool: str | None = None, *,
               source: str | None = None) -> Chain:
    """The :class:`Chain` of the URDF joints from link ``base`` to link ``tool``."""
    _, by_child = parse_urdf(text, source=source)
    joints, pending = [], np.eye(4)
    for j in _path(by_child, base, tool, source):
        if j.element.find("mimic") is not None:
            raise InputError("a mimic joint (driven by another joint) cannot be part of a serial chain",
                             file=source, field=f"joint {j.name}")
        if j.type == "fixed":
            pending = pending @ j.origin
            continue
        if j.type not in MOVING:
            raise InputError(f"joint type {j.type!r} has no place in a serial chain; expected revolute, "
                             "continuous, prismatic or fixed", file=source, field=f"joint {j.name}")
        try:
            joints.append(ChainJoint(pending @ j.origin, j.axis, 0.0, MOVING[j.type], j.name))
        except InputError as e:
            raise InputError(e.reason, file=source, field=f"joint {j.name}") from None
        pending = np.eye(4)
    if not joints:
        raise InputError(f"no moving joint between {base!r} and {tool!r}", file=source, field="tool")
    return Chain(tuple(joints), pending)


def read_urdf(path, base: str | None = None, tool: str | None = None) -> Chain:
    """Read the chain from ``base`` to ``tool`` of a URDF file."""
    from rwhe.io.atomic import read_text

    return urdf_chain(read_text(Path(path), MAX_BYTES, "URDF"), base, tool, source=str(path))


def _num(v: float) -> str:
    return repr(float(v)) if v != 0 else "0"


def _set_origin(el: ET.Element, T: np.ndarray) -> None:
    xyz, rpy = pose_to_xyz_rpy(T)
    o = el.find("origin")
    if o is None:
        o = ET.Element("origin")
        el.insert(0, o)
    o.set("xyz", " ".join(_num(v) for v in xyz))
    o.set("rpy", " ".join(_num(v) for v in rpy))


def urdf_text(chain: Chain, template: str | None = None, base: str | None = None, tool: str | None = None, *,
              source: str | None = None) -> tuple[str, list[str]]:
    """A URDF text of ``chain`` and notes: the template's moving joints from ``base`` to ``tool`` get
    the chain's origins in order (a note where the chain's joint names are others), or a minimal URDF."""
    if template is None:
        return _minimal(chain), []
    root, by_child = parse_urdf(template, source=source)
    path = _path(by_child, base, tool, source)
    moving = [j for j in path if j.type != "fixed"]
    if len(moving) != chain.dof:
        raise InputError(f"the URDF chain has {len(moving)} moving joints, the kinematics {chain.dof}",
                         file=source, field="urdf")
    names = [j.name for j in chain.joints]
    notes = []
    if all(names) and names != [j.name for j in moving]:
        notes.append(f"the chain's joints {', '.join(names)} written in order into the URDF's "
                     f"{', '.join(j.name for j in moving)}")
    c = with_axes(chain, [j.axis / np.linalg.norm(j.axis) for j in moving])
    after = path[path.index(moving[-1]) + 1:]            # the fixed joints after the last moving one
    trailing = np.eye(4)
    for j in after:
        trailing = trailing @ j.origin
    folded = fold_tool(c, trailing)
    if folded is not None:
        c = folded
    elif after:     # the tool moved off the last axis: the first fixed joint after it carries the change
        rest = np.eye(4)
        for j in after[1:]:
            rest = rest @ j.origin
        _set_origin(after[0].element, c.T_flange_tool @ np.linalg.inv(rest))
        notes.append(f"fixed joint {after[0].name} rewritten too: the chain's tool is not where the URDF's was")
    else:
        raise InputError(f"the chain's flange_to_tool is not a turn about and a shift along {moving[-1].name}'s axis, "
                         f"and no fixed joint follows it in the URDF to carry it", file=source, field="urdf")
    pending, k = np.eye(4), 0
    for j in path:
        if j.type == "fixed":
            pending = pending @ j.origin
            continue
        _set_origin(j.element, np.linalg.inv(pending) @ c.joints[k].origin)
        pending, k = np.eye(4), k + 1
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n", notes


def _minimal(chain: Chain) -> str:
    """A URDF of the chain alone: links ``base``, ``link_1`` ... ``link_n``, ``tool``."""
    c = with_axes(chain, [j.axis for j in chain.joints])
    root = ET.Element("robot", name=chain.name or "rwhe_chain")
    links = ["base"] + [f"link_{i + 1}" for i in range(c.dof)] + ["tool"]
    for name in links:
        ET.SubElement(root, "link", name=name)
    for i, j in enumerate(c.joints):
        el = ET.SubElement(root, "joint", name=j.name or f"joint_{i + 1}", type=j.type)
        _set_origin(el, j.origin)
        ET.SubElement(el, "parent", link=links[i])
        ET.SubElement(el, "child", link=links[i + 1])
        ET.SubElement(el, "axis", xyz=" ".join(_num(v) for v in j.axis))
        if j.type == "revolute":
            ET.SubElement(el, "limit", lower="-6.283185307179586", upper="6.283185307179586", effort="0",
                          velocity="0")
    el = ET.SubElement(root, "joint", name="tool_joint", type="fixed")
    _set_origin(el, c.T_flange_tool)
    ET.SubElement(el, "parent", link=links[-2])
    ET.SubElement(el, "child", link="tool")
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_urdf(path, chain: Chain, template=None, base: str | None = None, tool: str | None = None) -> list[str]:
    """Write ``chain`` as URDF (into the ``template`` file's joints where given); returns notes."""
    from rwhe.io.atomic import read_text, write_atomic

    text = None if template is None else read_text(Path(template), MAX_BYTES, "URDF")
    out, notes = urdf_text(chain, text, base, tool, source=None if template is None else str(template))
    write_atomic(Path(path), out)
    return notes


__all__ = ["MOVING", "UrdfJoint", "parse_urdf", "read_urdf", "urdf_chain", "urdf_text", "write_urdf"]
