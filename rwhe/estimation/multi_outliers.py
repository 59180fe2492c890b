"""Outlier captures of a several-camera problem: the test and the decision
(``SolveOptions.outliers``), as for one camera (:mod:`rwhe.estimation.outliers`).

:func:`multi_flags` fits with a robust loss on every robot prior, board pose and corner set
(``robust_capture`` of :func:`rwhe.estimation.multi_model.multi_graph`; the ``nonlinear``
method: a Cauchy loss on every pose-chain error), starting from the plain fit, and names the
captures whose standardised residuals exceed ``outlier_threshold`` sigmas: the robot reading
against the corrected robot pose (6 dof), the corners of every view (a normal score of their
chi-square, :func:`rwhe.estimation.model.corner_chi2_limit`), every board pose, and with
``nonlinear`` every view's pose-chain error.  :func:`with_multi_outlier_decision` repeats the
test on the rest while it finds more (``OUTLIER_ROUNDS``) and then drops the named captures
and solves again, or flags them; more than ``OUTLIER_MAX_FRACTION`` of the captures named is
no outlier problem: the plain fit stands and a warning says the noise model does not fit.

As for one camera, robot readings that fail only as their neighbours' do are a systematic
error, kept and named in one warning (:func:`rwhe.estimation.outliers.shared_readings`, on the
corrected robot poses of the robust fit); and with ``estimate_noise`` the captures are judged
by the noise the data show without their suspects (:func:`clean_noise`: estimated on all
captures, the suspects named under that, estimated again without them).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rwhe.errors import DegenerateError
from rwhe.estimation.model import corner_chi2_limit, keys
from rwhe.estimation.multi_fit import MultiProblem, corner_residuals
from rwhe.estimation.multi_model import (
    multi_graph,
    multi_values,
    node_key,
    observation_links,
    pose_chain_covariance,
    pose_error_graph,
)
from rwhe.estimation.multi_start import nodes_of
from rwhe.estimation.optimize import levenberg_marquardt
from rwhe.estimation.outliers import (
    OUTLIER_DROPPED,
    OUTLIER_MAX_FRACTION,
    OUTLIER_ROUNDS,
    ROBUST_MIN_ERROR,
    flagged,
    noise_model_warning,
    pose_delta,
    shared_readings,
    shared_warning,
    too_many_outliers,
)
from rwhe.factors.chain import evaluate
from rwhe.factors.posechain import pose_residual, sqrt_information
from rwhe.geometry import inverse, se3_log
from rwhe.result import NoiseEstimate, Note, Outlier, options_to_dict
from rwhe.result.multi import MultiResult

__all__ = ["multi_flags", "clean_noise", "with_multi_outlier_decision", "OUTLIER_MAX_FRACTION"]


def _view(o) -> str:
    return f"{o.camera} on {o.board}"


def multi_flags(pb: MultiProblem, plain: MultiResult, noise=None, shared: list | None = None
                ) -> list[tuple[int, Note]]:
    """``[(capture index, reason)]`` of the captures the robust fit (started at ``plain``, the
    plain fit of ``pb``) finds inconsistent with the rest (the module docstring), judged by
    ``noise`` (default: ``plain``'s estimate where it estimated one, else the dataset's).  Robot
    readings that fail as their neighbours' do are not returned but appended to ``shared``
    (if given), as :func:`rwhe.estimation.outliers.robust_flags` does."""
    import gtsam

    ds, options = pb.dataset, pb.options
    if noise is None:
        noise = (NoiseEstimate.from_dict(plain.noise_estimated).applied_to(ds.noise) if plain.noise_estimated
                 else ds.noise)
    thr = options.outlier_threshold
    ropts = replace(options, estimate_noise=False, outliers=None, min_error=max(options.min_error, ROBUST_MIN_ERROR))
    start = dict(plain.poses)
    _, _, kb, _ = keys()
    nodes = nodes_of(ds)
    if options.method == "nonlinear":
        graph = pose_error_graph(ds, start, pb.held, pb.observed, fixed=pb.fixed, noise=noise, robust=True)
        v0 = gtsam.Values()
        for n in nodes:
            v0.insert(node_key(n), gtsam.Pose3(start[n.pose_name]))
        values, _ = levenberg_marquardt(graph, v0, ropts)
        B = ds.tool_poses
    else:
        graph = multi_graph(ds, start, pb.held, noise=noise, fixed=pb.fixed, robust_capture=True,
                            outlier_threshold=thr)
        # as for one camera (rwhe.estimation.outliers.name_outliers): the plain fit's poses, and its
        # corrected robot poses only with estimate_noise; else the readings (a view whose corners are
        # listed in reverse turns the plain fit's robot pose by 180 deg, which would blame the reading)
        B0 = np.stack([c.T_base_tool_corrected for c in plain.captures]) if options.estimate_noise else None
        values, _ = levenberg_marquardt(graph, multi_values(ds, start, robot=B0), ropts)
        B = np.stack([values.atPose3(kb(i)).matrix() for i in range(len(ds.captures))])
    poses = {n.pose_name: values.atPose3(node_key(n)).matrix() for n in nodes}
    sig = noise.robot_sigmas()
    board_R = sqrt_information(np.diag(noise.board_sigmas() ** 2))
    A = {(i, cam, brd): T for (cam, brd), views in pb.observed.items() for i, T in views}
    out = []
    for i, c in enumerate(ds.captures):
        codes, reasons = [], []
        if options.method != "nonlinear":
            d = float(np.linalg.norm(se3_log(inverse(c.tool_pose) @ B[i]) / sig))
            if d > thr:
                dr, dt = pose_delta(c.tool_pose, B[i])
                codes.append("robot_pose")
                reasons.append(f"robot pose inconsistent with the rest ({d:.1f} sigma: {dr:.2f} deg, "
                               f"{dt * 1e3:.1f} mm from the reading)")
        for o in c.observations:
            links = observation_links(ds, i, o, B[i])
            mats = ([poses[ds.camera(o.camera).pose_name]] + ([links[1].pose] if len(links) == 3 else [])
                    + [poses[ds.board(o.board).pose_name]])
            implied = evaluate(mats, [l.sign for l in links])[0]
            if options.method == "nonlinear":
                R = sqrt_information(pose_chain_covariance(ds, i, o, A[(i, o.camera, o.board)], poses, noise))
                e = float(np.linalg.norm(pose_residual([implied], [1], A[(i, o.camera, o.board)], R)))
                if e > thr:
                    codes.append("pose_chain")
                    reasons.append(f"{_view(o)}: pose chain inconsistent with the rest ({e:.1f} sigma)")
            elif o.corners is not None:
                r = corner_residuals(ds, poses, B, i, o) / noise.pixel_px
                if float(np.sum(r ** 2)) > corner_chi2_limit(r.size, thr):
                    codes.append("board_detection")
                    reasons.append(f"{_view(o)}: board detection inconsistent (corner RMS "
                                   f"{noise.pixel_px * math.sqrt(np.mean(r ** 2)):.2f} px, model "
                                   f"{noise.pixel_px:.2f} px)")
            else:
                e = float(np.linalg.norm(pose_residual([implied], [1], o.board_pose, board_R)))
                if e > thr:
                    dr, dt = pose_delta(o.board_pose, implied)
                    codes.append("board_pose")
                    reasons.append(f"{_view(o)}: board pose inconsistent with the rest ({e:.1f} sigma: "
                                   f"{dr:.2f} deg, {dt * 1e3:.1f} mm from the observed pose)")
        if reasons:
            out.append((i, Note("+".join(dict.fromkeys(codes)), c.name, "; ".join(reasons))))
    if options.method == "nonlinear":
        return out
    common = shared_readings(ds.tool_poses, B, sig, out, thr)
    if shared is not None:
        shared.extend((i, why) for i, why in out if i in common)
    return [(i, why) for i, why in out if i not in common]


def clean_noise(pb: MultiProblem, plain: MultiResult, solve):
    """The noise the outlier test judges by with ``estimate_noise``: ``plain``'s estimate (all
    captures), or, where the robust fit under it names suspects and at least half of the captures
    (and 3) remain, the estimate of ``solve`` on the others (:func:`rwhe.estimation.outliers.
    with_clean_noise_estimate` for one camera: gross outliers inflate the first estimate)."""
    ds = pb.dataset
    noise = NoiseEstimate.from_dict(plain.noise_estimated).applied_to(ds.noise)
    suspects = dict(multi_flags(pb, plain, noise))
    keep = [i for i in range(len(ds.captures)) if i not in suspects]
    if suspects and len(keep) >= max(3, len(ds.captures) // 2):
        clean = solve(ds.replace(captures=tuple(ds.captures[i] for i in keep)), replace(pb.options, outliers=None))
        noise = NoiseEstimate.from_dict(clean.noise_estimated).applied_to(ds.noise)
    return noise


def with_multi_outlier_decision(pb: MultiProblem, fit, solve) -> MultiResult:
    """Apply ``pb.options.outliers`` ("drop" or "flag"): ``fit(pb)`` is the plain fit,
    ``solve(dataset, options)`` the whole several-camera solve (a drop solves the rest again)."""
    ds, options = pb.dataset, pb.options
    n = len(ds.captures)
    plain = fit(pb)
    noise = clean_noise(pb, plain, solve) if options.estimate_noise else ds.noise
    named: dict[int, Note] = {}
    shared: dict[int, Note] = {}
    keep = list(range(n))
    sub, sub_fit = pb, plain
    for _ in range(OUTLIER_ROUNDS):
        common: list = []
        found = [(keep[j], why) for j, why in multi_flags(sub, sub_fit, noise, common)]
        shared.update((keep[j], why) for j, why in common)
        if not found:
            break
        named.update(found)
        failing = {**shared, **named}       # the readings a systematic error explains fail the model too
        if too_many_outliers(failing, n):
            warn = noise_model_warning(failing, n, options)
            return replace(plain, warnings=(warn,) + plain.warnings, options=options_to_dict(options))
        keep = [i for i in keep if i not in named]
        if len(keep) < 3:
            break
        sub_ds = ds.replace(captures=tuple(ds.captures[i] for i in keep))
        sub_fit = solve(sub_ds, replace(options, outliers=None))
        sub = replace(pb, dataset=sub_ds, observed={k: [(keep.index(i), T) for i, T in v if i in keep]
                                                    for k, v in pb.observed.items()},
                      start=dict(sub_fit.poses))
    kept = shared_warning(ds, sorted((i, w) for i, w in shared.items() if i not in named))
    if not named:
        return replace(plain, warnings=kept + plain.warnings) if kept else plain
    named_list = sorted(named.items())
    names = [c.name for c in ds.captures]
    if options.outliers == "drop":
        if len(keep) < 3:
            raise DegenerateError(f"{len(named)} of {n} captures are outliers: too few remain")
        result = sub_fit
        dropped = tuple(Outlier(names[i], f"dropped: {why}", dropped=True, codes=tuple(why.code.split("+")))
                        for i, why in named_list)
        warn = tuple(Note(OUTLIER_DROPPED, o.name, f"capture {o.name} {o.reason}") for o in dropped)
        return replace(result, outliers=dropped, warnings=warn + kept + result.warnings,
                       options=options_to_dict(options))
    return replace(flagged(plain, names, named_list, kept), options=options_to_dict(options))
