"""The several-camera model: keys, chains, graphs (:mod:`rwhe.estimation.multi` solves it).

Variables: one pose per camera ``T_<on>_<camera>`` (key ``c<j>``), one per board
``T_<on>_<board>`` (key ``t<j>``), one true robot pose ``b<i>`` per capture, and with
``refine_intrinsics`` the intrinsics ``k<j>`` of camera j.  Every observation of board d by
camera c is one reprojection factor (or pose factor) through the chain
``T_camera_board = inv(T_p_camera) @ T_p_q(b_i) @ T_q_board``, with ``T_p_q`` the robot pose
``b_i`` (camera on the base, board on the tool), its inverse (camera on the tool, board on the
base) or nothing (both on one frame).

- :func:`multi_graph`: the ``stochastic`` graph (robot priors, every observation, held
  components), optionally with robust losses, and the noise group of every whitened row
  (for the variance components of :mod:`rwhe.estimation.noise`);
- :func:`pose_error_graph`: the ``nonlinear`` graph, robot poses held at their readings, one
  pose factor per observation (its PnP pose and covariance, plus the robot noise carried
  through the chain);
- :func:`parse_multi_fixed`: held pose components (``--fix T_tool_left.tz=0.12m``, HALCON's
  ToEstimate), with the free gauges' holds (:mod:`rwhe.estimation.multi_start`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rwhe.errors import InputError
from rwhe.estimation.degeneracy import linear_system
from rwhe.estimation.model import keys
from rwhe.estimation.multi_start import Node, frame_link, nodes_of
from rwhe.factors.chain import Link
from rwhe.factors.posechain import pose_factor
from rwhe.factors.priors import COMPONENTS, component_factor
from rwhe.factors.reprojection import reprojection_factor, reprojection_residual
from rwhe.geometry import adjoint, inverse
from rwhe.problem import Noise
from rwhe.rig import MultiDataset

__all__ = ["node_key", "intrinsics_key", "observation_links", "MultiFixed", "parse_multi_fixed", "gauge_holds",
           "held_factors", "multi_capture_factors", "multi_graph", "multi_values", "multi_information",
           "observation_covariance", "pose_chain_covariance", "robot_jacobian", "pose_error_graph", "ROBOT_GROUPS",
           "BOARD_GROUPS"]

#: The noise groups of a robot prior's and of a board pose factor's whitened rows.
ROBOT_GROUPS = ("robot_rotation",) * 3 + ("robot_translation",) * 3
BOARD_GROUPS = ("board_rotation",) * 3 + ("board_translation",) * 3


def node_key(node: Node) -> int:
    """``c<j>`` for camera j, ``t<j>`` for board j."""
    import gtsam
    return gtsam.symbol("c" if node.kind == "camera" else "t", node.index)


def intrinsics_key(j: int) -> int:
    """``k<j>``: the intrinsics [fx fy cx cy k1 k2 p1 p2 k3] of camera j, where they are refined."""
    import gtsam
    return gtsam.symbol("k", j)


def observation_links(ds: MultiDataset, i: int, obs, robot) -> list[Link]:
    """The chain of one observation: ``inv(T_p_camera) @ T_p_q(robot) @ T_q_board``; ``robot`` is
    the key of capture i's robot pose or a 4x4 ``T_base_tool``."""
    cam, brd = ds.camera(obs.camera), ds.board(obs.board)
    kc = node_key(Node("camera", cam.name, cam.on, ds.cameras.index(cam)))
    kd = node_key(Node("board", brd.name, brd.on, ds.boards.index(brd)))
    s = frame_link(cam.on, brd.on)
    links = [Link(-1, key=kc)]
    if s != 0:
        links.append(Link(s, key=int(robot)) if isinstance(robot, (int, np.integer)) else
                     Link(s, pose=np.asarray(robot)))
    return links + [Link(1, key=kd)]


# --------------------------------------------------------------------------- held components


@dataclass(frozen=True)
class MultiFixed:
    """One held component of a camera's or board's pose: ``pose`` (``T_tool_left``), ``component``
    (``rx``..``tz``, :data:`rwhe.factors.priors.COMPONENTS`) and ``value`` (metres, radians; None:
    its start value; rotations relative to the start rotation)."""

    pose: str
    component: str
    value: float | None = None

    @property
    def name(self) -> str:
        return f"{self.pose}.{self.component}"


def parse_multi_fixed(ds: MultiDataset, fix) -> list[MultiFixed]:
    """``SolveOptions.fix`` (``[(name, value or None)]``) as held components of ``ds``'s poses:
    a name is ``POSE.COMPONENT`` with POSE a pose name (``T_tool_left``) or a camera's or board's
    name (``left``).  InputError (field ``fix``) for any other name or a component held twice."""
    by_name = {c.name: c.pose_name for c in ds.cameras} | {b.name: b.pose_name for b in ds.boards}
    poses = set(ds.pose_names)
    out: list[MultiFixed] = []
    for name, value in fix:
        head, _, comp = str(name).rpartition(".")
        pose = head if head in poses else by_name.get(head)
        if pose is None or comp not in COMPONENTS:
            raise InputError(f"cannot fix {name!r}: expected POSE.COMPONENT with POSE one of "
                             f"{', '.join(ds.pose_names)} (or a camera's or board's name) and COMPONENT one of "
                             f"{', '.join(COMPONENTS)}", field="fix")
        f = MultiFixed(pose, comp, None if value is None else float(value))
        if any(g.name == f.name for g in out):
            raise InputError(f"{f.name} is fixed twice", field="fix")
        out.append(f)
    return out


