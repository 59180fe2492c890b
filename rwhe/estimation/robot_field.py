"""The robot's correlated errors: a smooth field over the workspace plus independent noise.

Model (issue 14, item 1).  Capture i's reading ``B_i`` and true tool pose ``T_i``
(``T_base_tool``): ``delta_i = Log(inv(B_i) @ T_i) = f(x_i) + e_i`` (GTSAM Pose3
tangent, ``[w (rad), v (m)]``).  ``e_i ~ N(0, (s_r sigma)^2)`` is the independent
noise of the independent model, ``sigma`` the robot sigmas the solve was given;
``f`` is a Gaussian process per tangent component, squared-exponential kernel over the
input ``u(x) = [p - p_mean, lever * Log(R_mean^T R)]`` (tool position in metres, tool
orientation as a rotation vector scaled by ``lever`` metres per radian; ``lever = 0``:
position only) with length scale ``length``, in weight space: ``f(x) = kron(phi(x)^T, I6) W``
with the exact kernel's basis at the training readings (:mod:`rwhe.estimation.field_basis`:
``phi(x) = k(x, X) U_r diag(lam_r)^-1/2``, rank at most N) and the weights
``W ~ N(0, (a sigma)^2)`` per component: a field of standard deviation ``a sigma`` at every
pose, correlated over ``length``, exactly the process at the training readings.
``W`` is one GTSAM Vector variable (key ``w0``) with a Gaussian prior;
each capture's robot prior becomes :func:`rwhe.factors.field.field_factor` on
(``b<i>``, ``w0``).  With ``a -> 0`` it is the independent model.

Hyperparameters ``theta = (s_r, a, length, lever)`` and the noise of the observations: by the Laplace
marginal likelihood (evidence) of the graph linearised at the independent model's optimum, on a grid
(:data:`GRID_SCALE`, ...; :mod:`rwhe.estimation.field_evidence`; the independent model's on the finer
:data:`INDEPENDENT_SCALES`), exact for the robot factors' W part and accurate for mm-sized pose changes.
The pixel sigma needs no robot: each capture's own PnP residual, pooled with ``2N - 6`` degrees of freedom
per capture (item 2); pose-only sets get a scale of the board sigmas on the grid.  ``auto`` takes the field
where its best evidence beats the independent model's best by more than :data:`AUTO_LOG_BF` (e^3, about 20;
with ``estimate_noise`` e^1 where independent noise must grow: field_check.auto_bar) and a spatially blocked
predictive check on the training captures does not find the field worse beyond the training poses than the
independent model (:mod:`rwhe.estimation.field_check`), else returns the independent model untouched; the
field's solve starts from the linearised model's mean.  Where the models within 2 log-units of the best put
the field's share of the robot's error both below 0.3 and above 0.7, the data cannot separate field and
independent noise: a warning says so (the independent noise is not inflated to cover it).

Prediction at a new reading: ``T = B Exp(Phi(x) W_hat)``, covariance with the
joint covariance of (X, Z, W), the independent noise and the process's variance at ``x``
that the weights do not carry, ``a^2 sigma^2 (k(x, x) - phi(x) phi(x)^T)`` (0 at the
training readings).  :func:`field_prediction` makes it jointly over the readings (the split
check), :func:`predict_field` reading by reading, from the same Jacobians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np

from rwhe.estimation.field_basis import (  # noqa: F401 - FEATURES, SEED re-exported
    FEATURES,
    SEED,
    FieldBasis,
    basis_from_dict,
    make_basis,
    remainder_covariance,
    remainder_variances,
    workspace,
)
from rwhe.estimation.field_check import (  # noqa: F401 - AUTO_LOG_BF re-exported
    AUTO_LOG_BF,
    PredictiveCheck,
    accepts_field,
    auto_bar,
    posterior_mean,
    predictive_check,
    refused_on_positive_evidence,
)
from rwhe.estimation.field_check import kept_independent_notes as _kept_notes
from rwhe.estimation.field_evidence import (  # noqa: F401 - Linearised, linearise, log_evidence(s) re-exported
    Choice,
    Linearised,
    eliminate,
    field_evidences,
    field_features,
    field_mean,
    linearise,
    log_evidence,
    log_evidences,
    observation_floor,
    scale_terms,
)
from rwhe.estimation.field_select import (  # noqa: F401 - SELECTIONS, SEPARABLE_WINDOW re-exported
    SELECTIONS,
    SEPARABLE_WINDOW,
    TIE_WINDOW,
    select,
    separable,
)
from rwhe.estimation.noise import pnp_pixel_sigma  # noqa: F401 - re-exported, and patched by the tests
from rwhe.result.packed import pack_symmetric, unpack_symmetric

#: the independent noise's scale on the given robot sigmas; never below 1: a part of the workspace that
#: scatters less does not show that the rest does (docs/robot-errors.md, "Never below the given sigmas")
GRID_SCALE = (1.0, 3.0, 10.0)
#: the independent model's scales the field must beat: with GRID_SCALE's alone, errors 5x the given sigmas were
#: taken for a field (scale 3 and a short field of amplitude 3 fit them better than 3 or 10; docs/robot-errors.md)
INDEPENDENT_SCALES = (1.0, 1.5, 2.0, 3.0, 4.5, 6.5, 10.0)
#: the field's amplitude on the given robot sigmas
GRID_AMPLITUDE = (0.3, 1.0, 3.0, 10.0, 30.0)
#: length scales, in units of the workspace radius (RMS distance of the tool positions from their mean)
GRID_LENGTH = (0.5, 1.0, 2.0, 4.0)
#: orientation lever, in units of (workspace radius / RMS rotation angle about the mean orientation): the kernel
#: over position alone (0) or position and orientation (1; kinematic errors follow the joints, which set both;
#: docs/benchmarks.md, "The orientation in the kernel, ...")
GRID_LEVER = (0.0, 1.0)
#: scales of the board sigmas tried for pose-only data (no PnP residual to measure them); never below 1
GRID_BOARD = (1.0, 3.0)
#: how the field's hyperparameters are chosen (rwhe.estimation.field_select.SELECTIONS): "evidence" (the mode of
#: the marginal likelihood), "cv" (the blocked CV predictive log density), "tiebreak" (that density among the
#: models within TIE_WINDOW log-units of the evidence's mode)
SELECTION = "evidence"
#: how rwhe.estimation.degeneracy.systematic_robot_errors' warning starts
SYSTEMATIC_WARNING = "the errors look systematic"


def weights_key() -> int:
    """The GTSAM key of the field's weights (:func:`rwhe.factors.field.field_weights_key`)."""
    from rwhe.factors.field import field_weights_key
    return field_weights_key()


