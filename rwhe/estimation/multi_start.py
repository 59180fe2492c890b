"""The structure of a several-camera problem and its closed-form start.

Every camera and board is a node; every observation an edge between its camera and its board.
An edge whose two ends ride on different frames (a camera on the tool seeing a board on the
base, or a camera on the base seeing a board on the tool) goes through the robot: it is an
AX=ZB problem of its own.  An edge whose ends share a frame (both on the tool, or both on the
base) gives only their relative pose.

Gauge (:func:`gauges`): a connected set of nodes is determined, given enough robot motion,
when it holds nodes on both frames (then it holds an edge through the robot); a set whose
nodes all ride on one frame never meets the robot readings, and its pose in that frame is
free (6 DOF): the solver holds its first node at the start and names it.

Start (:func:`closed_form_start`): per determined set, the through-robot pair with the most
observations is solved by the single-camera closed form
(:func:`rwhe.estimation.closed_form.initialise`, AX=ZB with ``A = T_camera_board`` and ``B``
the robot reading); the other nodes follow along the edges, each pose the average over its
edge's captures of what that capture implies (``T_p_board = T_p_q(B_i) @ T_q_camera @ A_i``,
and the inverse relation for a camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rwhe.errors import DegenerateError, InputError
from rwhe.geometry import average_transforms, inverse
from rwhe.rig import MultiDataset
from rwhe.setups import Setup

__all__ = ["Node", "nodes_of", "frame_link", "observed_pose", "observed_poses", "Gauge", "gauges",
           "closed_form_start", "MIN_PAIR_CAPTURES"]

#: Observations a through-robot pair needs before its closed form is tried.
MIN_PAIR_CAPTURES = 3


@dataclass(frozen=True)
class Node:
    """A camera (``kind == "camera"``) or board of the dataset, its parent frame and index."""

    kind: str
    name: str
    on: str
    index: int

    @property
    def pose_name(self) -> str:
        return f"T_{self.on}_{self.name}"


def nodes_of(ds: MultiDataset) -> list[Node]:
    """Cameras, then boards, in the dataset's order (the order of the result)."""
    return ([Node("camera", c.name, c.on, j) for j, c in enumerate(ds.cameras)]
            + [Node("board", b.name, b.on, j) for j, b in enumerate(ds.boards)])


def frame_link(camera_on: str, board_on: str) -> int:
    """The exponent ``s`` of the robot reading ``B = T_base_tool`` in ``T_<camera_on>_<board_on>``:
    ``-1`` (tool -> base: ``inv(B)``), ``+1`` (base -> tool: ``B``), ``0`` (one frame: identity)."""
    if camera_on == board_on:
        return 0
    return -1 if camera_on == "tool" else 1


def _frames(s: int, B: np.ndarray) -> np.ndarray:
    return np.eye(4) if s == 0 else (B if s > 0 else inverse(B))


def observed_pose(ds: MultiDataset, i: int, obs, *, fast: bool = True) -> np.ndarray:
    """``T_camera_board`` of one observation: PnP of its corners (``fast``: OpenCV's solve alone, as
    a start; else refined, for the pose-error methods that use it as it is), or its board pose."""
    if obs.board_pose is not None:
        return obs.board_pose
    from rwhe.vision.detection import solve_pnp
    try:
        return solve_pnp(obs.corners, ds.board(obs.board).board, ds.camera(obs.camera).camera, fast=fast)
    except Exception as e:
        raise DegenerateError(f"capture {i} ({ds.captures[i].name}): camera {obs.camera}, board {obs.board}: no "
                              f"board pose fits the corners ({e}); check the intrinsics, the board geometry and "
                              "these corners") from None


def observed_poses(ds: MultiDataset, *, fast: bool = True) -> dict:
    """``{(camera, board): [(capture index, T_camera_board), ...]}`` over every observation
    (``fast``: as :func:`observed_pose`)."""
    out: dict = {}
    for i, c in enumerate(ds.captures):
        for o in c.observations:
            out.setdefault((o.camera, o.board), []).append((i, observed_pose(ds, i, o, fast=fast)))
    return out


@dataclass(frozen=True)
class Gauge:
    """One connected set of cameras and boards; ``held`` is the node held at its start where the
    set never meets the robot (None: the set is determined through the robot readings)."""

    nodes: tuple[Node, ...]
    held: Node | None

    def message(self) -> str:
        names = ", ".join(n.pose_name for n in self.nodes)
        frame = self.nodes[0].on
        return (f"{names} never {'see each other' if len(self.nodes) > 1 else 'is seen'} through the robot "
                f"(all ride on the {frame}): their pose in the {frame} frame is free; {self.held.pose_name} is "
                f"held at its start (identity) and the others are relative to it")


