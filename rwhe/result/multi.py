"""The several-camera result (:func:`rwhe.estimation.multi.solve_multi`): every camera's and
board's pose, their joint covariance, the camera-to-camera poses with theirs, and its file form
(``rwhe-result/1`` with ``formulation: multi_camera``, DESIGN.md "Several cameras and boards")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwhe.result.base import (
    TANGENT,
    CaptureResult,
    NoiseEstimate,
    Outlier,
    ResultBase,
    covariance_from_file,
    inputs_from_file,
    noise_to_dict,
)

__all__ = ["Relative", "MultiResult", "camera_cross_validation", "multi_result_from_dict", "FORMULATION"]

FORMULATION = "multi_camera"


@dataclass(frozen=True, eq=False)
class Relative:
    """``T_<a>_<b>`` between two cameras on one frame and its 6x6 covariance (the tangent of
    ``T_a_b``, rotation first), None where the joint covariance is."""

    a: str
    b: str
    pose: np.ndarray
    covariance: np.ndarray | None

    @property
    def name(self) -> str:
        return f"T_{self.a}_{self.b}"

    def summary(self, *, baseline: bool = True) -> str:
        """One line: the translation in mm (and the baseline), the sigmas' norms in deg and mm."""
        t = 1e3 * np.asarray(self.pose)[:3, 3]
        line = f"{self.name}: t = [{t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}] mm"
        if baseline:
            line += f" (baseline {np.linalg.norm(t):.2f} mm)"
        if self.covariance is not None:
            s = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
            line += (f"  sigma rot {math.degrees(float(np.linalg.norm(s[:3]))):.4f} deg, "
                     f"trans {1e3 * float(np.linalg.norm(s[3:])):.3f} mm")
        return line

    def to_dict(self) -> dict:
        d = {"cameras": [self.a, self.b], "pose": np.asarray(self.pose).tolist()}
        if self.covariance is not None:
            d["covariance"] = np.asarray(self.covariance).tolist()
        return d


