"""Rerun recording of a several-camera solve (:class:`rwhe.result.multi.MultiResult`), the
several-camera counterpart of :func:`rwhe.viz.recording.record_result`.

One timeline, ``capture``, one step per capture; transforms are our ``T_parent_child``.
Entity layout:

- ``world/base``: the robot base at the identity; ``world/base/tool``: the current capture's
  corrected tool pose; ``world/base/tools/<capture>``: every corrected tool pose (from its step);
- every camera at ``world/base/<camera>`` (on the base) or ``world/base/tool/<camera>`` (on
  the tool), with its axes, its frustum (``<camera>/image``: the pinhole of its intrinsics) and,
  per step, the view's image where the file gave one, the ``detected`` and ``reprojected``
  corners of its views and their ``residuals``;
- every board at ``world/base/<board>`` or ``world/base/tool/<board>`` with its points;
- ``<camera or board>/uncertainty``: the ellipsoid of the pose's position (3 sigma of its
  translation block, own frame, magnified by one round factor for the recording, named in the
  label with the pose's sigmas in deg and mm);
- ``plots/sigma/<pose>/<component>``: the final sigmas (deg, mm; own frame), on the step after
  the last capture; ``plots/camera_rms_px``: the reprojection RMS of each camera, a bar each;
- ``log``: the result's warnings and a line with the camera-to-camera poses and their sigmas.

The blueprint puts the 3D view left and one image view per camera right.
"""

from __future__ import annotations

import math
import os

import numpy as np

from rwhe.factors.chain import evaluate
from rwhe.factors.projection import project
from rwhe.io.atomic import commit, discard, temp_beside
from rwhe.poses import matrix_to_quat
from rwhe.result import COMPONENTS

__all__ = ["entity_of", "record_multi_result", "TIMELINE", "ELLIPSOID_SIZE_M"]

TIMELINE = "capture"
ELLIPSOID_SIZE_M = 0.03


def entity_of(name: str, on: str) -> str:
    """The entity of a camera or board riding on ``on`` (``tool`` or ``base``)."""
    return f"world/base/tool/{name}" if on == "tool" else f"world/base/{name}"


def _blueprint(cameras):
    import rerun.blueprint as rrb

    views = [rrb.Spatial2DView(name=f"{n}", origin=f"{entity_of(n, on)}/image") for n, (on, _) in cameras.items()]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(name="cell", origin="world"),
        rrb.Vertical(*views, rrb.Horizontal(rrb.BarChartView(name="camera RMS (px)", origin="plots/camera_rms_px"),
                                            rrb.TextLogView(name="warnings", origin="log"))),
        column_shares=[3, 2]), collapse_panels=True)


def _scale(result) -> float:
    """One round magnification (1-2-5 steps) bringing the largest 3-sigma ellipsoid to about
    ELLIPSOID_SIZE_M."""
    if result.covariance is None:
        return 1.0
    worst = max(float(np.linalg.eigvalsh(result.block(n)[3:, 3:])[-1]) for n in result.poses)
    e = math.log10(ELLIPSOID_SIZE_M / (3.0 * math.sqrt(max(worst, 1e-18))))
    return max(1.0, min((m * 10.0 ** math.floor(e) for m in (1, 2, 5, 10)), key=lambda f: abs(math.log10(f) - e)))


def record_multi_result(result, dataset, path=None, *, spawn: bool = False) -> None:
    """Write a Rerun recording of ``result`` (solved from ``dataset``, a :class:`rwhe.rig.MultiDataset`)
    to ``path`` (.rrd, written beside it and renamed when complete) and/or stream it to a spawned
    viewer.  Captures the result dropped as outliers are not shown (its warnings name them)."""
    import rerun as rr

    rec = rr.RecordingStream("rwhe")
    sinks = []
    if spawn:
        rec.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    tmp = None if path is None else temp_beside(path)
    if tmp is not None:
        sinks.append(rr.FileSink(tmp))
    try:
        rec.set_sinks(*sinks, default_blueprint=_blueprint(result.cameras))
        _log(rr, rec, result, dataset)
        rec.flush()
        rec.disconnect()
        if tmp is not None:
            commit(tmp, os.fspath(path))
            tmp = None
    finally:
        if tmp is not None:
            try:
                rec.disconnect()
            except Exception:        # pragma: no cover - already disconnected
                pass
            discard(tmp)


def _transform(rr, T):
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


