"""Kinematics files for ``rwhe convert``: a chain read from any source, written back as a form.

Sources (:func:`read_kinematics_source`, told apart by content): a URDF (``<robot>``), a
controller ``calibration.conf`` (``[mounting]``, needs the model), Universal Robots'
``kinematics:`` YAML, an ``rwhe-result/1`` file holding ``kinematics.chain`` (a calibrated
chain, written by the kinematic calibration), and any YAML/JSON file with a dataset-style
``kinematics`` section (a dataset file, or what :func:`rwhe.robot.forms.write_chain` writes for
``dh``, ``mdh``, ``poe``, ``chain``).  :func:`convert_kinematics` reads the chain of one source
and writes it as the form of another, the original (``--kinematics ORIGINAL``): the URDF
whose joint origins to rewrite, the UR file, the DH table whose choices to keep.
"""

from __future__ import annotations

from pathlib import Path

from rwhe.errors import InputError
from rwhe.robot.chain import Chain, from_dh
from rwhe.robot.forms import OUTPUT_FORMATS, KinematicsForm, write_chain

MAX_BYTES = 32 << 20
SUFFIX_FORMATS = {".urdf": "urdf", ".conf": "ur_conf"}


def read_kinematics_source(path, *, model: str | None = None, base: str | None = None,
                           tool: str | None = None) -> tuple[Chain, KinematicsForm]:
    """The chain of a kinematics source file and the form it is in (see the module docstring)."""
    from rwhe.io.atomic import read_text
    from rwhe.io.documents import parse_document

    p = Path(path)
    src = str(p)
    text = read_text(p, MAX_BYTES, "kinematics")
    if text.lstrip().startswith("<"):
        from rwhe.robot.urdf import urdf_chain
        return urdf_chain(text, base, tool, source=src), KinematicsForm("urdf", path=src, base=base, tool=tool)
    if "[mounting]" in text:
        from rwhe.robot.ur import calibrated_dh, parse_calibration_conf
        try:
            table = calibrated_dh(model, parse_calibration_conf(text, source=src))
        except InputError as e:
            raise InputError(e.reason, file=src, field="--model" if e.field == "kinematics.model" else e.field) \
                from None
        return from_dh(table), KinematicsForm("ur_conf", path=src, model=table.name, table=table)
    doc = parse_document(text, src)
    kin = doc.get("kinematics") if isinstance(doc, dict) else None
    if isinstance(doc, dict) and doc.get("format") == "rwhe-result/1":
        if not isinstance(kin, dict) or not isinstance(kin.get("chain"), list):
            raise InputError("the result holds no kinematics.chain (calibrate with --calibrate-kinematics)",
                             file=src, field="kinematics.chain")
        try:
            return Chain.from_dict(kin), KinematicsForm("chain", path=src)
        except InputError as e:
            raise e.located(file=src) from None
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"not a chain ({type(e).__name__}: {e})", file=src, field="kinematics.chain") from None
    if isinstance(kin, dict) and "shoulder" in kin:
        from rwhe.robot.ur import ur_yaml_chain
        return ur_yaml_chain(doc, source=src), KinematicsForm("ur_yaml", path=src, model=model)
    if isinstance(kin, dict):
        from rwhe.datasets.sections import read_kinematics_file
        chain, _, form = read_kinematics_file(p)
        return chain, form
    raise InputError("not a kinematics source: expected a URDF, a UR kinematics YAML or calibration.conf, an "
                     "rwhe result with kinematics.chain, or a file with a kinematics section", file=src)


def convert_kinematics(src, dst, *, like=None, to: str | None = None, model: str | None = None,
                       base: str | None = None, tool: str | None = None) -> list[str]:
    """Read the chain of ``src`` and write it to ``dst`` as ``to`` (default: the form of ``like``,
    else from the name: ``.urdf``, ``.conf``); returns notes.  ``base``/``tool`` (URDF links) and
    ``model`` (of a calibration.conf) apply to both files."""
    if to is not None and to not in OUTPUT_FORMATS:
        raise InputError(f"unknown kinematics format {to!r}; expected one of {', '.join(OUTPUT_FORMATS)}",
                         field="--to")
    chain, _ = read_kinematics_source(src, model=model, base=base, tool=tool)
    form = None if like is None else read_kinematics_source(like, model=model, base=base, tool=tool)[1]
    fmt = to or (form.default_output() if form is not None else SUFFIX_FORMATS.get(Path(dst).suffix.lower()))
    if form is not None and form.kind == "ur_conf" and fmt == "ur_conf" and model is None:
        model = form.model
    if fmt == "ur_conf" and form is None and model is not None:
        form = KinematicsForm("ur_conf", model=model)
    try:
        return write_chain(dst, chain, fmt, form)
    except InputError as e:
        raise e.located(file=str(src)) from None


__all__ = ["SUFFIX_FORMATS", "convert_kinematics", "read_kinematics_source"]