# --------------------------------------------------------------------------- evidence

def evidence_grid(lin: Linearised, tool_poses, *, boards=(1.0,), window: float | None = None,
                  eliminated: dict | None = None, features: dict | None = None,
                  centred: bool | None = None) -> tuple[list[Choice], list[Choice]]:
    """(independent models, field models) with their log evidence, each sorted best first.  Each basis's
    features (:func:`rwhe.estimation.field_evidence.field_features`) are made once and shared by every
    scale, each scale's elimination (:func:`eliminate`, :func:`scale_terms`) once and shared by every basis.

    ``window``: the field models more than ``window`` log-units below the best are left out of the list,
    and those an upper bound shows to be (:func:`field_evidences`' ``above``) are not factored at all: the
    scales are taken best independent evidence first, so that the best found so far rises early.  The
    best model and every model within ``window`` of it are those of the full grid, with the same numbers.
    A scale whose bound (:func:`rwhe.estimation.field_evidence.observation_floor`) keeps every field below
    the window is not set up for any basis.  ``eliminated`` (a dict, if given) receives each (board, scale)'s
    :func:`eliminate` (None where singular), which the field's start reuses; ``features`` likewise each
    (length, lever)'s ``(basis, field_features)``; ``centred``: :func:`make_basis`'s."""
    ws = workspace(tool_poses)
    _, _, radius, angle = ws
    bases = {}
    for length in GRID_LENGTH:
        for lever in GRID_LEVER:
            basis = make_basis(tool_poses, length * radius, lever * radius / angle, ws=ws, centred=centred)
            bases[(length, lever)] = field_features(basis.features(tool_poses))
            if features is not None:
                features[(length, lever)] = (basis, bases[(length, lever)])
    scales = [(bd, s, eliminate(lin, s, bd)) for bd in boards for s in GRID_SCALE]   # shared by every field
    if eliminated is not None:
        eliminated.update(((bd, s), e) for bd, s, e in scales)
    ind = [Choice(s, 0.0, 0.0, 0.0, bd, -math.inf if e is None else e.independent) for bd, s, e in scales]
    between = [Choice(s, 0.0, 0.0, 0.0, bd, -math.inf if e is None else e.independent) for bd in boards
               for s in INDEPENDENT_SCALES if s not in GRID_SCALE for e in (eliminate(lin, s, bd),)]
    evs = {}
    best = -math.inf
    order = range(len(scales)) if window is None else sorted(range(len(scales)), key=lambda j: -ind[j].log_evidence)
    floor = None if window is None else observation_floor(lin)
    for j in order:
        bd, s, e = scales[j]
        if floor is not None and e is not None:
            # no field of this scale can reach the window (observation_floor's bound): its rows not set up
            bound = e.independent + 0.5 * max(0.0, e.residual - floor / bd ** 2)
            if bound < best - window - max(1.0, 1e-6 * abs(best)):   # a margin for the rounding of both sides
                for key in bases:
                    evs[(j, key)] = [None] * len(GRID_AMPLITUDE)
                continue
        terms = None if e is None else scale_terms(lin, e)
        for key, f in bases.items():
            got = ([-math.inf] * len(GRID_AMPLITUDE) if e is None else
                   field_evidences(lin, e, f, GRID_AMPLITUDE, terms=terms,
                                   above=None if window is None else best - window, window=window or 0.0))
            evs[(j, key)] = got
            best = max([best] + [v for v in got if v is not None])
    fld = []
    for j, (bd, s, _) in enumerate(scales):                       # the full grid's order (ties as before)
        for (length, lever) in bases:
            for a, ev in zip(GRID_AMPLITUDE, evs[(j, (length, lever))]):
                if ev is not None and (window is None or ev >= best - window):
                    fld.append(Choice(s, a, length, lever, bd, ev))
    return (sorted(ind + between, key=lambda c: -c.log_evidence), sorted(fld, key=lambda c: -c.log_evidence))


