"""Rerun recordings of calibrations: batch results and live sessions.

One timeline, ``capture``, with one step per capture.  Entity layout (every
transform is Rerun's parent-from-child, i.e. our ``T_parent_child``):

- ``world``: the 3D view's root (z up).  The setups have no separate cell
  frame, so ``world/base`` (the robot base) is logged at the identity;
- ``world/base/tools/<name>``: the tool pose ``T_base_tool`` of each capture
  (estimated; from its step on);
- ``world/base/tool``: the tool pose of the current capture;
- eye-in-hand: ``world/base/board`` (``T_base_board``) and
  ``world/base/tool/camera`` (``T_tool_camera``); eye-to-hand:
  ``world/base/camera`` and ``world/base/tool/board``;
- ``.../board/points``: the board's points (static); ``.../board/uncertainty``
  and ``.../camera/uncertainty``: ellipsoids of each unknown's position
  (3 sigma of the translation block, in the pose's own frame, magnified by
  one factor per recording, chosen from 1-2-5 steps so that the first ones
  are about ``ELLIPSOID_SIZE_M``, and named in the label);
- ``.../camera/image``: pinhole (the camera frustum), the capture's image
  where there is one, ``detected`` and ``reprojected`` corners and
  ``residuals`` (lines from detected to reprojected);
- ``world/base/suggestion``: the next best tool pose, when one is asked for;
- ``plots/sigma/<unknown>/<component>``: standard deviations (rx ry rz in
  deg, tx ty tz in mm, own frame); ``plots/reprojection_rms_px``: RMS over all
  corners so far; ``plots/capture_rms_px``: a bar per capture;
- ``log``: warnings (degeneracy, outliers, skipped images).

The default blueprint puts the 3D view left, the image view and the plots
right.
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

ELLIPSOID_SIZE_M = 0.03        # the first ellipsoids are magnified to about this size (3 sigma) ...
TIMELINE = "capture"


def entity_paths(setup) -> dict[str, str]:
    """Where each thing lives for ``setup`` (see the module docstring)."""
    eih = setup.moving_camera
    cam = "world/base/tool/camera" if eih else "world/base/camera"
    board = "world/base/board" if eih else "world/base/tool/board"
    return {"camera": cam, "board": board, "image": f"{cam}/image", "tool": "world/base/tool",
            "tools": "world/base/tools", "suggestion": "world/base/suggestion", "log": "log",
            "sigma": "plots/sigma", "rms": "plots/reprojection_rms_px", "bars": "plots/capture_rms_px"}


def blueprint(setup):
    """The default layout: 3D view, image view, sigma and RMS plots, bars, log."""
    import rerun.blueprint as rrb

    p = entity_paths(setup)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="cell", origin="world"),
            rrb.Vertical(
                rrb.Spatial2DView(name="image", origin=p["image"]),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name="sigma (deg, mm)", origin=p["sigma"]),
                    rrb.TimeSeriesView(name="reprojection RMS (px)", origin=p["rms"]),
                ),
                rrb.Horizontal(
                    rrb.BarChartView(name="per-capture RMS (px)", origin=p["bars"]),
                    rrb.TextLogView(name="warnings", origin=p["log"]),
                ),
                row_shares=[3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _transform(rr, T):
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


class Recorder:
    """A Rerun stream for one calibration, to a file (``path``) and/or a
    spawned viewer (``spawn``)."""

    def __init__(self, setup, camera, board, *, path: str | os.PathLike | None = None, spawn: bool = False,
                 application_id: str = "rwhe", atomic: bool = True):
        """``atomic``: the file is written beside ``path`` and renamed onto it when complete (an interruption
        leaves an earlier file as it was); False: written at ``path`` itself, a temporary file the caller
        renames (:mod:`rwhe.viz.background`)."""
        import rerun as rr

        self.rr = rr
        self.setup, self.camera, self.board = setup, camera, board
        self.p = entity_paths(setup)
        self.rec = rr.RecordingStream(application_id)
        bp = blueprint(setup)
        sinks = []
        if spawn:
            self.rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        self.path, self._tmp = (None, None) if path is None else (os.fspath(path),
                                                                 temp_beside(path) if atomic else None)
        try:
            if path is not None:     # written beside the target and renamed at close(): never a truncated recording
                sinks.append(rr.FileSink(self._tmp or self.path))
            self.rec.set_sinks(*sinks, default_blueprint=bp)
        except BaseException:
            self.abort()
            raise
        self._bars: list[float] = []
        self._scale: float | None = None
        self._static()

    def _static(self) -> None:
        rr, rec, p = self.rr, self.rec, self.p
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/base", rr.Transform3D(), rr.TransformAxes3D(0.1), static=True)
        if self.board is not None:
            rec.log(f"{p['board']}/points", rr.Points3D(self.board.points, radii=0.002, colors=[230, 180, 40]),
                    static=True)
        cam = self.camera
        if cam is not None:
            w, h = cam.image_size or (int(2 * cam.cx), int(2 * cam.cy))
            rec.log(p["image"], rr.Pinhole(image_from_camera=cam.K, resolution=[w, h], image_plane_distance=0.08),
                    static=True)
        names = self.setup.unknown_names
        for n in names:
            for c in COMPONENTS:
                unit = "deg" if c[0] == "r" else "mm"
                rec.log(f"{p['sigma']}/{n}/{c}", rr.SeriesLines(names=f"{n}.{c} ({unit})"), static=True)
        rec.log(p["rms"], rr.SeriesLines(names="reprojection RMS (px)"), static=True)

    # -- per step -----------------------------------------------------------------------

    def log_step(self, step: int, *, name: str, tool: np.ndarray, X, Z, covariance, image=None, corners=None,
                 B_est=None, rms_px=None, capture_rms_px=None) -> None:
        """Everything of one step.  ``tool``: the capture's ``T_base_tool``
        (estimated where known); ``X``, ``Z`` the current estimate (None before
        there is one); ``B_est`` the pose used for the reprojection."""
        rr, rec, p = self.rr, self.rec, self.p
        self.log_capture_frame(step, name, tool, image)
        rec.log(p["tool"], _transform(rr, tool), rr.TransformAxes3D(0.06))
        if X is not None:
            rec.log(p["camera"], _transform(rr, X), rr.TransformAxes3D(0.05))
            rec.log(p["board"], _transform(rr, Z), rr.TransformAxes3D(0.08))
        if corners is not None:
            rec.log(f"{p['image']}/detected", rr.Points2D(corners.uv, radii=2.0, colors=[40, 200, 40]))
            if X is not None and self.camera is not None:
                T, _, _ = evaluate([X, tool if B_est is None else B_est, Z], [-1, self.setup.robot_sign, 1])
                pts = self.board.lookup(corners.ids)
                pred = project(pts @ T[:3, :3].T + T[:3, 3], self.camera.intrinsics_vector())
                rec.log(f"{p['image']}/reprojected", rr.Points2D(pred, radii=1.5, colors=[220, 40, 220]))
                rec.log(f"{p['image']}/residuals",
                        rr.LineStrips2D(np.stack([corners.uv, pred], axis=1), colors=[255, 80, 80]))
        if covariance is not None:
            self._covariance(covariance)
        if rms_px is not None:
            rec.log(p["rms"], rr.Scalars(rms_px))
        self._bars.append(float("nan") if capture_rms_px is None else capture_rms_px)
        rec.log(p["bars"], rr.BarChart(np.nan_to_num(np.asarray(self._bars)), color=[90, 140, 230]))

    def log_capture_frame(self, step: int, name: str, tool: np.ndarray, image=None) -> None:
        """What only capture ``step`` has: its own tool frame and its image (sets the time)."""
        rr, rec, p = self.rr, self.rec, self.p
        rec.set_time(TIMELINE, sequence=step)
        rec.log(f"{p['tools']}/{name}", _transform(rr, tool), rr.TransformAxes3D(0.04))
        if image is not None:
            if isinstance(image, (str, os.PathLike)):
                rec.log(p["image"], rr.EncodedImage(path=os.fspath(image)))
            else:
                rec.log(p["image"], rr.Image(np.asarray(image)))

    def send_steps(self, entity: str, steps, columns) -> None:
        """Columns of one entity, one row per step (Rerun's columnar API: one call, not one a step)."""
        if len(steps):
            self.rec.send_columns(entity, indexes=[self.rr.TimeColumn(TIMELINE, sequence=np.asarray(steps))],
                                  columns=columns)

    def _covariance(self, cov: np.ndarray) -> None:
        rr, rec, p = self.rr, self.rec, self.p
        sig, ells = self._uncertainty(cov)
        for n, vals in sig.items():
            for c, v in zip(COMPONENTS, vals):
                rec.log(f"{p['sigma']}/{n}/{c}", rr.Scalars(v))
        for ent, (half, quat, label) in ells.items():
            rec.log(f"{ent}/uncertainty",
                    rr.Ellipsoids3D(half_sizes=[half], quaternions=[quat], colors=[80, 200, 255],
                                    fill_mode="MajorWireframe", labels=[label]))

    def _uncertainty(self, cov: np.ndarray):
        """``({unknown: sigmas (deg, mm)}, {entity: (half sizes, quaternion xyzw, label)})`` of a
        covariance of (X, Z); the first one fixes the ellipsoids' magnification."""
        p = self.p
        s = np.sqrt(np.clip(np.diag(cov), 0, None))
        sig, ells = {}, {}
        for o, n, ent in ((0, self.setup.camera_name, p["camera"]), (6, self.setup.board_name, p["board"])):
            sig[n] = [math.degrees(s[o + k]) if k < 3 else 1000.0 * s[o + k] for k in range(len(COMPONENTS))]
            C = cov[o + 3:o + 6, o + 3:o + 6]
            w, V = np.linalg.eigh(0.5 * (C + C.T))
            if self._scale is None:       # ... by a round factor, fixed for the whole recording
                e = math.log10(ELLIPSOID_SIZE_M / (3.0 * math.sqrt(max(float(w[-1]), 1e-18))))
                self._scale = max(1.0, min((m * 10.0 ** math.floor(e) for m in (1, 2, 5, 10)),
                                           key=lambda f: abs(math.log10(f) - e)))
            if np.linalg.det(V) < 0:
                V[:, 0] *= -1
            ells[ent] = (3.0 * self._scale * np.sqrt(np.clip(w, 0, None)),
                         matrix_to_quat(V, "xyzw"),                  # Rerun wants x y z w
                         f"{n} position, 3 sigma x{self._scale:g}")
        return sig, ells

    def log_warning(self, message: str, level: str = "WARN") -> None:
        self.rec.log(self.p["log"], self.rr.TextLog(message, level=level))

    def log_session_step(self, session, status, image=None) -> None:
        """One :meth:`rwhe.Session.add_capture`: the capture just added and the status."""
        i = status.n_captures - 1
        cap = session.captures[i]
        B = cap.tool_pose
        if session.determined:
            B = session.tool_pose_estimate(i)
        self.log_step(i, name=cap.name or f"{i:03d}", tool=B, X=status.X, Z=status.Z,
                      covariance=status.covariance, image=image if image is not None else cap.image,
                      corners=cap.corners, rms_px=status.reprojection_rms_px, capture_rms_px=status.capture_rms_px)
        if status.missing:
            self.log_warning(f"after capture {cap.name}: {status.missing}",
                             "WARN" if not status.determined or status.undetermined else "INFO")
        if status.done:
            self.log_warning(f"after capture {cap.name}: the stop_at target is met", "INFO")

    def log_suggestion(self, session, suggestion) -> None:
        rr, rec, p = self.rr, self.rec, self.p
        rec.log(p["suggestion"], _transform(rr, suggestion.T_base_tool), rr.TransformAxes3D(0.1))
        if self.setup.moving_camera and self.camera is not None:
            cam = self.camera
            w, h = cam.image_size or (int(2 * cam.cx), int(2 * cam.cy))
            rec.log(f"{p['suggestion']}/camera", _transform(rr, session.estimate[0]))
            rec.log(f"{p['suggestion']}/camera/frustum",
                    rr.Pinhole(image_from_camera=cam.K, resolution=[w, h], image_plane_distance=0.08,
                               color=[255, 160, 0]))
        t, r = suggestion.worst_sigmas
        self.log_warning(f"next best pose: candidate {suggestion.index} (predicted worst sigma {1000 * t:.3f} mm, "
                         f"{math.degrees(r):.4f} deg)", "INFO")

    def log_final(self, result, dataset) -> None:
        """The final (fully relinearised) estimate, on one step after the last capture."""
        rr, rec, p = self.rr, self.rec, self.p
        rec.set_time(TIMELINE, sequence=len(dataset.captures))
        rec.log(p["camera"], _transform(rr, result.X), rr.TransformAxes3D(0.05))
        rec.log(p["board"], _transform(rr, result.Z), rr.TransformAxes3D(0.08))
        for cap, cr in zip(dataset.captures, result.captures):
            rec.log(f"{p['tools']}/{cap.name}", _transform(rr, cr.T_base_tool_corrected), rr.TransformAxes3D(0.04))
        if result.covariance is not None:
            self._covariance(result.covariance)
        for w in result.warnings:
            self.log_warning(w)

    def close(self) -> None:
        """Flush and close the sinks (the file gets its footer), then put the file in place."""
        try:
            self.rec.flush()
            self.rec.disconnect()
            if self._tmp is not None:
                commit(self._tmp, self.path)
                self._tmp = None
        finally:
            self.abort()

    def abort(self) -> None:
        """Stop recording and remove the unfinished file (an earlier recording at ``path`` stays)."""
        if self._tmp is not None:
            try:
                self.rec.disconnect()
            except Exception:       # pragma: no cover - already disconnected
                pass
            discard(self._tmp)
            self._tmp = None


def _prefix_covariances(result, dataset) -> list:
    """Covariance of (X, Z) from the first k captures at the final estimate, for each k
    (None while the captures leave a component undetermined), under the noise the result used."""
    import gtsam

    from rwhe.estimation.degeneracy import diagnose, reduced_information
    from rwhe.estimation.model import capture_factors, fixed_from_names, held_component_factors, keys, robot_sigmas
    from rwhe.estimation.noise import noise_used

    setup = dataset.setup
    kx, kz, kb, _ = keys()
    noise = result.noise              # the noise the result used: the estimated one where it estimated it
    if noise is None:                 # a result made before results carried it
        noise = noise_used(dataset.noise, result.noise_estimated, None)
    sig = robot_sigmas(setup, noise)
    intr = dataset.camera.intrinsics_vector() if dataset.camera is not None else None
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(result.X))
    values.insert(kz, gtsam.Pose3(result.Z))
    priors = gtsam.NonlinearFactorGraph()
    for f in held_component_factors(fixed_from_names(setup, result.fixed), kx, kz, result.X, result.Z):
        priors.add(f)             # held components: at the estimate (rotations relative to it)
    L = reduced_information(priors, values, [kx, kz], [6, 6]) if priors.size() else np.zeros((12, 12))
    out = []
    for i, (c, cr) in enumerate(zip(dataset.captures, result.captures)):
        g = gtsam.NonlinearFactorGraph()
        for f, _ in capture_factors(setup, i, c, dataset.board, noise, sig, intr):
            g.add(f)
        v = gtsam.Values(values)
        v.insert(kb(i), gtsam.Pose3(cr.T_base_tool_corrected))
        L = L + reduced_information(g, v, [kx, kz], [6, 6])
        d = diagnose(L, setup.unknown_names, fixed=result.fixed)
        out.append(None if d.undetermined else np.linalg.inv(L))
    return out