def gauges(ds: MultiDataset) -> list[Gauge]:
    """The connected sets of nodes; InputError for a camera or board that nothing observes."""
    nodes = nodes_of(ds)
    index = {(n.kind, n.name): k for k, n in enumerate(nodes)}
    parent = list(range(len(nodes)))

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    seen = set()
    for c in ds.captures:
        for o in c.observations:
            a, b = index[("camera", o.camera)], index[("board", o.board)]
            seen.update((a, b))
            parent[root(a)] = root(b)
    for k, n in enumerate(nodes):
        if k not in seen:
            raise InputError(f"{n.kind} {n.name} is in no observation: nothing determines {n.pose_name}",
                             field=f"{n.kind}s")
    sets: dict = {}
    for k, n in enumerate(nodes):
        sets.setdefault(root(k), []).append(n)
    out = []
    for members in sets.values():
        through = len({n.on for n in members}) > 1
        out.append(Gauge(tuple(members), None if through else members[0]))
    return out


def closed_form_start(ds: MultiDataset, poses: dict, method: str = "auto") -> tuple[dict, dict]:
    """Start poses ``{pose name: 4x4}`` of every camera and board, and ``{pose name: how}``
    (the closed form's name, ``via <pose name>`` for a chained one, ``held``).

    ``poses`` is :func:`observed_poses`'s.  Raises DegenerateError where a determined set has
    no through-robot pair with MIN_PAIR_CAPTURES observations."""
    from rwhe.estimation.closed_form import initialise

    B = ds.tool_poses
    noise = ds.noise
    node = {(n.kind, n.name): n for n in nodes_of(ds)}
    edges = sorted(poses.items(), key=lambda kv: -len(kv[1]))
    start: dict = {}
    how: dict = {}
    for g in gauges(ds):
        members = {n.pose_name for n in g.nodes}
        if g.held is not None:
            start[g.held.pose_name], how[g.held.pose_name] = np.eye(4), "held"
        else:
            candidates = [(k, obs) for k, obs in edges if node[("camera", k[0])].pose_name in members
                          and node[("camera", k[0])].on != node[("board", k[1])].on
                          and len(obs) >= MIN_PAIR_CAPTURES]
            pair = candidates[0] if candidates else None
            if pair is None:
                raise DegenerateError(f"{', '.join(sorted(members))}: no camera sees a board through the robot in "
                                      f"{MIN_PAIR_CAPTURES} captures or more: no closed form can start them")
            (c, b), obs = pair
            cam = node[("camera", c)]
            setup = Setup.EYE_IN_HAND if cam.on == "tool" else Setup.EYE_TO_HAND
            idx = [i for i, _ in obs]
            init = initialise(setup, B[idx], np.stack([A for _, A in obs]), method,
                              rotation_sigma=noise.robot_rotation_rad, translation_sigma=noise.robot_translation_m)
            start[cam.pose_name] = init.X
            start[node[("board", b)].pose_name] = init.Z
            how[cam.pose_name] = how[node[("board", b)].pose_name] = init.method
        _chain(edges, node, B, start, how, members)
    return start, how


def _chain(edges, node, B, start, how, members) -> None:
    """Give every node of ``members`` a start from its neighbours, best-observed edges first."""
    grown = True
    while grown:
        grown = False
        for (c, b), obs in edges:
            cam, brd = node[("camera", c)], node[("board", b)]
            if cam.pose_name not in members:
                continue
            have_c, have_b = cam.pose_name in start, brd.pose_name in start
            if have_c == have_b:
                continue
            s = frame_link(cam.on, brd.on)
            if have_c:
                C = start[cam.pose_name]
                # T_q_board = inv(T_p_q) @ T_p_camera @ A
                est = [inverse(_frames(s, B[i])) @ C @ A for i, A in obs]
                start[brd.pose_name], how[brd.pose_name] = average_transforms(np.stack(est)), f"via {cam.pose_name}"
            else:
                D = start[brd.pose_name]
                # T_p_camera = T_p_q @ T_q_board @ inv(A)
                est = [_frames(s, B[i]) @ D @ inverse(A) for i, A in obs]
                start[cam.pose_name], how[cam.pose_name] = average_transforms(np.stack(est)), f"via {brd.pose_name}"
            grown = True