# --------------------------------------------------------------------------- the graph

@dataclass
class RobotErrorModel:
    """What :func:`add_robot_error_model` chose.  ``model`` "independent" leaves the solve as it was
    (``graph``, ``values``, ``noise``, ``robot_sigmas`` are then the ones given)."""

    model: str
    graph: object
    values: object
    noise: object
    robot_sigmas: np.ndarray
    choice: Choice | None
    best_independent: Choice | None
    basis: FieldBasis | None = None
    field_sigmas: np.ndarray | None = None       # (6,) prior sigma of every weight's components
    pixel_estimated: float | None = None
    warnings: list = dc_field(default_factory=list)
    best_field: Choice | None = None             # the best field model, also where auto refused it
    check: PredictiveCheck | None = None         # auto's blocked predictive check (rwhe.estimation.field_check)
    cv_log_density: float | None = None          # the chosen model's blocked CV score (field_select), if selected so
    observation_scales: np.ndarray | None = None  # (n,) each observation's sigma in the field graph over the given one
    options_robust: bool = False                 # the observations under a robust loss
    information: object = None                   # the field graph's dense information (field_information)
    bar: float = AUTO_LOG_BF                     # the log Bayes factor the field had to beat (field_check.auto_bar)
    check_positive: PredictiveCheck | None = None  # the check that refused a field only the lowered bar let through

    @property
    def refused(self) -> bool:
        """auto kept the independent model although the evidence found the errors correlated (the blocked
        check refused the field): the independent noise must then not be re-estimated to cover them."""
        return self.model == "independent" and self.check is not None

    def without_noise_estimate(self) -> str:
        """The warning of a solve that asked for ``estimate_noise`` where :attr:`refused`."""
        return ("robot errors: the evidence finds the robot's errors correlated (log Bayes factor "
                f"{self.best_field.log_evidence - self.best_independent.log_evidence:.1f}) but the field does not "
                f"predict beyond the training poses (blocked check t = {self.check.t:+.1f}); the noise is not "
                "re-estimated: variance-component estimation would inflate the independent robot noise to cover "
                "the correlated error")

    def plain_normal(self, plain, linear, values) -> list:
        """The normal equations per factor of the independent graph ``plain`` (2 a capture: robot prior, observation)
        at ``values`` (:func:`rwhe.estimation.degeneracy.linear_system`'s ``normal``, the deletion screen's), from
        ``linear``, the field graph's linearisation there (or :attr:`information`'s of it): an observation's factor
        is the independent graph's with its sigma times :attr:`observation_scales`, so only the robot priors are
        linearised again.  [] under a robust loss (no screen then) or where ``plain`` holds other factors."""
        n = len(self.observation_scales)
        if self.model != "correlated" or self.options_robust or plain.size() != 2 * n:
            return []
        out = []
        read = self.information is not None and self.information.last is linear
        for i, r in enumerate(self.observation_scales):
            f = plain.at(2 * i).linearize(values)
            A, b = f.jacobian()
            out.append((list(f.keys()), A.T @ A, A.T @ b, float(b @ b), len(b)))
            if read:                                 # the information made them already
                keys, AtA, Atb, bb, rows = self.information.normal[i]
            else:
                f = linear.at(2 * i + 1)
                A, b = f.jacobian()
                keys, AtA, Atb, bb, rows = list(f.keys()), A.T @ A, A.T @ b, float(b @ b), len(b)
            r2 = r * r
            out.append((keys, AtA * r2, Atb * r2, bb * r2, rows))
        return out

    def linear_solver(self):
        """The ``linear_solver`` of the field's :func:`rwhe.estimation.optimize.levenberg_marquardt`: the
        robot poses eliminated block by block, then X, Z[, K] and the weights densely
        (:func:`rwhe.estimation.optimize.local_schur_solver`)."""
        import gtsam

        from rwhe.estimation.optimize import local_schur_solver
        return local_schur_solver(self.values, [k for k in self.values.keys() if gtsam.Symbol(k).chr() == ord("b")],
                                  self.information)

    def record(self, values=None, joint_cov: np.ndarray | None = None) -> dict:
        """The result's ``extra["robot_errors"]`` entry: model, hyperparameters, evidence, and for
        the field its basis, weights and the joint covariance of (X, Z, W) prediction needs."""
        out = {"model": self.model}
        if self.best_independent is not None:
            out["log_evidence_independent"] = self.best_independent.log_evidence
            out["independent_scale"] = self.best_independent.scale
        if self.best_field is not None:
            out["log_evidence_field"] = self.best_field.log_evidence
        if self.choice is not None:
            c = self.choice
            out.update(log_evidence_field=c.log_evidence, scale=c.scale, amplitude=c.amplitude,
                       length_radius=c.length, lever=c.lever, board_scale=c.board)
        if self.pixel_estimated is not None:
            out["pixel_px_pnp"] = self.pixel_estimated
        if self.cv_log_density is not None:
            out["selection"] = SELECTION
            out["cv_log_density"] = self.cv_log_density
            out["log_evidence_field_mode"] = self.best_field.log_evidence
        if self.check is not None:
            out["predictive_check"] = self.check.to_dict()
        if self.bar != AUTO_LOG_BF:
            out["field_bar"] = self.bar
        if self.check_positive is not None:
            out["predictive_check_positive"] = self.check_positive.to_dict()
        if self.model == "correlated":
            out["basis"] = self.basis.to_dict()
            out["field_sigmas"] = self.field_sigmas.tolist()
            if values is not None:
                out["weights"] = values.atVector(weights_key()).tolist()
            out["covariance_xzw"] = None if joint_cov is None else pack_symmetric(joint_cov)
        return out

    def apply(self, result, values, full_cov: np.ndarray | None, with_intrinsics: bool):
        """``result`` with the record in ``extra["robot_errors"]`` and this model's warnings; for the
        field, the joint covariance of (X, Z, W) taken from ``full_cov`` (X, Z[, K], W order), and
        the independent model's "errors look systematic" warning dropped (the field models them)."""
        from dataclasses import replace

        cov = None
        if full_cov is not None and self.model == "correlated":
            xzw = np.r_[0:12, (21 if with_intrinsics else 12):len(full_cov)]
            cov = full_cov[np.ix_(xzw, xzw)]
        kept = tuple(w for w in result.warnings
                     if self.model == "independent" or not w.startswith(SYSTEMATIC_WARNING))
        return replace(result, extra={**result.extra, "robot_errors": self.record(values, cov)},
                       warnings=kept + tuple(self.warnings))


