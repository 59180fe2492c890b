"""The noise model from the data: variance-component estimation (Foerstner) of the
robot's rotation and translation sigmas, the pixel sigma and the board-pose sigmas
(HALCON's tool_rotation_deviation / tool_translation_deviation), and the noise a
solve finally used.

:func:`estimate_noise` re-solves the stochastic graph with the sigmas scaled by
:func:`variance_factors` until they settle (``SolveOptions.noise_rounds`` at most);
:func:`noise_estimate` reports them (:class:`rwhe.result.NoiseEstimate`);
:func:`noise_used` is the noise a result says its final solve used; :func:`pnp_pixel_sigma` the
corner noise from each capture's own PnP fit (no robot involved).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rwhe.estimation.model import keys, stochastic_graph
from rwhe.estimation.optimize import levenberg_marquardt
from rwhe.problem import SIGMA_BOUNDS, Noise
from rwhe.progress import track
from rwhe.result import NoiseEstimate


def estimate_noise(pb, graph, groups, values, history, noise: Noise, robot_sigmas: np.ndarray):
    """Re-estimate the noise from the residuals of the solved stochastic graph (``graph``,
    ``groups`` from :func:`rwhe.estimation.model.stochastic_graph`, ``values`` its solution,
    ``history`` its errors per iteration)
    and solve again, up to ``pb.options.noise_rounds`` times, until every variance factor is
    within 1 % of 1.  Returns ``(graph, values, history, noise, robot_sigmas, rounds)`` of
    the last solve."""
    options = pb.options
    kx, kz, _, kk = keys()
    rounds = 0
    for _ in track(range(options.noise_rounds), options.noise_rounds, "estimating the noise (rounds, at most)"):
        gk = [kx, kz] + ([kk] if options.refine_intrinsics else [])
        dims = [6, 6] + ([9] if options.refine_intrinsics else [])
        if pb.kinematic is not None:                # the kinematic parameters are global too
            from rwhe.estimation.kinematic import params_key
            gk.append(params_key())
            dims.append(pb.kinematic.n_free)
        factors = variance_factors(graph, values, groups, gk, dims)
        rounds += 1
        noise, robot_sigmas = scaled_noise(noise, robot_sigmas, factors, pb.dataset.setup.scara)
        graph, groups = stochastic_graph(pb, noise, robot_sigmas)
        values, history = levenberg_marquardt(graph, values, options)
        if all(abs(v - 1.0) < 0.01 for v in factors.values()):
            break
    return graph, values, history, noise, robot_sigmas, rounds


def noise_estimate(dataset, noise: Noise, robot_sigmas: np.ndarray, rounds: int,
                   kinematic: bool = False) -> NoiseEstimate:
    """What :func:`estimate_noise` found, in the file's units; the pixel sigma only with
    corners, the board-pose sigmas only with board poses; with ``kinematic`` (the robot
    poses through the joint readings) the joint sigma instead of the robot's."""
    if kinematic:
        est = NoiseEstimate(joints_deg=math.degrees(noise.joint_rad), joints_m=noise.joint_m, rounds=rounds)
    else:
        est = NoiseEstimate(robot_rotation_deg=math.degrees(robot_sigmas[2]),
                            robot_translation_m=float(robot_sigmas[3]), rounds=rounds)
    if dataset.has_corners:
        est = replace(est, pixel_px=noise.pixel_px)
    if dataset.has_board_poses:
        est = replace(est, board_rotation_deg=math.degrees(noise.board_rotation_rad),
                      board_translation_m=noise.board_translation_m)
    return est


def variance_factors(graph, values, groups, global_keys, dims) -> dict[str, float]:
    """Variance-component estimates: per noise group, the factor by which its
    variance should be scaled, ``r^T r / redundancy`` (Foerstner).

    Redundancy of a whitened row = 1 - its diagonal element of the hat
    matrix ``A Sigma A^T``, with Sigma the joint marginal of the factor's
    variables, from the per-capture Schur structure (linear in the captures).
    """
    parts = variance_components(graph, values, groups, global_keys, dims)
    return {g: rr / red for g, (rr, red) in parts.items() if g and red > 1.0}


