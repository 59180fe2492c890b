"""The trials of ``rwhe study`` (:mod:`rwhe.checks.study`): the grid (:class:`StudySpec`,
:class:`GridPoint`), the seed of each trial, the capture plans, the Cramer-Rao bound at the
truth, and one trial from simulation to its table row (:func:`run_trial`).  Nothing here needs
Dask: :mod:`rwhe.checks.study_runner` runs the trials, :mod:`rwhe.checks.study_output` writes
them."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import InputError

PLANS = ("hemisphere", "random")
SETUPS = ("eye_in_hand", "eye_to_hand")
BLOCKS = {"X_rot": slice(0, 3), "X_trans": slice(3, 6), "Z_rot": slice(6, 9), "Z_trans": slice(9, 12)}
UNITS = {"X_rot": "deg", "X_trans": "mm", "Z_rot": "deg", "Z_trans": "mm"}
SCALE = {"X_rot": math.degrees(1.0), "X_trans": 1000.0, "Z_rot": math.degrees(1.0), "Z_trans": 1000.0}

# --------------------------------------------------------------------------- the grid

@dataclass(frozen=True)
class GridPoint:
    """One scenario: setup, number of captures, corner sigma (px), robot sigmas per axis, plan."""

    setup: str
    captures: int
    pixel_px: float
    robot_rotation_deg: float
    robot_translation_mm: float
    plan: str

    def key(self) -> str:
        """Canonical text of the point (the seed hash and file labels use it)."""
        return (f"{self.setup}|n={self.captures}|px={self.pixel_px!r}|rot={self.robot_rotation_deg!r}deg|"
                f"trans={self.robot_translation_mm!r}mm|{self.plan}")


@dataclass(frozen=True)
class StudySpec:
    """What to sweep.  ``robot_noise``: pairs (rotation deg, translation mm), per axis.

    ``board``: (cols, rows, square m) of the chessboard (inner corners); the
    default 5 x 4 board (20 corners) keeps a trial near 10 ms.
    ``method``: the solve method of every trial.  ``chunk_size``: trials per
    Dask task (None: about 16 tasks per worker, at most 25 trials each).
    """

    setup: str = "eye_in_hand"
    captures: tuple[int, ...] = (5, 10, 20)
    pixel_px: tuple[float, ...] = (0.3,)
    robot_noise: tuple[tuple[float, float], ...] = ((0.05, 0.2),)
    plans: tuple[str, ...] = PLANS
    trials: int = 20
    board: tuple[int, int, float] = (5, 4, 0.04)
    distance_m: float = 0.45
    method: str = "stochastic"
    seed: int = 0

    def __post_init__(self):
        if self.setup not in SETUPS:
            raise InputError(f"unknown setup {self.setup!r}; a study supports {', '.join(SETUPS)}",
                             field="setup")
        object.__setattr__(self, "captures", tuple(int(n) for n in self.captures))
        object.__setattr__(self, "pixel_px", tuple(float(v) for v in self.pixel_px))
        object.__setattr__(self, "robot_noise", tuple((float(a), float(b)) for a, b in self.robot_noise))
        object.__setattr__(self, "plans", tuple(self.plans))
        object.__setattr__(self, "board", (int(self.board[0]), int(self.board[1]), float(self.board[2])))
        if not self.captures or min(self.captures) < 3:
            raise InputError("every number of captures must be at least 3", field="captures")
        if not self.pixel_px or min(self.pixel_px) <= 0:
            raise InputError("corner sigmas must be positive", field="pixel_px")
        if not self.robot_noise or min(min(p) for p in self.robot_noise) <= 0:
            raise InputError("robot sigmas must be positive", field="robot_noise")
        bad = [p for p in self.plans if p not in PLANS]
        if bad or not self.plans:
            raise InputError(f"unknown plan {bad[0] if bad else ''!r}; expected {' or '.join(PLANS)}",
                             field="plans")
        if self.trials < 1:
            raise InputError("trials must be at least 1", field="trials")
        if self.method not in ("linear", "nonlinear", "stochastic"):
            raise InputError(f"unknown method {self.method!r}", field="method")

    def grid(self) -> list[GridPoint]:
        return [GridPoint(self.setup, n, px, rot, trans, plan) for n in self.captures for px in self.pixel_px
                for rot, trans in self.robot_noise for plan in self.plans]

    def tasks(self) -> list[tuple[int, GridPoint, int, int]]:
        """(trial index, grid point, trial number, seed) for every trial, in table order."""
        out = []
        for p in self.grid():
            for k in range(self.trials):
                out.append((len(out), p, k, trial_seed(self.seed, p, k)))
        return out


def trial_seed(study_seed: int, point: GridPoint, trial: int) -> int:
    """A 63-bit seed from the text of (study seed, grid point, trial): stable across processes."""
    h = hashlib.blake2b(f"rwhe-study/1|{study_seed}|{point.key()}|{trial}".encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little") >> 1


# --------------------------------------------------------------------------- one trial

def random_views(center: np.ndarray, n: int, rng: np.random.Generator, distance_m: float = 0.45) -> np.ndarray:
    """``T_board_camera`` (n, 4, 4): cameras from random directions over the board.

    Elevation uniform in [25, 85] deg, azimuth uniform, distance
    ``distance_m`` times U(0.85, 1.15), aim point within 2 cm of ``center``
    (board frame, metres), roll about the optical axis U(-30, 30) deg.  The
    camera is on the board's -z side, as in :func:`hemisphere_plan`.
    """
    from rwhe.datasets.synthetic import look_at

    views = []
    for _ in range(n):
        e = math.radians(rng.uniform(25.0, 85.0))
        a = rng.uniform(0.0, 2 * math.pi)
        d = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), -math.sin(e)])
        target = center + np.r_[rng.uniform(-0.02, 0.02, 2), 0.0]
        eye = center + distance_m * rng.uniform(0.85, 1.15) * d
        views.append(look_at(eye, target, math.radians(rng.uniform(-30.0, 30.0)), up=np.array([0.0, -1.0, 0.0])))
    return np.stack(views)


def crb_at_truth(dataset, truth) -> np.ndarray:
    """Cramer-Rao bound (12, 12) of ``[X, Z]`` (right tangent at the truth, [rx ry rz (rad) tx ty tz (m)]
    each) of the stochastic model, from the solver's graph at the truth (module docstring).

    ``truth`` needs ``X``, ``Z`` and ``tool_poses`` (the true ``T_base_tool`` of every capture).
    Raises numpy's LinAlgError where the information is singular.
    """
    import gtsam

    from rwhe.estimation.degeneracy import reduced_information
    from rwhe.estimation.model import capture_factors, keys, robot_sigmas

    kx, kz, kb, _ = keys()
    B = np.asarray(truth.tool_poses, float)
    cam = dataset.camera
    k = cam.intrinsics_vector() if cam is not None else None
    sig = robot_sigmas(dataset.setup, dataset.noise)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(np.asarray(truth.X, float)))
    values.insert(kz, gtsam.Pose3(np.asarray(truth.Z, float)))
    for i, c in enumerate(dataset.captures):
        exact = replace(c, tool_pose=B[i])          # the prior's Jacobian at its own mean
        for f, _ in capture_factors(dataset.setup, i, exact, dataset.board, dataset.noise, sig, k):
            graph.add(f)
        values.insert(kb(i), gtsam.Pose3(B[i]))
    info = reduced_information(graph, values, [kx, kz], [6, 6])
    return np.linalg.inv(info)


@dataclass(frozen=True)
class TrialRow:
    """One trial of the table; errors, sigmas and bounds in deg and mm (NaN where the trial failed)."""

    index: int
    setup: str
    captures: int
    pixel_px: float
    robot_rotation_deg: float
    robot_translation_mm: float
    plan: str
    trial: int
    seed: int
    captures_used: int
    corners: int
    X_rot_err_deg: float
    X_trans_err_mm: float
    Z_rot_err_deg: float
    Z_trans_err_mm: float
    X_rot_sigma_deg: float
    X_trans_sigma_mm: float
    Z_rot_sigma_deg: float
    Z_trans_sigma_mm: float
    X_rot_crb_deg: float
    X_trans_crb_mm: float
    Z_rot_crb_deg: float
    Z_trans_crb_mm: float
    nees: float
    nees_crb: float
    iterations: int
    failure: str = ""

    @property
    def ok(self) -> bool:
        return not self.failure


def _block_lengths(v: np.ndarray) -> dict[str, float]:
    return {b: float(np.linalg.norm(v[s])) * SCALE[b] for b, s in BLOCKS.items()}


def _block_sigmas(C: np.ndarray | None) -> dict[str, float]:
    if C is None:
        return {b: math.nan for b in BLOCKS}
    return {b: math.sqrt(max(float(np.trace(C[s, s])), 0.0)) * SCALE[b] for b, s in BLOCKS.items()}


def run_trial(index: int, point: GridPoint, trial: int, seed: int, *, board: tuple[int, int, float] = (5, 4, 0.04),
              distance_m: float = 0.45, method: str = "stochastic") -> TrialRow:
    """Simulate grid point ``point`` with ``seed``, solve, compare with the truth and the bound."""
    from rwhe.datasets.synthetic import simulate
    from rwhe.estimation.batch import solve
    from rwhe.poses import se3_log
    from rwhe.problem import Board, Noise
    from rwhe.setups import invert

    rng = np.random.default_rng(seed)
    brd = Board.chessboard(*board)
    noise = Noise(robot_rotation_rad=math.radians(point.robot_rotation_deg),
                  robot_translation_m=point.robot_translation_mm / 1000.0, pixel_px=point.pixel_px)
    views = random_views(brd.center, point.captures, rng, distance_m) if point.plan == "random" else None
    ds, truth = simulate(point.setup, n_captures=point.captures, rng=rng, noise=noise, board=brd, views=views,
                         distance_m=distance_m)
    head = dict(index=index, setup=point.setup, captures=point.captures, pixel_px=point.pixel_px,
                robot_rotation_deg=point.robot_rotation_deg, robot_translation_mm=point.robot_translation_mm,
                plan=point.plan, trial=trial, seed=seed, captures_used=len(ds.captures),
                corners=int(sum(len(c.corners) for c in ds.captures)))
    nan = {f"{b}_{kind}_{UNITS[b]}": math.nan for b in BLOCKS for kind in ("err", "sigma", "crb")}
    try:
        crb = crb_at_truth(ds, truth)
    except Exception as e:                       # too few captures for a bound: the trial says so
        return TrialRow(**head, **nan, nees=math.nan, nees_crb=math.nan, iterations=0,
                        failure=f"no bound: {type(e).__name__}: {e}"[:200])
    crb_row = {f"{b}_crb_{UNITS[b]}": v for b, v in _block_sigmas(crb).items()}
    try:
        res = solve(ds, method, outliers=None, robot_errors="independent")   # the model the bound is of
    except Exception as e:                       # a degenerate draw fails this trial, not the study
        msg = str(e).strip().splitlines()
        out = dict(nan, **crb_row)
        return TrialRow(**head, **out, nees=math.nan, nees_crb=math.nan, iterations=0,
                        failure=f"{type(e).__name__}: {msg[0] if msg else ''}"[:200])
    e = np.concatenate([se3_log(invert(truth.X) @ res.X), se3_log(invert(truth.Z) @ res.Z)])
    C = res.covariance
    nees = float(e @ np.linalg.solve(C, e)) if C is not None else math.nan
    return TrialRow(**head,
                    **{f"{b}_err_{UNITS[b]}": v for b, v in _block_lengths(e).items()},
                    **{f"{b}_sigma_{UNITS[b]}": v for b, v in _block_sigmas(C).items()},
                    **crb_row, nees=nees, nees_crb=float(e @ np.linalg.solve(crb, e)),
                    iterations=len(res.iterations) - 1)

