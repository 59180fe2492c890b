"""One fit of a several-camera problem by its method, and the result it makes
(:mod:`rwhe.estimation.multi` sets the problem up and applies the outlier test).

Methods (HALCON's names, as for one camera, :mod:`rwhe.estimation.batch`):

- ``linear``: the closed-form start (:func:`rwhe.estimation.multi_start.closed_form_start`) as
  it is; its covariance is that of the stochastic model at that estimate (a warning says so);
- ``nonlinear``: pose-error refinement with the robot poses held at their readings
  (:func:`rwhe.estimation.multi_model.pose_error_graph`);
- ``stochastic``: the full graph (:func:`rwhe.estimation.multi_model.multi_graph`), with a
  robust loss on every corner where asked, and with ``estimate_noise`` the robot, pixel and
  board-pose sigmas re-estimated from the residuals (variance components,
  :func:`rwhe.estimation.noise.variance_factors`) until they settle.

The covariance is the inverse of the information of every camera and board pose (robot poses
eliminated; refined intrinsics folded in); camera-to-camera poses carry ``J S J^T``
(:func:`relative_poses`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import DegenerateError
from rwhe.estimation.degeneracy import diagnose
from rwhe.estimation.model import keys
from rwhe.estimation.multi_model import (
    gauge_holds,
    intrinsics_key,
    multi_graph,
    multi_information,
    multi_values,
    node_key,
    observation_links,
    pose_error_graph,
)
from rwhe.estimation.multi_start import Node, nodes_of
from rwhe.estimation.noise import scaled_noise, variance_factors
from rwhe.estimation.optimize import levenberg_marquardt
from rwhe.factors.reprojection import corner_residuals_px
from rwhe.geometry import adjoint, inverse
from rwhe.problem import Camera
from rwhe.progress import track
from rwhe.result import CaptureResult, NoiseEstimate, Note, options_to_dict
from rwhe.result.multi import MultiResult, Relative
from rwhe.rig import MultiDataset

__all__ = ["MultiProblem", "fit_multi", "relative_poses", "corner_residuals", "FREE_GAUGE", "UNDETERMINED",
           "LINEAR_COVARIANCE"]

FREE_GAUGE = "free_gauge"
UNDETERMINED = "undetermined"
LINEAR_COVARIANCE = "linear_covariance"


@dataclass
class MultiProblem:
    """A several-camera problem as the fits see it: the dataset, the options, the start poses
    and how each was found, the held gauge nodes (:class:`rwhe.estimation.multi_start.Gauge`'s),
    the held components (:class:`rwhe.estimation.multi_model.MultiFixed`), the observed
    ``T_camera_board`` of every view (:func:`rwhe.estimation.multi_start.observed_poses`) and the
    gauges' warnings."""

    dataset: MultiDataset
    options: object
    start: dict
    how: dict
    held: list
    fixed: list
    observed: dict
    gauge_notes: tuple = ()


def relative_poses(ds: MultiDataset, poses: dict, cov: np.ndarray | None) -> tuple[Relative, ...]:
    """``T_a_b`` for every pair of cameras on one frame (file order, a before b) with its covariance."""
    names = list(poses)
    out = []
    cams = list(ds.cameras)
    for ia, a in enumerate(cams):
        for b in cams[ia + 1:]:
            if a.on != b.on:
                continue              # a camera on the tool and one on the base: their pose changes with the robot
            Ta, Tb = poses[a.pose_name], poses[b.pose_name]
            T = inverse(Ta) @ Tb
            C = None
            if cov is not None:
                ka, kb_ = names.index(a.pose_name), names.index(b.pose_name)
                idx = np.r_[6 * ka:6 * ka + 6, 6 * kb_:6 * kb_ + 6]
                J = np.hstack([-adjoint(inverse(T)), np.eye(6)])      # T_a_b Exp(d) with d = -Ad(inv T) x_a + x_b
                S = cov[np.ix_(idx, idx)]
                C = J @ S @ J.T
                C = 0.5 * (C + C.T)
            out.append(Relative(a.name, b.name, T, C))
    return tuple(out)


def corner_residuals(ds: MultiDataset, poses: dict, B: np.ndarray, i: int, obs) -> np.ndarray:
    """The px residuals (n, 2) of one corner observation of capture i at ``poses`` and robot poses ``B``."""
    links = observation_links(ds, i, obs, B[i])
    cam, brd = ds.camera(obs.camera), ds.board(obs.board)
    mats = [poses[cam.pose_name]] + ([links[1].pose] if len(links) == 3 else []) + [poses[brd.pose_name]]
    return corner_residuals_px(mats, [l.sign for l in links], brd.board.lookup(obs.corners.ids), obs.corners.uv,
                               cam.camera.intrinsics_vector())


def _residuals(ds: MultiDataset, poses: dict, B_corr: np.ndarray):
    """Per capture and per camera: (sum of squared px residuals, count of coordinates)."""
    per_cap = [[0.0, 0] for _ in ds.captures]
    per_cam = {c.name: [0.0, 0] for c in ds.cameras}
    for i, c in enumerate(ds.captures):
        for o in c.observations:
            if o.corners is None:
                continue
            r = corner_residuals(ds, poses, B_corr, i, o)
            s, m = float(np.sum(r ** 2)), r.size
            per_cap[i][0] += s
            per_cap[i][1] += m
            per_cam[o.camera][0] += s
            per_cam[o.camera][1] += m
    return per_cap, per_cam


def _rms(s, m):
    return math.sqrt(s / m) if m else None


def _global_keys(ds: MultiDataset, refine: bool) -> tuple[list, list]:
    nodes = nodes_of(ds)
    gk, dims = [node_key(n) for n in nodes], [6] * len(nodes)
    if refine:
        gk += [intrinsics_key(j) for j in range(len(ds.cameras))]
        dims += [9] * len(ds.cameras)
    return gk, dims


def _estimate_noise(pb: MultiProblem, values, history, graph_of):
    """Variance-component estimation: rescale the sigmas by the factors of the solved graph and
    solve again, up to ``noise_rounds`` times, until every factor is within 1 % of 1.  Returns
    ``(graph, values, history, noise, NoiseEstimate)``."""
    ds, options = pb.dataset, pb.options
    noise = ds.noise
    gk, dims = _global_keys(ds, bool(options.refine_intrinsics))
    groups: list = []
    graph = graph_of(noise, groups)
    rounds = 0
    for _ in track(range(options.noise_rounds), options.noise_rounds, "estimating the noise (rounds, at most)"):
        factors = variance_factors(graph, values, groups, gk, dims)
        rounds += 1
        noise, _ = scaled_noise(noise, noise.robot_sigmas(), factors, False)
        groups = []
        graph = graph_of(noise, groups)
        values, history = levenberg_marquardt(graph, values, options)
        if all(abs(v - 1.0) < 0.01 for v in factors.values()):
            break
    obs = [o for c in ds.captures for o in c.observations]
    est = NoiseEstimate(robot_rotation_deg=math.degrees(noise.robot_rotation_rad),
                        robot_translation_m=noise.robot_translation_m, rounds=rounds,
                        pixel_px=noise.pixel_px if any(o.corners is not None for o in obs) else None,
                        board_rotation_deg=math.degrees(noise.board_rotation_rad)
                        if any(o.board_pose is not None for o in obs) else None,
                        board_translation_m=noise.board_translation_m
                        if any(o.board_pose is not None for o in obs) else None)
    return graph, values, history, noise, est


def fit_multi(pb: MultiProblem) -> MultiResult:
    """The fit of ``pb`` by ``pb.options.method`` (the module docstring), without the outlier test."""
    import gtsam

    ds, options, init, held = pb.dataset, pb.options, pb.start, pb.held
    method = options.method
    refine = bool(options.refine_intrinsics)
    _, _, kb, _ = keys()
    nodes = nodes_of(ds)

    def graph_of(noise, groups=None):
        return multi_graph(ds, init, held, refine_intrinsics=refine, noise=noise, fixed=pb.fixed,
                           robust=options.robust, robust_threshold=options.robust_threshold, groups=groups)

    noise, est = ds.noise, None
    notes = list(pb.gauge_notes)
    if method == "nonlinear":
        graph = pose_error_graph(ds, init, held, pb.observed, fixed=pb.fixed)
        values = gtsam.Values()
        for n in nodes:
            values.insert(node_key(n), gtsam.Pose3(init[n.pose_name]))
        values, history = levenberg_marquardt(graph, values, options)
    else:
        graph = graph_of(noise)
        values = multi_values(ds, init, refine_intrinsics=refine)
        if method == "stochastic":
            values, history = levenberg_marquardt(graph, values, options)
            if options.estimate_noise:
                graph, values, history, noise, est = _estimate_noise(pb, values, history, graph_of)
        else:                                   # linear: the closed form as it is
            history = (graph.error(values),)
            notes.append(Note(LINEAR_COVARIANCE, None, "the linear method's covariance is that of the stochastic "
                                                       "model at the closed-form estimate, not of the closed form "
                                                       "itself: the closed form's own sigmas are usually larger"))
    poses = {n.pose_name: values.atPose3(node_key(n)).matrix() for n in nodes}
    if not all(np.all(np.isfinite(T)) for T in poses.values()):
        raise DegenerateError("the solve diverged (non-finite estimate)")
    B_corr = (ds.tool_poses if method == "nonlinear" else
              np.stack([values.atPose3(kb(i)).matrix() for i in range(len(ds.captures))]))
    used = ds
    if refine:
        used = ds.replace(cameras=tuple(replace(c, camera=Camera.from_vector(values.atVector(intrinsics_key(j)),
                                                                             c.camera.image_size))
                                        for j, c in enumerate(ds.cameras)))
    cov = diag = intr_sigma = None
    if options.covariance:
        Lam = multi_information(ds, graph, values, refine_intrinsics=refine)
        P = 6 * len(nodes)
        L_poses = Lam[:P, :P] - Lam[:P, P:] @ np.linalg.solve(Lam[P:, P:], Lam[P:, :P]) if refine else Lam
        held_names = tuple(f.name for f in gauge_holds(held) + list(pb.fixed))
        diag = diagnose(L_poses, tuple(n.pose_name for n in nodes), fixed=held_names)
        w = np.linalg.eigvalsh(Lam)
        if w[0] > 1e-13 * w[-1]:
            full = np.linalg.inv(Lam)
            cov = 0.5 * (full[:P, :P] + full[:P, :P].T)
            if refine:
                s_k = np.sqrt(np.maximum(np.diag(full[P:, P:]), 0.0))
                intr_sigma = {c.name: s_k[9 * j:9 * j + 9] for j, c in enumerate(ds.cameras)}
    per_cap, per_cam = _residuals(used, poses, B_corr)
    tot = [sum(p[0] for p in per_cap), sum(p[1] for p in per_cap)]
    if diag is not None and (diag.undetermined or diag.weak):
        notes.append(Note(UNDETERMINED, None, diag.message()))
    caps = tuple(CaptureResult(name=c.name, T_base_tool_corrected=B_corr[i], reprojection_rms_px=_rms(*per_cap[i]))
                 for i, c in enumerate(ds.captures))
    return MultiResult(poses=poses, covariance=cov, relative=relative_poses(ds, poses, cov),
                       cameras={c.name: (c.on, c.camera) for c in used.cameras}, intrinsics_refined=refine,
                       intrinsics_sigma=intr_sigma,
                       boards={b.name: b.on for b in ds.boards}, captures=caps, iterations=history,
                       reprojection_rms_px=_rms(*tot), per_camera_rms_px={k: _rms(*v) for k, v in per_cam.items()},
                       start_methods=dict(pb.how), held=tuple(n.pose_name for n in held),
                       fixed=tuple(f.name for f in pb.fixed), diagnosis=diag, warnings=tuple(notes),
                       source=ds.source, method=method, options=options_to_dict(options), noise=noise,
                       noise_estimated=est, start_poses={k: np.asarray(v) for k, v in init.items()})


def held_nodes(sets) -> list[Node]:
    """The nodes the free gauges hold (:func:`rwhe.estimation.multi_start.gauges`)."""
    return [g.held for g in sets if g.held is not None]
