"""Pose math: rotation parameterisations and file pose formats.

SE(3)/SO(3) kernels live in :mod:`rwhe.geometry` (re-exported here under their
old names); the quaternion conversions are computed here, the Euler conversions wrap scipy's
``Rotation``, imported inside the functions.  Conventions, fixed here once:

* ``T_a_b`` (4, 4) is the pose of frame ``b`` in frame ``a``: ``p_a = T_a_b @ p_b``.
  Rotations are active, right-handed, and act on column vectors.
* Tangent vectors are ``xi = [wx, wy, wz, vx, vy, vz]`` (rotation rad first,
  then translation m), exactly GTSAM's ``Pose3.Expmap`` / ``Pose3.Logmap``:
  ``se3_exp(xi) = expm([[skew(w), v], [0, 0]])``.
* Quaternions are Hamilton, unit, in the order the name says (``wxyz`` or
  ``xyzw``); :func:`matrix_to_quat` returns the canonical sign ``w >= 0``.
* Rotation vectors (axis * angle: UR ``rx ry rz``, ViSP theta-u) are
  ``so3_log`` / ``so3_exp``.
* Euler orders name three axes.  Capitals are intrinsic (rotating axes),
  lower case extrinsic (fixed axes), as scipy: intrinsic ``'ZYX'`` with
  angles ``(a, b, c)`` is ``Rz(a) @ Ry(b) @ Rx(c)``; extrinsic ``'xyz'``
  with angles ``(a, b, c)`` is ``Rz(c) @ Ry(b) @ Rx(a)`` (so ``'xyz'`` with
  ``(a, b, c)`` equals ``'ZYX'`` with ``(c, b, a)``).  Angle ``k`` always
  turns about axis ``order[k]``.
* HALCON pose tuples ``[tx, ty, tz, a, b, c, code]`` (m, deg) are converted
  in :func:`halcon_to_matrix` and :func:`matrix_to_halcon` only.

Functions that say "stack" take any leading shape: ``(..., 3)`` in,
``(..., 3, 3)`` out.  File readers and writers go through
:func:`to_matrix` and :func:`from_matrix`; those raise :class:`InputError`
naming what was received.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rwhe.errors import InputError

# isort: off
from rwhe.geometry import average_transforms, make_transform, numerical_jacobian, pose_difference
from rwhe.geometry import project_to_rotation, rotation_angle, se3_exp, se3_log, skew, so3_exp, so3_log
from rwhe.geometry import quat_xyzw_to_rotation, rotation_to_quat_xyzw
# isort: on
from rwhe.units import FILE_ANGLE_UNITS, FILE_LENGTH_UNITS

__all__ = [
    "POSE_FORMATS", "EULER_ORDERS", "HALCON_CODES", "LENGTH_UNITS", "ANGLE_UNITS",
    "is_rotation", "check_transform", "make_transform", "rotation_angle", "pose_difference",
    "so3_exp", "so3_log", "se3_exp", "se3_log", "numerical_jacobian", "project_to_rotation", "average_transforms",
    "quat_to_matrix", "matrix_to_quat", "rotvec_to_matrix", "matrix_to_rotvec", "euler_to_matrix", "matrix_to_euler",
    "halcon_to_matrix", "matrix_to_halcon", "to_matrix", "from_matrix",
]

#: Pose formats of the dataset file's ``robot.pose_format`` (and ``halcon``).
POSE_FORMATS: tuple[str, ...] = ("matrix", "xyz_quat_wxyz", "xyz_quat_xyzw", "xyz_rotvec", "xyz_euler", "halcon")

#: Euler orders: six Tait-Bryan and six proper orders, intrinsic (capitals)
#: then extrinsic (lower case).
_ORDERS_UPPER = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX",
                 "XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")
EULER_ORDERS: tuple[str, ...] = _ORDERS_UPPER + tuple(o.lower() for o in _ORDERS_UPPER)

#: Metres per unit of length, radians per unit of angle.
LENGTH_UNITS: dict[str, float] = FILE_LENGTH_UNITS     # the file unit grammar: rwhe.units
ANGLE_UNITS: dict[str, float] = FILE_ANGLE_UNITS

#: HALCON pose type code -> (OrderOfTransform, OrderOfRotation), all with
#: ViewOfTransform 'point'.  See :func:`halcon_to_matrix`.
HALCON_CODES: dict[int, tuple[str, str]] = {
    0: ("Rp+T", "gba"), 2: ("Rp+T", "abg"), 4: ("Rp+T", "rodriguez"),
    8: ("R(p-T)", "gba"), 10: ("R(p-T)", "abg"), 12: ("R(p-T)", "rodriguez"),
}

_FORMAT_LAYOUT = {
    "xyz_quat_wxyz": (7, "x y z qw qx qy qz"),
    "xyz_quat_xyzw": (7, "x y z qx qy qz qw"),
    "xyz_rotvec": (6, "x y z rx ry rz"),
    "xyz_euler": (6, "x y z a1 a2 a3"),
    "halcon": (7, "tx ty tz a b c code"),
}

_AXIS = {"X": 0, "Y": 1, "Z": 2}
_GIMBAL_LOCK = 1e-14     # |cos| (Tait-Bryan) or |sin| (proper) of the middle angle


# --------------------------------------------------------------------------- basics

def _fmt_values(a: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in np.ravel(a)) + "]"


def is_rotation(R: Any, tol: float = 1e-6) -> bool:
    """True if ``R`` is a finite (3, 3) matrix with ``max|R^T R - I| <= tol`` and det > 0."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.max(np.abs(R.T @ R - np.eye(3))) <= tol and np.linalg.det(R) > 0)


