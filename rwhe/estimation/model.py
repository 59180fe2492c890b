"""The model every estimator builds on: keys, the chain per setup, held components, robot
sigmas, the factors of one capture, and the graphs of the two fixed-target models.

Variables (GTSAM keys, :func:`keys`): ``x0`` the camera pose X (``T_tool_camera`` or
``T_base_camera``), ``z0`` the board pose Z (``T_base_board`` or ``T_tool_board``),
``b<i>`` the true robot pose ``T_base_tool`` of capture i, ``k0`` the intrinsics
[fx fy cx cy k1 k2 p1 p2 k3] when they are refined.  Every capture obeys
``T_camera_board_i = inv(X) @ B_i^s @ Z`` (:func:`links_for`) with ``s = -1``
eye-in-hand and ``s = +1`` eye-to-hand.

The batch solver (:mod:`rwhe.estimation.batch`), the incremental session, the
recording and the study build their graphs from :func:`capture_factors`,
:func:`held_component_factors` and :func:`robot_sigmas` alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, NamedTuple

import numpy as np

from rwhe.errors import InputError
from rwhe.estimation.closed_form import Initial
from rwhe.factors.chain import Link
from rwhe.factors.posechain import pose_factor
from rwhe.factors.priors import COMPONENTS, FIX_SIGMA, component_factor
from rwhe.factors.reprojection import ReprojectionBatch, reprojection_factor
from rwhe.factors.robust import BlockLoss
from rwhe.geometry import adjoint
from rwhe.problem import Dataset, Noise
from rwhe.setups import Setup, invert

__all__ = ["COMPONENTS", "FIX_SIGMA", "Keys", "keys", "links_for", "Fixed", "parse_fixed", "fixed_from_names",
           "Problem", "subproblem", "robot_sigmas", "held_component_factors", "chain_jacobians",
           "robot_to_board_jacobian", "capture_factors", "robot_noise_model", "corner_chi2_limit", "capture_kernel",
           "ROBUST_SIGMAS", "stochastic_graph", "pose_error_graph", "initial_values"]


class Keys(NamedTuple):
    """The GTSAM keys: ``x`` (X), ``z`` (Z), ``b(i)`` (capture i's true robot pose), ``k`` (intrinsics)."""

    x: int
    z: int
    b: Callable[[int], int]
    k: int


_KEYS: list = []                    # the Keys, made at the first call (gtsam imported then, not with the module)


def keys() -> Keys:
    """The keys of the model's variables (``kx, kz, kb, kk = keys()``)."""
    if not _KEYS:
        import gtsam
        _KEYS.append(Keys(gtsam.symbol("x", 0), gtsam.symbol("z", 0), (lambda i: gtsam.symbol("b", i)),
                          gtsam.symbol("k", 0)))
    return _KEYS[0]


def links_for(setup: Setup, X, B, Z) -> list[Link]:
    """The chain ``inv(X) @ B^s @ Z``; each of X, B, Z is a key (int) or a 4x4 constant."""
    def link(sign, v):
        return Link(sign, key=int(v)) if isinstance(v, (int, np.integer)) else Link(sign, pose=np.asarray(v))
    return [link(-1, X), link(setup.robot_sign, B), link(1, Z)]


@dataclass(frozen=True)
class Fixed:
    """One held pose component: ``unknown`` is "X" or "Z"."""

    name: str
    unknown: str
    component: str
    value: float | None


def parse_fixed(setup: Setup, fix) -> list[Fixed]:
    """The held components, SCARA's gauge first."""
    out = []
    if setup.scara:
        out.append(Fixed(f"{setup.board_name}.tz", "Z", "tz", 0.0))
    alias = {setup.camera_name: "X", "camera": "X", "X": "X", setup.board_name: "Z", "board": "Z", "Z": "Z"}
    for name, value in fix:
        head, _, comp = name.rpartition(".")
        if head not in alias or comp not in COMPONENTS:
            raise InputError(f"cannot fix {name!r}: expected POSE.COMPONENT (e.g. {setup.camera_name}.tz) with "
                             f"POSE one of {setup.camera_name}, {setup.board_name}, camera, board and COMPONENT "
                             f"one of {', '.join(COMPONENTS)}", field="fix")
        u = alias[head]
        full = f"{setup.camera_name if u == 'X' else setup.board_name}.{comp}"
        if any(f.name == full for f in out):
            if setup.scara and full == f"{setup.board_name}.tz":
                raise InputError(f"{full} is SCARA's unobservable component: it is held at 0; "
                                 "use rwhe scara-z to recover it", field="fix")
            raise InputError(f"{full} is fixed twice", field="fix")
        out.append(Fixed(full, u, comp, value))
    return out



def fixed_from_names(setup: Setup, names) -> list[Fixed]:
    """The held components a result lists (``result.fixed``, full names), each held at the estimate."""
    alias = {setup.camera_name: "X", setup.board_name: "Z"}
    out = []
    for name in names:
        head, _, comp = name.rpartition(".")
        if head in alias and comp in COMPONENTS:
            out.append(Fixed(name, alias[head], comp, None))
    return out


@dataclass
class Problem:
    """One fixed-target problem as the solvers see it: the dataset, the options
    (:class:`rwhe.estimation.options.SolveOptions`), the held components (:class:`Fixed`),
    the start (:class:`rwhe.estimation.closed_form.Initial`), the observed board poses
    ``A`` (n, 4, 4) with their covariances ``A_cov`` (the pose-error methods), the
    motion advice for messages and, with ``calibrate_kinematics``, the
    :class:`rwhe.estimation.kinematic.KinematicModel` (each capture's robot prior is then
    its kinematic factor)."""

    dataset: Dataset
    options: object
    fixed: list
    init: Initial
    A: np.ndarray
    A_cov: list
    advice: str
    kinematic: object | None = None


def subproblem(pb: Problem, keep) -> Problem:
    """``pb`` on the captures ``keep`` (indices) only."""
    ds = pb.dataset
    kin = pb.kinematic
    if kin is not None:
        kin = replace(kin, Q=kin.Q[list(keep)], forward=None)
    return replace(pb, dataset=ds.replace(captures=tuple(ds.captures[i] for i in keep)), A=pb.A[list(keep)],
                   A_cov=[pb.A_cov[i] for i in keep] if pb.A_cov else pb.A_cov, kinematic=kin)


def robot_sigmas(setup: Setup, noise: Noise, *, held: float = FIX_SIGMA) -> np.ndarray:
    """The robot reading's sigmas ``[rx ry rz (rad), tx ty tz (m)]`` in the model: the noise's,
    with SCARA's tilts (rx, ry: the robot turns about base z only) at ``held``."""
    s = noise.robot_sigmas()
    if Setup.parse(setup).scara:
        s[:2] = held
    return s


def held_component_factors(fixed, key_x: int, key_z: int, X0: np.ndarray, Z0: np.ndarray) -> list:
    """Component priors (:func:`rwhe.factors.priors.component_factor`) for the held components
    ``fixed`` (:class:`Fixed`) of X and Z: at their given value, else at the start pose's
    (``X0``, ``Z0``; rotations relative to the start rotation)."""
    out = []
    for u, key, T0 in (("X", key_x, X0), ("Z", key_z, Z0)):
        mine = [f for f in fixed if f.unknown == u]
        if not mine:
            continue
        vals = []
        for f in mine:
            a = COMPONENTS.index(f.component)
            if f.value is not None:
                vals.append(f.value)
            else:
                vals.append(0.0 if a < 3 else float(T0[a - 3, 3]))
        out.append(component_factor(key, [f.component for f in mine], vals, T0[:3, :3]))
    return out


def chain_jacobians(setup: Setup, X: np.ndarray, B: np.ndarray, Z: np.ndarray):
    """``T_camera_board`` and its Jacobians (6x6 each, right tangents) on X, Z
    and the robot reading B (``T_base_tool``).

    ``T = inv(X) @ B^s @ Z``.  X -> X Exp(x): ``T Exp(-Ad(inv T) x)``;
    Z -> Z Exp(z): ``T Exp(z)``; B -> B Exp(b): eye-to-hand
    ``T Exp(Ad(inv Z) b)``, eye-in-hand ``T Exp(-Ad(inv(Z) B) b)``.
    """
    setup = Setup.parse(setup)
    Bs = B if setup.robot_sign > 0 else invert(B)
    T = invert(X) @ Bs @ Z
    J_X = -adjoint(invert(T))
    J_Z = np.eye(6)
    J_B = adjoint(invert(Z)) if setup.robot_sign > 0 else -adjoint(invert(Z) @ B)
    return T, J_X, J_Z, J_B


def robot_to_board_jacobian(setup, X, B_i, Z) -> np.ndarray:
    """d T_camera_board (right tangent) / d T_base_tool (right tangent), 6x6."""
    return chain_jacobians(setup, X, B_i, Z)[3]


def capture_factors(setup: Setup, i: int, capture, board, noise: Noise, robot_sigmas: np.ndarray,
                    intrinsics, *, robust: str | None = None, robust_threshold: float = 3.0,
                    robust_capture: bool = False, outlier_threshold: float = 6.0, batch=None, robot_model=None):
    """The factors of capture ``i`` in the stochastic graph, with their noise groups.

    A prior on ``b<i>`` (the true ``T_base_tool_i``) from the reading, and one
    reprojection factor for its corners or one pose factor for its board
    pose, through ``inv(X) @ b_i^s @ Z``.  ``intrinsics`` is a fixed 9-vector
    or the key of the intrinsics variable.  Returns ``[(factor, groups)]``
    where ``groups`` names the noise group of each whitened row.  The batch
    solver and the incremental Session build their graphs from this alone.
    ``robust_capture`` puts a Cauchy loss (threshold 3 sigma) on the robot
    prior and the board-pose factor and :func:`capture_kernel` on the
    capture's corners as a whole, for finding outlier captures.  ``batch``: the graph's
    :class:`rwhe.factors.reprojection.ReprojectionBatch`, if its corner factors are to be
    evaluated together (a batch solve; not iSAM2).  ``robot_model``: the robot prior's noise
    model (:func:`robot_noise_model` of ``robot_sigmas`` and ``robust_capture``) where the caller
    built it once for all its captures.
    """
    import gtsam

    kx, kz, kb, _ = keys()
    if robot_model is None:
        robot_model = robot_noise_model(robot_sigmas, robust_capture)
    out = [(gtsam.PriorFactorPose3(kb(i), gtsam.Pose3(capture.tool_pose), robot_model),
            ("robot_rotation",) * 3 + ("robot_translation",) * 3)]
    links = links_for(setup, kx, kb(i), kz)
    if capture.corners is not None:
        n_rows = 2 * len(capture.corners)
        out.append((reprojection_factor(links, board.lookup(capture.corners.ids), capture.corners.uv,
                                        noise.pixel_px, intrinsics, loss=robust, loss_c=robust_threshold,
                                        capture_loss=capture_kernel(n_rows, outlier_threshold)
                                        if robust_capture else None, batch=batch),
                    ("pixel",) * (2 * len(capture.corners))))
    else:
        out.append((pose_factor(links, capture.board_pose, np.diag(noise.board_sigmas() ** 2),
                                robust=ROBUST_SIGMAS if robust_capture else None),
                    ("board_rotation",) * 3 + ("board_translation",) * 3))
    return out


def robot_noise_model(robot_sigmas: np.ndarray, robust_capture: bool = False):
    """The noise model of a robot reading's prior in :func:`capture_factors`: the sigmas ``[r (rad),
    t (m)]``, under a Cauchy loss (3 sigma) with ``robust_capture``."""
    import gtsam

    model = gtsam.noiseModel.Diagonal.Sigmas(robot_sigmas)
    if robust_capture:
        model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(ROBUST_SIGMAS), model)
    return model


