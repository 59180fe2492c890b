"""HALCON's hand-eye operators on rwhe's graph: same arguments, same outputs.

Two APIs, after the HALCON reference manual:

- HALCON 10's one-call operator :func:`hand_eye_calibration` (X, Y, Z, Row,
  Col, NumPoints, RobotPoses, CameraParam, Method, QualityType) ->
  (CameraPose, CalibrationPose, Quality);
- the calibration data model of current HALCON: :func:`create_calib_data`,
  :func:`set_calib_data_cam_param`, :func:`set_calib_data_calib_object`,
  :func:`set_calib_data_observ_points` / :func:`set_calib_data_observ_pose`,
  :func:`set_calib_data`, :func:`calibrate_hand_eye` -> Errors,
  :func:`get_calib_data`.  The same operations are methods of :class:`CalibData`.

HALCON's conventions, converted here (tuples: :mod:`rwhe.compat.halcon_tuples`; camera parameters:
:mod:`rwhe.io.formats.halcon_camera`, shared with ``rwhe convert``) and nowhere else:

- A pose tuple ``[tx, ty, tz, a, b, c, type]`` (metres, degrees) "of cs1 in cs2"
  is our ``T_cs2_cs1`` (:func:`rwhe.poses.halcon_to_matrix`).  Names:
  ``tool_in_cam_pose`` = ``T_camera_tool`` = inv(``T_tool_camera``),
  ``obj_in_base_pose`` = ``T_base_board``, ``base_in_cam_pose`` = ``T_camera_base``
  = inv(``T_base_camera``), ``obj_in_tool_pose`` = ``T_tool_board``.
- HALCON 10's RobotPoses are ``T_tool_base`` (moving camera: "robot base in
  robot tool coordinates") or ``T_base_tool`` (stationary camera); the chain
  ``T_camera_board = CameraPose * RobotPose * CalibrationPose`` is the same
  for both, so the operator takes no setup argument.  Here the keyword
  ``moving_camera`` (default True) says which one the poses are; it decides
  only where the robot's noise is modelled, never the chain.
- Image points are (Row, Col) with the origin at the centre of the top-left
  pixel, as OpenCV's (v, u).
- Camera parameters: HALCON's area-scan tuples ``['area_scan_division', Focus,
  Kappa, Sx, Sy, Cx, Cy, ImageWidth, ImageHeight]`` and
  ``['area_scan_polynomial', Focus, K1, K2, K3, P1, P2, Sx, Sy, Cx, Cy,
  ImageWidth, ImageHeight]``, or the untyped 8- and 12-value tuples of HALCON
  up to 12, converted by :mod:`rwhe.io.formats.halcon_camera` (the one
  conversion, shared with ``rwhe convert``).  ``fx = Focus / Sx``, ``fy = Focus / Sy``, ``cx = Cx``, ``cy = Cy``.
  HALCON's distortion maps *distorted* image-plane points to undistorted ones
  (the inverse of OpenCV's model).  The division model's map is closed-form,
  ``u = u~ / (1 + Kappa r~^2)``: the observed points are undistorted exactly
  with it and the solve uses a pinhole camera (pixel noise is then measured
  in the undistorted image, a change of scale of ``1 + Kappa r~^2``, a few per
  cent at the image corners).  A polynomial model with a nonzero coefficient
  has no exact OpenCV form and is refused; so are telecentric, tilt and
  line-scan cameras.
- Errors (and Quality 'error_pose'): ``[translation RMS (m), rotation RMS (deg),
  translation max (m), rotation max (deg)]`` of the pose chain over captures.
  'standard_deviation' (12 values) and 'covariance' (144, row-major) are of the
  pose-tuple parameters ``[tx, ty, tz (m), a, b, c (deg)]`` of CameraPose then
  CalibrationPose, propagated to first order from rwhe's 12x12 covariance.

Methods: HALCON's 'linear', 'nonlinear' and 'stochastic' are rwhe's methods of
the same names (:func:`rwhe.solve`).  Camera parameters are held fixed (as
HALCON with ``excluded_settings`` 'params'); the calibration plate's own
description files are not read: pass its points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwhe.compat.halcon_tuples import (  # noqa: F401
    CALIB_SETUPS,
    METHODS,
    QUALITY_TYPES,
    camera_to_halcon,
    errors_tuple,
    parse_method,
    parse_quality_types,
    pose_tuple_covariance,
    pose_tuples,
    to_halcon_tuples,
    tuples_dataset,
)
from rwhe.errors import InputError
from rwhe.io.formats.halcon_camera import DEFAULT_SX, HalconCamera, camera_from_halcon  # noqa: F401
from rwhe.poses import matrix_to_halcon
from rwhe.problem import Board, Capture, Corners, Dataset, Noise
from rwhe.setups import Setup, invert

# --------------------------------------------------------------------------- the HALCON 10 operator

def hand_eye_calibration(X, Y, Z, Row, Col, NumPoints, RobotPoses, CameraParam, Method="nonlinear",
                         QualityType="error_pose", *, moving_camera: bool = True,
                         noise: Noise | None = None) -> tuple[list, list, list[float]]:
    """HALCON 10's ``hand_eye_calibration``: (CameraPose, CalibrationPose, Quality).

    ``X, Y, Z`` (metres): the calibration points of every image, in the
    calibration object's frame, concatenated image after image; ``Row, Col``
    (pixels) their image points in the same order; ``NumPoints`` the number
    of points per image.  ``RobotPoses``: 7 values per image, ``T_tool_base``
    (``moving_camera``) or ``T_base_tool`` (stationary camera).  Returns
    CameraPose (``T_camera_tool`` resp. ``T_camera_base``) and CalibrationPose
    (``T_base_board`` resp. ``T_tool_board``) as pose tuples of the first
    robot pose's type, and Quality after ``QualityType`` (a name or a list of
    names, whose values are concatenated).  ``noise`` sets the sigmas of the
    robot poses and the pixels (default :class:`rwhe.Noise`).
    """
    from rwhe.estimation.batch import solve

    method = parse_method(Method)
    types = parse_quality_types(QualityType)
    if method == "linear" and any(q != "error_pose" for q in types):
        raise InputError("Method 'linear' gives only QualityType 'error_pose'", field="QualityType")
    cols = {"X": X, "Y": Y, "Z": Z, "Row": Row, "Col": Col}
    arrays = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in cols.items()}
    counts = np.asarray(NumPoints).reshape(-1)
    if counts.size < 3 or np.any(counts < 4) or np.any(counts != np.round(counts)):
        raise InputError(f"NumPoints must give at least 3 images of at least 4 points each, got "
                         f"{counts.tolist()}", field="NumPoints")
    counts = counts.astype(int)
    total = int(counts.sum())
    for k, a in arrays.items():
        if a.size != total:
            raise InputError(f"{a.size} values, but NumPoints adds up to {total}", field=k)
    robot, codes = pose_tuples(RobotPoses, "RobotPoses")
    if len(robot) != counts.size:
        raise InputError(f"{len(robot)} robot poses for {counts.size} images", field="RobotPoses")
    hcam = camera_from_halcon(CameraParam)
    setup = Setup.EYE_IN_HAND if moving_camera else Setup.EYE_TO_HAND
    tool = invert(robot) if moving_camera else robot            # T_base_tool
    pts = np.stack([arrays["X"], arrays["Y"], arrays["Z"]], axis=1)
    uv = hcam.pixels(arrays["Row"], arrays["Col"])
    ds = tuples_dataset(setup, pts, uv, counts, tool, hcam.camera, noise or Noise())
    result = solve(ds, method, robot_errors="independent")      # HALCON's model: each reading's own noise
    code = codes[0]
    camera_pose = matrix_to_halcon(invert(result.X), code)
    calibration_pose = matrix_to_halcon(result.Z, code)
    quality: list[float] = []
    for q in types:
        if q == "error_pose":
            quality += errors_tuple(result.errors)
            continue
        if result.covariance is None:
            raise InputError("the data do not determine both poses, so there is no covariance: "
                             + (result.diagnosis.message() if result.diagnosis is not None else ""),
                             field="QualityType")
        C = pose_tuple_covariance(result.X, result.Z, result.covariance, code)
        quality += (np.sqrt(np.clip(np.diag(C), 0, None)).tolist() if q == "standard_deviation"
                    else C.reshape(-1).tolist())
    return camera_pose, calibration_pose, quality


# --------------------------------------------------------------------------- the calibration data model

@dataclass(eq=False)
class CalibData:
    """HALCON's calibration data model for one camera and one calibration object.

    Filled with the ``set_*`` operators, solved by :meth:`calibrate_hand_eye`,
    read with :meth:`get_calib_data`.  ``noise`` gives the robot and pixel
    sigmas (default :class:`rwhe.Noise`); ``result`` holds the rwhe
    :class:`~rwhe.result.Result` after a calibration.
    """

    setup: Setup
    noise: Noise = field(default_factory=Noise)
    optimization_method: str = "nonlinear"
    camera: HalconCamera | None = None
    object_points: np.ndarray | None = None
    tools: dict = field(default_factory=dict)          # pose index -> (T_base_tool, type code)
    points: dict = field(default_factory=dict)         # pose index -> (Row, Column, Index)
    poses: dict = field(default_factory=dict)          # pose index -> T_camera_board
    result: object | None = None
    dataset: Dataset | None = None

    # -- set

    def set_calib_data_cam_param(self, CameraIdx, CameraType, CameraParam) -> None:
        """``CameraType`` is [] with a typed ``CameraParam`` (HALCON 13+), or the type name (legacy)."""
        _index(CameraIdx, "CameraIdx")
        params = [CameraParam] if isinstance(CameraParam, str) else list(CameraParam)
        if CameraType and not (params and isinstance(params[0], str)):
            params = [CameraType, *params]
        self.camera = camera_from_halcon(params)

    def set_calib_data_calib_object(self, CalibObjIdx, CalibObjDescr) -> None:
        _index(CalibObjIdx, "CalibObjIdx")
        if isinstance(CalibObjDescr, str):
            raise InputError(f"calibration plate description files ({CalibObjDescr!r}) are not read; pass "
                             "the points as [X1..Xn, Y1..Yn, Z1..Zn] (metres)", field="CalibObjDescr")
        v = np.asarray(CalibObjDescr, dtype=float)
        if v.ndim == 2 and v.shape[1] == 3:
            v = v.T.reshape(-1)
        v = v.reshape(-1)
        if v.size < 12 or v.size % 3:
            raise InputError(f"expected [X1..Xn, Y1..Yn, Z1..Zn] with n >= 4, got {v.size} values",
                             field="CalibObjDescr")
        self.object_points = v.reshape(3, -1).T.copy()

    def set_calib_data_observ_points(self, CameraIdx, CalibObjIdx, CalibObjPoseIdx, Row, Column, Index,
                                     Pose=None) -> None:
        """Observed image points of one pose; ``Index`` into the calibration object's points.

        ``Pose`` (HALCON's start pose of the object in the camera) is not
        needed: rwhe computes its own.
        """
        _index(CameraIdx, "CameraIdx")
        _index(CalibObjIdx, "CalibObjIdx")
        k = _pose_index(CalibObjPoseIdx)
        r, c = np.asarray(Row, float).reshape(-1), np.asarray(Column, float).reshape(-1)
        idx = np.asarray(Index).reshape(-1).astype(int)
        if not (r.size == c.size == idx.size) or r.size < 4:
            raise InputError(f"Row, Column and Index must have the same length, at least 4; got {r.size}, "
                             f"{c.size}, {idx.size}", capture=k, field="Row, Column, Index")
        self.points[k] = (r, c, idx)
        self.poses.pop(k, None)

    def set_calib_data_observ_pose(self, CameraIdx, CalibObjIdx, CalibObjPoseIdx, ObjInCameraPose) -> None:
        """A 3D sensor's pose of the calibration object (``T_camera_board``) at one pose index."""
        _index(CameraIdx, "CameraIdx")
        _index(CalibObjIdx, "CalibObjIdx")
        k = _pose_index(CalibObjPoseIdx)
        T, _ = pose_tuples(ObjInCameraPose, "ObjInCameraPose")
        self.poses[k] = T[0]
        self.points.pop(k, None)

    def set_calib_data(self, ItemType, ItemIdx, DataName, DataValue) -> None:
        """('model', 'general', 'optimization_method', 'linear' | 'nonlinear' | 'stochastic'),
        ('tool', PoseIdx, 'tool_in_base_pose', Pose) and ('camera', Idx, 'excluded_settings', 'params')."""
        if ItemType == "model" and DataName == "optimization_method":
            self.optimization_method = parse_method(DataValue)
        elif ItemType == "tool" and DataName == "tool_in_base_pose":
            T, codes = pose_tuples(DataValue, "tool_in_base_pose")
            self.tools[_pose_index(ItemIdx)] = (T[0], codes[0])
        elif ItemType == "camera" and DataName == "excluded_settings":
            vals = [DataValue] if isinstance(DataValue, str) else list(DataValue)
            if vals != ["params"]:
                raise InputError("camera parameters are always held fixed here: only 'params' can be "
                                 f"excluded, got {DataValue!r}", field="excluded_settings")
        else:
            raise InputError(f"unsupported item ({ItemType!r}, {ItemIdx!r}, {DataName!r}); supported: "
                             "('model', 'general', 'optimization_method'), ('tool', i, 'tool_in_base_pose'), "
                             "('camera', i, 'excluded_settings')", field="DataName")
        self.result = None

    # -- calibrate

    def build_dataset(self) -> Dataset:
        """The rwhe :class:`Dataset` of what was set, one capture per pose index in order."""
        observed = sorted(set(self.points) | set(self.poses))
        missing = sorted(set(observed) - set(self.tools))
        if missing:
            raise InputError(f"pose {missing[0]} has an observation but no 'tool_in_base_pose'",
                             capture=missing[0], field="tool_in_base_pose")
        if len(observed) < 3:
            raise InputError(f"{len(observed)} poses with observations: at least 3 are needed", field="observations")
        if self.points and (self.camera is None or self.object_points is None):
            raise InputError("observed points need set_calib_data_cam_param and set_calib_data_calib_object",
                             field="camera" if self.camera is None else "calib_object")
        board = None
        if self.points:
            n = len(self.object_points)
            board = Board("points", np.arange(n), self.object_points)
        caps = []
        for k in observed:
            T_base_tool = self.tools[k][0]
            if k in self.poses:
                caps.append(Capture(tool_pose=T_base_tool, board_pose=self.poses[k], name=str(k)))
                continue
            r, c, idx = self.points[k]
            if np.any(idx < 0) or np.any(idx >= len(self.object_points)):
                raise InputError(f"point index out of range 0..{len(self.object_points) - 1}", capture=k,
                                 field="Index")
            caps.append(Capture(tool_pose=T_base_tool, corners=Corners(idx, self.camera.pixels(r, c)), name=str(k)))
        return Dataset(setup=self.setup, captures=tuple(caps), camera=self.camera.camera if self.points else None,
                       board=board, noise=self.noise, source="<CalibData>")

    def calibrate_hand_eye(self) -> list[float]:
        """Solve; returns HALCON's Errors: [translation RMS (m), rotation RMS (deg), max (m), max (deg)]."""
        from rwhe.estimation.batch import solve

        self.dataset = self.build_dataset()
        # HALCON's model: each reading's own noise (rwhe's default, auto, may add a field HALCON has not)
        self.result = solve(self.dataset, self.optimization_method, robot_errors="independent")
        return errors_tuple(self.result.errors)

    # -- get

    def _code(self) -> int:
        codes = {c for _, c in self.tools.values()}
        return codes.pop() if len(codes) == 1 else 0

    def get_calib_data(self, ItemType, ItemIdx, DataName):
        """The items our results support; poses as HALCON tuples of the input poses' type (else 0)."""
        if ItemType == "tool" and DataName == "tool_in_base_pose":
            k = _pose_index(ItemIdx)
            if k not in self.tools:
                raise InputError(f"no tool pose {k}", field="ItemIdx")
            T, code = self.tools[k]
            return matrix_to_halcon(T, code)
        if ItemType == "model" and DataName == "optimization_method":
            return self.optimization_method
        if ItemType != "model":
            raise InputError(f"unsupported item type {ItemType!r}; expected 'model' or 'tool'", field="ItemType")
        r = self.result
        if r is None:
            raise InputError("no result yet: call calibrate_hand_eye first", field=DataName)
        moving = self.setup.moving_camera
        names = {"tool_in_cam_pose": (True, lambda: invert(r.X)), "obj_in_base_pose": (True, lambda: r.Z),
                 "base_in_cam_pose": (False, lambda: invert(r.X)), "obj_in_tool_pose": (False, lambda: r.Z)}
        if DataName in names:
            for_moving, get = names[DataName]
            if for_moving != moving:
                raise InputError(f"{DataName!r} belongs to the {'moving' if for_moving else 'stationary'} camera "
                                 "setups", field="DataName")
            return matrix_to_halcon(get(), self._code())
        stochastic = r.method == "stochastic"
        if DataName == "hand_eye_calib_error":
            return errors_tuple(r.errors)
        if DataName == "hand_eye_calib_error_corrected_tool" and stochastic:
            return errors_tuple(r.errors_corrected)
        if DataName == "camera_calib_error" and self.dataset.has_corners:
            return [_direct_rms(self.dataset)]
        if DataName == "camera_calib_error_corrected_tool" and stochastic and self.dataset.has_corners:
            return [float(r.errors.reprojection_rms_px)]
        raise InputError(f"item {DataName!r} is not available for this result (method {r.method!r}); "
                         "supported: tool_in_cam_pose, obj_in_base_pose (moving camera), base_in_cam_pose, "
                         "obj_in_tool_pose (stationary camera), hand_eye_calib_error, camera_calib_error (with "
                         "points), and with 'stochastic' hand_eye_calib_error_corrected_tool and "
                         "camera_calib_error_corrected_tool", field="DataName")


def _direct_rms(ds: Dataset) -> float:
    """RMS (px) of the corners against each image's own PnP pose (HALCON's 'camera_calib_error')."""
    from rwhe.estimation.batch import observed_board_poses
    from rwhe.factors.reprojection import corner_residuals_px

    A, _ = observed_board_poses(ds, covariances=False)
    k = ds.camera.intrinsics_vector()
    sq, n = 0.0, 0
    for T, c in zip(A, ds.captures):
        if c.corners is None:
            continue
        r = corner_residuals_px([T], [1], ds.board.lookup(c.corners.ids), c.corners.uv, k)
        sq, n = sq + float(np.sum(r ** 2)), n + r.size
    return math.sqrt(sq / n)


def _index(v, name: str) -> None:
    if v not in (0, "general", [], None):
        raise InputError(f"only one camera and one calibration object (index 0) are supported, got {v!r}",
                         field=name)


def _pose_index(v) -> int:
    try:
        k = int(v)
    except (TypeError, ValueError):
        k = -1
    if k < 0 or k != v:
        raise InputError(f"expected a pose index (an integer >= 0), got {v!r}", field="CalibObjPoseIdx")
    return k


# HALCON-style operator functions over a CalibData handle.

def create_calib_data(CalibSetup: str, NumCameras: int = 1, NumCalibObjects: int = 1, *,
                      noise: Noise | None = None) -> CalibData:
    """HALCON ``create_calib_data`` for the four hand-eye setups (one camera, one object)."""
    if CalibSetup not in CALIB_SETUPS:
        raise InputError(f"unsupported CalibSetup {CalibSetup!r}; expected one of {', '.join(CALIB_SETUPS)}",
                         field="CalibSetup")
    if NumCameras != 1 or NumCalibObjects != 1:
        raise InputError(f"one camera and one calibration object are supported, got {NumCameras} and "
                         f"{NumCalibObjects}", field="NumCameras")
    return CalibData(CALIB_SETUPS[CalibSetup], noise or Noise())


def set_calib_data_cam_param(CalibDataID: CalibData, CameraIdx, CameraType, CameraParam) -> None:
    CalibDataID.set_calib_data_cam_param(CameraIdx, CameraType, CameraParam)


def set_calib_data_calib_object(CalibDataID: CalibData, CalibObjIdx, CalibObjDescr) -> None:
    CalibDataID.set_calib_data_calib_object(CalibObjIdx, CalibObjDescr)


def set_calib_data_observ_points(CalibDataID: CalibData, CameraIdx, CalibObjIdx, CalibObjPoseIdx, Row, Column,
                                 Index, Pose=None) -> None:
    CalibDataID.set_calib_data_observ_points(CameraIdx, CalibObjIdx, CalibObjPoseIdx, Row, Column, Index, Pose)


def set_calib_data_observ_pose(CalibDataID: CalibData, CameraIdx, CalibObjIdx, CalibObjPoseIdx,
                               ObjInCameraPose) -> None:
    CalibDataID.set_calib_data_observ_pose(CameraIdx, CalibObjIdx, CalibObjPoseIdx, ObjInCameraPose)


def set_calib_data(CalibDataID: CalibData, ItemType, ItemIdx, DataName, DataValue) -> None:
    CalibDataID.set_calib_data(ItemType, ItemIdx, DataName, DataValue)


def calibrate_hand_eye(CalibDataID: CalibData) -> list[float]:
    return CalibDataID.calibrate_hand_eye()


def get_calib_data(CalibDataID: CalibData, ItemType, ItemIdx, DataName):
    return CalibDataID.get_calib_data(ItemType, ItemIdx, DataName)