def add_robot_error_model(graph, values, pb, noise, robot_sigmas) -> RobotErrorModel:
    """Choose the robot-error model of ``pb.options.robot_errors`` for the independent optimum
    ``values`` of ``graph`` (the stochastic graph, :func:`rwhe.estimation.model.capture_factors`'
    order), and for the field build its graph: the observations with the estimated noise, a
    :func:`rwhe.factors.field.field_factor` per capture and the weights' prior.  ``pb`` is the
    batch solver's problem (dataset, options)."""
    from dataclasses import replace

    import gtsam

    from rwhe.estimation.field_information import FieldInformation
    from rwhe.estimation.model import capture_factors, robot_noise_model
    from rwhe.factors.field import FieldBatch, field_factor
    from rwhe.factors.reprojection import ReprojectionBatch

    ds, options = pb.dataset, pb.options
    n = len(ds.captures)
    B = ds.tool_poses
    kx, kz, kk = gtsam.symbol("x", 0), gtsam.symbol("z", 0), gtsam.symbol("k", 0)
    keys, dims = [kx, kz], [6, 6]
    if options.refine_intrinsics:
        keys.append(kk)
        dims.append(9)
    lin = linearise(graph, values, n, keys, dims)
    pixel = pnp_pixel_sigma(ds, pb.A) if ds.has_corners else None
    if pixel is not None:
        # the observation rows are whitened by the graph's pixel sigma: the PnP one is a scale of them
        boards = (pixel / noise.pixel_px,)
    else:
        boards = GRID_BOARD
    # what separable() reads, and the models the selection may take (field_select: "cv" all of them)
    window = None if SELECTION == "cv" else max(SEPARABLE_WINDOW, TIE_WINDOW if SELECTION == "tiebreak" else 0.0)
    elim: dict = {}
    made: dict = {}
    # the field's mean is X's (eye-in-hand) or Z's (eye-to-hand) gauge only while none of that pose is held
    gauge_held = any(f.unknown == ("X" if ds.setup.robot_sign < 0 else "Z") for f in pb.fixed)
    ind, fld = evidence_grid(lin, B, boards=boards, window=window, eliminated=elim, features=made,
                             centred=False if gauge_held else None)
    unchanged = RobotErrorModel("independent", graph, values, noise, robot_sigmas, None, ind[0],
                                pixel_estimated=pixel, best_field=fld[0])
    auto = options.robot_errors == "auto"
    unchanged.bar = bar = auto_bar(options.estimate_noise, AUTO_LOG_BF, ind[0].scale) if auto else AUTO_LOG_BF
    notes = lambda: _kept_notes(ind, fld[0], unchanged.check, n, bar, options.estimate_noise)  # noqa: E731
    if auto and not fld[0].log_evidence > ind[0].log_evidence + bar:
        unchanged.warnings = notes()
        return unchanged
    cv = None
    if SELECTION == "evidence":
        c = fld[0]
    else:
        c, cv = select(fld, lin, B, {key: f.phi for key, (_, f) in made.items()}, SELECTION)   # the grid's features
    basis, chosen = made[(c.length, c.lever)]                       # the grid's basis of that choice
    phi = chosen.phi
    if auto:
        # the check compares the field with what auto returns otherwise: the given sigmas (scale 1, board 1)
        unchanged.check = predictive_check(lin, B, Choice(1.0, 0.0, 0.0, 0.0, 1.0, math.nan), c, phi)
        if not accepts_field(unchanged.check):
            if not fld[0].log_evidence > ind[0].log_evidence + AUTO_LOG_BF:   # only the lowered bar let it through:
                unchanged.bar = bar if unchanged.check is not None else AUTO_LOG_BF  # no check: the strong bar decides
                unchanged.check_positive, unchanged.check, bar = unchanged.check, None, AUTO_LOG_BF  # not refused
            unchanged.warnings = notes() + refused_on_positive_evidence(unchanged.check_positive, fld[0], ind[0])
            return unchanged
    import scipy.linalg  # noqa: F401 - the field is taken: its start, solve, covariance use scipy's LAPACK

    from rwhe.numeric import single_thread_new_blas
    single_thread_new_blas()                    # whose OpenBLAS is loaded now: on one thread too
    warnings = []
    ok, lo, hi = separable(fld)
    if not ok:
        warnings.append(f"robot errors: the data cannot separate the robot's correlated error from its "
                        f"independent noise (the field's share of the robot error is between {lo:.2f} and "
                        f"{hi:.2f} among the models the evidence cannot tell apart); the field model is used "
                        "and the independent noise is not inflated to cover it")
    sig = robot_sigmas * c.scale
    field_sig = robot_sigmas * c.amplitude
    if pixel is not None:
        new_noise = replace(noise, pixel_px=pixel)
    else:
        new_noise = replace(noise, board_rotation_rad=noise.board_rotation_rad * c.board,
                            board_translation_m=noise.board_translation_m * c.board)
    intr = kk if options.refine_intrinsics else (ds.camera.intrinsics_vector() if ds.camera is not None else None)
    kw = weights_key()
    g2 = gtsam.NonlinearFactorGraph()
    batch = ReprojectionBatch()                 # the corner factors evaluated together, as the stochastic graph's
    fbatch = FieldBatch()                       # and the field factors
    robot_model = robot_noise_model(sig)        # capture_factors' robot prior, not used here: made once
    for i, cap in enumerate(ds.captures):
        obs = capture_factors(ds.setup, i, cap, ds.board, new_noise, sig, intr, robust=options.robust,
                              robust_threshold=options.robust_threshold, batch=batch, robot_model=robot_model)[1][0]
        g2.add(field_factor(gtsam.symbol("b", i), kw, cap.tool_pose, phi[i], sig, batch=fbatch))
        g2.add(obs)
    for j in range(2 * n, graph.size()):
        g2.add(graph.at(j))
    M = phi.shape[1]
    g2.add(gtsam.PriorFactorVector(kw, np.zeros(6 * M), gtsam.noiseModel.Diagonal.Sigmas(np.tile(field_sig, M))))
    v2 = _linear_start(lin, values, keys, dims, c, chosen, robot_sigmas, elim.get((c.board, c.scale)))
    scales = np.array([pixel / noise.pixel_px if cap.corners is not None else 1.0 if pixel is not None else c.board
                       for cap in ds.captures])
    return RobotErrorModel("correlated", g2, v2, new_noise, sig, c, ind[0], basis, field_sig, pixel, warnings,
                           fld[0], unchanged.check, cv_log_density=cv, observation_scales=scales,
                           options_robust=options.robust is not None,
                           information=FieldInformation(n, phi, sig, field_sig, kw), bar=bar)