#: The threshold (whitened units) of ``robust_capture``'s Cauchy loss on each robot prior and board pose.
ROBUST_SIGMAS = 3.0


def corner_chi2_limit(n_rows: int, threshold: float) -> float:
    """The whitened squared corner residual of one capture (``n_rows`` = 2 x corners) above
    which :func:`flag_outliers` calls its detection inconsistent: a normal score of
    ``threshold**2`` of its chi-square with ``n_rows - 6`` degrees of freedom."""
    dof = max(n_rows - 6, 1)
    return dof + threshold * threshold * math.sqrt(2 * dof)


def capture_kernel(n_rows: int, threshold: float):
    """GTSAM m-estimator for one capture's corners as a whole (the norm ``x`` of all its
    whitened residuals): least squares up to ``x^2 = tau^2`` (:func:`corner_chi2_limit`, so a
    good capture of any size keeps its full weight), then a logarithmic loss, weight
    ``tau^2 / x^2``, so a capture whose corners cannot all fit one pose (say its corner order
    reversed) stops pulling the fit that names the outliers."""
    import gtsam

    tau2 = corner_chi2_limit(n_rows, threshold)

    def weight(x):
        return 1.0 if x * x <= tau2 else tau2 / (x * x)

    def loss(x):
        return 0.5 * x * x if x * x <= tau2 else 0.5 * tau2 * (1.0 + math.log(x * x / tau2))

    m = gtsam.noiseModel.mEstimator
    return m.Custom(weight, loss, m.Base.ReweightScheme.Block, "capture")

