"""Live calibration of several cameras: an iSAM2 session that takes observations from any of
its cameras per capture (:class:`MultiSession`), and a several-camera dataset replayed through it
(:func:`calibrate_multi_incremental`, ``rwhe calibrate --incremental``).

The model is the batch solver's (:func:`rwhe.estimation.multi_model.multi_capture_factors`: a
prior on each true robot pose ``b<i>``, one factor per observation through its chain; the free
gauges' holds and the held components).  Until the captures determine every camera and board
(each seen at least once, a closed-form start for every set through the robot,
:func:`rwhe.estimation.multi_start.closed_form_start`, and a reduced information with no
undetermined direction) the factors wait in a pending graph and :attr:`MultiStatus.missing`
says what is missing; on the first capture that determines them the session refines the pending
graph by Levenberg-Marquardt and hands it to GTSAM's ISAM2 in one update, after which each
capture's factors go to ISAM2 on their own.  Each status carries the poses and their joint
marginal covariance from ISAM2.  :meth:`MultiSession.finish` solves the session's captures in
batch from the ISAM2 estimate (:func:`rwhe.estimation.multi.solve_multi`) and returns its
:class:`rwhe.result.multi.MultiResult`, as the batch solve would.

:meth:`MultiSession.suggest` ranks candidate robot poses by the predicted joint covariance of
every pose (the next best pose).  Not with several cameras yet: capture folders and a live
recording (``rwhe calibrate --incremental --rrd`` records the final result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import DegenerateError, InputError
from rwhe.estimation.degeneracy import diagnose
from rwhe.estimation.model import keys
from rwhe.estimation.multi_fit import held_nodes
from rwhe.estimation.multi_model import (
    gauge_holds,
    held_factors,
    multi_capture_factors,
    multi_information,
    multi_values,
    node_key,
    parse_multi_fixed,
)
from rwhe.estimation.multi_start import closed_form_start, gauges, nodes_of, observed_pose
from rwhe.estimation.optimize import levenberg_marquardt
from rwhe.estimation.options import SolveOptions
from rwhe.estimation.session_types import parse_stop_at
from rwhe.factors.reprojection import corner_residuals_px
from rwhe.problem import Noise
from rwhe.rig import MultiCapture, MultiDataset, Observation

__all__ = ["MultiStatus", "MultiSession", "calibrate_multi_incremental", "check_session_options", "MIN_CORNERS"]

#: Fewer board points predicted in an image than this and :meth:`MultiSession.suggest` counts no view.
MIN_CORNERS = 6


@dataclass(frozen=True, eq=False)
class MultiStatus:
    """The session after one :meth:`MultiSession.add_capture`: ``determined`` (every camera and
    board pose determined), ``missing`` (what is missing, in words; "" when nothing), ``poses``
    (``{T_<on>_<name>: 4x4}``, None before determined) and their joint ``covariance`` (6 per pose,
    cameras then boards), the reprojection RMS over all corners and per camera so far, ``done``
    (the ``stop_at`` target met: every pose's worst translation and rotation sigma below it)."""

    n_captures: int
    determined: bool
    missing: str
    poses: dict | None = None
    covariance: np.ndarray | None = None
    reprojection_rms_px: float | None = None
    per_camera_rms_px: dict | None = None
    done: bool = False
    name: str = ""

    def sigmas(self) -> dict[str, np.ndarray]:
        """``{pose: [rx ry rz (rad), tx ty tz (m)]}`` (own frame)."""
        if self.covariance is None:
            return {}
        s = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        return {n: s[6 * k:6 * k + 6] for k, n in enumerate(self.poses)}


def check_session_options(options: SolveOptions) -> None:
    """InputError (field ``--incremental``) for options the session cannot solve with."""
    if options.method != "stochastic" or options.estimate_noise or options.refine_intrinsics:
        raise InputError("the session solves the stochastic model with fixed intrinsics and noise: method, "
                         "estimate_noise and refine_intrinsics are not available", field="--incremental")


def _worst(cov: np.ndarray, n: int) -> tuple[float, float]:
    """(translation m, rotation rad): the largest sigma along any direction over ``n`` poses."""
    t = r = 0.0
    for k in range(n):
        C = cov[6 * k:6 * k + 6, 6 * k:6 * k + 6]
        r = max(r, math.sqrt(max(float(np.linalg.eigvalsh(C[:3, :3])[-1]), 0.0)))
        t = max(t, math.sqrt(max(float(np.linalg.eigvalsh(C[3:, 3:])[-1]), 0.0)))
    return t, r


class MultiSession:
    """Incremental calibration of several cameras with ISAM2; see the module docstring.

    ``cameras``, ``boards``: the rig's (:class:`rwhe.rig.RigCamera`, :class:`rwhe.rig.RigBoard`);
    ``noise``: shared by every camera; ``options``: a :class:`rwhe.estimation.options.SolveOptions`
    (stochastic; its init, robust loss, held components, iterations and outlier test, the last at
    :meth:`finish`); ``stop_at``: "0.2mm,0.05deg" or (m, rad); ``relinearize_threshold``: ISAM2's.
    """

    def __init__(self, cameras, boards, noise: Noise = Noise(), *, options: SolveOptions | None = None,
                 stop_at=None, relinearize_threshold: float = 1e-3, source: str | None = None):
        from rwhe.estimation.multi import check_multi_options

        self.options = options or SolveOptions(outliers=None)
        self._empty = MultiDataset(cameras=tuple(cameras), boards=tuple(boards), captures=(), noise=noise,
                                   source=source or "<session>")
        check_session_options(self.options)
        check_multi_options(self._empty, self.options)
        self._fixed = parse_multi_fixed(self._empty, self.options.fix)
        self.stop_at = parse_stop_at(stop_at)
        self.relinearize_threshold = relinearize_threshold
        self._captures: list[MultiCapture] = []
        self._A: dict = {}                   # (camera, board) -> [(capture index, T_camera_board)]
        self._isam = None
        self._how: dict = {}
        self._start: dict = {}
        self._n_before = 0
        self._status: MultiStatus | None = None

    @classmethod
    def from_dataset_header(cls, ds: MultiDataset, **kw) -> "MultiSession":
        """A session with the cameras, boards and noise of ``ds`` (its captures not added)."""
        return cls(ds.cameras, ds.boards, ds.noise, source=ds.source, **kw)

    @property
    def determined(self) -> bool:
        return self._isam is not None

    def dataset(self) -> MultiDataset:
        """The captures added so far, as a :class:`rwhe.rig.MultiDataset`."""
        return self._empty.replace(captures=tuple(self._captures))

    def add_capture(self, tool_pose, observations, name: str | None = None) -> MultiStatus:
        """Add one robot reading ``T_base_tool`` (4x4, metres) and what the cameras saw there
        (:class:`rwhe.rig.Observation` with corners or a board pose; any subset of the cameras)."""
        name = f"{len(self._captures):03d}" if name is None else str(name)
        if any(c.name == name for c in self._captures):
            raise InputError(f"duplicate capture name {name!r}", capture=name, field="name")
        obs = tuple(observations)
        for o in obs:
            if o.corners is None and o.board_pose is None:
                raise InputError("an image observation: detect it first (corners or a board pose)", capture=name,
                                 field="observations")
        cap = MultiCapture(np.asarray(tool_pose, float), obs, name)
        ds = self._empty.replace(captures=tuple(self._captures) + (cap,))       # checks the names
        i = len(self._captures)
        self._captures.append(cap)
        for o in obs:
            self._A.setdefault((o.camera, o.board), []).append((i, observed_pose(ds, i, o)))
        if self._isam is None:
            self._status = self._try_start(name)
        else:
            import gtsam

            graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
            for f, _ in self._factors(ds, i, cap):
                graph.add(f)
            values.insert(keys()[2](i), gtsam.Pose3(cap.tool_pose))
            self._isam.update(graph, values)
            self._status = self._status_now(name)
        return self._status

    def _factors(self, ds, i, cap):
        return multi_capture_factors(ds, i, cap, robust=self.options.robust,
                                     robust_threshold=self.options.robust_threshold)

    def _try_start(self, name: str) -> MultiStatus:
        import gtsam

        ds = self.dataset()
        n = len(ds.captures)
        base = dict(n_captures=n, determined=False, name=name)
        seen = {x for c in ds.captures for o in c.observations for x in (("camera", o.camera), ("board", o.board))}
        unseen = [f"{k} {nm}" for k, nm in [("camera", c.name) for c in ds.cameras] + [("board", b.name)
                                                                                       for b in ds.boards]
                  if (k, nm) not in seen]
        if unseen:
            return MultiStatus(missing=f"not seen yet: {', '.join(unseen)}", **base)
        if n < 3:
            return MultiStatus(missing=f"{n} captures: at least 3 are needed", **base)
        try:
            start, how = closed_form_start(ds, self._A, self.options.init)
        except DegenerateError as e:
            return MultiStatus(missing=str(e), **base)
        except Exception as e:            # noqa: BLE001 - closed forms break down on degenerate motion
            return MultiStatus(missing=f"the closed forms found no estimate ({type(e).__name__})", **base)
        held = held_nodes(gauges(ds))
        graph = gtsam.NonlinearFactorGraph()
        for i, c in enumerate(ds.captures):
            for f, _ in self._factors(ds, i, c):
                graph.add(f)
        for f in held_factors(ds, gauge_holds(held) + self._fixed, start):
            graph.add(f)
        values = multi_values(ds, start)
        values, _ = levenberg_marquardt(graph, values, self.options)
        nodes = nodes_of(ds)
        diag = diagnose(multi_information(ds, graph, values), tuple(nd.pose_name for nd in nodes),
                        fixed=tuple(f.name for f in gauge_holds(held) + self._fixed))
        if diag.undetermined:
            return MultiStatus(missing=diag.message(), **base)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        self._isam = gtsam.ISAM2(params)
        self._isam.update(graph, values)
        self._how, self._start, self._n_before = how, start, n
        return self._status_now(name)

    def poses(self) -> dict:
        """The current estimate of every camera and board pose (after determined)."""
        ds = self.dataset()
        return {nd.pose_name: self._isam.calculateEstimatePose3(node_key(nd)).matrix() for nd in nodes_of(ds)}

    def _status_now(self, name: str) -> MultiStatus:
        ds = self.dataset()
        nodes = nodes_of(ds)
        ks = [node_key(nd) for nd in nodes]
        jm = self._isam.jointMarginalCovariance(ks)
        cov = np.block([[jm.at(a, b) for b in ks] for a in ks])
        poses = self.poses()
        kb = keys()[2]
        per_cam = {c.name: [0.0, 0] for c in ds.cameras}
        for i, c in enumerate(ds.captures):
            B = self._isam.calculateEstimatePose3(kb(i)).matrix()
            for o in c.observations:
                if o.corners is None:
                    continue
                rc, rb = ds.camera(o.camera), ds.board(o.board)
                s = 0 if rc.on == rb.on else (-1 if rc.on == "tool" else 1)
                mats = [poses[rc.pose_name]] + ([B] if s else []) + [poses[rb.pose_name]]
                r = corner_residuals_px(mats, [-1] + ([s] if s else []) + [1], rb.board.lookup(o.corners.ids),
                                        o.corners.uv, rc.camera.intrinsics_vector())
                per_cam[o.camera][0] += float(np.sum(r ** 2))
                per_cam[o.camera][1] += r.size
        tot = [sum(v[0] for v in per_cam.values()), sum(v[1] for v in per_cam.values())]
        done = False
        if self.stop_at is not None:
            t, r = _worst(cov, len(nodes))
            done = t <= self.stop_at[0] and r <= self.stop_at[1]
        return MultiStatus(n_captures=len(ds.captures), determined=True, missing="", poses=poses, covariance=cov,
                           reprojection_rms_px=math.sqrt(tot[0] / tot[1]) if tot[1] else None,
                           per_camera_rms_px={k: math.sqrt(v[0] / v[1]) if v[1] else None for k, v in per_cam.items()},
                           done=done, name=name)

    def predicted_views(self, T_base_tool: np.ndarray) -> list[Observation]:
        """The views a capture at ``T_base_tool`` would give at the current estimate: every camera-board
        pair whose board points fall in the camera's image (at least ``MIN_CORNERS``), their noise-free
        corners."""
        from rwhe.factors.projection import project
        from rwhe.geometry import inverse
        from rwhe.problem import Corners

        poses = self.poses()
        B = np.asarray(T_base_tool, float)
        frame = {"base": np.eye(4), "tool": B}
        out = []
        for rc in self._empty.cameras:
            for rb in self._empty.boards:
                T = inverse(frame[rc.on] @ poses[rc.pose_name]) @ frame[rb.on] @ poses[rb.pose_name]
                P = rb.board.points @ T[:3, :3].T + T[:3, 3]
                front = P[:, 2] > 0.05
                if front.sum() < MIN_CORNERS:
                    continue
                uv = project(P[front], rc.camera.intrinsics_vector())
                w, h = rc.camera.image_size or (2 * rc.camera.cx, 2 * rc.camera.cy)
                ok = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
                if ok.sum() >= MIN_CORNERS:
                    out.append(Observation(rc.name, rb.name, corners=Corners(rb.board.ids[front][ok], uv[ok])))
        return out

    def suggest(self, candidates) -> list:
        """Rank candidate tool poses ``T_base_tool`` (n, 4, 4), metres, best first: by the
        log-determinant of the predicted joint covariance of every camera and board pose after a
        capture there (its robot prior and the views :meth:`predicted_views` expects, linearised at
        the current estimate, the robot pose eliminated).  Candidates no camera would see a board
        from are left out.  :class:`rwhe.estimation.session_types.Suggestion` each (``n_visible``:
        the corners predicted over all views; ``worst_sigmas`` over every pose)."""
        from rwhe.estimation.session_types import Suggestion

        if self._isam is None:
            raise DegenerateError("no estimate yet, so nothing to predict from: "
                                  + (self._status.missing if self._status else "add captures first"))
        import gtsam

        ds = self.dataset()
        nodes = nodes_of(ds)
        cov = self._status.covariance
        L0 = np.linalg.inv(0.5 * (cov + cov.T))
        now = float(np.linalg.slogdet(cov)[1])
        poses = self.poses()
        i = len(ds.captures)
        out = []
        for j, B in enumerate(np.asarray(candidates, float).reshape(-1, 4, 4)):
            views = self.predicted_views(B)
            if not views:
                continue
            cap = MultiCapture(B, tuple(views), f"candidate{j}")
            graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
            for f, _ in self._factors(ds.replace(captures=ds.captures + (cap,)), i, cap):
                graph.add(f)
            for nd in nodes:
                values.insert(node_key(nd), gtsam.Pose3(poses[nd.pose_name]))
            values.insert(keys()[2](i), gtsam.Pose3(B))
            L = L0 + multi_information(ds, graph, values)
            C = np.linalg.inv(L)
            ld = float(np.linalg.slogdet(C)[1])
            out.append(Suggestion(j, B, ld, now - ld, _worst(C, len(nodes)),
                                  sum(len(v.corners) for v in views)))
        out.sort(key=lambda x: x.logdet)
        return out

    def finish(self):
        """The batch solve of the session's captures from the ISAM2 estimate
        (:func:`rwhe.estimation.multi.solve_multi`, with its outlier test); its start methods are
        the session's closed forms, ``extra["incremental"]`` says when the poses were determined."""
        from rwhe.estimation.multi import solve_multi

        if self._isam is None:
            raise DegenerateError("the captures do not determine every camera and board yet: "
                                  + (self._status.missing if self._status else "no captures"))
        res = solve_multi(self.dataset(), options=self.options, start=self.poses())
        return replace(res, start_methods=dict(self._how),
                       extra={**res.extra, "incremental": {"captures": len(self._captures),
                                                           "determined_at_capture": self._n_before}})


def calibrate_multi_incremental(ds: MultiDataset, options: SolveOptions | None = None, *, stop_at=None,
                                on_status=None):
    """Replay ``ds`` through a :class:`MultiSession` capture by capture and return ``finish()``'s
    result (``rwhe calibrate --incremental`` on a several-camera file).  With ``outliers="drop"``
    the batch solve names the outlier captures first and the replay leaves them out (listed as
    dropped, as the batch solve does); with ``stop_at``, ``extra["incremental"]["stop_at"]`` says
    at which capture (1-based) the target was first met (None: not met)."""
    from rwhe.estimation.multi import solve_multi

    options = options or SolveOptions(outliers=None)
    check_session_options(options)              # before the batch outlier test spends a solve
    dropped: tuple = ()
    if options.outliers == "drop":
        batch = solve_multi(ds, options=options)
        dropped = tuple(o for o in batch.outliers if o.dropped)
        names = {o.name for o in dropped}
        ds = ds.replace(captures=tuple(c for c in ds.captures if c.name not in names))
    session = MultiSession.from_dataset_header(
        ds, options=replace(options, outliers=None if options.outliers == "drop" else options.outliers),
        stop_at=stop_at)
    met_at = None
    for k, c in enumerate(ds.captures, 1):
        st = session.add_capture(c.tool_pose, [Observation(o.camera, o.board, corners=o.corners,
                                                           board_pose=o.board_pose, image=o.image)
                                               for o in c.observations], name=c.name)
        if st.done and met_at is None:
            met_at = k
        if on_status is not None:
            on_status(st)
    res = session.finish()
    inc = dict(res.extra["incremental"])
    if session.stop_at is not None:
        inc["stop_at"] = {"translation_m": session.stop_at[0], "rotation_rad": session.stop_at[1],
                          "met_at_capture": met_at}
    if dropped:
        from rwhe.estimation.outliers import OUTLIER_DROPPED
        from rwhe.result import Note
        inc["dropped"] = [o.name for o in dropped]
        res = replace(res, outliers=dropped + tuple(res.outliers), warnings=tuple(
            Note(OUTLIER_DROPPED, o.name, f"capture {o.name} {o.reason}") for o in dropped) + tuple(res.warnings))
    from rwhe.result import options_to_dict
    return replace(res, options=options_to_dict(options), extra={**res.extra, "incremental": inc})
