"""One reader for the result files of every family."""

from __future__ import annotations

import json
import os
from pathlib import Path

from rwhe.result.calibration import result_from_dict
from rwhe.result.motion import motion_result_from_dict


def read_result(path: str | os.PathLike) -> dict:
    """The result file as a dict (JSON or YAML)."""
    text = Path(path).read_text()
    if str(path).endswith((".yaml", ".yml")):
        import yaml
        return yaml.safe_load(text)
    return json.loads(text)


def result_from_file_dict(d: dict, *, source: str | None = None):
    """The result a file's dict holds, whatever its family: a :class:`rwhe.result.MotionResult`
    for ``formulation: motion_pairs``, a :class:`rwhe.result.multi.MultiResult` for
    ``formulation: multi_camera``, else a :class:`rwhe.result.Result` (a SCARA z
    correction stored in the file is kept in ``extra``, and so is the robot-error model, ``robot_errors``)."""
    from dataclasses import replace

    if isinstance(d, dict) and d.get("formulation") == "motion_pairs":
        return motion_result_from_dict(d, source=source)
    if isinstance(d, dict) and d.get("formulation") == "multi_camera":
        from rwhe.result.multi import multi_result_from_dict
        return multi_result_from_dict(d, source=source)
    res = result_from_dict(d, source=source)
    if "scara_z_correction" in d:
        res = replace(res, extra={"scara_z_correction": d["scara_z_correction"]})
    if "robot_errors" in d:              # the robot-error field: prediction needs it (rwhe.estimation.robot_field)
        rec = d["robot_errors"]
        if isinstance(rec, dict) and rec.get("covariance_xzw") is not None:    # checked here, named with the file
            from rwhe.errors import InputError
            from rwhe.result.packed import unpack_symmetric
            try:
                unpack_symmetric(rec["covariance_xzw"], "robot_errors.covariance_xzw")
            except InputError as e:
                raise InputError(e.reason, file=source, field=e.field) from None
        res = replace(res, extra={**res.extra, "robot_errors": rec})
    return res


def load_result(path):
    """Read an ``rwhe-result/1`` file (JSON, or YAML by extension) of any family
    (:func:`result_from_file_dict`); InputError naming the file where it cannot be read."""
    from rwhe.errors import InputError

    try:
        d = read_result(path)
    except FileNotFoundError:
        raise InputError("no such result file", file=str(path)) from None
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read result file: {e}", file=str(path)) from None
    return result_from_file_dict(d, source=str(path))
