"""One fit of a fixed-target problem and the result it makes: the pose-error methods
(``linear``, ``nonlinear``: robot poses held at their readings) and the ``stochastic``
graph (every robot pose a variable), without the outlier test
(:mod:`rwhe.estimation.outliers` wraps these), and :func:`make_result`, which the
session's finish uses too.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rwhe.errors import DegenerateError
from rwhe.estimation.closed_form import METHODS as INIT_CLOSED_FORMS
from rwhe.estimation.degeneracy import Diagnosis, systematic_robot_errors
from rwhe.estimation.model import Problem, initial_values, keys, pose_error_graph, robot_sigmas, stochastic_graph
from rwhe.estimation.noise import estimate_noise, noise_estimate, noise_used
from rwhe.estimation.observations import convention_findings
from rwhe.estimation.optimize import covariance_and_diagnosis, levenberg_marquardt
from rwhe.factors.reprojection import corner_residuals_px_many
from rwhe.geometry import rotation_angle, se3_exp, se3_log
from rwhe.numeric import median
from rwhe.problem import Camera, Dataset
from rwhe.result import CaptureResult, Errors, Note, Result, options_to_dict
from rwhe.setups import Setup, invert

#: The codes of the warnings (:class:`rwhe.result.Note`) a fit gives.
CAMERA_ESTIMATED = "camera_estimated"
UNDETERMINED = "undetermined"
WEAK = "weak"
MOTION_ADVICE = "motion_advice"
SYSTEMATIC_ROBOT_ERRORS = "systematic_robot_errors"
LINEAR_COVARIANCE = "linear_covariance"


def fit(pb: Problem, *, normal: list | None = None) -> Result:
    """The fit of ``pb`` by its method, without the outlier test; ``normal``: see :func:`solve_stochastic`."""
    if pb.options.method != "stochastic":
        return solve_pose_error(pb)
    if not takes_robot_error_model(pb):
        return solve_stochastic(pb, normal=normal)
    # the field's evidence, solve and covariance: dense factors of a few hundred rows, on one BLAS thread
    # (scipy's OpenBLAS too, where the field is taken: rwhe.estimation.robot_field imports it then)
    from rwhe.numeric import single_threaded_blas
    with single_threaded_blas():
        return solve_stochastic(pb, normal=normal)


def takes_robot_error_model(pb: Problem) -> bool:
    """:func:`solve_stochastic` chooses a robot-error model (:mod:`rwhe.estimation.robot_field`): a
    ``robot_errors`` other than "independent", on a setup that is not SCARA, without calibrated kinematics
    (``auto`` is the independent model there; ``correlated`` is refused by name before)."""
    return pb.options.robot_errors != "independent" and not pb.dataset.setup.scara and pb.kinematic is None


def without_outlier_test(pb: Problem) -> Problem:
    return replace(pb, options=replace(pb.options, outliers=None))


#: A result whose median capture reprojects worse than this (px) is no calibration: an
#: absurd start the solver could not leave (a wrong convention, nonsense values).
ABSURD_REPROJECTION_PX = 100.0


def check_fit(dataset: Dataset, result: Result) -> Result:
    """``result``, unless its median capture reprojects worse than ABSURD_REPROJECTION_PX:
    then DegenerateError (with what the convention check finds)."""
    per = [c.reprojection_rms_px for c in result.captures if c.reprojection_rms_px is not None]
    if not per or not float(median(per)) > ABSURD_REPROJECTION_PX:
        return result
    found = convention_findings(dataset)
    raise DegenerateError(
        f"no fit: the median capture reprojects {float(np.median(per)):.3g} px off "
        + (f"with the {result.init_method} closed form" if result.method == "linear" else
           f"after {len(result.iterations) - 1} iterations from the {result.init_method} start: the start was "
           "absurd and the solver could not leave it")
        + ("; the convention check finds: " + "; ".join(found) if found else
           ": check the pose format, units and Euler order (rwhe check)"))



def solve_pose_error(pb: Problem) -> Result:
    """The ``linear`` (closed form) or ``nonlinear`` (pose-error refinement) fit."""
    import gtsam

    dataset, options, init = pb.dataset, pb.options, pb.init
    kx, kz, _, _ = keys()
    B = dataset.tool_poses
    graph = pose_error_graph(pb)
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(init.X))
    values.insert(kz, gtsam.Pose3(init.Z))
    if options.method == "nonlinear":
        values, history = levenberg_marquardt(graph, values, options)
    else:
        history = (graph.error(values),)
    X = values.atPose3(kx).matrix()
    Z = values.atPose3(kz).matrix()
    cov, diag = covariance_and_diagnosis(graph, values, pb, False) if options.covariance else (None, None)
    note = None
    if options.method == "linear" and cov is not None:
        cov, note = closed_form_covariance(pb, cov)
    result = make_result(pb, X, Z, B, cov, history, diagnosis=diag)
    return replace(result, warnings=result.warnings + (Note(LINEAR_COVARIANCE, None, note),)) if note else result


#: Directions of the input space the linear method's covariance is propagated along
#: (see :func:`closed_form_covariance`): all of them (exact) up to this many.
LINEAR_COVARIANCE_DIRECTIONS = 96


def closed_form_covariance(pb: Problem, model_cov: np.ndarray) -> tuple[np.ndarray, str | None]:
    """Covariance of the closed form's own estimate: the input covariances (robot
    readings with the robot noise, observations with theirs) carried to first order
    through the closed form that gave it, ``cov = J S J^T`` (12x12, X then Z, GTSAM Pose3
    local coordinates).

    ``J S J^T = sum_k (J L d_k)(J L d_k)^T`` over any orthonormal basis ``d_k`` of the
    whitened inputs (``S = L L^T``, 12 per capture); each term is one forward difference
    of the closed form along ``L d_k``.  Up to LINEAR_COVARIANCE_DIRECTIONS inputs this
    is exact; beyond, that many random orthonormal directions scaled by
    ``sqrt(inputs / directions)`` give an unbiased estimate (about
    ``sqrt(2 / directions)`` = 14 % relative scatter per variance at 96).  Where
    there is no closed form to differentiate (start poses, held components) or it fails
    near the estimate, the covariance of the nonlinear model at the estimate stays, and the
    second value says so (a warning for the result; None when the propagation was made).
    """
    from rwhe.estimation.closed_form import closed_form, scara_closed_form

    setup, init = pb.dataset.setup, pb.init
    name = init.method
    fallback = ("the linear method's covariance is that of the nonlinear model at the closed-form estimate, "
                "not of the closed form itself ({}): the closed form's own sigmas are usually larger")
    if pb.options.fix or name not in INIT_CLOSED_FORMS + ("scara",):
        why = "held components" if pb.options.fix else "start poses given"
        return model_cov, fallback.format(why)
    B, A = pb.dataset.tool_poses, pb.A

    def estimate(Bp, Ap):
        X, Z = scara_closed_form(setup, Bp, Ap) if name == "scara" else closed_form(setup, Bp, Ap, name)
        return np.concatenate([se3_log(invert(init.X) @ X), se3_log(invert(init.Z) @ Z)])

    n = len(B)
    Sb = np.diag(robot_sigmas(setup, pb.dataset.noise))            # sqrt of the robot covariance (diagonal)
    La = [np.linalg.cholesky(0.5 * (C + C.T) + 1e-30 * np.eye(6)) for C in pb.A_cov]
    dim = 12 * n
    if dim <= LINEAR_COVARIANCE_DIRECTIONS:
        D, scale = np.eye(dim), 1.0
    else:
        rng = np.random.default_rng(12345)          # reproducible: the same data give the same sigmas
        q, _ = np.linalg.qr(rng.normal(size=(dim, LINEAR_COVARIANCE_DIRECTIONS)))
        D, scale = q.T, dim / LINEAR_COVARIANCE_DIRECTIONS
    eps = 1e-3                                      # a thousandth of a sigma: first order, far above rounding
    try:
        f0 = estimate(B, A)
        cov = np.zeros((12, 12))
        for d in D:
            d = d.reshape(n, 12)
            db = d[:, :6] @ Sb.T
            da = np.einsum("iab,ib->ia", np.stack(La), d[:, 6:])
            g = (estimate(B @ se3_exp(eps * db), A @ se3_exp(eps * da)) - f0) / eps
            cov += np.outer(g, g)
    except Exception:                               # noqa: BLE001 - a closed form that breaks down nearby
        return model_cov, fallback.format(f"{name} cannot be differentiated at these data")
    cov *= scale
    if not np.all(np.isfinite(cov)):
        return model_cov, fallback.format(f"{name} cannot be differentiated at these data")
    return 0.5 * (cov + cov.T), None

def solve_stochastic(pb: Problem, *, normal: list | None = None) -> Result:
    """The ``stochastic`` fit: the full graph, the noise re-estimated where asked.  ``normal`` (a list, if
    given) receives the normal equations of every factor of the final graph at the estimate, as the
    covariance linearised them (:func:`rwhe.estimation.degeneracy.linear_system`; nothing without
    ``options.covariance``, nor where the robot-error field is taken): the outlier test's deletion
    screen reuses them."""
    dataset, options = pb.dataset, pb.options
    kx, kz, kb, kk = keys()
    B = dataset.tool_poses
    cam = dataset.camera
    values = initial_values(pb)
    noise = dataset.noise
    sigmas = robot_sigmas(dataset.setup, noise)
    rounds = 0
    graph, groups = stochastic_graph(pb, noise, sigmas)
    values, history = levenberg_marquardt(graph, values, options)
    plain = graph
    field = None
    if takes_robot_error_model(pb):
        from rwhe.estimation.robot_field import add_robot_error_model
        field = add_robot_error_model(graph, values, pb, noise, sigmas)
        graph, values, noise, sigmas = field.graph, field.values, field.noise, field.robot_sigmas
        if field.model == "correlated":
            # from the linearised model's mean: one step reaches the optimum where the model holds (model_stop)
            values, history = levenberg_marquardt(graph, values, options, linear_solver=field.linear_solver(),
                                                  model_stop=True, gaussian=options.robust is None)
    correlated = field is not None and field.model == "correlated"
    refused = field is not None and field.refused      # correlated errors the field cannot carry: no VCE
    if refused and options.estimate_noise:
        field.warnings.append(field.without_noise_estimate())
    leaning = None
    if options.estimate_noise and not refused:     # the given sigmas fit, a field favoured besides: no VCE either
        from rwhe.estimation.field_check import leans_correlated
        leaning = leans_correlated(field)
    if leaning:
        field.warnings.append(leaning)
    if options.estimate_noise and not correlated and not refused and not leaning:
        graph, values, history, noise, sigmas, rounds = estimate_noise(pb, graph, groups, values, history, noise,
                                                                       sigmas)
    X = values.atPose3(kx).matrix()
    Z = values.atPose3(kz).matrix()
    B_corr = np.stack([values.atPose3(kb(i)).matrix() for i in range(len(B))])
    cov = diag = None
    camera_refined = intr_sigma = None
    if options.refine_intrinsics:
        camera_refined = Camera.from_vector(values.atVector(kk), cam.image_size)
    full = None
    if options.covariance:
        # the deletion screen reads factor 2i as capture i's robot prior and 2i+1 as its observation: the
        # independent graph's layout, not the field's (its robot factors carry W): with the field, its normal
        # equations are made from the field graph's linearisation, which the covariance reads too
        linear = graph.linearize(values) if correlated else None
        full, diag = covariance_and_diagnosis(graph, values, pb, options.refine_intrinsics,
                                              normal=None if correlated else normal, linear=linear,
                                              information=field.information if correlated else None)
        if correlated and normal is not None:
            normal[:] = field.plain_normal(plain, linear, values)
        if full is not None:
            cov = full[:12, :12]
            if options.refine_intrinsics:
                intr_sigma = np.sqrt(np.diag(full[12:21, 12:21]))
    est = (noise_estimate(dataset, noise, sigmas, rounds, kinematic=pb.kinematic is not None)
           if options.estimate_noise or correlated else None)
    kin = None
    if pb.kinematic is not None:
        from rwhe.estimation.kinematic import kinematics_result
        kin = kinematics_result(pb.kinematic, values, full, noise, 21 if options.refine_intrinsics else 12)
    result = make_result(pb, X, Z, B_corr, cov, history, diagnosis=diag, camera=camera_refined or cam,
                         camera_refined=camera_refined, intr_sigma=intr_sigma, noise_estimated=est,
                         robot_sigmas=sigmas, kinematics=kin)
    return field.apply(result, values, full, options.refine_intrinsics) if field is not None else result


def chain_errors(setup: Setup, X, Z, tool_poses, board_poses) -> tuple[np.ndarray, np.ndarray]:
    """Per capture: translation (m) and rotation (rad) between the robot's tool
    pose and the one implied by the camera's view, ``B^s = X A Z^-1``."""
    implied = X @ board_poses @ invert(Z)
    if setup.robot_sign < 0:
        implied = invert(implied)
    dt = np.linalg.norm(implied[:, :3, 3] - tool_poses[:, :3, 3], axis=1)
    dr = rotation_angle(np.swapaxes(tool_poses[:, :3, :3], 1, 2) @ implied[:, :3, :3])
    return dt, dr


