"""The convention check's fit: the camera observations once (:func:`observations`), then per
reading (:func:`evaluate`) a closed form and a few Levenberg-Marquardt steps on the whitened
pose-chain errors, giving the normalised residual and HALCON's pose-chain RMS errors
(:mod:`rwhe.checks.conventions` says what they mean)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe import poses
from rwhe.checks.conventions_readings import RawPoses, Reading, interpret_poses
from rwhe.checks.conventions_report import Hypothesis
from rwhe.errors import InputError, RwheError
from rwhe.geometry import adjoint, skew
from rwhe.numeric import median
from rwhe.problem import Dataset, Noise
from rwhe.setups import Setup, invert

#: Median of the chi-square distribution with 6 degrees of freedom.
CHI2_6_MEDIAN = 5.348
#: Levenberg-Marquardt iterations of each fit.
ITERATIONS = 10

#: Largest noise rotation sigma (rad) a reading of the other angle unit may rescale the
#: file's sigmas to.
PLAUSIBLE_SIGMA_RAD = math.radians(2.0)


@dataclass(frozen=True)
class Observations:
    """The camera side of every usable capture, read once for all readings."""

    A: np.ndarray            # (n, 4, 4) T_camera_board as declared
    cov: np.ndarray          # (n, 6, 6) its covariance [w, v]
    pose_rows: np.ndarray    # indices of board_pose captures
    keep: np.ndarray         # indices into the dataset's captures


def observations(ds: Dataset) -> tuple[Observations, list[str]]:
    """``T_camera_board`` and its covariance per capture (the board pose, or PnP on the corners with
    the reprojection model's covariance), and a note per capture left out."""
    from rwhe.factors.reprojection import reprojection_residual

    notes, A, covs, keep, rows = [], [], [], [], []
    k = ds.camera.intrinsics_vector() if ds.camera is not None else None
    board_cov = np.diag(ds.noise.board_sigmas() ** 2)
    for i, c in enumerate(ds.captures):
        if c.board_pose is not None:
            rows.append(len(A))
            A.append(c.board_pose)
            covs.append(board_cov)
            keep.append(i)
        elif c.corners is not None and ds.camera is not None and ds.board is not None:
            from rwhe.vision.pnp import solve_pnp
            try:
                T = solve_pnp(c.corners, ds.board, ds.camera, fast=True)
                pts = ds.board.lookup(c.corners.ids)
                _, (J,), _ = reprojection_residual([T], [1], pts, c.corners.uv, k, ds.noise.pixel_px,
                                                   jacobians=True)
                covs.append(np.linalg.inv(J.T @ J + 1e-12 * np.eye(6)))
            except (RwheError, np.linalg.LinAlgError) as e:
                notes.append(f"capture {c.name}: left out ({e})")
                continue
            A.append(T)
            keep.append(i)
        else:
            notes.append(f"capture {c.name}: left out (no corners and no board pose)")
    if not A:
        return Observations(np.zeros((0, 4, 4)), np.zeros((0, 6, 6)), np.zeros(0, int), np.zeros(0, int)), notes
    return Observations(np.stack(A), np.stack(covs), np.array(rows, int), np.array(keep, int)), notes


# --------------------------------------------------------------------------- fitting


def _jr_inv(e: np.ndarray) -> np.ndarray:
    """Inverse right Jacobians of SE(3) (n, 6, 6) at tangents ``e`` (n, 6), to second order:
    ``Log(Exp(e) Exp(u)) = e + (I + ad_e / 2 + ad_e^2 / 12) u + O(u^2, |e|^3 u)``."""
    ad = np.zeros((len(e), 6, 6))
    W = skew(e[:, :3])
    ad[:, :3, :3] = W
    ad[:, 3:, 3:] = W
    ad[:, 3:, :3] = skew(e[:, 3:])
    return np.eye(6) + 0.5 * ad + ad @ ad / 12.0


def _closed_form(setup: Setup, B: np.ndarray, A: np.ndarray, noise: Noise):
    from rwhe.estimation.closed_form import initialise

    for method in (("auto",) if setup.scara else ("shah", "park", "tsai")):
        try:
            init = initialise(setup, B, A, method, rotation_sigma=noise.robot_rotation_rad,
                              translation_sigma=noise.robot_translation_m)
        except Exception:  # noqa: BLE001 - a closed form that breaks down on this reading just loses
            continue
        if np.all(np.isfinite(init.X)) and np.all(np.isfinite(init.Z)):
            return init.X, init.Z
    return None


def _fit(setup: Setup, B: np.ndarray, A: np.ndarray, cov_A: np.ndarray, noise: Noise) -> tuple:
    """(residual, translation rms m, rotation rms deg, X, Z) of the chain fit; inf where none.

    ``B`` (n, 4, 4) ``T_base_tool`` as this reading gives them, ``A`` (n, 4, 4)
    ``T_camera_board`` and ``cov_A`` (n, 6, 6) its covariance.  Closed form,
    then up to :data:`ITERATIONS` Levenberg-Marquardt steps on the whitened
    chain errors ``e_i = Log(inv(A_i) inv(X) C_i Z)``, ``C_i = B_i^s``, with
    ``X <- X Exp(dx)``, ``Z <- Z Exp(dz)``: ``de_i/dz = Jr^-1(e_i)`` and
    ``de_i/dx = -Jr^-1(e_i) Ad(inv(Z) inv(C_i) X)``.
    """
    fail = (math.inf, math.inf, math.inf)
    if not (np.all(np.isfinite(B)) and np.all(np.isfinite(A))):
        return fail
    start = _closed_form(setup, B, A, noise)
    if start is None:
        return fail
    X, Z = start
    C = B if setup.robot_sign > 0 else invert(B)
    Ci = invert(C)
    # covariance of e_i: the observation plus the robot reading carried through the chain
    #   s=+1: d chain / d B = Ad(inv(Z));  s=-1: -Ad(inv(inv(B) Z)) = -Ad(inv(Z) B)
    G = adjoint(np.broadcast_to(invert(Z), B.shape) if setup.robot_sign > 0 else invert(Z) @ B)
    S = cov_A + G @ np.diag(noise.robot_sigmas() ** 2) @ np.swapaxes(G, 1, 2)
    try:
        Lt = np.swapaxes(np.linalg.cholesky(np.linalg.inv(S)), 1, 2)   # S^-1 = L L^T; whiten with L^T
    except np.linalg.LinAlgError:
        return fail
    Ai = invert(A)

    def errors(X, Z):
        e = poses.se3_log(Ai @ invert(X) @ C @ Z)                    # (n, 6)
        return e, np.einsum("nij,nj->ni", Lt, e)

    e, r = errors(X, Z)
    cost, lam = float(np.sum(r ** 2)), 1e-4
    for _ in range(ITERATIONS):
        Jr = _jr_inv(e)
        J = np.concatenate([-Jr @ adjoint(invert(Z) @ Ci @ X), Jr], axis=2)   # (n, 6, 12)
        Jw = (Lt @ J).reshape(-1, 12)
        H, g = Jw.T @ Jw, Jw.T @ r.reshape(-1)
        improved = False
        for _ in range(8):
            try:
                step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            E = poses.se3_exp(np.stack([step[:6], step[6:]]))
            X_new, Z_new = X @ E[0], Z @ E[1]
            e_new, r_new = errors(X_new, Z_new)
            c_new = float(np.sum(r_new ** 2))
            if c_new < cost:
                small = cost - c_new < 1e-6 * cost
                X, Z, e, r, cost, improved = X_new, Z_new, e_new, r_new, c_new, True
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if not improved or small:
            break
    chi2 = np.sum(r ** 2, axis=1)
    residual = math.sqrt(float(median(chi2)) / CHI2_6_MEDIAN)
    implied = X @ A @ invert(Z)                                  # B^s implied by the camera's view
    if setup.robot_sign < 0:
        implied = invert(implied)
    dt = np.linalg.norm(implied[:, :3, 3] - B[:, :3, 3], axis=1)
    dr = poses.rotation_angle(np.swapaxes(B[:, :3, :3], 1, 2) @ implied[:, :3, :3])
    return (residual if math.isfinite(residual) else math.inf,
            float(np.sqrt(np.mean(dt ** 2))), float(np.degrees(np.sqrt(np.mean(np.square(dr))))), X, Z)



def evaluate(reading: Reading, raw: RawPoses, ds: Dataset, obs: Observations) -> Hypothesis:
    """The hypothesis of ``reading``: the raw numbers read its way, the chain fitted to them."""
    def done(res=(math.inf, math.inf, math.inf)) -> Hypothesis:
        return Hypothesis(reading.key, reading.description, reading.fix, *res[:3],
                          *(res[3:] if len(res) > 3 else (None, None)))

    keep = obs.keep
    try:
        if (reading.fmt, reading.order, reading.angle_unit) == (raw.pose_format, raw.euler_order, raw.angle_unit):
            B = np.stack([ds.captures[i].tool_pose for i in keep])
            A = obs.A.copy()
        else:
            B = interpret_poses([raw.tool[i] for i in keep], reading.fmt, reading.order, raw.length_unit,
                           reading.angle_unit)
            A = obs.A.copy()
            if len(obs.pose_rows):
                A[obs.pose_rows] = interpret_poses([raw.board[keep[j]] for j in obs.pose_rows], reading.fmt,
                                              reading.order, raw.length_unit, reading.angle_unit)
    except InputError:
        return done()
    cov = obs.cov
    if reading.tool_inverted:
        B = invert(B)
    if reading.tool_scale != 1.0:
        B = B.copy()
        B[:, :3, 3] *= reading.tool_scale
    if reading.board_inverted and len(obs.pose_rows):
        r = obs.pose_rows
        Ad = adjoint(A[r])                      # inv(A Exp(d)) = inv(A) Exp(-Ad(A) d)
        cov = cov.copy()
        cov[r] = Ad @ cov[r] @ np.swapaxes(Ad, 1, 2)
        A[r] = invert(A[r])
    noise = ds.noise
    f = poses.ANGLE_UNITS[reading.angle_unit] / poses.ANGLE_UNITS[raw.angle_unit]
    if (f != 1.0 and raw.noise_rotations
            and max(noise.robot_rotation_rad, noise.board_rotation_rad) * f <= PLAUSIBLE_SIGMA_RAD):
        # the file's noise rotations are written in its angle unit, so they change with it (the
        # true reading of a rad-declared-as-deg file would be judged by sigmas 57x too tight);
        # only to plausible values: a wrong reading must not win by a loose yardstick
        noise = replace(noise, robot_rotation_rad=noise.robot_rotation_rad * f,
                        board_rotation_rad=noise.board_rotation_rad * f)
        if len(obs.pose_rows):
            cov = cov.copy()
            cov[obs.pose_rows] = np.diag(noise.board_sigmas() ** 2)
    return done(_fit(ds.setup, B, A, cov, noise))