def check_transform(T: Any, *, tol: float = 1e-6, field: str | None = None,
                    capture: int | str | None = None, file: str | None = None) -> np.ndarray:
    """A validated float (4, 4) copy of the rigid transform ``T``.

    Raises :class:`InputError` (with ``field``, ``capture``, ``file``) naming
    the received shape, NaN/inf, a last row other than [0, 0, 0, 1], a
    reflection (det < 0), or a rotation block whose ``max|R^T R - I|``
    exceeds ``tol`` (the message states both numbers).
    """
    where = dict(field=field, capture=capture, file=file)
    try:
        M = np.array(T, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected a 4x4 transform of numbers, got {T!r:.80}", **where) from None
    if M.shape != (4, 4):
        raise InputError(f"expected a 4x4 transform, got shape {M.shape}", **where)
    if not np.all(np.isfinite(M)):
        raise InputError("transform contains NaN or inf", **where)
    if np.max(np.abs(M[3] - (0.0, 0.0, 0.0, 1.0))) > tol:
        raise InputError(f"last row must be [0, 0, 0, 1], got {_fmt_values(M[3])}", **where)
    _check_rotation_block(M[:3, :3], tol, where)
    M[3] = (0.0, 0.0, 0.0, 1.0)
    return M


def _check_rotation_block(R: np.ndarray, tol: float, where: dict) -> None:
    det = float(np.linalg.det(R))
    if det < 0:
        raise InputError(f"rotation part has determinant {det:.6g} < 0 "
                         "(a reflection, not a rotation)", **where)
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > tol:
        raise InputError(f"rotation part is not orthonormal: max |R^T R - I| = {err:.3g} "
                         f"exceeds the tolerance {tol:g}", **where)


# --------------------------------------------------------------------------- quaternions

def _check_quat_order(order: str) -> None:
    if order not in ("wxyz", "xyzw"):
        raise InputError(f"unknown quaternion order {order!r}; expected 'wxyz' or 'xyzw'")


def quat_to_matrix(q: Any, order: str = "wxyz") -> np.ndarray:
    """Rotations (..., 3, 3) of Hamilton quaternions (..., 4) in ``order``.

    Non-unit quaternions are normalised; a zero (or non-finite) one raises
    :class:`InputError`.  (The same matrices as scipy's ``Rotation.from_quat``, computed here
    so that reading a file does not import scipy: about 0.9 s on a 2-core machine.)
    """
    _check_quat_order(order)
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise InputError(f"expected quaternions of 4 values, got shape {q.shape}")
    if order == "wxyz":
        q = q[..., [1, 2, 3, 0]]
    n = np.linalg.norm(q, axis=-1)
    if not np.all(np.isfinite(n)):
        raise InputError("quaternion contains NaN or inf")
    if np.any(n < 1e-12):
        raise InputError(f"quaternion has zero norm: {_fmt_values(q[n < 1e-12][0][[3, 0, 1, 2]])}")
    if q.size == 0:
        return np.zeros(q.shape[:-1] + (3, 3))
    return quat_xyzw_to_rotation(q / n[..., None])


def matrix_to_quat(R: Any, order: str = "wxyz") -> np.ndarray:
    """Unit quaternions (..., 4) in ``order`` of rotations (..., 3, 3).

    :func:`rwhe.geometry.rotation_to_quat_xyzw`.  Sign: ``w >= 0``; for ``w == 0`` (half turns)
    the first non-zero of x, y, z is positive.  (scipy's
    ``Rotation.as_quat(canonical=True)`` agrees to rounding; not imported: about 0.9 s.)
    """
    _check_quat_order(order)
    R = np.asarray(R, dtype=float)
    if R.size == 0:
        return np.zeros(R.shape[:-2] + (4,))
    q = rotation_to_quat_xyzw(R.reshape(-1, 3, 3))
    q = q.reshape(R.shape[:-2] + (4,))
    return q if order == "xyzw" else q[..., [3, 0, 1, 2]]


# --------------------------------------------------------------------------- rotation vectors

def rotvec_to_matrix(rotvec: Any) -> np.ndarray:
    """Rotations (..., 3, 3) of rotation vectors (axis * angle, rad) (..., 3).

    The UR controller's ``rx ry rz`` and ViSP's theta-u are this vector.
    """
    return so3_exp(rotvec)


def matrix_to_rotvec(R: Any) -> np.ndarray:
    """Rotation vectors (..., 3), angle in [0, pi] rad, of rotations (..., 3, 3); robust near pi."""
    return so3_log(R)


# --------------------------------------------------------------------------- Euler angles

def _check_euler_order(order: Any) -> str:
    if not isinstance(order, str) or order not in EULER_ORDERS:
        raise InputError(
            f"unknown Euler order {order!r}; expected three axes, all capitals (intrinsic) "
            f"or all lower case (extrinsic): {' '.join(_ORDERS_UPPER)} or lower case",
            field="robot.euler_order")
    return order


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Elementary rotations about axis 0/1/2 by ``angle`` (...,) rad: (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    p, q = (axis + 1) % 3, (axis + 2) % 3
    R = np.zeros(np.shape(angle) + (3, 3))
    R[..., axis, axis] = 1.0
    R[..., p, p], R[..., p, q] = c, -s
    R[..., q, p], R[..., q, q] = s, c
    return R


def euler_to_matrix(angles: Any, order: str) -> np.ndarray:
    """Rotations (..., 3, 3) of Euler angles (..., 3) in rad; angle k turns about ``order[k]``.

    Intrinsic ``'ABC'``: ``R_A(a) @ R_B(b) @ R_C(c)``; extrinsic ``'abc'``:
    ``R_C(c) @ R_B(b) @ R_A(a)``.  (scipy's ``Rotation.from_euler``, whose
    convention this is.)
    """
    from scipy.spatial.transform import Rotation

    order = _check_euler_order(order)
    angles = np.asarray(angles, dtype=float)
    if angles.shape[-1:] != (3,):
        raise InputError(f"expected 3 Euler angles, got shape {angles.shape}")
    if angles.size == 0:
        return np.zeros(angles.shape[:-1] + (3, 3))
    R = Rotation.from_euler(order, angles.reshape(-1, 3)).as_matrix()
    return R.reshape(angles.shape[:-1] + (3, 3))


def matrix_to_euler(R: Any, order: str) -> np.ndarray:
    """Euler angles (..., 3) in rad of rotations (..., 3, 3); inverse of :func:`euler_to_matrix`.

    Ranges: first and third angle in (-pi, pi]; middle angle in [-pi/2, pi/2]
    (Tait-Bryan) or [0, pi] (proper Euler).  At gimbal lock the third angle is
    0 and the first carries the whole rotation about the locked axis.  The
    third angle is always read from the residual rotation, so
    ``euler_to_matrix(matrix_to_euler(R))`` reproduces ``R`` to rounding.

    Ours, not scipy's ``as_euler``: within 1e-7 rad of gimbal lock scipy
    snaps to the lock (reconstruction error ~2x the distance, 2e-9 at 1e-9
    rad), and for extrinsic orders it zeroes the last angle of the sequence,
    not the one applied last.  Here the lock is exact (``_GIMBAL_LOCK``).
    """
    order = _check_euler_order(order)
    R = np.asarray(R, dtype=float)
    if order.islower():       # extrinsic abc == intrinsic CBA with reversed angles
        return _intrinsic_angles(R, order[::-1].upper())[..., ::-1]
    return _intrinsic_angles(R, order)


def _intrinsic_angles(R: np.ndarray, order: str) -> np.ndarray:
    i, j, k = (_AXIS[ch] for ch in order)
    m = 3 - i - j                       # the axis that is neither i nor j
    s = 1.0 if j == (i + 1) % 3 else -1.0   # e_i x e_j = s e_m
    r = lambda a, b: R[..., a, b]  # noqa: E731
    if i != k:                          # Tait-Bryan: R[i, k] = s sin b
        cb = np.hypot(r(i, i), r(i, j))
        b = np.arctan2(s * r(i, k), cb)
        a = np.arctan2(-s * r(j, k), r(k, k))
        lock = cb < _GIMBAL_LOCK
    else:                               # proper Euler: R[i, i] = cos b
        sb = np.hypot(r(i, j), r(i, m))
        b = np.arctan2(sb, r(i, i))
        a = np.arctan2(r(j, i), -s * r(m, i))
        lock = sb < _GIMBAL_LOCK
    # At lock R = R_i(a') R_j(b): column j is R_i(a') e_j = cos a' e_j + s sin a' e_m.
    a = np.where(lock, np.arctan2(s * r(m, j), r(j, j)), a)
    M = _axis_rotation(j, -b) @ _axis_rotation(i, -a) @ R      # = R_k(c)
    p, q = (k + 1) % 3, (k + 2) % 3
    c = np.where(lock, 0.0, np.arctan2(M[..., q, p], M[..., p, p]))
    return np.stack([a, b, c], axis=-1)


# --------------------------------------------------------------------------- HALCON

def _gibbs_to_matrix(g: np.ndarray) -> np.ndarray:
    """Rotation of a Rodriguez (Gibbs) vector ``g = axis * tan(angle / 2)``."""
    G = skew(g)
    return np.eye(3) + 2.0 / (1.0 + g @ g) * (G + G @ G)


def _halcon_code(code: Any) -> int:
    try:
        c = float(code)
    except (TypeError, ValueError):
        c = math.nan
    if math.isfinite(c) and c == round(c) and int(c) in HALCON_CODES:
        return int(c)
    shown = f"{c:g}" if math.isfinite(c) else repr(code)
    raise InputError(
        f"unsupported HALCON pose type code {shown}; supported: "
        + ", ".join(f"{k} ({t}, {r})" for k, (t, r) in HALCON_CODES.items())
        + "; 'coordinate_system' views (odd codes) are not supported, convert them "
          "with convert_pose_type(..., 'point')")


def halcon_to_matrix(pose7: Any) -> np.ndarray:
    """The (4, 4) transform of a HALCON pose tuple ``[tx, ty, tz, a, b, c, code]``.

    HALCON's units: translation in metres, angles in degrees (the Rodriguez
    components are unitless).  A HALCON pose "of cs1 in cs2" maps points of
    cs1 into cs2, so it is our ``T_cs2_cs1`` (``tool_in_base_pose`` =
    ``T_base_tool``).  The code is the pose type (HALCON ``create_pose``):

    * rotation, OrderOfRotation: ``'gba'`` (codes 0, 8): ``R = Rx(a) Ry(b) Rz(c)``;
      ``'abg'`` (2, 10): ``R = Rz(c) Ry(b) Rx(a)``; ``'rodriguez'`` (4, 12):
      ``(a, b, c) = axis * tan(angle / 2)``.
    * OrderOfTransform: ``'Rp+T'`` (0, 2, 4): ``p' = R p + T``;
      ``'R(p-T)'`` (8, 10, 12): ``p' = R (p - T)``, i.e. translation ``-R T``.

    ViewOfTransform ``'coordinate_system'`` (the odd codes) is rejected.
    """
    p = _as_vector(pose7, 7, "halcon", None)
    order_t, order_r = HALCON_CODES[_halcon_code(p[6])]
    a, b, c = p[3:6]
    if order_r == "gba":
        R = euler_to_matrix(np.deg2rad([a, b, c]), "XYZ")
    elif order_r == "abg":
        R = euler_to_matrix(np.deg2rad([a, b, c]), "xyz")
    else:
        R = _gibbs_to_matrix(p[3:6])
    t = p[:3] if order_t == "Rp+T" else -R @ p[:3]
    return make_transform(R, t)


def matrix_to_halcon(T: Any, code: int = 0) -> list[float]:
    """HALCON pose tuple ``[tx, ty, tz (m), a, b, c (deg), code]`` of a (4, 4) transform.

    Inverse of :func:`halcon_to_matrix`; angles in (-180, 180].  A half turn
    has no Rodriguez vector: codes 4 and 12 raise :class:`InputError` for it.
    """
    M = check_transform(T)
    code = _halcon_code(code)
    order_t, order_r = HALCON_CODES[code]
    R, t = M[:3, :3], M[:3, 3]
    if order_r == "gba":
        rot = np.rad2deg(matrix_to_euler(R, "XYZ"))
    elif order_r == "abg":
        rot = np.rad2deg(matrix_to_euler(R, "xyz"))
    else:
        q = matrix_to_quat(R)
        if q[0] < 1e-12:
            raise InputError("a 180-degree rotation has no Rodriguez vector (tan 90 deg); "
                             "use HALCON pose type 0 or 2")
        rot = q[1:] / q[0]
    trans = t if order_t == "Rp+T" else -R.T @ t
    return [float(v) for v in trans] + [float(v) for v in rot] + [code]


# --------------------------------------------------------------------------- file formats

def _check_format(fmt: Any) -> str:
    if fmt not in POSE_FORMATS:
        raise InputError(f"unknown pose format {fmt!r}; expected one of {', '.join(POSE_FORMATS)}",
                         field="robot.pose_format")
    return fmt


def _unit_scales(length_unit: Any, angle_unit: Any) -> tuple[float, float]:
    if length_unit not in LENGTH_UNITS:
        raise InputError(f"unknown length unit {length_unit!r}; expected 'm' or 'mm'",
                         field="units.length")
    if angle_unit not in ANGLE_UNITS:
        raise InputError(f"unknown angle unit {angle_unit!r}; expected 'deg' or 'rad'",
                         field="units.angle")
    return LENGTH_UNITS[length_unit], ANGLE_UNITS[angle_unit]


def _as_vector(values: Any, n: int, fmt: str, field: str | None) -> np.ndarray:
    layout = _FORMAT_LAYOUT[fmt][1]
    try:
        v = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected {n} numbers for pose format {fmt!r} ({layout}), "
                         f"got {values!r:.80}", field=field) from None
    if v.ndim != 1 or v.size != n:
        got = f"{v.size}" if v.ndim == 1 else f"an array of shape {v.shape}"
        raise InputError(f"expected {n} numbers for pose format {fmt!r} ({layout}), got {got}",
                         field=field)
    if not np.all(np.isfinite(v)):
        raise InputError(f"pose contains NaN or inf: {_fmt_values(v)}", field=field)
    return v


def _as_matrix(values: Any, field: str | None, tol: float) -> np.ndarray:
    expected = "a 4x4 or 3x4 matrix, or 16 or 12 numbers row-major"
    try:
        M = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected {expected}, got {values!r:.80}", field=field) from None
    if M.ndim == 1 and M.size in (16, 12):
        M = M.reshape(-1, 4)
    if M.shape not in ((4, 4), (3, 4)):
        got = f"{M.size} numbers" if M.ndim == 1 else f"shape {M.shape}"
        raise InputError(f"expected {expected}, got {got}", field=field)
    if not np.all(np.isfinite(M)):
        raise InputError("transform contains NaN or inf", field=field)
    if M.shape == (4, 4) and np.max(np.abs(M[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-9:
        raise InputError(f"last row must be [0, 0, 0, 1], got {_fmt_values(M[3])}", field=field)
    _check_rotation_block(M[:3, :3], tol, dict(field=field))
    return M[:3]


def to_matrix(values: Any, fmt: str, *, euler_order: str | None = None,
              length_unit: str = "m", angle_unit: str = "deg",
              field: str | None = None, tol: float = 1e-3) -> np.ndarray:
    """The (4, 4) transform, translation in metres, of one pose as a file writes it.

    ``fmt`` is one of :data:`POSE_FORMATS`:

    * ``matrix``: 4x4 or 3x4 nested list, or 16 / 12 numbers row-major;
      translation in ``length_unit``.  The rotation block may be off
      orthonormal by up to ``tol`` (files print few digits); it is replaced
      by the nearest rotation.
    * ``xyz_quat_wxyz`` / ``xyz_quat_xyzw``: x y z, then a Hamilton quaternion
      in that order (normalised; zero norm is an error).
    * ``xyz_rotvec``: x y z rx ry rz, the rotation vector's length in ``angle_unit``.
    * ``xyz_euler``: x y z a1 a2 a3, angle k about ``euler_order[k]`` in
      ``angle_unit`` (see :func:`euler_to_matrix`); ``euler_order`` is required.
    * ``halcon``: HALCON's 7-tuple (:func:`halcon_to_matrix`) in HALCON's own
      units, always metres and degrees: ``length_unit`` and ``angle_unit`` do
      not apply.

    Errors are :class:`InputError`: a bad ``fmt`` names field
    ``robot.pose_format``, a bad order ``robot.euler_order``, bad units
    ``units.length`` / ``units.angle``; bad values name ``field`` (the caller
    adds file and capture with :meth:`InputError.located`).
    """
    fmt = _check_format(fmt)
    to_m, to_rad = _unit_scales(length_unit, angle_unit)
    if fmt == "xyz_euler":
        if euler_order is None:
            raise InputError("pose format 'xyz_euler' needs robot.euler_order (capitals "
                             "intrinsic, lower case extrinsic, e.g. ZYX)", field="robot.euler_order")
        euler_order = _check_euler_order(euler_order)
    if fmt == "matrix":
        M = _as_matrix(values, field, tol)
        return make_transform(project_to_rotation(M[:, :3]), M[:, 3] * to_m)
    if fmt == "halcon":
        try:
            return halcon_to_matrix(values)
        except InputError as err:
            raise err.located(field=field) from None
    v = _as_vector(values, _FORMAT_LAYOUT[fmt][0], fmt, field)
    t = v[:3] * to_m
    if fmt == "xyz_quat_wxyz" or fmt == "xyz_quat_xyzw":
        try:
            R = quat_to_matrix(v[3:], order=fmt[-4:])
        except InputError as err:
            raise err.located(field=field) from None
    elif fmt == "xyz_rotvec":
        R = so3_exp(v[3:] * to_rad)
    else:
        R = euler_to_matrix(v[3:] * to_rad, euler_order)
    return make_transform(R, t)


def from_matrix(T: Any, fmt: str, *, euler_order: str | None = None,
                length_unit: str = "m", angle_unit: str = "deg",
                halcon_code: int = 0) -> list:
    """One pose as a file writes it: the inverse of :func:`to_matrix`.

    ``T`` is a (4, 4) transform in metres (checked with :func:`check_transform`).
    Returns a list of floats (``matrix``: a 4x4 nested list) in the layout and
    units of ``fmt``; quaternions have ``w >= 0``, rotation vectors an angle
    in [0, 180] deg, Euler angles the ranges of :func:`matrix_to_euler`;
    ``halcon`` uses ``halcon_code`` and HALCON's own m and deg.
    """
    fmt = _check_format(fmt)
    to_m, to_rad = _unit_scales(length_unit, angle_unit)
    if fmt == "xyz_euler":
        if euler_order is None:
            raise InputError("pose format 'xyz_euler' needs robot.euler_order",
                             field="robot.euler_order")
        euler_order = _check_euler_order(euler_order)
    M = check_transform(T)
    if fmt == "halcon":
        return matrix_to_halcon(M, halcon_code)
    R, t = M[:3, :3], M[:3, 3] / to_m
    if fmt == "matrix":
        out = M.copy()
        out[:3, 3] = t
        return out.tolist()
    if fmt == "xyz_quat_wxyz" or fmt == "xyz_quat_xyzw":
        rot = matrix_to_quat(R, order=fmt[-4:])
    elif fmt == "xyz_rotvec":
        rot = so3_log(R) / to_rad
    else:
        rot = matrix_to_euler(R, euler_order) / to_rad
    return [float(x) for x in t] + [float(x) for x in rot]
