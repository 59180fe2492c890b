"""The input forms of a robot's kinematics, and a :class:`Chain` written back in one of them.

Every form reads into the one internal :class:`rwhe.robot.chain.Chain` (docs/kinematics.md):

========== ============================================================ ==========================
form       what                                                         module
========== ============================================================ ==========================
``model``  a built-in table: UR3e ... UR10, FR3, Panda                  :mod:`rwhe.robot.kinematics`
``dh``     a DH table, standard or modified (Craig)                     :mod:`rwhe.robot.dh`
``ur_yaml`` Universal Robots' ``kinematics:`` YAML (ur_calibration)     :mod:`rwhe.robot.ur`
``ur_conf`` the controller's ``calibration.conf`` deltas to a model     :mod:`rwhe.robot.ur`
``urdf``   a URDF chain from a base link to a tool link                 :mod:`rwhe.robot.urdf`
``poe``    product of exponentials: space screw axes, home pose         :mod:`rwhe.robot.poe`
``chain``  the internal form itself (a result's ``kinematics.chain``)   :mod:`rwhe.robot.chain`
========== ============================================================ ==========================

A :class:`KinematicsForm` records which form a chain was read from (with its file, links,
model and table), so that :func:`write_chain` can write a calibrated chain back as that form
(``rwhe convert RESULT OUT --kinematics ORIGINAL``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.robot.chain import Chain
from rwhe.robot.kinematics import Kinematics

FORMS = ("model", "dh", "ur_yaml", "ur_conf", "urdf", "poe", "chain")
#: What ``write_chain`` writes: ``dh`` / ``mdh`` the standard / modified table.
OUTPUT_FORMATS = ("ur_yaml", "ur_conf", "urdf", "dh", "mdh", "poe", "chain")
KINEMATICS_FILE_UNITS = {"length": "m", "angle": "rad"}


@dataclass(frozen=True, eq=False)
class KinematicsForm:
    """Where a chain came from: ``kind`` (one of :data:`FORMS`), the file it was read from
    (``path``), the URDF's ``base`` / ``tool`` links, the ``model``, the DH ``table`` and the
    ``flange_to_tool`` (4, 4, m) the dataset file added after the form's own flange."""

    kind: str
    path: str | None = None
    model: str | None = None
    base: str | None = None
    tool: str | None = None
    table: Kinematics | None = None
    flange_to_tool: np.ndarray = field(default_factory=lambda: np.eye(4))

    def default_output(self) -> str:
        """The output format of this form (a DH table keeps its convention)."""
        if self.kind in ("model", "dh"):
            return "mdh" if self.table is not None and self.table.convention == "modified" else "dh"
        return self.kind


def _strip_tool(chain: Chain, form: KinematicsForm | None) -> Chain:
    """The chain without the dataset file's ``flange_to_tool`` (forms that end at their flange)."""
    if form is None or np.array_equal(form.flange_to_tool, np.eye(4)):
        return chain
    return Chain(chain.joints, chain.T_flange_tool @ np.linalg.inv(form.flange_to_tool), chain.name)


def kinematics_document(section: dict) -> dict:
    """An rwhe kinematics file: the dataset file's ``units`` and ``kinematics`` sections alone
    (read back with ``kinematics: {file: PATH}`` or ``rwhe convert``)."""
    return {"units": dict(KINEMATICS_FILE_UNITS), "kinematics": section}


def chain_section(chain: Chain, fmt: str, form: KinematicsForm | None = None) -> dict:
    """The ``kinematics`` section (metres, radians) of ``chain`` as ``dh``, ``mdh``, ``poe`` or ``chain``."""
    if fmt in ("dh", "mdh"):
        from rwhe.robot.dh import dh_of_chain, dh_section

        convention = "modified" if fmt == "mdh" else "standard"
        like = form.table if form is not None and form.table is not None \
            and form.table.convention == convention else None
        return dh_section(dh_of_chain(chain, convention, like))
    if fmt == "poe":
        from rwhe.robot.poe import poe_section
        return poe_section(chain)
    if fmt == "chain":
        return {"chain": chain.to_dict()}
    raise InputError(f"unknown kinematics format {fmt!r}; expected one of {', '.join(OUTPUT_FORMATS)}",
                     field="--to")


def write_chain(path, chain: Chain, fmt: str | None = None, form: KinematicsForm | None = None) -> list[str]:
    """Write ``chain`` to ``path`` as ``fmt`` (default: the ``form`` it was read from); returns notes.

    ``form`` carries the original: the URDF whose joint origins to rewrite, the model of a
    ``calibration.conf``, the DH table whose choices to keep.
    """
    from rwhe.io.atomic import write_atomic
    from rwhe.io.documents import dump_yaml

    fmt = fmt or (form.default_output() if form is not None else None)
    if fmt is None:
        raise InputError("which kinematics form? give --to (one of " + ", ".join(OUTPUT_FORMATS)
                         + ") or --kinematics ORIGINAL", field="--to")
    if fmt == "model":
        fmt = "dh"
    if fmt not in OUTPUT_FORMATS:
        raise InputError(f"unknown kinematics format {fmt!r}; expected one of {', '.join(OUTPUT_FORMATS)}",
                         field="--to")
    if fmt == "ur_yaml":
        from rwhe.robot.ur import write_ur_yaml
        return write_ur_yaml(path, _strip_tool(chain, form))
    if fmt == "ur_conf":
        from rwhe.robot.ur import calibration_conf_text
        model = (form.model if form is not None else None) or chain.name
        write_atomic(Path(path), calibration_conf_text(_strip_tool(chain, form), model))
        return ["only the [mounting] deltas are written; the controller's other calibration.conf keys "
                "(checksums, raw offsets) are its own"]
    if fmt == "urdf":
        from rwhe.robot.urdf import write_urdf
        urdf = form is not None and form.kind == "urdf"
        return write_urdf(path, _strip_tool(chain, form), form.path if urdf else None,
                          form.base if urdf else None, form.tool if urdf else None)
    write_atomic(Path(path), dump_yaml(kinematics_document(chain_section(chain, fmt, form))))
    return []


__all__ = ["FORMS", "KINEMATICS_FILE_UNITS", "KinematicsForm", "OUTPUT_FORMATS", "chain_section",
           "kinematics_document", "write_chain"]
