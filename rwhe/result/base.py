"""What every result family shares: the base class, typed warnings, outliers and noise
estimates, the pose-chain errors, and the file form's helpers.

The families (:class:`rwhe.result.Result` for the fixed-target estimate,
:class:`rwhe.result.MotionResult` for motion pairs, the robot-world estimate of
:mod:`rwhe.estimation.robot_world`) derive from :class:`ResultBase`; one reader
(:func:`rwhe.result.load_result`) reads their files back.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from rwhe.factors.priors import COMPONENTS
from rwhe.io.atomic import write_atomic

TANGENT = "gtsam Pose3 local coordinates: [rx, ry, rz (rad), tx, ty, tz (m)] at the estimate"

__all__ = ["TANGENT", "COMPONENTS", "Note", "Outlier", "NoiseEstimate", "Errors", "CaptureResult", "ResultBase",
           "noise_to_dict", "noise_from_dict", "options_to_dict", "dumps_result"]


class Note(str):
    """One warning of a result: ``Note(code, capture, text)``.

    It is its ``text`` (a str: ``str()``, the result file and every reader of
    warnings as text see exactly the words they always saw), with a ``code``
    saying which warning it is, so that code and tests match the code and not
    the prose, and the name of the ``capture`` it is about (None: the whole
    calibration).  A warning that was given as plain text reads back with code
    ``"text"`` (:func:`as_note`).
    """

    def __new__(cls, code: str, capture: str | None, text: str):
        self = super().__new__(cls, text)
        self.code = str(code)
        self.capture = None if capture is None else str(capture)
        return self

    @property
    def text(self) -> str:
        return str(self)

    def __repr__(self) -> str:
        return f"Note({self.code!r}, {self.capture!r}, {str(self)!r})"

    def __reduce__(self):
        return (Note, (self.code, self.capture, str(self)))

    def to_dict(self) -> dict:
        return {"code": self.code, "capture": self.capture, "text": str(self)}


def as_note(w) -> Note:
    """``w`` as a :class:`Note` (a plain string becomes code ``"text"``)."""
    return w if isinstance(w, Note) else Note("text", None, str(w))


class Outlier(tuple):
    """One capture named an outlier.  It unpacks and compares as ``(name, reason)``, as results
    always listed them; ``dropped``: the estimate leaves it out (else it is only flagged, and
    included); ``codes``: what disagrees (``robot_pose``, ``board_detection``, ``board_pose``,
    ``pose_chain``)."""

    def __new__(cls, name: str, reason: str, *, dropped: bool = False, codes: tuple[str, ...] = ()):
        self = super().__new__(cls, (str(name), reason))
        self.dropped = bool(dropped)
        self.codes = tuple(codes)
        return self

    @property
    def name(self) -> str:
        return self[0]

    @property
    def reason(self) -> str:
        return self[1]

    def __getnewargs_ex__(self):
        return (self[0], self[1]), {"dropped": self.dropped, "codes": self.codes}

    def __repr__(self) -> str:
        return f"Outlier({self[0]!r}, {self[1]!r}, dropped={self.dropped}, codes={self.codes})"

    def to_dict(self) -> dict:
        return {"name": self[0], "reason": str(self[1]), "dropped": self.dropped, "codes": list(self.codes)}


_NOISE_KEYS = ("robot_rotation_deg", "robot_translation_m", "rounds", "pixel_px", "board_rotation_deg",
               "board_translation_m", "joints_deg", "joints_m")


@dataclass(frozen=True, eq=False)
class NoiseEstimate(Mapping):
    """The sigmas a solve estimated from its residuals (variance components), in the file's
    units (deg, m, px); ``rounds``: the re-solves it took.  The groups the data have no
    residuals of (pixels without corners, board poses without pose observations) are None.
    Reads as the mapping results always gave (``est["pixel_px"]``, ``dict(est)``: the keys
    that are set)."""

    robot_rotation_deg: float | None = None
    robot_translation_m: float | None = None
    rounds: int | None = None
    pixel_px: float | None = None
    board_rotation_deg: float | None = None
    board_translation_m: float | None = None
    joints_deg: float | None = None                # joint readings (kinematic calibration)
    joints_m: float | None = None

    def __getitem__(self, key):
        if key not in _NOISE_KEYS or getattr(self, key) is None:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return (k for k in _NOISE_KEYS if getattr(self, k) is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __repr__(self) -> str:
        return "NoiseEstimate(" + ", ".join(f"{k}={v!r}" for k, v in self.items()) + ")"

    @classmethod
    def from_dict(cls, d, *, source: str | None = None) -> "NoiseEstimate | None":
        """From the file's ``noise_estimated`` mapping (None stays None)."""
        if d is None or isinstance(d, NoiseEstimate):
            return d
        if not isinstance(d, Mapping):
            from rwhe.errors import InputError
            raise InputError("expected a mapping", file=source, field="noise_estimated")
        return cls(**{k: d[k] for k in _NOISE_KEYS if k in d})

    def applied_to(self, noise):
        """``noise`` (a :class:`rwhe.Noise`) with the sigmas estimated here."""
        from dataclasses import replace

        ch = {}
        if self.robot_rotation_deg is not None:
            ch.update(robot_rotation_rad=math.radians(self.robot_rotation_deg),
                      robot_translation_m=self.robot_translation_m)
        if self.pixel_px is not None:
            ch["pixel_px"] = self.pixel_px
        if self.board_rotation_deg is not None:
            ch.update(board_rotation_rad=math.radians(self.board_rotation_deg),
                      board_translation_m=self.board_translation_m)
        if self.joints_deg is not None:
            ch.update(joint_rad=math.radians(self.joints_deg), joint_m=self.joints_m)
        return replace(noise, **ch)