@dataclass(frozen=True, eq=False)
class MultiResult(ResultBase):
    """A calibration of several cameras and boards.

    ``poses``: ``{T_<parent>_<name>: 4x4}``, cameras then boards (``covariance_order``);
    ``covariance``: their joint marginal (6 per pose, :data:`rwhe.result.TANGENT`), None where
    the information is singular; ``relative``: camera-to-camera poses; ``cameras``: ``{name:
    (on, Camera)}``; ``held``: the poses held at their start (free gauges, named in a warning);
    ``reprojection_rms_px``: over every corner, and per camera in ``per_camera_rms_px``;
    ``intrinsics_refined``: the cameras' intrinsics are the refined ones, with their 9 sigmas
    ``[fx fy cx cy (px) k1 k2 p1 p2 k3]`` per camera in ``intrinsics_sigma``; ``fixed``: the
    held components (``T_tool_left.tz``); ``outliers``: the captures named outliers
    (:class:`rwhe.result.Outlier`, dropped or flagged); ``noise_estimated``: the sigmas estimated
    from the residuals (:class:`rwhe.result.NoiseEstimate`), where asked.
    """

    poses: dict
    covariance: np.ndarray | None
    relative: tuple[Relative, ...]
    cameras: dict
    boards: dict
    captures: tuple[CaptureResult, ...]
    iterations: tuple[float, ...]
    reprojection_rms_px: float | None
    per_camera_rms_px: dict
    start_methods: dict
    held: tuple[str, ...] = ()
    fixed: tuple[str, ...] = ()
    outliers: tuple = ()
    noise_estimated: NoiseEstimate | None = None
    intrinsics_refined: bool = False
    intrinsics_sigma: dict | None = None
    diagnosis: object | None = None
    warnings: tuple[str, ...] = ()
    source: str | None = None
    method: str = "stochastic"
    options: dict | None = None
    noise: object | None = None
    start_poses: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def covariance_order(self) -> tuple[str, ...]:
        return tuple(self.poses)

    @property
    def degenerate(self) -> bool:
        return bool(self.diagnosis is not None and self.diagnosis.degenerate)

    def sigmas(self) -> dict[str, np.ndarray]:
        """``{pose name: 6 sigmas [rx ry rz (rad), tx ty tz (m)]}`` in each pose's own tangent."""
        if self.covariance is None:
            return {}
        s = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        return {n: s[6 * k:6 * k + 6] for k, n in enumerate(self.poses)}

    def block(self, name: str) -> np.ndarray | None:
        """The 6x6 covariance of one pose."""
        if self.covariance is None:
            return None
        k = list(self.poses).index(name)
        return self.covariance[6 * k:6 * k + 6, 6 * k:6 * k + 6]

    def board_for(self, camera: str, board: str | None = None) -> str:
        """``board``, checked to be a board of this result on the other frame than ``camera``; by
        default the first such board.  InputError (field ``--camera-name`` / ``--board-name``)
        naming the cameras or boards there are."""
        from rwhe.errors import InputError

        if camera not in self.cameras:
            raise InputError(f"unknown camera {camera!r}; the result's cameras are {', '.join(self.cameras)}",
                             file=self.source, field="--camera-name")
        on = self.cameras[camera][0]
        other = [b for b, b_on in self.boards.items() if b_on != on]
        if board is None:
            if not other:
                raise InputError(f"camera {camera} rides on the {on} and no board of the result is on the other "
                                 "frame: no robot chain relates them", file=self.source, field="--camera-name")
            return other[0]
        if board not in other:
            raise InputError(f"board {board!r} is not a board on the other frame than camera {camera} (on the "
                             f"{on}); expected one of {', '.join(other) or 'none'}", file=self.source,
                             field="--board-name")
        return board

    def pair_result(self, camera: str, board: str | None = None):
        """The single-camera :class:`rwhe.result.Result` of one camera and one board on the other
        frame (:meth:`board_for`): eye-in-hand for a camera on the tool, eye-to-hand for one on the
        base; X and Z this result's poses, their 12x12 joint block of the covariance, the camera's
        intrinsics as ``camera_refined`` (so that predictions and located objects use them), the
        noise and options of this solve, the captures (corrected tool poses; their RMS over every
        camera).  Its pose-chain errors are not computed (NaN); ``extra`` names the camera and board,
        and holds this camera's held-out figures where the result has a cross-validation
        (:func:`camera_cross_validation`).
        What ``rwhe predict``, ``locate-object``, ``export`` and ``convert`` use per camera."""
        from rwhe.result.base import Errors
        from rwhe.result.calibration import Result
        from rwhe.setups import Setup

        board = self.board_for(camera, board)
        on, cam = self.cameras[camera]
        xn, zn = f"T_{on}_{camera}", f"T_{self.boards[board]}_{board}"
        cov = None
        if self.covariance is not None:
            names = list(self.poses)
            idx = np.r_[6 * names.index(xn):6 * names.index(xn) + 6, 6 * names.index(zn):6 * names.index(zn) + 6]
            cov = self.covariance[np.ix_(idx, idx)]
        nan = float("nan")
        extra = {"multi_camera": {"camera": camera, "board": board}}
        if self.extra.get("cross_validation"):
            extra["cross_validation"] = camera_cross_validation(self.extra["cross_validation"], camera)
        return Result(setup=Setup.EYE_IN_HAND if on == "tool" else Setup.EYE_TO_HAND, method=self.method,
                      X=np.asarray(self.poses[xn]), Z=np.asarray(self.poses[zn]), covariance=cov,
                      errors=Errors(nan, nan, nan, nan, self.per_camera_rms_px.get(camera)), captures=self.captures,
                      iterations=self.iterations, init_method=str(self.start_methods.get(xn, "")),
                      camera_refined=cam, noise=self.noise, noise_estimated=self.noise_estimated,
                      options=self.options, source=self.source,
                      extra=extra)

    def to_dict(self) -> dict:
        d = {"format": "rwhe-result/1", "formulation": FORMULATION, "method": self.method,
             "cameras": [{"name": n, "on": on, "K": cam.K.tolist(), "dist": cam.dist.tolist(),
                          **({"image_size": list(cam.image_size)} if cam.image_size else {})}
                         for n, (on, cam) in self.cameras.items()],
             "boards": [{"name": n, "on": on} for n, on in self.boards.items()],
             "poses": {k: np.asarray(v).tolist() for k, v in self.poses.items()},
             "start_methods": dict(self.start_methods), "held": list(self.held),
             "intrinsics_refined": self.intrinsics_refined}
        if self.fixed:
            d["fixed"] = list(self.fixed)
        d["outliers"] = [o.to_dict() for o in self.outliers]
        if self.noise_estimated is not None:
            d["noise_estimated"] = dict(self.noise_estimated)
        if self.intrinsics_sigma is not None:
            d["intrinsics_sigma"] = {k: np.asarray(v).tolist() for k, v in self.intrinsics_sigma.items()}
        if self.covariance is not None:
            d["covariance"] = {"order": list(self.covariance_order), "tangent": TANGENT,
                               "matrix": self.covariance.tolist()}
        d["relative"] = {r.name: r.to_dict() for r in self.relative}
        d["errors"] = {"reprojection_rms_px": self.reprojection_rms_px,
                       "per_camera_rms_px": dict(self.per_camera_rms_px)}
        d["captures"] = [{"name": c.name, "reprojection_rms_px": c.reprojection_rms_px,
                          "T_base_tool_corrected": np.asarray(c.T_base_tool_corrected).tolist(),
                          **({"outlier": True, "outlier_reason": str(c.outlier_reason)} if c.outlier else {})}
                         for c in self.captures]
        if self.diagnosis is not None:
            d["diagnosis"] = self.diagnosis.to_dict()
            d["degenerate"] = self.degenerate
        if self.noise is not None:
            d["noise"] = noise_to_dict(self.noise)
        if self.options is not None:
            d["options"] = self.options
        return self.with_common_fields(d)

    def format(self) -> str:
        """The report ``rwhe calibrate`` prints: every pose with its sigmas (mm, deg), the
        camera-to-camera poses, the reprojection RMS per camera."""
        sig = self.sigmas()
        lines = [f"method: {self.method} ({len(self.cameras)} cameras, {len(self.boards)} boards, "
                 f"{len(self.captures)} captures)"]
        for n, T in self.poses.items():
            t = 1e3 * np.asarray(T)[:3, 3]
            line = f"{n}: t = [{t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}] mm"
            if n in sig:
                s = sig[n]
                line += (f"  sigma rot {math.degrees(float(np.linalg.norm(s[:3]))):.4f} deg, "
                         f"trans {1e3 * float(np.linalg.norm(s[3:])):.3f} mm")
            lines.append(line + ("  (held)" if n in self.held else ""))
        lines += [r.summary() for r in self.relative]
        if self.reprojection_rms_px is not None:
            per = ", ".join(f"{n} {v:.3f}" for n, v in self.per_camera_rms_px.items() if v is not None)
            lines.append(f"reprojection RMS: {self.reprojection_rms_px:.3f} px ({per})")
        est = self.noise_estimated
        if est:
            parts = [f"robot {est['robot_rotation_deg']:.4g} deg / {1e3 * est['robot_translation_m']:.4g} mm"]
            if "pixel_px" in est:
                parts.append(f"pixel {est['pixel_px']:.3g} px")
            if "board_rotation_deg" in est:
                parts.append(f"board pose {est['board_rotation_deg']:.4g} deg / "
                             f"{1e3 * est['board_translation_m']:.4g} mm")
            lines.append(f"noise estimated: {', '.join(parts)} ({est['rounds']} rounds)")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def camera_cross_validation(cv: dict, camera: str) -> dict:
    """One camera's part of a several-camera ``cross_validation`` entry
    (:func:`rwhe.estimation.multi_validation.multi_cross_validation_summary`), in the single-camera
    entry's form (what ``rwhe export`` writes into each camera's sidecar)."""
    out = {"k": cv["k"], "seed": cv["seed"], "excluded": list(cv.get("excluded", ())), "camera": camera}
    for kind in ("random", "blocked"):
        s = cv[kind]
        out[kind] = {"folds": kind, "k": cv["k"], **s["per_camera"][camera], "failed_folds": s["failed_folds"],
                     "failed": s.get("failed", [])}
    return out


