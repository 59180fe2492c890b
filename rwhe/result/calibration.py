"""The fixed-target calibration result (X and Z, their 12x12 covariance) and its file form,
``rwhe-result/1`` (units and tangent: :mod:`rwhe.result`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rwhe.result.base import (
    COMPONENTS,
    TANGENT,
    CaptureResult,
    Errors,
    NoiseEstimate,
    Outlier,
    ResultBase,
    covariance_from_file,
    inputs_from_file,
    noise_to_dict,
)
from rwhe.setups import Setup


@dataclass(frozen=True, eq=False)
class Result(ResultBase):
    """A solved calibration.

    ``X`` is the camera's pose (``T_tool_camera`` or ``T_base_camera``), ``Z``
    the board's (``T_base_board`` or ``T_tool_board``); ``poses`` gives them by
    name.  ``errors`` use the reported tool poses, ``errors_corrected`` the
    estimated ones (stochastic only).
    """

    setup: Setup
    method: str
    X: np.ndarray
    Z: np.ndarray
    covariance: np.ndarray | None
    errors: Errors
    captures: tuple[CaptureResult, ...]
    iterations: tuple[float, ...]
    init_method: str
    errors_corrected: Errors | None = None
    camera_refined: object | None = None          # rwhe.Camera when intrinsics were estimated
    intrinsics_sigma: np.ndarray | None = None     # [fx, fy, cx, cy, k1, k2, p1, p2, k3]
    warnings: tuple[str, ...] = ()                 # each a rwhe.result.Note (code, capture, text)
    noise_estimated: NoiseEstimate | None = None   # sigmas estimated from the residuals
    fixed: tuple[str, ...] = ()                    # held components, e.g. "T_base_board.tz"
    outliers: tuple[Outlier, ...] = ()             # (capture name, reason) each; dropped ones say so
    diagnosis: object | None = None                # rwhe.estimation.degeneracy.Diagnosis
    noise: object | None = None                    # rwhe.Noise the final solve used (after any estimation)
    options: dict | None = None                    # the SolveOptions, as written to the file
    source: str | None = None                      # the dataset file solved
    start_poses: dict | None = None                # the start values by name (4x4), where the solve began
    extra: dict = field(default_factory=dict)
    kinematics: object | None = None               # rwhe.result.kinematics.KinematicsResult (calibrate_kinematics)

    @property
    def poses(self) -> dict[str, np.ndarray]:
        return {self.setup.camera_name: self.X, self.setup.board_name: self.Z}

    @property
    def covariance_order(self) -> tuple[str, str]:
        return self.setup.unknown_names

    @property
    def degenerate(self) -> bool:
        return bool(self.diagnosis is not None and self.diagnosis.degenerate)

    def sigmas(self, frame: str = "own") -> dict[str, np.ndarray]:
        """Standard deviations per unknown, [rx, ry, rz (rad), tx, ty, tz (m)].

        ``frame="own"``: the covariance's own axes (GTSAM tangent: translation
        in the pose's child frame).  ``frame="parent"``: translation along the
        parent frame's axes, as the pose's translation vector reads (the frame
        in which SCARA's gauge and ``fix`` hold ``tx ty tz``); rotation as own.
        """
        if self.covariance is None:
            return {}
        out = {}
        for name, T, o in ((self.setup.camera_name, self.X, 0), (self.setup.board_name, self.Z, 6)):
            C = self.covariance[o:o + 6, o:o + 6]
            s = np.sqrt(np.clip(np.diag(C), 0, None))
            if frame == "parent":
                R = T[:3, :3]
                s[3:] = np.sqrt(np.clip(np.diag(R @ C[3:, 3:] @ R.T), 0, None))
            out[name] = s
        return out

    def _sigma_dict(self, frame: str) -> dict:
        out = {}
        for name, s in self.sigmas(frame).items():
            out[name] = {c: (None if f"{name}.{c}" in self.fixed and (frame == "parent" or c[0] == "r")
                             else float(v)) for c, v in zip(COMPONENTS, s)}
        return out

    def to_dict(self) -> dict:
        d = {
            "format": "rwhe-result/1",
            "setup": self.setup.value,
            "method": self.method,
            "init_method": self.init_method,
            "poses": {k: v.tolist() for k, v in self.poses.items()},
        }
        if self.covariance is not None:
            d["covariance"] = {"order": list(self.covariance_order), "tangent": TANGENT,
                               "matrix": self.covariance.tolist()}
            d["sigmas"] = self._sigma_dict("own")
            d["sigmas_parent_frame"] = self._sigma_dict("parent")
        if self.fixed:
            d["fixed"] = list(self.fixed)
        d["outliers"] = [(o if isinstance(o, Outlier) else Outlier(*o)).to_dict() for o in self.outliers]
        if self.diagnosis is not None:
            d["diagnosis"] = self.diagnosis.to_dict()
            d["degenerate"] = self.degenerate
        d["errors"] = self.errors.to_dict()
        if self.errors_corrected is not None:
            d["errors_corrected_tool"] = self.errors_corrected.to_dict()
        if self.camera_refined is not None:
            cam = self.camera_refined
            d["camera"] = {"K": cam.K.tolist(), "dist": cam.dist.tolist(),
                           "image_size": list(cam.image_size) if cam.image_size else None}
            if self.intrinsics_sigma is not None:
                d["camera"]["sigma"] = dict(zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
                                                self.intrinsics_sigma.tolist()))
        if self.noise_estimated is not None:
            d["noise_estimated"] = dict(self.noise_estimated)
        if self.noise is not None:
            d["noise"] = noise_to_dict(self.noise)
        if self.kinematics is not None:
            d["kinematics"] = self.kinematics.to_dict(self.covariance_order)
        if self.options is not None:
            d["options"] = dict(self.options)
        d["captures"] = [{
            "name": c.name,
            "reprojection_rms_px": c.reprojection_rms_px,
            "translation_error": c.translation_error,
            "rotation_error_deg": c.rotation_error_deg,
            "outlier": c.outlier,
            **({"outlier_reason": c.outlier_reason} if c.outlier_reason else {}),
            "T_base_tool_corrected": c.T_base_tool_corrected.tolist(),
        } for c in self.captures]
        return self.with_common_fields(d)


def result_from_dict(d: dict, *, source: str | None = None) -> Result:
    """A Result from its ``rwhe-result/1`` dict (as :func:`read_result` returns it).

    Raises InputError naming the field for a file that is not a result.
    """
    from rwhe.errors import InputError
    from rwhe.poses import check_transform
    from rwhe.problem import Camera

    if not isinstance(d, dict) or d.get("format") != "rwhe-result/1":
        raise InputError("not an rwhe-result/1 file (format key missing or different)", file=source, field="format")
    try:
        setup = Setup.parse(d["setup"])
        poses = d["poses"]
        X = check_transform(poses[setup.camera_name], field=f"poses.{setup.camera_name}", file=source)
        Z = check_transform(poses[setup.board_name], field=f"poses.{setup.board_name}", file=source)
        cov = covariance_from_file(d, 12, source=source)
        e = d["errors"]
        errors = Errors.from_dict(e)
        caps = tuple(CaptureResult(name=str(c["name"]), T_base_tool_corrected=np.asarray(c["T_base_tool_corrected"]),
                                   reprojection_rms_px=c.get("reprojection_rms_px"),
                                   translation_error=c.get("translation_error", 0.0),
                                   rotation_error_deg=c.get("rotation_error_deg", 0.0),
                                   outlier=bool(c.get("outlier", False)), outlier_reason=c.get("outlier_reason"))
                     for c in d.get("captures", []))
        inputs = inputs_from_file(d, source=source)
        outliers = tuple(Outlier(o["name"], o["reason"], dropped=bool(o.get("dropped", str(o["reason"]).startswith(
            "dropped"))), codes=tuple(o.get("codes", ()))) for o in d.get("outliers", []))
        noise_estimated = NoiseEstimate.from_dict(d.get("noise_estimated"), source=source)
        kinematics = None
        if d.get("kinematics") is not None:
            from rwhe.result.kinematics import KinematicsResult
            kinematics = KinematicsResult.from_dict(d["kinematics"], source=source)
        cam = None
        if "camera" in d:
            c = d["camera"]
            cam = Camera(K=np.asarray(c["K"]), dist=np.asarray(c["dist"]),
                         image_size=tuple(c["image_size"]) if c.get("image_size") else None)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"malformed result file ({type(exc).__name__}: {exc})", file=source) from None
    return Result(setup=setup, method=str(d.get("method", "")), X=X, Z=Z, covariance=cov, errors=errors,
                  captures=caps, iterations=tuple(float(i["error"]) for i in d.get("iterations", [])),
                  init_method=str(d.get("init_method", "")), camera_refined=cam,
                  fixed=tuple(d.get("fixed", ())),
                  outliers=outliers, source=source, noise_estimated=noise_estimated, kinematics=kinematics,
                  **inputs)