@dataclass(frozen=True)
class Errors:
    """HALCON's four pose-chain errors and the reprojection RMS.

    Per capture, the tool pose implied by the camera's view and the two
    unknowns is compared with the robot's tool pose: translation difference
    (m) and rotation angle (deg).  ``reprojection_rms_px`` is over all
    corners (None without corners).
    """

    translation_rms: float
    rotation_rms_deg: float
    translation_max: float
    rotation_max_deg: float
    reprojection_rms_px: float | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("translation_rms", "rotation_rms_deg", "translation_max",
                                              "rotation_max_deg", "reprojection_rms_px")}

    @classmethod
    def from_dict(cls, e: dict) -> "Errors":
        return cls(e["translation_rms"], e["rotation_rms_deg"], e["translation_max"], e["rotation_max_deg"],
                   e.get("reprojection_rms_px"))


@dataclass(frozen=True, eq=False)
class CaptureResult:
    name: str
    T_base_tool_corrected: np.ndarray
    reprojection_rms_px: float | None = None
    translation_error: float = 0.0
    rotation_error_deg: float = 0.0
    outlier: bool = False
    outlier_reason: str | None = None


class ResultBase:
    """The base of every result family: its file form (``to_dict``, which each family
    defines), :meth:`write`, and its warnings as :class:`Note` (:attr:`notes`)."""

    def to_dict(self) -> dict:
        raise NotImplementedError

    def write(self, path: str | os.PathLike) -> None:
        """Write atomically as JSON (YAML where the name ends in .yaml/.yml)."""
        write_atomic(path, dumps_result(self.to_dict(), yaml_out=str(path).endswith((".yaml", ".yml"))))

    @property
    def notes(self) -> tuple[Note, ...]:
        """The warnings, each a :class:`Note` (code, capture, text)."""
        return tuple(as_note(w) for w in getattr(self, "warnings", ()))

    def with_common_fields(self, d: dict) -> dict:
        """``d`` (a family's file form) with what every family's file ends in: the error per
        iteration, the warnings (text) and their notes (code, capture, text), the source,
        the start poses, and the family's ``extra``."""
        d["iterations"] = [{"error": e} for e in self.iterations]
        d["warnings"] = list(self.warnings)
        d["notes"] = notes_to_list(self.warnings)
        if getattr(self, "source", None) is not None:
            d["source"] = self.source
        if getattr(self, "start_poses", None) is not None:
            d["start_poses"] = {k: np.asarray(v).tolist() for k, v in self.start_poses.items()}
        d.update(getattr(self, "extra", {}))
        return d


def covariance_from_file(d: dict, n: int, *, source: str | None = None) -> np.ndarray | None:
    """The file's ``covariance.matrix`` (n x n, finite), or None where it has none."""
    if "covariance" not in d:
        return None
    cov = np.asarray(d["covariance"]["matrix"], dtype=float)
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        from rwhe.errors import InputError
        raise InputError(f"must be a finite {n}x{n} matrix, got shape {cov.shape}", file=source,
                         field="covariance.matrix")
    return cov