def multi_result_from_dict(d: dict, *, source: str | None = None) -> MultiResult:
    """The :class:`MultiResult` a file's dict holds (its poses, covariance, relative poses,
    cameras and errors, the cross-validation and split check in ``extra`` where it has them; the
    diagnosis stays in the file)."""
    from rwhe.poses import check_transform
    from rwhe.problem import Camera

    poses = {k: check_transform(v, field=f"poses.{k}", file=source) for k, v in d["poses"].items()}
    cov = covariance_from_file(d, 6 * len(poses), source=source)
    rel = []
    for r in d.get("relative", {}).values():
        a, b = r["cameras"]
        c = r.get("covariance")
        rel.append(Relative(a, b, np.asarray(r["pose"], float), None if c is None else np.asarray(c, float)))
    cams = {c["name"]: (c["on"], Camera(np.asarray(c["K"], float), np.asarray(c["dist"], float),
                                        tuple(c["image_size"]) if c.get("image_size") else None))
            for c in d["cameras"]}
    caps = tuple(CaptureResult(name=c["name"], T_base_tool_corrected=np.asarray(c["T_base_tool_corrected"], float),
                               reprojection_rms_px=c.get("reprojection_rms_px"), outlier=bool(c.get("outlier", False)),
                               outlier_reason=c.get("outlier_reason")) for c in d.get("captures", ()))
    outliers = tuple(Outlier(o["name"], o["reason"], dropped=bool(o.get("dropped", False)),
                             codes=tuple(o.get("codes", ()))) for o in d.get("outliers", ()))
    inputs = inputs_from_file(d, source=source)
    return MultiResult(poses=poses, covariance=cov, relative=tuple(rel), cameras=cams,
                       boards={b["name"]: b["on"] for b in d["boards"]}, captures=caps,
                       iterations=tuple(float(i["error"]) for i in d.get("iterations", ())),
                       reprojection_rms_px=d.get("errors", {}).get("reprojection_rms_px"),
                       per_camera_rms_px=dict(d.get("errors", {}).get("per_camera_rms_px", {})),
                       start_methods=dict(d.get("start_methods", {})), held=tuple(d.get("held", ())),
                       fixed=tuple(d.get("fixed", ())), outliers=outliers,
                       noise_estimated=NoiseEstimate.from_dict(d.get("noise_estimated"), source=source),
                       intrinsics_refined=bool(d.get("intrinsics_refined", False)),
                       intrinsics_sigma={k: np.asarray(v, float) for k, v in d["intrinsics_sigma"].items()}
                       if isinstance(d.get("intrinsics_sigma"), dict) else None,
                       source=d.get("source", source), method=d.get("method", "stochastic"),
                       extra={k: d[k] for k in ("cross_validation", "split_check") if k in d}, **inputs)