def stochastic_graph(pb: Problem, noise: Noise, robot_sigmas: np.ndarray, *, robust_capture: bool = False,
                     losses: list | None = None):
    """The full graph; returns (graph, groups) with ``groups[i]`` the noise
    group of each whitened row of factor i (see :func:`rwhe.estimation.noise.variance_factors`).
    With ``pb.kinematic`` each capture's robot prior is its kinematic factor (noise group
    "joints", the joint sigmas of ``noise``) and the parameters' prior comes last.
    ``losses`` (a list, if given) receives ``(factor index, rwhe.factors.robust.BlockLoss)`` of each
    factor that ``robust_capture`` puts under a loss, for
    :func:`rwhe.estimation.optimize.loss_curvature`."""
    import gtsam

    dataset, options = pb.dataset, pb.options
    kx, kz, kb, kk = keys()
    kin = pb.kinematic
    cam = dataset.camera
    intr = kk if options.refine_intrinsics else (cam.intrinsics_vector() if cam is not None else None)
    graph = gtsam.NonlinearFactorGraph()
    groups = []
    batch = ReprojectionBatch()
    robot_model = robot_noise_model(robot_sigmas, robust_capture)        # one for every capture
    for i, c in enumerate(dataset.captures):
        fs = capture_factors(dataset.setup, i, c, dataset.board, noise, robot_sigmas, intr,
                             robust=options.robust, robust_threshold=options.robust_threshold,
                             robust_capture=robust_capture, outlier_threshold=options.outlier_threshold,
                             batch=batch, robot_model=robot_model)
        if kin is not None:                     # the robot prior (first) through the kinematics instead
            fs[0] = kin.capture_factor(kb(i), i, noise, robust=ROBUST_SIGMAS if robust_capture else None)
        if robust_capture and losses is not None:
            corner_rows = 2 * len(c.corners) if c.corners is not None else 0
            losses += [(graph.size(), BlockLoss.cauchy(ROBUST_SIGMAS)),
                       (graph.size() + 1, BlockLoss("log", corner_chi2_limit(corner_rows, options.outlier_threshold))
                        if corner_rows else BlockLoss.cauchy(ROBUST_SIGMAS))]
        for f, g in fs:
            graph.add(f)
            groups.append(g)
    n_before = graph.size()
    for f in held_component_factors(pb.fixed, kx, kz, pb.init.X, pb.init.Z):
        graph.add(f)
    if kin is not None:
        graph.add(kin.prior_factor())
    groups += [()] * (graph.size() - n_before)
    return graph, groups


