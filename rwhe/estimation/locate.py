"""Use a calibration: locate an object in the robot base, with its uncertainty.

The pose-estimation use of hand-eye calibration: the camera sees an object
(a checkerboard, a part with known points), and the robot must reach it.

- eye-in-hand: ``T_base_object = T_base_tool @ T_tool_camera @ T_camera_object``;
- eye-to-hand: ``T_base_object = T_base_camera @ T_camera_object`` (no robot pose enters).

Uncertainty, first order, GTSAM Pose3 tangent at ``T_base_object``
(``[rx, ry, rz (rad), tx, ty, tz (m)]``, translation in the object frame),
from three independent sources, each a right perturbation ``T <- T @ Exp(xi)``:

- the calibration: the X block (rows/columns 0..5, the camera pose) of the
  result's joint 12x12 covariance.  Z (``T_base_board`` / ``T_tool_board``,
  the calibration board) enters neither chain, so neither Z's block nor its
  correlation with X matters here; a motion-pair result carries X's 6x6 only;
- the robot reading ``T_base_tool`` (eye-in-hand only), ``robot_cov`` (6x6);
- the observation ``T_camera_object``: given with ``object_cov``, or from
  corners by PnP with the covariance ``inv(J^T J)`` of the whitened
  reprojection residual at the PnP pose (as :func:`rwhe.estimation.batch.observed_board_poses`).

``cov = J_B S_B J_B^T + J_X S_X J_X^T + S_C`` with ``J_B = Ad(inv(X C))`` and
``J_X = Ad(inv(C))`` (GTSAM's adjoint, [w, v] order).  The camera
intrinsics are taken as exact.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from rwhe.errors import InputError
from rwhe.geometry import adjoint, skew
from rwhe.problem import Board, Camera, Corners, Noise
from rwhe.setups import invert


def observe_object(corners: Corners, board: Board, camera: Camera, pixel_px: float = 0.5
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``T_camera_object`` (4, 4) by PnP and its covariance (6, 6), right tangent [w, v].

    ``pixel_px``: sigma of each corner coordinate.  The covariance is
    ``inv(J^T J)`` of the reprojection residual whitened by ``pixel_px``.
    """
    from rwhe.factors.reprojection import reprojection_residual
    from rwhe.vision.detection import solve_pnp

    if len(corners) < 4:
        raise InputError(f"only {len(corners)} corners; at least 4 are needed", field="corners")
    pts = board.lookup(corners.ids)
    T = solve_pnp(corners, board, camera)
    _, (J,), _ = reprojection_residual([T], [1], pts, corners.uv, camera.intrinsics_vector(), pixel_px,
                                       jacobians=True)
    return T, np.linalg.inv(J.T @ J)


