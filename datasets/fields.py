"""Checked access to the fields of a parsed document (the dataset file's grammar of values).

:class:`Fields` holds the parsing state (the file, its units and pose format)
and checks single values: numbers, integers, arrays of a shape, mappings with
known keys, lengths and sigmas within bounds.  Its errors name the file, the
capture and the field.  The dataset file's sections are read by its subclass
:class:`rwhe.datasets.sections.Sections`.
"""

from __future__ import annotations

import math
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from rwhe.errors import InputError
from rwhe.problem import SIGMA_BOUNDS
from rwhe.units import FILE_ANGLE_UNITS as ANGLE_UNITS

MAX_ID = 2**31 - 1  # corner and point ids: OpenCV's int32
# Bounds on what a number may mean, past which the linear algebra overflows or
# underflows (a translation of 1e300 m, a pixel sigma of 1e-300): the file is refused,
# the field named.  Lengths in metres after the unit conversion.
MAX_LENGTH_M = 1e4                    # any translation, board length, DH length: 10 km


def describe(v: Any) -> str:
    """What a value of a parsed document is, for messages: ``a string ('x')``, ``a mapping`` ..."""
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"a boolean ({v})"
    if isinstance(v, str):
        return f"a string ({v!r})" if len(v) < 40 else "a string"
    if isinstance(v, dict):
        return "a mapping"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, (int, float)):
        return f"a number ({v!r})"
    return f"a {type(v).__name__}"


def is_number(v: Any) -> bool:
    """An int or float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class Fields:
    """Checked access to a parsed document: the file, its units and pose format; builds located errors.

    Every check raises one :class:`rwhe.errors.InputError` naming the file
    (``source``), the capture and the field.  :class:`rwhe.datasets.sections.Sections`
    adds the readers of the dataset file's sections.
    """

    def __init__(self, source: str, base_dir: Path):
        self.source = source
        self.base_dir = base_dir
        self.length_unit, self.angle_unit = "m", "deg"
        self.length, self.angle = 1.0, ANGLE_UNITS["deg"]
        self.pose_format, self.euler_order = "matrix", None
        self.image_size: tuple[int, int] | None = None
        self.kinematics = None  # rwhe.robot.chain.Chain where the file has a kinematics section
        self.kinematics_table = None  # its rwhe.robot.kinematics.Kinematics where the form is a DH table
        self.kinematics_form = None  # rwhe.robot.forms.KinematicsForm: the form it was read from
        self.joint_unit = "deg"

    def error(self, message: str, *, capture: int | None = None, field: str | None = None):
        return InputError(message, file=self.source, capture=capture, field=field)

    # -- generic checks

    def get(self, m: dict, key: str, field: str | None = None,
            capture: int | None = None) -> Any:
        if m.get(key) is None:
            what = f"{key!r} is empty (null)" if key in m else f"missing key {key!r}"
            raise self.error(what, capture=capture, field=field or key)
        return m[key]

    def mapping(self, v: Any, field: str, capture: int | None = None) -> None:
        if not isinstance(v, dict):
            raise self.error(f"must be a mapping, got {describe(v)}", capture=capture, field=field)

    def keys(self, m: dict, allowed: tuple[str, ...], prefix: str,
             capture: int | None = None) -> None:
        for k in m:
            if k not in allowed:
                raise self.error(f"unknown key {k!r}; expected one of {', '.join(allowed)}",
                                 capture=capture, field=f"{prefix}{k}")

    def number(self, v: Any, field: str, capture: int | None = None, *,
               positive: bool = False) -> float:
        if not is_number(v):
            raise self.error(f"expected a number, got {describe(v)}", capture=capture, field=field)
        x = float(v) if not isinstance(v, int) or abs(v) < 2**1023 else math.inf
        if not math.isfinite(x):
            raise self.error(f"must be finite, got {x}", capture=capture, field=field)
        if positive and x <= 0:
            raise self.error(f"must be positive, got {v!r}", capture=capture, field=field)
        return x

    def integer(self, v: Any, field: str, capture: int | None = None, *, minimum: int = 0,
                maximum: int = MAX_ID) -> int:
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            raise self.error(f"expected an integer, got {describe(v)}", capture=capture, field=field)
        if not minimum <= v <= maximum:
            raise self.error(f"must be an integer from {minimum} to {maximum}, got {v}",
                             capture=capture, field=field)
        return v

    def array(self, v: Any, shape: tuple | None, field: str,
              capture: int | None = None) -> np.ndarray:
        """A numeric array of ``shape`` (``-1``: any length; None: any shape).

        Refuses ragged lists, strings, booleans, null, NaN and inf.
        """
        a = numeric_array(v)
        if a is not None:               # numbers only: numpy has the shape (the checks below name anything else)
            if shape is not None and (len(a.shape) != len(shape) or any(
                    s != -1 and s != g for s, g in zip(shape, a.shape))):
                raise self.error(f"expected shape {_describe(shape)}, got {_describe(a.shape)}",
                                 capture=capture, field=field)
            if not np.all(np.isfinite(a)):
                raise self.error("must be finite (found NaN or inf)", capture=capture, field=field)
            return a
        got = _shape(v)
        if got is None or (shape is None and not isinstance(v, list)):
            want = "list" if shape is None else _describe(shape)
            raise self.error(f"expected a {want} of numbers, got "
                             f"{describe(v) if not isinstance(v, list) else 'a ragged list'}",
                             capture=capture, field=field)
        if shape is not None and (len(got) != len(shape) or any(
                s != -1 and s != g for s, g in zip(shape, got))):
            raise self.error(f"expected shape {_describe(shape)}, got {_describe(got)}",
                             capture=capture, field=field)
        bad = _first_non_number(v)
        if bad is not None:
            raise self.error(f"expected numbers, got {describe(bad)}", capture=capture, field=field)
        try:
            a = np.array(v, dtype=float).reshape(got)
        except OverflowError:  # an integer beyond the float range
            a = np.full(got, np.inf)
        if not np.all(np.isfinite(a)):
            raise self.error("must be finite (found NaN or inf)", capture=capture, field=field)
        return a

    def length_bound(self, metres: float, field: str, capture: int | None = None,
                     what: str = "length") -> None:
        """Refuse a length (m) beyond MAX_LENGTH_M, stated in the file's unit."""
        if metres > MAX_LENGTH_M:
            raise self.error(f"a {what} of {metres / self.length:.6g} {self.length_unit} is beyond "
                             f"{MAX_LENGTH_M / self.length:g} {self.length_unit} ({MAX_LENGTH_M / 1000:g} km)",
                             capture=capture, field=field)

    def sigma_bound(self, si: float, kind: str, field: str) -> None:
        """Refuse a sigma (SI) outside SIGMA_BOUNDS[kind], stated in the file's unit."""
        lo, hi = SIGMA_BOUNDS[kind]
        if lo <= si <= hi:
            return
        scale, unit = {"translation": (self.length, self.length_unit), "rotation": (self.angle, self.angle_unit),
                       "pixel": (1.0, "px")}[kind]
        raise self.error(f"a sigma of {si / scale:.6g} {unit} is outside {lo / scale:.6g} .. {hi / scale:.6g} {unit}",
                         field=field)