def _linear_start(lin, values, keys, dims, c: Choice, feats, robot_sigmas: np.ndarray, e=None):
    """Start values of the field's solve: the independent optimum ``values`` moved by the linearised
    field model's mean (:func:`rwhe.estimation.field_check.posterior_mean`, the Gauss-Newton step a
    first iteration would take from there, without a solve of the whole system), the weights
    ``W = sigma V``; zero weights from the optimum where the linear model is singular.  ``e``: the chosen
    scale's elimination, which the evidence made: the mean is then its back substitution
    (:func:`rwhe.estimation.field_evidence.field_mean`, the same numbers to the rounding: 1.0 ms against 2.3)."""
    import gtsam

    out = gtsam.Values(values)
    M = feats.phi.shape[1]
    mean = (posterior_mean(lin, np.arange(lin.n), c.scale, c.board, feats.phi, c.amplitude) if e is None
            else field_mean(lin, e, feats, c.amplitude))
    if mean is None:
        out.insert(weights_key(), np.zeros(6 * M))
        return out
    x, db = mean
    delta = gtsam.VectorValues()
    for k, o, d in zip(keys, np.cumsum([0] + dims[:-1]), dims):
        delta.insert(k, x[o:o + d])
    for i in range(lin.n):
        delta.insert(gtsam.symbol("b", i), db[i])
    out = out.retract(delta)
    out.insert(weights_key(), x[lin.p:] * np.tile(robot_sigmas, M))
    return out