def variance_components(graph, values, groups, global_keys, dims, *, ungrouped: bool = False) -> dict:
    """Per noise group ``(r^T r, redundancy)`` of :func:`variance_factors`; with ``ungrouped`` the
    factors without a group (priors: the kinematic parameters', the held components') too, as group
    ``""`` (a diagnosis: their sigmas are given, not estimated)."""
    from rwhe.estimation.degeneracy import linear_system

    ls = linear_system(graph, values, global_keys, dims)
    Sgg = ls.covariance()
    out: dict[str, list] = {}
    for i in range(graph.size()):
        if not groups[i] and not ungrouped:
            continue
        h = ls.hat_diagonal(i, Sgg)
        b = ls.rows[i][1]
        names = groups[i] or ("",) * len(b)
        for g in set(names):
            rows = np.array([gg == g for gg in names])
            acc = out.setdefault(g, [0.0, 0.0])
            acc[0] += float(np.sum(b[rows] ** 2))
            acc[1] += float(np.sum(1.0 - h[rows]))
    return {g: (rr, red) for g, (rr, red) in out.items()}


def scaled_noise(noise: Noise, robot_sigmas: np.ndarray, factors: dict[str, float], scara: bool):
    """The sigmas scaled by the variance factors, kept inside SIGMA_BOUNDS (noise-free
    residuals would drive a sigma to 0 and the information to infinity)."""
    def scaled(sigma, group, kind):
        lo, hi = SIGMA_BOUNDS[kind]
        f = factors.get(group, 1.0)
        return min(max(sigma * math.sqrt(f if math.isfinite(f) else 1.0), lo), hi)

    sr = robot_sigmas.copy()
    sr[2 if scara else 0:3] = [scaled(v, "robot_rotation", "rotation") for v in sr[2 if scara else 0:3]]
    sr[3:] = [scaled(v, "robot_translation", "translation") for v in sr[3:]]
    noise = replace(noise,
                    pixel_px=scaled(noise.pixel_px, "pixel", "pixel"),
                    board_rotation_rad=scaled(noise.board_rotation_rad, "board_rotation", "rotation"),
                    board_translation_m=scaled(noise.board_translation_m, "board_translation", "translation"),
                    robot_rotation_rad=float(sr[2]), robot_translation_m=float(sr[3]),
                    joint_rad=scaled(noise.joint_rad, "joints", "rotation"),
                    joint_m=scaled(noise.joint_m, "joints", "translation"))
    return noise, sr



def noise_used(noise: Noise, estimated: NoiseEstimate | dict | None, robot_sigmas: np.ndarray | None) -> Noise:
    """The priors the final solve used: the dataset's, with the estimated sigmas where it estimated them.
    (The robot's from the final ``robot_sigmas`` where given: rz and tx, which SCARA's held rx, ry
    leave alone; else from ``estimated``.)"""
    est = estimated or {}
    ch = {}
    if robot_sigmas is not None:
        ch.update(robot_rotation_rad=float(robot_sigmas[2]), robot_translation_m=float(robot_sigmas[3]))
    elif "robot_rotation_deg" in est:
        ch.update(robot_rotation_rad=math.radians(est["robot_rotation_deg"]),
                  robot_translation_m=est["robot_translation_m"])
    if "pixel_px" in est:
        ch["pixel_px"] = est["pixel_px"]
    if "board_rotation_deg" in est:
        ch.update(board_rotation_rad=math.radians(est["board_rotation_deg"]),
                  board_translation_m=est["board_translation_m"])
    if "joints_deg" in est:
        ch.update(joint_rad=math.radians(est["joints_deg"]), joint_m=est["joints_m"])
    return replace(noise, **ch)


def pnp_pixel_sigma(dataset, poses=None) -> float | None:
    """The corner noise from each capture's own PnP residual: ``sqrt(sum r^2 / sum (2N - 6))``,
    no robot involved; None without corners.  ``poses``: each capture's PnP ``T_camera_board``
    (n, 4, 4) where the caller has them (the solve's observed board poses,
    :func:`rwhe.estimation.observations.observed_board_poses`), else PnP here."""
    from rwhe.factors.reprojection import corner_residuals_px_many
    from rwhe.vision.detection import solve_pnp

    k = dataset.camera.intrinsics_vector() if dataset.camera is not None else None
    chains, points, uv = [], [], []
    for i, c in enumerate(dataset.captures):
        if c.corners is None:
            continue
        if poses is not None:
            T = poses[i]
        else:
            try:
                T = solve_pnp(c.corners, dataset.board, dataset.camera)
            except Exception:                       # noqa: BLE001, S112 - a capture PnP cannot fit: not counted
                continue
        chains.append([T])
        points.append(dataset.board.lookup(c.corners.ids))
        uv.append(c.corners.uv)
    # every capture's residuals in one vectorised pass (one by one: 2.5 ms at 30 x 88 corners, together 1.2 ms)
    res = corner_residuals_px_many(chains, [1], points, uv, k)
    ss = sum(float(np.sum(r ** 2)) for r in res)
    dof = sum(r.size - 6 for r in res)                 # r is (N, 2): 2N residuals less the pose's 6
    return math.sqrt(ss / dof) if dof > 0 else None