def pose_error_graph(pb: Problem, *, robust: bool = False, losses: list | None = None):
    """Pose factors with the robot poses held at their readings; ``losses`` as :func:`stochastic_graph`'s
    (with ``robust``: each pose factor's Cauchy loss)."""
    import gtsam

    dataset, init = pb.dataset, pb.init
    setup = dataset.setup
    kx, kz, _, _ = keys()
    B = dataset.tool_poses
    Sigma_B = np.diag(robot_sigmas(setup, dataset.noise) ** 2)
    graph = gtsam.NonlinearFactorGraph()
    for i in range(len(B)):
        G = robot_to_board_jacobian(setup, init.X, B[i], init.Z)
        if robust and losses is not None:
            losses.append((graph.size(), BlockLoss.cauchy(ROBUST_SIGMAS)))
        graph.add(pose_factor(links_for(setup, kx, B[i], kz), pb.A[i], pb.A_cov[i] + G @ Sigma_B @ G.T,
                              robust=ROBUST_SIGMAS if robust else None))
    for f in held_component_factors(pb.fixed, kx, kz, pb.init.X, pb.init.Z):
        graph.add(f)
    return graph



def initial_values(pb: Problem):
    """X and Z at the start, every robot pose at its reading, the intrinsics where refined."""
    import gtsam

    kx, kz, kb, kk = keys()
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(pb.init.X))
    values.insert(kz, gtsam.Pose3(pb.init.Z))
    if pb.options.refine_intrinsics:
        values.insert(kk, pb.dataset.camera.intrinsics_vector())
    for i, c in enumerate(pb.dataset.captures):
        values.insert(kb(i), gtsam.Pose3(c.tool_pose))
    if pb.kinematic is not None:
        from rwhe.estimation.kinematic import params_key
        values.insert(params_key(), pb.kinematic.start())
    return values