# --------------------------------------------------------------------------- prediction

def _chains(record: dict, setup, X, Z, B: np.ndarray):
    """``(basis, T, G, J_B, C)`` of the field of ``record`` at readings ``B`` (n, 4, 4): each reading's
    predicted ``T_camera_board`` through ``B Exp(Phi W_hat)``, its Jacobian on (X, Z, W), on its robot
    pose, and the record's joint covariance of (X, Z, W) (None where it has none)."""
    from rwhe.estimation.model import chain_jacobians
    from rwhe.factors.field import field_matrix
    from rwhe.poses import se3_exp

    basis = basis_from_dict(record["basis"])
    W = np.asarray(record["weights"], float)
    C = unpack_symmetric(record.get("covariance_xzw"), "robot_errors.covariance_xzw")
    Ts, Gs, J_Bs = [], [], []
    for Bi, ph in zip(B, basis.features(B)):
        Phi = field_matrix(ph)
        T, J_X, J_Z, J_B = chain_jacobians(setup, X, Bi @ se3_exp(Phi @ W), Z)
        Ts.append(T)
        Gs.append(np.hstack([J_X, J_Z, J_B @ Phi]))     # the correction enters as T_true = B Exp(Phi W)
        J_Bs.append(J_B)
    return basis, np.stack(Ts), np.stack(Gs), np.stack(J_Bs), C


