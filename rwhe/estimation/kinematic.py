"""Kinematic calibration in the graph: the robot's error parameters solved with X and Z.

With ``SolveOptions.calibrate_kinematics`` each capture's robot prior becomes
:func:`rwhe.factors.kinematic.kinematic_factor` on (``b<i>``, ``p0``): the true tool
pose is the forward kinematics of the capture's joint readings through the nominal
chain (``Dataset.kinematics``, :class:`rwhe.robot.chain.Chain`) with error parameters
``p`` (7 per joint: ``[w (3, rad), v (3, m)]`` on the joint's origin, then its offset
delta), up to the joint readings' noise (``Noise.joint_rad`` / ``joint_m``) carried to
the tool plus a floor of :data:`FLOOR_ROTATION_RAD` / :data:`FLOOR_TRANSLATION_M` (the
Jacobian of fewer than six joints leaves directions without noise).

``p0`` holds only the free parameters; the rest stay exactly at nominal.  Which are
free (:func:`identify`): "offsets" frees only the joint offsets, "geometric" all seven
per joint; of those, the ones the data can separate from X, Z and each other.  The
stacked Jacobians of ``T_base_tool(q_k)`` (right tool tangent, over the captures) on a
constant tool-side perturbation (what the unknown on the tool takes up: X eye-in-hand,
Z eye-to-hand), a constant base-side one (the unknown on the base) and the candidate
parameters, each column scaled by its prior tolerance, are taken greedily in tiers of
preference (:func:`preference_order`: offsets, then origin rotations and translations
perpendicular to the joint axis, those along the axis last; the parameters of a joint
that never moved after all others); within a tier the column that adds the most (the
largest residual after projection on the columns taken, in tolerance units) first, so
that a held parameter is expressed by the free ones with small coefficients.  A column
that adds no rank (relative residual below :data:`RANK_TOL`) is held and named with
what takes it up.

Prior: every free parameter ~ N(0, tolerance^2) about nominal (:data:`TOLERANCE`:
1 mm per origin translation and 0.1 deg per origin rotation, a well-made arm's deviation
from its drawings, as the per-robot calibrations of Universal Robots differ from the
nominal table by a few tenths of a degree and millimetre; 1 deg per revolute offset and
1 mm per prismatic one: an encoder's zero is set when the arm is mastered, not machined,
and the real FR3 set's joint 5 is 1.28 deg off, which a 0.1 deg prior pulled back by 3.4
of its sigmas; ``SolveOptions.kinematic_tolerance`` overrides them).  A free parameter whose data-only sigma (the
information of the data alone, the prior removed) exceeds its tolerance is named weak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwhe.errors import InputError

#: prior tolerances: origin rotation (rad), origin translation (m), revolute offset (rad), prismatic offset (m)
TOLERANCE = {"rotation": math.radians(0.1), "translation": 1e-3, "offset_revolute": math.radians(1.0),
             "offset_prismatic": 1e-3}
#: noise floor of the kinematic residual, per tool-tangent component (rad, m)
FLOOR_ROTATION_RAD = 1e-6
FLOOR_TRANSLATION_M = 1e-6
#: a candidate column whose residual after projection on the accepted ones is below this fraction of its norm
#: adds no rank (exact absorption leaves ~1e-12; the weakest real parameters of 30 captures ~1e-3)
RANK_TOL = 1e-6
#: metres per radian weighing the rotation rows of the identifiability analysis
LEVER_M = 0.5
#: a joint whose readings span less than this many joint sigmas (and at least 1e-6 rad or m) never moved
STILL_SIGMAS = 20.0
#: GTSAM key character of the parameter vector
PARAMS_CHAR = "p"
MODES = ("offsets", "geometric")


def params_key() -> int:
    import gtsam
    return gtsam.symbol(PARAMS_CHAR, 0)


def tolerance_table(option=None) -> dict:
    """:data:`TOLERANCE` with ``SolveOptions.kinematic_tolerance`` (``(rotation rad, translation m,
    revolute offset rad)`` or None) in place of the defaults; a prismatic offset takes the translation's."""
    if option is None:
        return dict(TOLERANCE)
    rot, trans, off = option
    return {"rotation": rot, "translation": trans, "offset_revolute": off, "offset_prismatic": trans}