class Calibration:
    """A solved calibration, ready to locate objects.

    ``result``: an :class:`rwhe.Result` (or a motion-pair result) with a
    covariance; ``camera``: the intrinsics for images (default: the result's
    refined camera, if any).  ``Calibration.load(path)`` reads a result file.
    """

    def __init__(self, result, *, camera: Camera | None = None):
        if result.covariance is None:
            raise InputError("the result has no covariance (a degenerate or covariance-free solve): "
                             "nothing to propagate", file=result.source, field="covariance")
        cov = np.asarray(result.covariance, float)
        if cov.shape not in ((6, 6), (12, 12)):
            raise InputError(f"expected a 6x6 or 12x12 covariance, got {cov.shape}", file=result.source,
                             field="covariance")
        self.result = result
        self.setup = result.setup
        self.X = np.asarray(result.X, float)
        self.X_cov = cov[:6, :6]                     # the camera pose's block; Z does not enter
        self.camera = camera or getattr(result, "camera_refined", None)
        if self.setup.scara and "scara_z_correction" not in getattr(result, "extra", {}):
            warnings.warn(f"SCARA result without a z correction: {self.setup.camera_name} absorbs the "
                          "unobservable z, so located heights are off by it; run rwhe scara-z first",
                          stacklevel=2)

    @classmethod
    def load(cls, path, *, camera: Camera | None = None) -> "Calibration":
        """From an ``rwhe-result/1`` file (either formulation)."""
        from rwhe.result import load_result

        return cls(load_result(path), camera=camera)

    @property
    def robot_cov_default(self) -> np.ndarray:
        """diag of [rx ry rz (rad), tx ty tz (m)]: the robot noise the result's solve used
        (:func:`rwhe.estimation.validation.robot_sigmas`), else (an old file that records none) rwhe's defaults."""
        from rwhe.estimation.validation import robot_sigmas

        try:
            s = robot_sigmas(self.result)
        except ValueError:
            s = Noise().robot_sigmas()
        return np.diag(s ** 2)

    def predict(self, tool_pose=None, *, joints=None, kinematics=None, joint_unit: str = "rad",
                noise: Noise | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The board pose the calibration predicts at a robot pose: ``T_camera_board`` (4, 4, metres)
        and its covariance (6, 6, right tangent of ``T_camera_board``, [w rad, v m]).

        ``tool_pose``: the controller's ``T_base_tool`` (4, 4) or several (n, 4, 4); or ``joints``
        (dof,) or (n, dof) through ``kinematics`` (a model name such as ``"UR5e"`` or a
        :class:`rwhe.robot.kinematics.Kinematics`; revolute joints in ``joint_unit``).  The robot noise is
        the one the result's solve used; ``noise`` overrides it (and is needed for a result file that
        records none).  The same prediction as ``rwhe predict`` (:func:`rwhe.estimation.validation.predict`).
        A result that calibrated the kinematics (``result.kinematics``) predicts from ``joints`` alone,
        through its calibrated chain, with the parameters' covariance carried into the prediction
        (``kinematics`` is then not needed, and a different one is refused); one that recovered its readings
        from tool poses (a Universal Robots model, :mod:`rwhe.robot.ik`) predicts ``tool_pose`` through its
        readings on the result's branch.
        """
        from rwhe.estimation.validation import predict

        if (tool_pose is None) == (joints is None):
            raise InputError("give exactly one of tool_pose and joints", field="tool_pose")
        if np.shape(self.result.covariance) != (12, 12):
            raise InputError("the result has no board pose (a motion-pair result): nothing to predict "
                             "T_camera_board with", file=self.result.source, field="covariance")
        kin = getattr(self.result, "kinematics", None)
        if kin is not None:
            return self._predict_calibrated(kin, joints, kinematics, joint_unit, tool_pose)
        if joints is not None:
            if kinematics is None:
                raise InputError("joints need kinematics (a model name such as 'UR5e', or a Kinematics)",
                                 field="kinematics")
            from rwhe.robot.kinematics import forward
            B = forward(kinematics, joints, joint_unit)
        else:
            B = np.asarray(tool_pose, float)
        try:
            p = predict(self.result, B, self.camera, noise=noise)
        except ValueError as e:
            raise InputError(str(e), field="joints" if joints is not None else "tool_pose") from None
        if B.ndim == 2:
            return p.T_camera_board[0], p.covariance[0]
        return p.T_camera_board, p.covariance

    def _predict_calibrated(self, kin, joints, kinematics, joint_unit: str, tool_pose=None):
        """:meth:`predict` of a result with calibrated kinematics (``kin``)."""
        from rwhe.estimation.validation import predict
        from rwhe.robot.kinematics import JOINT_UNITS

        if joints is None:              # from tool poses where the result recovered its readings from them
            joints, joint_unit = self._recovered(tool_pose), "rad"
        if kinematics is not None:
            raise InputError("the result carries its calibrated kinematics: give joints without kinematics",
                             field="kinematics")
        if joint_unit not in JOINT_UNITS:
            raise InputError(f"unknown joint unit {joint_unit!r}; expected rad or deg", field="joint_unit")
        q = np.array(joints, float)
        if q.shape[-1:] != (kin.nominal.dof,):
            raise InputError(f"expected {kin.nominal.dof} joint values, got shape {q.shape}", field="joints")
        revolute = np.array([j.type == "revolute" for j in kin.nominal.joints])
        q[..., revolute] *= JOINT_UNITS[joint_unit]
        p = predict(self.result, None, self.camera, joints=q.reshape(-1, kin.nominal.dof))
        if q.ndim == 1:
            return p.T_camera_board[0], p.covariance[0]
        return p.T_camera_board, p.covariance

    def _recovered(self, tool_pose) -> np.ndarray:
        """The joint readings (SI) of ``tool_pose`` (4, 4) or (n, 4, 4) on the branch the result recovered
        its own from (:func:`rwhe.estimation.validation.recovered_readings`); InputError where it did not, or
        where no readings on that branch give a pose."""
        from rwhe.estimation.validation import recovered_readings, unreached

        B = np.asarray(tool_pose, float)
        Q = recovered_readings(self.result, B)
        if Q is None:
            raise InputError("the result calibrated the robot's kinematics: give joints, not tool poses",
                             file=self.result.source, field="joints")
        miss = unreached(self.result, Q)
        if miss:
            raise InputError(f"no joint readings on the result's branch ({miss[1]}) give this tool pose"
                             + (f" (pose {miss[0]})" if B.ndim == 3 else ""), field="tool_pose")
        return Q[0] if B.ndim == 2 else Q

    def _locate_from_joints(self, joints, T_co, S_obs, J_B, J_X):
        """:meth:`locate` from joint readings through the calibrated kinematics."""
        from rwhe.estimation.kinematic import residual_covariances

        kin = getattr(self.result, "kinematics", None)
        if kin is None or not self.setup.moving_camera:
            raise InputError("joints locate an object only eye-in-hand, with a result that calibrated the robot's "
                             "kinematics", file=self.result.source, field="joints")
        q = np.asarray(joints, float).reshape(-1)
        if q.shape != (kin.nominal.dof,):
            raise InputError(f"expected {kin.nominal.dof} joint values, got {q.size}", field="joints")
        B, J_p, _ = kin.nominal.forward(q, kin.params, jacobians=True)
        J_B = adjoint(invert(self.X @ T_co))
        C = kin.covariance_xzp
        idx = np.r_[0:6, 12:len(C)]
        J = np.hstack([J_X, J_B @ J_p[:, kin.free]])
        cov = J @ C[np.ix_(idx, idx)] @ J.T + J_B @ residual_covariances(kin.nominal, q, kin, kin.params) @ J_B.T
        cov = cov + S_obs
        return B @ self.X @ T_co, 0.5 * (cov + cov.T)

    def jacobians(self, T_camera_object: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """``d T_base_object / d [robot, X, observation]`` (each 6x6, right tangents; robot None eye-to-hand)."""
        J_X = adjoint(invert(T_camera_object))
        J_B = adjoint(invert(self.X @ T_camera_object)) if self.setup.moving_camera else None
        return J_B, J_X, np.eye(6)

    def locate(self, T_base_tool: np.ndarray | None = None, *, T_camera_object: np.ndarray | None = None,
               object_cov: np.ndarray | None = None, corners: Corners | None = None, board: Board | None = None,
               camera: Camera | None = None, robot_cov: np.ndarray | None = None, pixel_px: float = 0.5,
               joints=None) -> tuple[np.ndarray, np.ndarray]:
        """``T_base_object`` (4, 4, metres) and its covariance (6, 6), see the module docstring.

        ``T_base_tool``: the robot's reading when the image was taken
        (eye-in-hand; ignored eye-to-hand).  The object: ``T_camera_object``
        (4, 4, metres) with ``object_cov`` (6, 6, [w, v], None = exact), or
        ``corners`` of ``board`` in an image from ``camera`` (default the
        calibration's), corner sigma ``pixel_px``.  ``robot_cov`` (6, 6,
        [w, v]; default :attr:`robot_cov_default`).  ``joints`` (dof,, SI) in place of
        ``T_base_tool`` where the result calibrated the kinematics (eye-in-hand): the tool pose is
        their forward kinematics through the calibrated chain, and the covariance carries the
        kinematic parameters' (with their correlation with X) and the readings' noise.
        """
        from rwhe.poses import check_transform

        if (T_camera_object is None) == (corners is None):
            raise InputError("give exactly one of T_camera_object and corners", field="T_camera_object")
        if corners is not None:
            camera = camera or self.camera
            if camera is None or board is None:
                raise InputError("corners need a board and camera intrinsics", field="camera" if board else "board")
            T_co, S_c = observe_object(corners, board, camera, pixel_px)
        else:
            T_co = check_transform(T_camera_object, field="T_camera_object")
            S_c = np.zeros((6, 6)) if object_cov is None else _cov6(object_cov, "object_cov")
        J_B, J_X, J_C = self.jacobians(T_co)
        cov = J_X @ self.X_cov @ J_X.T + J_C @ S_c @ J_C.T
        if joints is None and T_base_tool is not None and self.setup.moving_camera and \
                getattr(self.result, "kinematics", None) is not None and \
                ((getattr(self.result, "extra", None) or {}).get("robot_errors") or {}).get("joints_from_tool_poses"):
            joints = self._recovered(T_base_tool)       # the result predicts tool poses through their readings
        if joints is not None:
            return self._locate_from_joints(joints, T_co, cov - J_X @ self.X_cov @ J_X.T, J_B, J_X)
        if self.setup.moving_camera:
            if T_base_tool is None:
                raise InputError("eye-in-hand: the robot's tool pose at the image is needed", field="T_base_tool")
            B = check_transform(T_base_tool, field="T_base_tool")
            S_b = self.robot_cov_default if robot_cov is None else _cov6(robot_cov, "robot_cov")
            cov = cov + J_B @ S_b @ J_B.T
            T = B @ self.X @ T_co
        else:
            T = self.X @ T_co
        return T, 0.5 * (cov + cov.T)


def _cov6(C, name: str) -> np.ndarray:
    C = np.asarray(C, float)
    if C.shape != (6, 6) or not np.all(np.isfinite(C)) or np.linalg.eigvalsh(0.5 * (C + C.T))[0] < -1e-15:
        raise InputError(f"must be a finite positive semi-definite 6x6 matrix, got shape {C.shape}", field=name)
    return C


def point_covariance(T_base_object: np.ndarray, cov: np.ndarray, p_object) -> tuple[np.ndarray, np.ndarray]:
    """A point of the object (3,, metres, object frame) in the base and its 3x3 covariance (m^2, base axes)."""
    p = np.asarray(p_object, float).reshape(3)
    R = T_base_object[:3, :3]
    J = np.hstack([-R @ skew(p), R])                    # d(T Exp(xi) p)/d xi
    return T_base_object[:3, :3] @ p + T_base_object[:3, 3], J @ cov @ J.T


# --------------------------------------------------------------------------- a board and a camera given as text

def _spec(text: str, key: str, flag: str) -> tuple[dict, dict | None, str, Path]:
    """A mapping for ``key`` (board / camera) from a file or inline YAML; with its units."""
    from rwhe.io.documents import parse_document, read_document

    p = Path(text).expanduser()
    if p.is_file():
        try:
            doc = read_document(p)
        except InputError as e:
            raise e.located(field=flag) from None
        source, base = str(p), p.resolve().parent
    else:
        try:
            doc = parse_document(text, flag)
        except InputError:
            doc = None
        source, base = flag, Path.cwd()
        if not isinstance(doc, dict):
            raise InputError(f"expected a file or an inline YAML mapping, got {text!r}", field=flag)
    if not isinstance(doc, dict):
        raise InputError("expected a mapping", file=source, field=flag)
    units = doc.get("units")
    if isinstance(doc.get(key), dict):               # a dataset file or a wrapper: take its section
        doc = doc[key]
    else:
        doc = {k: v for k, v in doc.items() if k != "units"}
    return doc, units, source, base


def _board_camera(args) -> tuple[Board | None, Camera | None]:
    from rwhe.datasets.sections import Sections

    out = []
    for key, text in (("board", args.board), ("camera", args.camera)):
        if text is None:
            out.append(None)
            continue
        spec, units, source, base = _spec(text, key, f"--{key}")
        ctx = Sections(source, base)
        ctx.read_units(units)
        out.append(ctx.read_board(spec) if key == "board" else ctx.read_camera(spec))
    return out[0], out[1]


def read_board_camera(board: str | None, camera: str | None) -> tuple[Board | None, Camera | None]:
    """The board and the camera given as text (``rwhe locate-object --board`` / ``--camera``): each a
    file (a dataset file or one with the dataset file's section keys) or an inline YAML mapping, read
    with its ``units:``; None where not given.  InputError naming ``--board`` / ``--camera``."""
    from types import SimpleNamespace
    return _board_camera(SimpleNamespace(board=board, camera=camera))


__all__ = ["Calibration", "observe_object", "point_covariance", "read_board_camera"]