def field_prediction(record: dict, setup, X, Z, tool_poses, robot_sigmas: np.ndarray):
    """The joint prediction at readings ``tool_poses`` (n, 4, 4) with the field of ``record``
    (``Result.extra["robot_errors"]``, model "correlated"), in parts: ``(T, G, C, D)`` with ``T``
    (n, 4, 4) the predicted ``T_camera_board`` through the corrected pose ``B Exp(Phi W_hat)``,
    ``G`` (n, 6, p) each prediction's Jacobian on (X, Z, W), ``C`` (p, p) their joint covariance
    (None where the record has none), and ``D`` (6n, 6n) the covariance of the rest, carried through
    each reading's chain: the independent robot noise (per reading) and the field's variance the
    weights do not carry (:func:`rwhe.estimation.field_basis.remainder_covariance`, correlated across
    readings).  The joint covariance of the predictions is ``G C G^T + D``: O(n^2) memory, O(n^3) time,
    for the split check, which needs the cross terms; :func:`predict_field` makes only its diagonal
    blocks, reading by reading."""
    B = np.asarray(tool_poses, float).reshape(-1, 4, 4)
    basis, Ts, G, J_B, C = _chains(record, setup, X, Z, B)
    n = len(B)
    R = remainder_covariance(basis, record["field_sigmas"], B).reshape(n, 6, n, 6)
    D = np.einsum("iab,ibjc,jdc->iajd", J_B, R, J_B)
    S = np.diag(np.asarray(robot_sigmas, float) ** 2)
    for i, Ji in enumerate(J_B):
        D[i, :, i, :] += Ji @ S @ Ji.T
    return Ts, G, C, D.reshape(6 * n, 6 * n)


def predict_field(record: dict, setup, X, Z, tool_poses, robot_sigmas: np.ndarray):
    """Predicted ``T_camera_board`` (n, 4, 4) and covariances (n, 6, 6) at readings ``tool_poses``
    with the field of ``record``: :func:`field_prediction`'s diagonal blocks of ``G C G^T + D``, made
    reading by reading (``G_i C G_i^T + J_B,i (S + r_i diag(field_sigmas^2)) J_B,i^T`` with ``r_i`` the
    remainder's diagonal, :func:`rwhe.estimation.field_basis.remainder_variances`): O(n) memory, no
    (n, n) matrix.  NaN covariance where the record has none."""
    B = np.asarray(tool_poses, float).reshape(-1, 4, 4)
    basis, Ts, G, J_B, C = _chains(record, setup, X, Z, B)
    if C is None:
        return Ts, np.full((len(B), 6, 6), np.nan)
    rest = remainder_variances(basis, record["field_sigmas"], B) + np.asarray(robot_sigmas, float) ** 2
    P = G @ C @ np.swapaxes(G, 1, 2) + (J_B * rest[:, None, :]) @ np.swapaxes(J_B, 1, 2)
    return Ts, 0.5 * (P + np.swapaxes(P, 1, 2))


__all__ = ["AUTO_LOG_BF", "FEATURES", "Choice", "FieldBasis", "basis_from_dict", "field_prediction",
           "RobotErrorModel", "add_robot_error_model", "evidence_grid", "linearise", "log_evidence", "make_basis",
           "pnp_pixel_sigma", "predict_field", "remainder_covariance", "separable", "weights_key", "workspace"]