def gauge_holds(held: list[Node]) -> list[MultiFixed]:
    """The free gauges' holds: every component of each held node at its start."""
    return [MultiFixed(n.pose_name, c) for n in held for c in COMPONENTS]


def held_factors(ds: MultiDataset, fixed: list[MultiFixed], start: dict) -> list:
    """One component prior (:func:`rwhe.factors.priors.component_factor`) per pose with held
    components, at their values (or the start pose's)."""
    nodes = {n.pose_name: n for n in nodes_of(ds)}
    out = []
    for pose in dict.fromkeys(f.pose for f in fixed):
        mine = [f for f in fixed if f.pose == pose]
        T0 = np.asarray(start[pose], float)
        vals = [f.value if f.value is not None else (0.0 if COMPONENTS.index(f.component) < 3
                                                     else float(T0[COMPONENTS.index(f.component) - 3, 3]))
                for f in mine]
        out.append(component_factor(node_key(nodes[pose]), [f.component for f in mine], vals, T0[:3, :3]))
    return out


# --------------------------------------------------------------------------- graphs


def multi_capture_factors(ds: MultiDataset, i: int, capture, *, refine_intrinsics: bool = False,
                          noise: Noise | None = None, robust: str | None = None, robust_threshold: float = 3.0,
                          robust_capture: bool = False, outlier_threshold: float = 6.0) -> list:
    """The factors of capture ``i`` (``capture``: a :class:`rwhe.rig.MultiCapture`, robot key
    ``b<i>``): its robot prior and one factor per observation, each with the noise group of every
    whitened row, ``[(factor, groups)]``; options as :func:`multi_graph`'s.  The batch graph and
    the incremental session (:mod:`rwhe.estimation.multi_session`) are built from this alone."""
    import gtsam

    from rwhe.estimation.model import capture_kernel

    _, _, kb, _ = keys()
    noise = noise or ds.noise
    robot_model = gtsam.noiseModel.Diagonal.Sigmas(noise.robot_sigmas())
    if robust_capture:
        robot_model = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(3.0), robot_model)
    out = [(gtsam.PriorFactorPose3(kb(i), gtsam.Pose3(capture.tool_pose), robot_model), ROBOT_GROUPS)]
    for o in capture.observations:
        links = observation_links(ds, i, o, kb(i))
        if o.corners is not None:
            rc = ds.camera(o.camera)
            k = intrinsics_key(ds.cameras.index(rc)) if refine_intrinsics else rc.camera.intrinsics_vector()
            n_rows = 2 * len(o.corners)
            out.append((reprojection_factor(links, ds.board(o.board).board.lookup(o.corners.ids), o.corners.uv,
                                            noise.pixel_px, k, loss=robust, loss_c=robust_threshold,
                                            capture_loss=capture_kernel(n_rows, outlier_threshold)
                                            if robust_capture else None), ("pixel",) * n_rows))
        else:
            out.append((pose_factor(links, o.board_pose, np.diag(noise.board_sigmas() ** 2),
                                    robust=3.0 if robust_capture else None), BOARD_GROUPS))
    return out


def multi_graph(ds: MultiDataset, start: dict, held: list[Node], *, refine_intrinsics: bool = False,
                noise: Noise | None = None, fixed: list[MultiFixed] = (), robust: str | None = None,
                robust_threshold: float = 3.0, robust_capture: bool = False, outlier_threshold: float = 6.0,
                groups: list | None = None):
    """The stochastic graph: a robot prior per capture, a factor per observation, the held
    nodes' and held components' priors; with ``refine_intrinsics`` every camera's intrinsics
    are a variable (:func:`intrinsics_key`).

    ``noise``: the sigmas (default the dataset's); ``robust``: a loss on every corner (huber or
    cauchy, threshold ``robust_threshold`` sigmas); ``robust_capture``: the outlier test's robust
    fit (a Cauchy loss on every robot prior and board pose, a capture kernel on every corner set,
    as :func:`rwhe.estimation.model.capture_factors`).  ``groups`` (a list, if given) receives
    the noise group of every whitened row of each factor, in the graph's order."""
    import gtsam

    graph = gtsam.NonlinearFactorGraph()
    rows = [] if groups is None else groups
    for i, c in enumerate(ds.captures):
        for f, g in multi_capture_factors(ds, i, c, refine_intrinsics=refine_intrinsics, noise=noise, robust=robust,
                                          robust_threshold=robust_threshold, robust_capture=robust_capture,
                                          outlier_threshold=outlier_threshold):
            graph.add(f)
            rows.append(g)
    for f in held_factors(ds, gauge_holds(held) + list(fixed), start):
        graph.add(f)
        rows.append(())
    return graph