def parse_tolerance(text) -> tuple[float, float, float]:
    """``"1mm,0.1deg"`` or ``"1mm,0.1deg,1deg"`` (``--kinematic-tolerance``; lengths and angles with their
    units, the pair in either order) -> ``(rotation rad, translation m, revolute offset rad)``: the origins'
    translation and rotation tolerances and the joint offsets' (the rotation's when not given)."""
    from rwhe.units import UnitError, parse_quantity, parse_sigma_pair

    form = "LENGTH,ANGLE[,OFFSET_ANGLE] such as 1mm,0.1deg or 1mm,0.1deg,1deg"
    parts = [t.strip() for t in str(text).split(",")]
    if len(parts) not in (2, 3):
        raise UnitError(f"expected {form}, got {text!r}")
    rot, trans = parse_sigma_pair(",".join(parts[:2]), form=form)
    off = parse_quantity(parts[2], "angle", positive=True) if len(parts) == 3 else rot
    return rot, trans, off


def tolerances(chain, option=None) -> np.ndarray:
    """Prior sigma of every error parameter (7 dof,): :data:`TOLERANCE`, or ``option``
    (``SolveOptions.kinematic_tolerance``, :func:`tolerance_table`)."""
    tol = tolerance_table(option)
    out = []
    for j in chain.joints:
        off = tol["offset_revolute" if j.type == "revolute" else "offset_prismatic"]
        out += [tol["rotation"]] * 3 + [tol["translation"]] * 3 + [off]
    return np.array(out)


def still_joints(Q: np.ndarray, sigmas=None) -> list[int]:
    """Indices of the joints whose readings ``Q`` (n, dof) never changed beyond their noise:
    a span below :data:`STILL_SIGMAS` times the joint's sigma (``sigmas`` (dof,); None: 1e-6)."""
    lim = np.full(Q.shape[1], 1e-6) if sigmas is None else np.maximum(STILL_SIGMAS * np.asarray(sigmas), 1e-6)
    return [i for i in range(Q.shape[1]) if float(np.ptp(Q[:, i])) < lim[i]]


def preference_order(chain, mode: str, still=()) -> list[list[int]]:
    """The candidate parameters in the tiers :func:`identify` takes them in: the joint offsets, then
    the origin rotations and translations perpendicular to the joint's axis, then those along it,
    then every parameter of a joint that never moved (``still``)."""
    if mode not in MODES:
        raise InputError(f"unknown kinematic calibration {mode!r}; expected offsets or geometric",
                         field="calibrate_kinematics")
    n = chain.dof
    moving = [i for i in range(n) if i not in still]
    first = [7 * i + 6 for i in moving]
    perp, along = [], []
    for i in moving:
        a = int(np.argmax(np.abs(chain.joints[i].axis)))
        for base in (0, 3):
            for c in range(3):
                (along if c == a else perp).append(7 * i + base + c)
    last = [7 * i + 6 for i in still] + ([7 * i + c for i in still for c in range(6)] if mode == "geometric" else [])
    tiers = [first] + ([perp, along] if mode == "geometric" else []) + [last]
    return [t for t in tiers if t]


@dataclass(frozen=True)
class Identification:
    """``free`` (7 dof,) bool; ``held`` [(parameter name, reason)] of the candidates left at nominal."""

    free: np.ndarray
    held: tuple[tuple[str, str], ...]