def _log(rr, rec, result, ds) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/base", rr.Transform3D(), rr.TransformAxes3D(0.1), static=True)
    sig = result.sigmas()
    scale = _scale(result)
    for name, (on, cam) in result.cameras.items():
        ent = entity_of(name, on)
        rec.log(ent, _transform(rr, result.poses[f"T_{on}_{name}"]), rr.TransformAxes3D(0.05), static=True)
        w, h = cam.image_size or (int(2 * cam.cx), int(2 * cam.cy))
        rec.log(f"{ent}/image", rr.Pinhole(image_from_camera=cam.K, resolution=[w, h], image_plane_distance=0.08),
                static=True)
    for name, on in result.boards.items():
        ent = entity_of(name, on)
        rec.log(ent, _transform(rr, result.poses[f"T_{on}_{name}"]), rr.TransformAxes3D(0.08), static=True)
        rec.log(f"{ent}/points", rr.Points3D(ds.board(name).board.points, radii=0.002, colors=[230, 180, 40]),
                static=True)
    kept = {c.name: c for c in result.captures}
    caps = [(i, c, kept[c.name]) for i, c in enumerate(ds.captures) if c.name in kept]
    B = {i: cr.T_base_tool_corrected for i, _, cr in caps}
    for step, (i, cap, cr) in enumerate(caps):
        rec.set_time(TIMELINE, sequence=step)
        rec.log("world/base/tool", _transform(rr, B[i]), rr.TransformAxes3D(0.06))
        rec.log(f"world/base/tools/{cap.name}", _transform(rr, B[i]), rr.TransformAxes3D(0.04))
        if cr.outlier:
            rec.log("log", rr.TextLog(f"capture {cap.name}: outlier ({cr.outlier_reason})", level="WARN"))
        for o in cap.observations:
            if o.corners is None:
                continue
            on, cam = result.cameras[o.camera]
            bon = result.boards[o.board]
            img = f"{entity_of(o.camera, on)}/image"
            if o.image is not None and os.path.exists(o.image):
                rec.log(img, rr.EncodedImage(path=o.image))
            s = 0 if on == bon else (-1 if on == "tool" else 1)
            mats = [result.poses[f"T_{on}_{o.camera}"]] + ([B[i]] if s else []) + [result.poses[f"T_{bon}_{o.board}"]]
            T = evaluate(mats, [-1] + ([s] if s else []) + [1])[0]
            pts = ds.board(o.board).board.lookup(o.corners.ids)
            pred = project(pts @ T[:3, :3].T + T[:3, 3], cam.intrinsics_vector())
            rec.log(f"{img}/detected", rr.Points2D(o.corners.uv, radii=2.0, colors=[40, 200, 40]))
            rec.log(f"{img}/reprojected", rr.Points2D(pred, radii=1.5, colors=[220, 40, 220]))
            rec.log(f"{img}/residuals", rr.LineStrips2D(np.stack([o.corners.uv, pred], axis=1), colors=[250, 80, 60]))
    rec.set_time(TIMELINE, sequence=len(caps))
    for n in result.poses:
        ent = entity_of(n.split("_", 2)[2], n.split("_", 2)[1])
        if n in sig:
            s = sig[n]
            vals = [math.degrees(s[k]) if k < 3 else 1000.0 * s[k] for k in range(6)]
            for c, v in zip(COMPONENTS, vals):
                rec.log(f"plots/sigma/{n}/{c}", rr.Scalars(v))
            C = result.block(n)[3:, 3:]
            w, V = np.linalg.eigh(0.5 * (C + C.T))
            if np.linalg.det(V) < 0:
                V[:, 0] *= -1
            label = (f"{n}: sigma rot {', '.join(f'{v:.3g}' for v in vals[:3])} deg, trans "
                     f"{', '.join(f'{v:.3g}' for v in vals[3:])} mm (3 sigma x{scale:g})")
            rec.log(f"{ent}/uncertainty", rr.Ellipsoids3D(half_sizes=[3.0 * scale * np.sqrt(np.clip(w, 0, None))],
                                                          quaternions=[matrix_to_quat(V, "xyzw")],
                                                          colors=[80, 200, 255], fill_mode="MajorWireframe",
                                                          labels=[label]))
    rms = [result.per_camera_rms_px.get(n) for n in result.cameras]
    rec.log("plots/camera_rms_px", rr.BarChart(np.nan_to_num(np.asarray(rms, dtype=float)), color=[90, 140, 230]))
    for r in result.relative:
        rec.log("log", rr.TextLog(r.summary(), level="INFO"))
    for w in result.warnings:
        rec.log("log", rr.TextLog(str(w), level="WARN"))