def multi_values(ds: MultiDataset, start: dict, *, refine_intrinsics: bool = False, robot: np.ndarray | None = None):
    """Every camera and board at its start, every robot pose at its reading (or at ``robot``,
    (n, 4, 4)), the intrinsics where refined."""
    import gtsam

    _, _, kb, _ = keys()
    values = gtsam.Values()
    for n in nodes_of(ds):
        values.insert(node_key(n), gtsam.Pose3(start[n.pose_name]))
    for i, c in enumerate(ds.captures):
        values.insert(kb(i), gtsam.Pose3(c.tool_pose if robot is None else robot[i]))
    if refine_intrinsics:
        for j, c in enumerate(ds.cameras):
            values.insert(intrinsics_key(j), c.camera.intrinsics_vector())
    return values


def multi_information(ds: MultiDataset, graph, values, *, refine_intrinsics: bool = False,
                      robot: bool = True) -> np.ndarray:
    """The information of every camera and board pose (6 each, cameras then boards; then 9
    intrinsics per camera where refined), the robot poses eliminated (``robot``; False: a graph
    without robot variables, the pose-error one); at the truth with noise-free data this is the
    Fisher information whose inverse is the Cramer-Rao bound of the model."""
    nodes = nodes_of(ds)
    keys_, dims = [node_key(n) for n in nodes], [6] * len(nodes)
    if refine_intrinsics:
        keys_ += [intrinsics_key(j) for j in range(len(ds.cameras))]
        dims += [9] * len(ds.cameras)
    return linear_system(graph, values, keys_, dims).Lam


def observation_covariance(ds: MultiDataset, obs, T_camera_board: np.ndarray, noise: Noise) -> np.ndarray:
    """The 6x6 covariance [w, v] of one observed ``T_camera_board``: of the reprojection model at
    that pose (corners), or the board-pose sigmas."""
    if obs.corners is None:
        return np.diag(noise.board_sigmas() ** 2)
    _, (J,), _ = reprojection_residual([T_camera_board], [1], ds.board(obs.board).board.lookup(obs.corners.ids),
                                       obs.corners.uv, ds.camera(obs.camera).camera.intrinsics_vector(),
                                       noise.pixel_px, jacobians=True)
    return np.linalg.inv(J.T @ J + 1e-12 * np.eye(6))


def robot_jacobian(s: int, B: np.ndarray, D: np.ndarray) -> np.ndarray:
    """d T_camera_board / d T_base_tool (right tangents, 6x6) in ``inv(C) @ B^s @ D``: ``B -> B Exp(b)``
    gives ``T Exp(Ad(inv D) b)`` for s = +1 and ``T Exp(-Ad(inv(D) B) b)`` for s = -1."""
    return adjoint(inverse(D)) if s > 0 else -adjoint(inverse(D) @ B)


def pose_chain_covariance(ds: MultiDataset, i: int, obs, T_camera_board: np.ndarray, poses: dict,
                          noise: Noise) -> np.ndarray:
    """The covariance of one observation's pose-chain error with the robot held at its reading:
    the observation's (:func:`observation_covariance`) plus the reading's noise through the chain
    at ``poses`` (none where camera and board ride on one frame)."""
    cov = observation_covariance(ds, obs, T_camera_board, noise)
    rc, rb = ds.camera(obs.camera), ds.board(obs.board)
    s = frame_link(rc.on, rb.on)
    if s != 0:
        G = robot_jacobian(s, ds.captures[i].tool_pose, poses[rb.pose_name])
        cov = cov + G @ np.diag(noise.robot_sigmas() ** 2) @ G.T
    return cov


def pose_error_graph(ds: MultiDataset, start: dict, held: list[Node], observed: dict, *,
                     fixed: list[MultiFixed] = (), noise: Noise | None = None, robust: bool = False):
    """The ``nonlinear`` graph: the robot poses held at their readings, one pose factor per
    observation on its observed ``T_camera_board`` (``observed``: :func:`rwhe.estimation.
    multi_start.observed_poses`), its covariance that of the observation plus the robot reading's
    noise carried through the chain at the start poses (:func:`pose_chain_covariance`);
    ``robust``: a Cauchy loss (3 sigma) on each, for the outlier test."""
    import gtsam

    noise = noise or ds.noise
    graph = gtsam.NonlinearFactorGraph()
    A = {(i, cam, brd): T for (cam, brd), views in observed.items() for i, T in views}
    for i, c in enumerate(ds.captures):
        for o in c.observations:
            T = A[(i, o.camera, o.board)]
            graph.add(pose_factor(observation_links(ds, i, o, c.tool_pose), T,
                                  pose_chain_covariance(ds, i, o, T, start, noise), robust=3.0 if robust else None))
    for f in held_factors(ds, gauge_holds(held) + list(fixed), start):
        graph.add(f)
    return graph