def stacked_jacobian(chain, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(G (6n, 12), J (6n, 7 dof))``: per capture the tool-tangent Jacobians of ``T_base_tool(q_k)``
    on a constant tool-side perturbation (I, 6 columns), a constant base-side one
    (``Ad(inv(T_k))``, 6) and the error parameters, rotation rows times :data:`LEVER_M`."""
    from rwhe.geometry import adjoint, inverse

    T, J_p, _ = chain.forward(Q, jacobians=True)
    n = len(Q)
    G = np.concatenate([np.broadcast_to(np.eye(6), (n, 6, 6)), adjoint(inverse(T))], axis=2)
    w = np.r_[np.full(3, LEVER_M), np.ones(3)]
    return (w[:, None] * G).reshape(6 * n, 12), (w[:, None] * J_p).reshape(6 * n, -1)


def identify(chain, Q: np.ndarray, setup, mode: str, joint_sigmas=None, tolerance=None) -> Identification:
    """Which error parameters the joint configurations ``Q`` (n, dof) can determine beside
    X and Z; see the module docstring.  The parameters of a joint that never moved (its readings
    within their noise, ``joint_sigmas`` (dof,)) are all held.  ``tolerance``: the prior tolerances
    (``SolveOptions.kinematic_tolerance``; None: :data:`TOLERANCE`), the units the columns are weighed in."""
    from rwhe.setups import Setup

    setup = Setup.parse(setup)
    tool_side = setup.camera_name if setup.moving_camera else setup.board_name
    base_side = setup.board_name if setup.moving_camera else setup.camera_name
    names = chain.param_names()
    still = still_joints(Q, joint_sigmas)
    G, J = stacked_jacobian(chain, Q)
    J = J * tolerances(chain, tolerance)
    tol = tolerance_table(tolerance)
    gauge_scale = np.r_[np.full(3, tol["rotation"]), np.full(3, tol["translation"])]
    G = G * np.tile(gauge_scale, 2)
    basis = np.zeros((G.shape[0], 0))
    cols, labels = [], []

    def add(c) -> bool:
        nonlocal basis
        norm = float(np.linalg.norm(c))
        if norm == 0.0:
            return False
        r = c - basis @ (basis.T @ c)
        r = r - basis @ (basis.T @ r)                # twice: Gram-Schmidt stays orthogonal
        if float(np.linalg.norm(r)) <= RANK_TOL * norm:
            return False
        basis = np.hstack([basis, (r / np.linalg.norm(r))[:, None]])
        return True

    for g in range(12):
        if add(G[:, g]):
            cols.append(G[:, g])
            labels.append(tool_side if g < 6 else base_side)
    free = np.zeros(chain.n_params, dtype=bool)
    held = []
    held_idx = []
    tiers = preference_order(chain, mode, still)
    if still:                                       # a joint that never moved: all its parameters held
        held_idx += tiers.pop()
    for tier in tiers:
        left = list(tier)
        while left:                  # the candidate of the tier that adds the most, while any adds rank
            r = J[:, left] - basis @ (basis.T @ J[:, left])
            r = r - basis @ (basis.T @ r)
            gain = np.linalg.norm(r, axis=0)
            norm = np.linalg.norm(J[:, left], axis=0)
            ok = gain > RANK_TOL * np.maximum(norm, 1e-300)
            if not ok.any():
                break
            j = int(np.argmax(np.where(ok, gain, -1.0)))
            k = left.pop(j)
            add(J[:, k])
            free[k] = True
            cols.append(J[:, k])
            labels.append(names[k])
        held_idx += left
    A = np.stack(cols, axis=1)
    held = [(names[k], _reason(J[:, k], A, labels, k // 7 in still, k // 7 + 1)) for k in sorted(held_idx)]
    return Identification(free, tuple(held))


def _reason(c: np.ndarray, A: np.ndarray, labels: list[str], still: bool, joint: int) -> str:
    """Why column ``c`` adds no rank: what of the accepted columns ``A`` (labelled) takes it up."""
    if not np.any(c):
        why = "no effect on the tool pose in these captures"
    else:
        a = np.linalg.lstsq(A, c, rcond=None)[0]
        share = np.abs(a) * np.linalg.norm(A, axis=0)
        by: dict[str, float] = {}
        for lab, s in zip(labels, share):
            by[lab] = by.get(lab, 0.0) + float(s)
        top = sorted(by.items(), key=lambda kv: -kv[1])
        total = sum(by.values()) or 1.0
        named = [lab for lab, s in top[:3] if s >= 0.1 * total] or [top[0][0]]
        gauges = [lab for lab in named if lab.startswith("T_")]
        params = [lab for lab in named if not lab.startswith("T_")]
        parts = []
        if gauges:
            parts.append("absorbed by " + " and ".join(gauges))
        if params:
            parts.append("indistinguishable from " + " and ".join(params))
        why = "; ".join(parts)
    return (f"joint {joint} never moved in these captures (its readings within their noise); " if still else
            "") + why


# --------------------------------------------------------------------------- the model in the graph

def check_joints(dataset) -> None:
    """InputError unless every capture has joint readings and the dataset its nominal chain."""
    missing = [i for i, c in enumerate(dataset.captures) if c.joints is None]
    if missing or dataset.kinematics is None:
        i = missing[0] if missing else None
        name = dataset.captures[i].name if missing else None
        raise InputError("calibrate_kinematics needs joint readings on every capture and the robot's kinematics "
                         + (f"(capture {name or i} has no joints; {len(missing)} of {len(dataset.captures)} "
                            "captures lack them)" if missing else "(the file has no kinematics section)"),
                         file=dataset.source, capture=i, field="joints" if missing else "kinematics")
    dof = dataset.kinematics.dof
    for i, c in enumerate(dataset.captures):
        if c.joints.shape != (dof,):
            raise InputError(f"expected {dof} joint values, got {c.joints.size}", file=dataset.source, capture=i,
                             field="joints")


def joint_sigmas(chain, noise) -> np.ndarray:
    """Per joint reading sigma (dof,): ``noise.joint_rad`` revolute, ``noise.joint_m`` prismatic."""
    return np.array([noise.joint_rad if j.type == "revolute" else noise.joint_m for j in chain.joints])


def residual_covariances(chain, Q: np.ndarray, noise, params=None) -> np.ndarray:
    """(n, 6, 6): ``J_q diag(sigma_q^2) J_q^T`` at readings ``Q`` plus the floor (tool tangent, [w, v]);
    ``noise``: anything with ``joint_rad`` and ``joint_m`` (a :class:`rwhe.Noise`)."""
    _, _, J_q = chain.forward(Q, params, jacobians=True)
    s2 = joint_sigmas(chain, noise) ** 2
    C = np.einsum("...ij,j,...kj->...ik", J_q, s2, J_q)
    floor = np.r_[np.full(3, FLOOR_ROTATION_RAD), np.full(3, FLOOR_TRANSLATION_M)] ** 2
    return C + np.diag(floor)


class BatchForward:
    """The forward kinematics of every capture at the free parameters, evaluated once per value."""

    def __init__(self, chain, Q: np.ndarray, free: np.ndarray):
        self.chain, self.Q, self.free = chain, np.asarray(Q, float), np.flatnonzero(free)
        self._key, self._out = None, None

    def full(self, p_free) -> np.ndarray:
        p = np.zeros(self.chain.n_params)
        p[self.free] = p_free
        return p

    def __call__(self, p_free):
        p_free = np.asarray(p_free, float)
        key = p_free.tobytes()
        if key != self._key:
            T, J_p, _ = self.chain.forward(self.Q, self.full(p_free), jacobians=True)
            self._key, self._out = key, (T, J_p[:, :, self.free])
        return self._out


@dataclass
class KinematicModel:
    """The kinematic calibration of one problem: the nominal chain, the mode, which parameters
    are free, their prior tolerances, the held ones (name, reason) and the captures' readings."""

    chain: object
    mode: str
    free: np.ndarray
    tolerance: np.ndarray
    held: tuple
    Q: np.ndarray
    forward: BatchForward = field(repr=False, default=None)

    def __post_init__(self):
        if self.forward is None:
            self.forward = BatchForward(self.chain, self.Q, self.free)

    @property
    def n_free(self) -> int:
        return int(self.free.sum())

    def capture_factor(self, pose_key: int, i: int, noise, *, robust: float | None = None):
        """Capture i's kinematic factor and its noise groups (all six rows "joints")."""
        from rwhe.factors.kinematic import kinematic_factor

        key = (noise.joint_rad, noise.joint_m)
        if getattr(self, "_covs", (None,))[0] != key:       # every capture's, once per joint noise
            self._covs = (key, residual_covariances(self.chain, self.Q, noise))
        C = self._covs[1][i]
        return kinematic_factor(pose_key, params_key(), i, self.forward, C, robust=robust), ("joints",) * 6

    def prior_factor(self):
        import gtsam
        return gtsam.PriorFactorVector(params_key(), np.zeros(self.n_free),
                                       gtsam.noiseModel.Diagonal.Sigmas(self.tolerance[self.free]))

    def start(self) -> np.ndarray:
        return np.zeros(self.n_free)


def robot_reference(kin: KinematicModel, values, B_corr: np.ndarray, noise) -> tuple[np.ndarray, np.ndarray]:
    """What the outlier test compares the estimated robot poses ``B_corr`` (n, 4, 4) with: the forward
    kinematics of the readings at the estimated parameters (n, 4, 4), and each capture's
    standardised distance from it, ``sqrt(e^T C^-1 e)`` with ``e = Log(inv(F) @ B_corr)``."""
    F, _ = kin.forward(values.atVector(params_key()))
    return F, standardised_distances(F, B_corr, residual_covariances(kin.chain, kin.Q, noise))


def standardised_distances(F: np.ndarray, T: np.ndarray, C: np.ndarray) -> np.ndarray:
    """(n,) ``sqrt(e^T C^-1 e)`` with ``e = Log(inv(F_i) @ T_i)``: each tool pose ``T`` (n, 4, 4) against the
    chain's forward kinematics ``F`` of its readings, in the kinematic factor's whitening ``C`` (n, 6, 6;
    :func:`residual_covariances`)."""
    from rwhe.geometry import inverse, se3_log

    e = np.stack([se3_log(inverse(F[i]) @ T[i]) for i in range(len(F))])
    return np.sqrt(np.einsum("ni,ni->n", e, np.linalg.solve(C, e[:, :, None])[:, :, 0]))


def kinematics_result(kin: KinematicModel, values, full_cov: np.ndarray | None, noise, offset: int):
    """The :class:`rwhe.result.kinematics.KinematicsResult` of the solved ``values``: the parameters,
    their covariance and the joint one of [X, Z, p] from ``full_cov`` (the globals' covariance, p at
    ``offset``), and the free parameters named weak where the data alone (the prior's information
    taken out) determine them worse than their tolerance."""
    from rwhe.result.kinematics import KinematicsResult

    p = kin.forward.full(values.atVector(params_key()))
    k = kin.n_free
    cov = cxzp = None
    weak = ()
    if full_cov is not None:
        idx = np.r_[0:12, offset:offset + k]
        cxzp = full_cov[np.ix_(idx, idx)]
        cov = cxzp[12:, 12:]
        tol = kin.tolerance[kin.free]
        info = np.linalg.inv(full_cov)
        info[offset:offset + k, offset:offset + k] -= np.diag(1.0 / tol ** 2)
        w, V = np.linalg.eigh(0.5 * (info + info.T))
        inv = np.where(w > 1e-12 * w[-1], 1.0 / np.where(w > 0, w, 1.0), np.inf)
        with np.errstate(invalid="ignore"):
            var = np.einsum("ij,j,ij->i", V, inv, V)[offset:offset + k]
        data_sigma = np.sqrt(np.where(np.isfinite(var), np.clip(var, 0, None), np.inf))
        names = kin.chain.param_names()
        weak = tuple(names[j] for j, s, t in zip(np.flatnonzero(kin.free), data_sigma, tol) if not s <= t)
    return KinematicsResult(kin.chain, kin.mode, p, kin.free.copy(), cov, tuple(kin.held), weak, cxzp,
                            float(noise.joint_rad), float(noise.joint_m), kin.tolerance.copy())


def kinematic_model(dataset, options) -> KinematicModel:
    """The :class:`KinematicModel` of ``dataset`` under ``options.calibrate_kinematics``; InputError
    for data or options it cannot work with."""
    check_joints(dataset)
    if options.method != "stochastic":
        raise InputError(f"calibrate_kinematics needs the stochastic method (every robot pose a variable), got "
                         f"{options.method}", field="method")
    if dataset.setup.scara:
        raise InputError("calibrate_kinematics is not available for SCARA setups (their robot poses are held to "
                         "base-z rotations)", field="setup")
    if options.robot_errors == "correlated":       # auto: the independent model on top of the kinematics
        raise InputError("calibrate_kinematics models the robot's systematic error itself: give it with "
                         "robot_errors='independent'", field="robot_errors")
    chain = dataset.kinematics
    Q = np.stack([c.joints for c in dataset.captures])
    tol = options.kinematic_tolerance
    ident = identify(chain, Q, dataset.setup, options.calibrate_kinematics, joint_sigmas(chain, dataset.noise), tol)
    return KinematicModel(chain, options.calibrate_kinematics, ident.free, tolerances(chain, tol), ident.held, Q)


__all__ = ["TOLERANCE", "FLOOR_ROTATION_RAD", "FLOOR_TRANSLATION_M", "RANK_TOL", "MODES", "BatchForward",
           "Identification", "KinematicModel", "check_joints", "identify", "joint_sigmas", "kinematic_model",
           "kinematics_result", "robot_reference", "standardised_distances", "params_key", "preference_order",
           "residual_covariances",
           "stacked_jacobian", "still_joints", "tolerances", "tolerance_table", "parse_tolerance", "STILL_SIGMAS"]