def errors_of(dt, dr, reproj_rms) -> Errors:
    """HALCON's errors from the per-capture translation (m) and rotation (rad) errors."""
    return Errors(translation_rms=float(np.sqrt(np.mean(dt ** 2))),
                  rotation_rms_deg=float(np.degrees(np.sqrt(np.mean(dr ** 2)))),
                  translation_max=float(np.max(dt)), rotation_max_deg=float(np.degrees(np.max(dr))),
                  reprojection_rms_px=reproj_rms)


def capture_corner_residuals(dataset: Dataset, X, Z, B, k) -> list:
    """Per capture its corners' reprojection residuals (n, 2) in pixels at X, Z and robot poses ``B``
    (None for a capture without corners), all captures in one vectorised pass."""
    rows = [i for i, c in enumerate(dataset.captures) if c.corners is not None]
    sign = dataset.setup.robot_sign
    res = corner_residuals_px_many([[X, B[i], Z] for i in rows], [-1, sign, 1],
                                   [dataset.board.lookup(dataset.captures[i].corners.ids) for i in rows],
                                   [dataset.captures[i].corners.uv for i in rows], k)
    out = [None] * len(dataset.captures)
    for i, r in zip(rows, res):
        out[i] = r
    return out


def make_result(pb: Problem, X, Z, B_used, cov, history, *, diagnosis: Diagnosis | None = None,
                camera=None, camera_refined=None, intr_sigma=None, noise_estimated=None,
                robot_sigmas: np.ndarray | None = None, kinematics=None) -> Result:
    """The :class:`rwhe.Result` of estimate X, Z with robot poses ``B_used`` (corrected, or the
    readings), covariance ``cov`` and error history: per-capture errors, the warnings (each a
    :class:`rwhe.result.Note`), and the inputs it came from (options, the noise used, start
    poses, held components, source); ``kinematics``: the calibrated kinematics
    (:class:`rwhe.result.kinematics.KinematicsResult`), whose readings are then the reference of
    the systematic-error check."""
    dataset, options, A = pb.dataset, pb.options, pb.A
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
        raise DegenerateError("the solve diverged (non-finite estimate). " + pb.advice)
    setup = dataset.setup
    camera = camera or dataset.camera
    B_rep = dataset.tool_poses
    per_rms = []
    sq_sum, count = 0.0, 0
    if dataset.has_corners:
        res = capture_corner_residuals(dataset, X, Z, B_used, camera.intrinsics_vector())
        for r in res:
            if r is None:
                per_rms.append(None)
                continue
            s = float(np.sum(r ** 2))
            sq_sum += s
            count += len(r)
            per_rms.append(math.sqrt(s / len(r)))
    else:
        per_rms = [None] * len(dataset.captures)
    overall = math.sqrt(sq_sum / count) if count else None
    dt, dr = chain_errors(setup, X, Z, B_rep, A)
    errors = errors_of(dt, dr, overall)
    errors_corr = None
    if options.method == "stochastic":
        dtc, drc = chain_errors(setup, X, Z, B_used, A)
        errors_corr = errors_of(dtc, drc, overall)
    caps = tuple(CaptureResult(name=c.name, T_base_tool_corrected=B_used[i], reprojection_rms_px=per_rms[i],
                               translation_error=float(dt[i]), rotation_error_deg=float(np.degrees(dr[i])))
                 for i, c in enumerate(dataset.captures))
    warnings = []
    if dataset.camera_estimated:
        warnings.append(Note(CAMERA_ESTIMATED, None, "the dataset gives no intrinsics: calibrated from these captures "
                             "(Zhang)" + (", then refined with the hand-eye poses" if options.refine_intrinsics else
                                          ", held fixed")))
    if diagnosis is not None and (diagnosis.undetermined or diagnosis.weak):
        warnings.append(Note(UNDETERMINED if diagnosis.undetermined else WEAK, None, diagnosis.message()))
    elif pb.advice:
        warnings.append(Note(MOTION_ADVICE, None, pb.advice))
    if options.method == "stochastic" and not setup.scara and kinematics is None:
        sigmas = robot_sigmas if robot_sigmas is not None else dataset.noise.robot_sigmas()
        joints = dataset.kinematics is not None and all(c.joints is not None for c in dataset.captures)
        w = systematic_robot_errors(B_rep, B_used, sigmas, auto=options.robot_errors == "auto", joints=joints)
        if w:
            warnings.append(Note(SYSTEMATIC_ROBOT_ERRORS, None, w))
    used = noise_used(dataset.noise, noise_estimated, robot_sigmas)
    return Result(setup=setup, method=options.method, X=X, Z=Z, covariance=cov, errors=errors,
                  captures=caps, iterations=history, init_method=pb.init.method, errors_corrected=errors_corr,
                  camera_refined=camera_refined, intrinsics_sigma=intr_sigma, source=dataset.source,
                  fixed=tuple(f.name for f in pb.fixed), diagnosis=diagnosis, warnings=tuple(warnings),
                  noise_estimated=noise_estimated, noise=used, options=options_to_dict(options),
                  kinematics=kinematics,
                  start_poses=None if pb.init is None else {setup.camera_name: np.asarray(pb.init.X),
                                                            setup.board_name: np.asarray(pb.init.Z)})