def numeric_array(v: Any) -> np.ndarray | None:
    """``v`` as a float array where it is a regular nested list of Python ints and floats only, as
    ``np.array(v, dtype=float)`` gives it; None for anything else (a scalar, a ragged list, a string,
    a bool, null, a numpy scalar, an integer beyond int64), which :meth:`Fields.array` then checks
    element by element to name what is wrong.  One numpy conversion and one pass over the element
    types instead of a Python walk over every number."""
    if not isinstance(v, list):
        return None
    try:
        a = np.array(v)
    except (ValueError, TypeError, OverflowError):
        return None
    if a.dtype.kind not in "fi":
        return None
    flat: Any = v
    for _ in range(a.ndim - 1):
        flat = chain.from_iterable(flat)
    if not set(map(type, flat)) <= {int, float}:     # numpy reads True as 1: every element a plain number
        return None
    return a.astype(float)


def _shape(v: Any) -> tuple[int, ...] | None:
    """Shape of a nested list of scalars, None where it is ragged or not a list."""
    if not isinstance(v, list):
        return () if not isinstance(v, (dict, list)) else None
    if not v:
        return (0,)
    subs = [_shape(x) for x in v]
    if any(s is None or s != subs[0] for s in subs):
        return None
    return (len(v),) + subs[0]  # type: ignore[operator]


def _first_non_number(v: Any) -> Any:
    if isinstance(v, list):
        for x in v:
            bad = _first_non_number(x)
            if bad is not None:
                return bad
        return None
    return None if is_number(v) else (v if v is not None else "null")


def _describe(shape: tuple) -> str:
    if not shape:
        return "single value"
    return "x".join("n" if s == -1 else str(s) for s in shape) if len(shape) > 1 else (
        "list" if shape[0] == -1 else f"list of {shape[0]}")


__all__ = ["MAX_ID", "MAX_LENGTH_M", "Fields", "describe", "is_number", "numeric_array"]