def inputs_from_file(d: dict, *, source: str | None = None) -> dict:
    """What a result file says its solve was given: ``noise`` (the noise used), ``options``,
    ``start_poses`` and the ``warnings`` (as notes), as keyword arguments of its family."""
    from rwhe.errors import InputError
    from rwhe.poses import check_transform

    options = d.get("options")
    if options is not None and not isinstance(options, dict):
        raise InputError("expected a mapping", file=source, field="options")
    start = None
    if isinstance(d.get("start_poses"), dict):
        start = {k: check_transform(v, field=f"start_poses.{k}", file=source) for k, v in d["start_poses"].items()}
    return {"noise": noise_from_dict(d["noise"], source=source) if "noise" in d else None, "options": options,
            "start_poses": start, "warnings": notes_from_file(d)}


def notes_to_list(warnings) -> list[dict]:
    """The file's ``notes``: code, capture and text of every warning, in order."""
    return [as_note(w).to_dict() for w in warnings]


def notes_from_file(d: dict) -> tuple[Note, ...]:
    """The warnings of a result file, with their codes where the file gives them."""
    texts = [str(w) for w in d.get("warnings", ())]
    coded = d.get("notes")
    if isinstance(coded, list) and len(coded) == len(texts):
        return tuple(Note(n.get("code", "text"), n.get("capture"), t) if isinstance(n, dict) else Note("text", None, t)
                     for n, t in zip(coded, texts))
    return tuple(Note("text", None, t) for t in texts)


def noise_to_dict(noise) -> dict:
    """The noise a solve used, in the file's units (deg, m, px)."""
    return {"robot_rotation_deg": math.degrees(noise.robot_rotation_rad),
            "robot_translation_m": noise.robot_translation_m, "pixel_px": noise.pixel_px,
            "board_rotation_deg": math.degrees(noise.board_rotation_rad),
            "board_translation_m": noise.board_translation_m}


def noise_from_dict(d, *, source: str | None = None):
    """The inverse of :func:`noise_to_dict`; InputError naming ``noise.<key>`` for a bad value."""
    from rwhe.errors import InputError
    from rwhe.problem import Noise

    if not isinstance(d, dict):
        raise InputError("expected a mapping", file=source, field="noise")
    kw = {}
    for key, name, scale in (("robot_rotation_deg", "robot_rotation_rad", math.pi / 180),
                             ("robot_translation_m", "robot_translation_m", 1.0), ("pixel_px", "pixel_px", 1.0),
                             ("board_rotation_deg", "board_rotation_rad", math.pi / 180),
                             ("board_translation_m", "board_translation_m", 1.0)):
        v = d.get(key)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
            raise InputError(f"must be a positive number, got {v!r}", file=source, field=f"noise.{key}")
        kw[name] = v * scale
    return Noise(**kw)


def options_to_dict(options) -> dict:
    """SolveOptions as plain data: scalars as they are, ``fix`` as [name, value] pairs,
    ``start`` by name (the 4x4 start poses are kept in the result's ``start_poses``)."""
    out = {}
    for f in fields(options):
        v = getattr(options, f.name)
        if f.name == "fix":
            v = [[str(n), None if x is None else float(x)] for n, x in v]
        elif f.name == "start":
            v = [str(n) for n, _ in v]
        out[f.name] = v
    return out


def _clean(o):
    """Deterministic, JSON-safe copy: NaN/inf become None, numpy scalars floats."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, str):
        return str(o)                   # a Note is its text
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    return o


def _plain_text(o) -> bool:
    """Whether every string in ``o`` (cleaned data) is printable ASCII and not empty."""
    if isinstance(o, str):
        return o != "" and o.isascii() and o.isprintable()
    if isinstance(o, dict):
        return all(_plain_text(k) and _plain_text(v) for k, v in o.items())
    if isinstance(o, list):
        return all(_plain_text(v) for v in o)
    return True


def dumps_result(d: dict, *, yaml_out: bool = False) -> str:
    d = _clean(d)
    if yaml_out:
        import yaml
        # libyaml's emitter writes the text of PyYAML's own four times faster (a 30-capture result: 18 ms),
        # character for character, except where a long double-quoted string (one with escapes: non-ASCII,
        # control characters) is wrapped and for an empty key (libyaml `'': 1`, PyYAML `? ''` then `: 1`);
        # data with any such string, or any empty one, take PyYAML's emitter, so the file is the same text.
        fast = getattr(yaml, "CSafeDumper", None) if _plain_text(d) else None
        return yaml.dump(d, Dumper=fast or yaml.SafeDumper, sort_keys=False)
    return json.dumps(d, indent=1) + "\n"
