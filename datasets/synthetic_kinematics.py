"""Synthetic captures from joint angles through a robot whose kinematics differ from its nominal
table: the oracle of the kinematic calibration (issue 15).

``simulate_kinematic(robot, setup, ...)``: the nominal chain (UR5e from Universal Robots'
DH table, FR3 from Franka's modified DH table), true error parameters
(:mod:`rwhe.robot.chain`'s 7 per joint, each ``+-rotation_deg`` or ``+-translation_m``
with random signs; offsets ``+-rotation_deg``), a scene (X, Z, camera, board) built around
a home configuration where the camera sees the board, and captures at joint
configurations found by inverse kinematics of the true chain to views of a spherical cap
over the board (each view at a seeded random direction within ``max_tilt_deg`` of the
board normal, distance and roll, then kept only where at least ``min_corners`` corners are
in the image).  The readings: ``q_read = q_true + N(0, joint_sigma^2)``; corners with
``N(0, pixel_px^2)``; each capture's ``tool_pose`` is the NOMINAL forward kinematics of its
readings (what a reader of the file computes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rwhe.factors.projection import project
from rwhe.poses import se3_exp, so3_exp
from rwhe.problem import Capture, Corners, Dataset, Noise
from rwhe.setups import Setup, invert

#: joint limits of the FR3 (rad, Franka's specifications)
FR3_LIMITS = ((-2.74, 2.74), (-1.78, 1.78), (-2.90, 2.90), (-3.04, -0.15), (-2.81, 2.81), (0.54, 4.52), (-3.02, 3.02))
#: home configurations: eye-in-hand the tool points down at the table, eye-to-hand it holds the board up
HOME = {"UR5e": (0.0, -1.75, 1.6, -1.42, -1.57, 0.0), "FR3": (0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785)}
HOME_ETH = {"UR5e": (0.0, -1.75, 1.6, -1.42, 1.57, 0.0), "FR3": (0.0, -0.3, 0.0, -2.2, 0.0, 3.4, 0.785)}


def nominal_chain(robot: str):
    """The nominal :class:`rwhe.robot.chain.Chain` of a built-in model (``"UR5e"``, ``"FR3"``:
    :func:`rwhe.robot.kinematics.robot`) with its joint limits (dof, 2)."""
    from rwhe.robot.chain import from_dh
    from rwhe.robot.kinematics import robot as builtin

    chain = from_dh(builtin(robot))
    if robot == "FR3":
        return chain, np.array(FR3_LIMITS)
    return chain, np.tile([-2 * math.pi, 2 * math.pi], (chain.dof, 1))


def true_parameters(chain, rng, rotation_deg: float = 0.05, translation_m: float = 0.0005) -> np.ndarray:
    """Error parameters (7 dof,): each rotation and offset ``+-rotation_deg``, each translation
    ``+-translation_m`` (random signs)."""
    mag = np.tile(np.r_[np.full(3, math.radians(rotation_deg)), np.full(3, translation_m),
                        math.radians(rotation_deg)], chain.dof)
    return mag * rng.choice([-1.0, 1.0], size=mag.size)


def inverse_kinematics(chain, params, target: np.ndarray, q0: np.ndarray, iterations: int = 100):
    """Joint values (dof,) with ``chain.forward(q, params) == target`` by damped least squares from
    ``q0``; None where it does not converge to 1e-10."""
    from rwhe.geometry import se3_log

    q = np.array(q0, float)
    for _ in range(iterations):
        T, _, J = chain.forward(q, params, jacobians=True)
        e = se3_log(invert(T) @ target)
        if np.linalg.norm(e) < 1e-10:
            return q
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
    return None


@dataclass(frozen=True, eq=False)
class KinematicTruth:
    """The generator's truth: X, Z, the nominal chain, the true parameters, the true joints."""

    X: np.ndarray
    Z: np.ndarray
    nominal: object
    params: np.ndarray
    joints: np.ndarray            # (n, dof) true joint values of the captures
    limits: np.ndarray
    setup: str = "eye_in_hand"

    @property
    def chain(self):
        return self.nominal.perturbed(self.params)