def record_result(result, dataset, path=None, *, spawn: bool = False, atomic: bool = True) -> None:
    """Write a Rerun recording of a batch result to ``path`` (.rrd) and/or
    stream it to a spawned viewer (``atomic``: see :class:`Recorder`).

    Step k shows capture k at the final estimate, and the covariance the
    first k captures give at that estimate (how the uncertainty fell as
    captures were added); the final covariance comes on the step after the
    last capture.  Captures the result dropped as outliers are not shown (the
    result's warnings name them).
    """
    kept = {c.name for c in result.captures}
    if len(kept) < len(dataset.captures):
        dataset = dataset.replace(captures=tuple(c for c in dataset.captures if c.name in kept))
    rec = Recorder(result.setup, dataset.camera, dataset.board, path=path, spawn=spawn, atomic=atomic)
    try:
        _record_steps(rec, result, dataset)
    except BaseException:       # Ctrl-C or an error: no partial recording under the name
        rec.abort()
        raise
    rec.close()


def _record_steps(rec, result, dataset) -> None:
    """The steps of :func:`record_result`, as :meth:`Recorder.log_step` would log them one by
    one, but each time series sent as columns in one call (issue 16: the recording is cheap)."""
    rr, p, setup = rec.rr, rec.p, rec.setup
    covs = _prefix_covariances(result, dataset)
    caps = list(zip(dataset.captures, result.captures))
    n = len(caps)
    steps = np.arange(n)
    sq, cnt = 0.0, 0
    rms_steps, rms = [], []
    B = np.stack([cr.T_base_tool_corrected for _, cr in caps]) if n else np.zeros((0, 4, 4))
    det_steps, det_uv, pred_uv = [], [], []
    k = rec.camera.intrinsics_vector() if rec.camera is not None else None
    for i, (cap, cr) in enumerate(caps):
        rec.log_capture_frame(i, cap.name or f"{i:03d}", cr.T_base_tool_corrected,
                              cap.image if cap.image and os.path.exists(cap.image) else None)
        if cr.outlier:
            rec.log_warning(f"capture {cap.name}: outlier ({cr.outlier_reason or 'large residual'})")
        if cap.corners is not None:
            det_steps.append(i)
            det_uv.append(cap.corners.uv)
            if k is not None:
                T, _, _ = evaluate([result.X, B[i], result.Z], [-1, setup.robot_sign, 1])
                pts = dataset.board.lookup(cap.corners.ids)
                pred_uv.append(project(pts @ T[:3, :3].T + T[:3, 3], k))
        if cr.reprojection_rms_px is not None:
            sq += cr.reprojection_rms_px ** 2 * len(cap.corners)
            cnt += len(cap.corners)
        if cnt:
            rms_steps.append(i)
            rms.append(math.sqrt(sq / cnt))
        rec._bars.append(float("nan") if cr.reprojection_rms_px is None else cr.reprojection_rms_px)
        rec.rec.log(p["bars"], rr.BarChart(np.nan_to_num(np.asarray(rec._bars)), color=[90, 140, 230]))

    def every(cls, **kw):          # one value per step
        return list(cls.columns(**{a: [v] * n for a, v in kw.items()}))

    def axes(length):
        return list(rr.TransformAxes3D.columns(axis_length=[length] * n))

    rec.send_steps(p["tool"], steps, list(rr.Transform3D.columns(translation=B[:, :3, 3], mat3x3=B[:, :3, :3]))
                   + axes(0.06))
    for ent, T, length in ((p["camera"], result.X, 0.05), (p["board"], result.Z, 0.08)):
        rec.send_steps(ent, steps, every(rr.Transform3D, translation=T[:3, 3], mat3x3=T[:3, :3]) + axes(length))
    if det_steps:
        lengths = [len(u) for u in det_uv]
        m = len(det_steps)
        img = p["image"]
        rec.send_steps(f"{img}/detected", det_steps,
                       list(rr.Points2D.columns(positions=np.concatenate(det_uv)).partition(lengths))
                       + list(rr.Points2D.columns(radii=[2.0] * m, colors=[[40, 200, 40]] * m)))
        if pred_uv:
            pred = np.concatenate(pred_uv)
            rec.send_steps(f"{img}/reprojected", det_steps,
                           list(rr.Points2D.columns(positions=pred).partition(lengths))
                           + list(rr.Points2D.columns(radii=[1.5] * m, colors=[[220, 40, 220]] * m)))
            rec.send_steps(f"{img}/residuals", det_steps,
                           list(rr.LineStrips2D.columns(strips=np.stack([np.concatenate(det_uv), pred], axis=1))
                                .partition(lengths)) + list(rr.LineStrips2D.columns(colors=[[255, 80, 80]] * m)))
    cov_steps = [i for i, c in enumerate(covs) if c is not None]
    if cov_steps:
        unc = [rec._uncertainty(covs[i]) for i in cov_steps]
        for name in unc[0][0]:
            for j, c in enumerate(COMPONENTS):
                rec.send_steps(f"{p['sigma']}/{name}/{c}", cov_steps,
                               rr.Scalars.columns(scalars=[u[0][name][j] for u in unc]))
        m = len(cov_steps)
        for ent in unc[0][1]:
            rec.send_steps(f"{ent}/uncertainty", cov_steps, rr.Ellipsoids3D.columns(
                half_sizes=[u[1][ent][0] for u in unc], quaternions=[u[1][ent][1] for u in unc],
                colors=[[80, 200, 255]] * m, fill_mode=["MajorWireframe"] * m, labels=[u[1][ent][2] for u in unc]))
    rec.send_steps(p["rms"], rms_steps, rr.Scalars.columns(scalars=rms))
    rec.log_final(result, dataset)