def _scene(setup: Setup, chain, params, home, board, distance_m):
    """X and Z such that at ``home`` the camera looks straight at the board centre from ``distance_m``."""
    from rwhe.datasets.synthetic import look_at

    B0 = chain.forward(np.asarray(home, float), params)
    V0 = look_at(board.center + np.array([0.0, 0.0, -distance_m]), board.center, 0.0, up=np.array([0.0, -1.0, 0.0]))
    if setup.moving_camera:            # camera 6 cm beside the flange, looking along the tool's z
        X = np.eye(4)
        X[:3, 3] = [0.06, 0.0, 0.05]
        X[:3, :3] = so3_exp(np.array([0.0, 0.0, math.pi / 2]))
        Z = B0 @ X @ invert(V0)        # T_base_board = T_base_camera @ T_camera_board
    else:                              # board 5 cm off the flange, facing along the tool's z
        Z = np.eye(4)
        Z[:3, 3] = [-board.center[0], -board.center[1], 0.05]
        Z[:3, :3] = np.diag([1.0, -1.0, -1.0])
        X = B0 @ Z @ V0                # T_base_camera = T_base_board @ T_board_camera
    return X, Z


def simulate_kinematic(robot: str = "UR5e", setup: Setup | str = Setup.EYE_IN_HAND, *, n_captures: int = 30,
                       seed: int = 0, rng=None, params=None, joint_sigma_deg: float = 0.005, pixel_px: float = 0.3,
                       rotation_deg: float = 0.05, translation_m: float = 0.0005, distance_m: float = 0.45,
                       max_tilt_deg: float = 40.0, min_corners: int = 40, camera=None, board=None,
                       freeze=(), noise: Noise | None = None) -> tuple[Dataset, KinematicTruth]:
    """A synthetic dataset with joint readings and its truth (see the module docstring).

    ``freeze``: joint indices (0-based) held at their home value in every capture (the
    degenerate plans); the other joints are then spread about home (normal, 0.25 rad) instead
    of aimed at views, and kept where the board is seen.  ``noise``: the dataset's priors
    (default: the generated pixel and joint sigmas, rwhe's robot sigmas)."""
    from rwhe.datasets.synthetic import default_board, default_camera, look_at

    setup = Setup.parse(setup)
    rng = rng if rng is not None else np.random.default_rng(seed)
    camera = camera or default_camera()
    board = board or default_board()
    chain, limits = nominal_chain(robot)
    p = true_parameters(chain, rng, rotation_deg, translation_m) if params is None else np.asarray(params, float)
    home = np.array((HOME if setup.moving_camera else HOME_ETH)[robot], float)
    true_chain = chain.perturbed(p)         # the same forward kinematics as chain.forward(q, p), faster
    X, Z = _scene(setup, true_chain, None, home, board, distance_m)
    k_vec = camera.intrinsics_vector()
    w, h = camera.image_size
    free = np.array([i not in freeze for i in range(chain.dof)])
    Q, caps = [], []
    tries = 0
    while len(Q) < n_captures:
        tries += 1
        if tries > 200 * n_captures:
            raise RuntimeError(f"found only {len(Q)} reachable views of {n_captures}")
        tilt = math.radians(max_tilt_deg) * math.sqrt(rng.uniform())
        az = rng.uniform(0, 2 * math.pi)
        d = distance_m * rng.uniform(0.85, 1.15)
        eye = board.center + d * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az),
                                           -math.cos(tilt)])
        V = look_at(eye, board.center + np.r_[rng.normal(size=2) * 0.02, 0.0], rng.uniform(-0.6, 0.6),
                    up=np.array([0.0, -1.0, 0.0]))
        target = Z @ V @ invert(X) if setup.moving_camera else X @ invert(V) @ invert(Z)
        seed_q = home + np.where(free, rng.normal(size=chain.dof) * 0.2, 0.0)
        if freeze:                  # the frozen joints at home, the others spread about it
            q = home + np.where(free, rng.normal(size=chain.dof) * 0.25, 0.0)
        else:
            q = inverse_kinematics(true_chain, None, target, seed_q)
        if q is None or np.any(q < limits[:, 0]) or np.any(q > limits[:, 1]):
            continue
        B = true_chain.forward(q)
        T = invert(X) @ (invert(B) if setup.moving_camera else B) @ Z
        P = board.points @ T[:3, :3].T + T[:3, 3]
        uv = project(P, k_vec)
        ok = (P[:, 2] > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        if ok.sum() < min_corners:
            continue
        uv = uv + rng.normal(size=uv.shape) * pixel_px
        q_read = q + rng.normal(size=q.shape) * math.radians(joint_sigma_deg)
        Q.append(q)
        caps.append(Capture(tool_pose=chain.forward(q_read), corners=Corners(board.ids[ok], uv[ok]),
                            name=f"{len(caps):03d}", joints=q_read))
    noise = noise or Noise(pixel_px=pixel_px, joint_rad=math.radians(joint_sigma_deg))
    ds = Dataset(setup=setup, captures=tuple(caps), camera=camera, board=board, noise=noise,
                 source="<synthetic kinematics>", kinematics=chain)
    return ds, KinematicTruth(X, Z, chain, p, np.stack(Q), limits, setup.value)


def heldout_joints(truth: KinematicTruth, dataset: Dataset, n: int, rng, joint_sigma_deg: float = 0.005, **kw):
    """``n`` new joint configurations of the same scene: (true joints (n, dof), readings (n, dof),
    true ``T_camera_board`` (n, 4, 4))."""
    ds, tr = simulate_kinematic(truth.nominal.name or "UR5e", dataset.setup, n_captures=n, rng=rng,
                                params=truth.params, joint_sigma_deg=joint_sigma_deg, **kw)
    assert np.allclose(tr.X, truth.X) and np.allclose(tr.Z, truth.Z)
    T = []
    for q in tr.joints:
        B = truth.chain.forward(q)
        T.append(invert(tr.X) @ (invert(B) if ds.setup.moving_camera else B) @ tr.Z)
    return tr.joints, np.stack([c.joints for c in ds.captures]), np.stack(T)


__all__ = ["FR3_LIMITS", "KinematicTruth", "equivalent_parameters", "heldout_joints", "inverse_kinematics",
           "nominal_chain", "simulate_kinematic", "true_parameters"]


def equivalent_parameters(truth: KinematicTruth, free: np.ndarray, Q: np.ndarray | None = None, iterations: int = 4):
    """The truth in the calibration's own terms: the error parameters with only ``free`` (7 dof,) set
    whose forward kinematics equals the true chain's up to a constant tool-side and base-side
    pose (what X and Z take up), fitted by Gauss-Newton over configurations ``Q`` (default: the
    truth's and 50 random ones).  Returns ``(params (7 dof,), X, Z)`` with X and Z the unknowns
    that, with those parameters, give the same ``T_camera_board`` as the truth."""
    from rwhe.geometry import se3_log

    chain = truth.nominal
    rng = np.random.default_rng(1)
    if Q is None:
        lo, hi = np.maximum(truth.limits[:, 0], -math.pi), np.minimum(truth.limits[:, 1], math.pi)
        Q = np.vstack([truth.joints, rng.uniform(lo, hi, (50, chain.dof))])
    B_true = chain.forward(Q, truth.params)
    idx = np.flatnonzero(free)
    x = np.r_[truth.params[idx], np.zeros(12)]

    def residual(x):
        p = np.zeros(chain.n_params)
        p[idx] = x[:len(idx)]
        xi, eta = x[len(idx):len(idx) + 6], x[len(idx) + 6:]
        ref = se3_exp(eta) @ B_true @ se3_exp(xi)
        return se3_log(invert(ref) @ chain.forward(Q, p)).reshape(-1)

    for _ in range(iterations):
        r = residual(x)
        J = np.stack([(residual(x + 1e-7 * e) - r) / 1e-7 for e in np.eye(len(x))], axis=1)
        x = x - np.linalg.lstsq(J, r, rcond=None)[0]
    assert np.abs(residual(x)).max() < 1e-9, "the held parameters are not absorbed exactly"
    p = np.zeros(chain.n_params)
    p[idx] = x[:len(idx)]
    xi, eta = x[len(idx):len(idx) + 6], x[len(idx) + 6:]
    if Setup.parse(truth.setup).moving_camera:
        return p, se3_exp(-xi) @ truth.X, se3_exp(eta) @ truth.Z
    return p, se3_exp(eta) @ truth.X, se3_exp(-xi) @ truth.Z
