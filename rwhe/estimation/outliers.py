"""Outlier captures: one test for both modes, and the decision.

:func:`name_outliers` fits with a robust loss on every robot prior, board pose and
capture's corners (:func:`robust_flags`) and names the captures whose standardised
residuals exceed ``outlier_threshold`` sigmas (:func:`flag_outliers`), repeating on
the rest while it finds more; robot readings that fail as their neighbours' do are a
systematic error, kept (:func:`shared_with_neighbours`).  :func:`with_outlier_decision`
applies ``SolveOptions.outliers`` ("drop": solve again without them; "flag": keep
them, say so).  The results say what was decided in typed form: ``Result.outliers``
(:class:`rwhe.result.Outlier`: ``dropped``, ``codes``) and warnings with the codes
below (:class:`rwhe.result.Note`).

The full solve a drop needs is passed in (``solve``: :func:`rwhe.estimation.batch.solve`),
so that this module sits below the batch solver.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rwhe.errors import DegenerateError
from rwhe.estimation.deletion import robust_fit_needed
from rwhe.estimation.field_check import lowered_bar_applies, strong_bar
from rwhe.estimation.fit import capture_corner_residuals, check_fit, fit
from rwhe.estimation.model import (
    Problem,
    corner_chi2_limit,
    initial_values,
    keys,
    pose_error_graph,
    robot_to_board_jacobian,
    stochastic_graph,
    subproblem,
)
from rwhe.estimation.model import robot_sigmas as model_robot_sigmas
from rwhe.estimation.optimize import levenberg_marquardt, loss_curvature
from rwhe.factors.chain import evaluate
from rwhe.geometry import rotation_angle, se3_log
from rwhe.problem import Noise
from rwhe.result import NoiseEstimate, Note, Outlier, Result, options_to_dict
from rwhe.setups import invert

#: Codes of the warnings about outliers (:class:`rwhe.result.Note`).
OUTLIER_DROPPED = "outlier_dropped"            # one per dropped capture
OUTLIER_FLAGGED = "outlier_flagged"            # one per flagged capture
OUTLIERS_INCLUDED = "outliers_included"        # flag mode: the estimate includes them
NOISE_MODEL_TOO_TIGHT = "noise_model_too_tight"  # too many fail to be outliers
SYSTEMATIC_KEPT = "systematic_kept"            # readings failing as their neighbours' do, kept
#: What a capture's reason says disagrees (the reason's code; several joined by "+").
REASONS = ("robot_pose", "board_detection", "board_pose", "pose_chain")


#: The robust fit stops when an iteration lowers its error by less than this fraction (or
#: ``SolveOptions.min_error``, if larger).  Reweighted alone (GTSAM's IRLS) it converges linearly under
#: the Cauchy losses (about 0.7 a step: 24-25 iterations on the demo, HALCON's 1e-10 took 36-40); with the
#: losses' curvature (:func:`rwhe.estimation.optimize.loss_curvature`) it converges quadratically near the
#: minimum and ends nearer it (6-7 iterations on the demo, robot poses within 0.002 mm of the minimum
#: against 0.09 mm; with refined intrinsics the corners keep the reweighted model: between the two).  The
#: captures named are the same on every case compared, and every stored result (tests/test_regression.py);
#: three reasons of 362 differ in their last printed digit, in fits that had not converged before or where
#: the new value is the converged one (bench/robust_fit.py and docs/benchmarks.md, "The robust fit with the
#: losses' curvature").  At 1e-6 a reason's millimetres changed in the last digit.
ROBUST_MIN_ERROR = 1e-8


def robust_flags(pb: Problem, shared: list | None = None, start: Result | None = None, *,
                 corrected: bool = True) -> list[tuple[int, Note]]:
    """Outlier captures found under a Cauchy loss on every robot prior and
    board observation, so that the outliers do not bias the fit that finds them.

    A robot reading that fails only because its neighbours' readings fail the same way is
    not an outlier but part of a systematic error (:func:`shared_with_neighbours`): it is
    not returned but appended to ``shared``, if given.  ``start``: a plain fit of (some of)
    these captures to start from (:func:`start_values`) instead of the closed form."""
    import gtsam

    dataset, options = pb.dataset, pb.options
    kx, kz, kb, _ = keys()
    robust_opts = replace(options, estimate_noise=False, outliers=None,
                          min_error=max(options.min_error, ROBUST_MIN_ERROR))
    rpb = replace(pb, options=robust_opts)
    if options.method == "stochastic":
        losses: list = []
        graph, _ = stochastic_graph(rpb, dataset.noise, model_robot_sigmas(dataset.setup, dataset.noise),
                                    robust_capture=True, losses=losses)
        v0 = (initial_values(rpb) if start is None or options.refine_intrinsics else
              start_values(rpb, start, corrected=corrected))
        values, _ = levenberg_marquardt(graph, v0, robust_opts, curvature=loss_curvature(v0, losses))
        B_corr = np.stack([values.atPose3(kb(i)).matrix() for i in range(len(dataset.captures))])
        ref = None
        if pb.kinematic is not None:        # the readings through the estimated kinematics (issue 15)
            from rwhe.estimation.kinematic import robot_reference
            ref = robot_reference(rpb.kinematic, values, B_corr, dataset.noise)
        flags = flag_outliers(rpb, values.atPose3(kx).matrix(), values.atPose3(kz).matrix(), B_corr,
                              robot_reference=ref)
        common = shared_with_neighbours(pb, flags, B_corr) if ref is None else set()
        if shared is not None:
            shared.extend((i, why) for i, why in flags if i in common)
        return [(i, why) for i, why in flags if i not in common]
    else:
        losses = []
        graph = pose_error_graph(rpb, robust=True, losses=losses)
        values = gtsam.Values()
        values.insert(kx, gtsam.Pose3(pb.init.X))
        values.insert(kz, gtsam.Pose3(pb.init.Z))
        values, _ = levenberg_marquardt(graph, values, robust_opts, curvature=loss_curvature(values, losses))
        B_corr = dataset.tool_poses
    return flag_outliers(rpb, values.atPose3(kx).matrix(), values.atPose3(kz).matrix(), B_corr)


def start_values(pb: Problem, start: Result, *, corrected: bool = True):
    """The values of ``pb``'s stochastic graph at a plain fit ``start``: its X, Z and corrected
    robot poses (by capture name), the reading for a capture the fit did not use; with
    ``corrected`` False every robot pose at its reading."""
    import gtsam

    kx, kz, kb, _ = keys()
    fitted = {c.name: c.T_base_tool_corrected for c in start.captures} if corrected else {}
    values = gtsam.Values()
    values.insert(kx, gtsam.Pose3(start.X))
    values.insert(kz, gtsam.Pose3(start.Z))
    for i, c in enumerate(pb.dataset.captures):
        values.insert(kb(i), gtsam.Pose3(fitted.get(c.name, c.tool_pose)))
    if pb.kinematic is not None:            # the fit's kinematic parameters, where it freed the same ones
        from rwhe.estimation.kinematic import params_key
        k = getattr(start, "kinematics", None)
        same = k is not None and np.array_equal(k.free, pb.kinematic.free)
        values.insert(params_key(), k.params[k.free] if same else pb.kinematic.start())
    return values


OUTLIER_ROUNDS = 3
#: Whether :func:`name_outliers` screens the plain fit by deletion scores before its robust fit
#: (:func:`rwhe.estimation.deletion.robust_fit_needed`); bench/outlier_screen.py turns it off to
#: compare every robust fit with the screen's decision.
SCREEN = True
NEIGHBOURS = 4              # spatial neighbours a robot reading's correction is compared with
NEIGHBOURS_MIN_CAPTURES = 12
SHARED_FACTOR = 2.0         # a reading within this many outlier thresholds of its neighbours' correction shares it


def shared_with_neighbours(pb: Problem, flags, B_corr) -> set[int]:
    """The flagged captures that fail only by their robot reading, in data whose robot errors
    are systematic, and whose robot correction is within twice the outlier threshold of the
    median correction of its ``NEIGHBOURS`` nearest captures (tool position; base frame, sigmas).

    A gross error in one reading (a wrong pose sent, a stale reading) is its own; a kinematic
    error is shared by neighbouring poses, and the readings where it is largest fail the
    independent-noise model without being outliers.  Dropping them would fit the estimate to
    the rest of the workspace (on Tabb's robot, with the noise estimated, the held-out
    prediction got worse: docs/benchmarks.md).  Systematic means: the corrections of the
    readings that pass correlate with their nearest neighbours' as
    :func:`rwhe.estimation.degeneracy.systematic_robot_errors` tests; with independent errors nothing is
    spared, and a reading far beyond its neighbours is still an outlier."""
    if pb.dataset.setup.scara:
        return set()
    return shared_readings(pb.dataset.tool_poses, B_corr, model_robot_sigmas(pb.dataset.setup, pb.dataset.noise),
                           flags, pb.options.outlier_threshold)


def shared_readings(B, B_corr, sig, flags, threshold: float) -> set[int]:
    """:func:`shared_with_neighbours` on the readings ``B`` (n, 4, 4), the corrected robot poses
    ``B_corr``, the robot sigmas ``sig`` (6,) and the outlier threshold: the one test of one camera
    and several (:mod:`rwhe.estimation.multi_outliers`)."""
    from rwhe.estimation.degeneracy import SYSTEMATIC_RHO, neighbour_correlation, robot_corrections

    n = len(B)
    robot_only = [i for i, why in flags if why.code == "robot_pose"]
    if not robot_only or n < NEIGHBOURS_MIN_CAPTURES:
        return set()
    passed = np.array([i for i in range(n) if i not in dict(flags)])
    if len(passed) < NEIGHBOURS_MIN_CAPTURES:
        return set()
    rho = float(neighbour_correlation(B[passed], B_corr[passed], sig)[6])
    if rho <= max(SYSTEMATIC_RHO, 2.0 / math.sqrt(len(passed))):
        return set()
    z = robot_corrections(B, B_corr, sig)
    P = B[:, :3, 3]
    thr = threshold
    shared = set()
    for i in robot_only:        # its nearest readings among those that pass: two bad ones cannot vouch for each other
        near = passed[np.argsort(np.linalg.norm(P[passed] - P[i], axis=1))[:NEIGHBOURS]]
        if np.linalg.norm(z[i] - np.median(z[near], axis=0)) <= SHARED_FACTOR * thr:
            shared.add(i)
    return shared


def name_outliers(pb: Problem, solve, fits: dict | None = None
                  ) -> tuple[list[tuple[int, Note]], Note | None, list[tuple[int, Note]]]:
    """The one outlier test of both modes: ``([(capture index, reason)], None, shared)``, or
    ``([], warning, shared)`` when too many captures fail for them to be outliers; ``shared``
    lists the robot readings that fail as their neighbours do (a systematic error, kept).
    Each reason is a :class:`rwhe.result.Note` whose code says what disagrees (``REASONS``,
    joined by "+"); ``solve``: the full solve (:func:`rwhe.estimation.batch.solve`), for the
    noise estimate without the suspects.

    A robust fit (:func:`robust_flags`) names the captures that disagree with the
    rest; it is repeated on the remaining captures (up to ``OUTLIER_ROUNDS`` fits, only
    while it names new ones), so that an outlier masked by worse ones is found too.
    With ``estimate_noise`` they are judged by the noise the data show, unless the plain fit, or
    the fit without its suspects, found the robot's errors correlated
    (:func:`correlated_errors_found`): then by the given noise, as without it.  ``fits`` (a dict,
    if given) receives the plain fits made on the way: with ``estimate_noise`` those of
    :func:`with_clean_noise_estimate`, else the plain fit of all captures (``fits[None]``); each
    robust fit starts from the one of its captures, or of the most captures (judged by the given
    noise from the plain fit's X and Z only, the robot poses at their readings: 6 iterations on 30
    clean captures against 7 from the closed form).

    Judged by the given noise because the errors were found correlated, too many failing says the given
    noise is too tight whatever the field: a field of large amplitude and short length had explained gross
    errors together with the smooth ones (a prior 5x too tight and two readings 30-50 mm off: the field
    taken, 18 of 20 failing, none named, X 3 mm off).  The captures are then judged by the independent
    model with the noise estimated, and the robot-error model is chosen on those it keeps."""
    given = pb
    by_estimate = pb.options.estimate_noise
    if by_estimate:
        first = check_fit(pb.dataset, fit(replace(pb, options=replace(pb.options, outliers=None))))
        if fits is not None:
            fits[None] = first
        judged = None if correlated_errors_found(first) else with_clean_noise_estimate(pb, solve, fits, first)
        by_estimate = judged is not None
        if by_estimate:
            pb = judged
    elif fits is not None and None not in fits:
        # the plain fit first: the result where nothing is named, and where the robust fit starts
        normal: list = []                   # its linearisation at its estimate, for the screen below
        try:
            fits[None] = fit(replace(pb, options=replace(pb.options, outliers=None)), normal=normal)
        except DegenerateError:             # no plain fit of all captures: the robust fit starts alone
            pass
        # Where no capture's deletion score comes near its limit, the robust fit would name nothing
        # and the result is the plain fit: skip it (rwhe.estimation.deletion).
        if SCREEN and not robust_fit_needed(pb, fits.get(None), normal or None):
            return [], None, []
    n = len(pb.dataset.captures)
    keep = list(range(n))
    clean = next((k for k in (fits or {}) if k is not None), None)     # the fit without the suspects
    if not by_estimate:                     # judged by the given noise: each robust fit starts from the plain fit
        clean = None
    named: dict[int, str] = {}
    shared: dict[int, str] = {}
    for _ in range(OUTLIER_ROUNDS):
        common: list = []
        start = None if fits is None else (fits.get(tuple(keep), fits.get(clean, fits.get(None))) if by_estimate
                                           else fits.get(None))
        # Without estimate_noise the robust fit takes the plain fit's X and Z but the readings: a
        # capture whose corners are listed in reverse order makes the plain fit turn its robot pose by
        # 180 deg, and from there the robust fit would blame the robot reading, not the corners.
        found = [(keep[j], why) for j, why in robust_flags(subproblem(pb, keep), common, start,
                                                           corrected=by_estimate)]
        shared.update((keep[j], why) for j, why in common)
        if not found:
            break
        named.update(found)
        failing = {**shared, **named}       # the readings a systematic error explains fail the model too
        if too_many_outliers(failing, n):
            if given.options.estimate_noise and not by_estimate and given.options.robot_errors != "independent":
                # (its own fits: not results of the solve this test is for)
                return name_outliers(replace(given, options=replace(given.options, robot_errors="independent")),
                                     solve)
            return [], noise_model_warning(failing, n, pb.options), []
        keep = [i for i in keep if i not in named]
        if len(keep) < 3:
            break
    return sorted(named.items()), None, sorted((i, w) for i, w in shared.items() if i not in named)


def shared_warning(dataset, shared) -> tuple[Note, ...]:
    """The warning that names the readings kept as part of a systematic error (none: ())."""
    if not shared:
        return ()
    names = ", ".join(dataset.captures[i].name for i, _ in shared)
    return (Note(SYSTEMATIC_KEPT, None,
                 f"{len(shared)} robot reading(s) disagree with the noise model as their neighbours' do ({names}): "
                 "a systematic robot error, not outliers, so they are kept; the covariance, which assumes "
                 "independent errors, understates the uncertainty there (--split-check measures it)"),)


def with_outlier_decision(pb: Problem, plain, solve, fits: dict | None = None) -> Result:
    """Apply ``pb.options.outliers`` ("drop" or "flag") to the captures :func:`name_outliers`
    names; ``plain()`` gives the fit on all captures without the outlier test, ``solve`` the
    full solve of a dataset (:func:`rwhe.estimation.batch.solve_as_given`: a drop solves the rest
    again).  The result records ``pb.options`` (its inner solves ran without the test).

    ``fits``: a dict that :func:`name_outliers` fills with the plain fits it makes (key None:
    ``fit`` of ``pb`` without the test on all captures; a tuple of capture indices: ``solve``
    of those without the test); a drop of exactly such a set takes that result instead of
    solving again (the same call on the same data: the same numbers).  Only where ``plain``
    is ``fit`` of ``pb`` without the test (the batch solve), which may then take ``fits[None]``."""
    return replace(_outlier_decision(pb, plain, solve, fits), options=options_to_dict(pb.options))


def _outlier_decision(pb: Problem, plain, solve, fits: dict | None = None) -> Result:
    dataset, options = pb.dataset, pb.options
    with strong_bar():                  # judged as without the lowered bar; the model then chosen with it
        named, too_many, shared = name_outliers(pb, solve, fits)
    kept = shared_warning(dataset, shared)
    if too_many is not None:
        result = plain()
        return replace(result, warnings=(too_many,) + kept + result.warnings)
    if not named:
        result = plain()
        return replace(result, warnings=kept + result.warnings) if kept else result
    names = [c.name for c in dataset.captures]
    if options.outliers == "drop":
        keep = [i for i in range(len(names)) if i not in dict(named)]
        if len(keep) < 3:
            raise DegenerateError(f"{len(named)} of {len(names)} captures are outliers: too few remain")
        result = (fits or {}).get(tuple(keep))
        if result is None or lowered_bar_applies(result, options):
            sub = dataset.replace(captures=tuple(dataset.captures[i] for i in keep))
            result = solve(sub, options=replace(options, outliers=None))
        dropped = tuple(Outlier(names[i], f"dropped: {why}", dropped=True, codes=tuple(why.code.split("+")))
                        for i, why in named)
        warn = tuple(Note(OUTLIER_DROPPED, n, f"capture {n} {why}") for n, why in dropped)
        return replace(result, outliers=dropped, warnings=warn + kept + result.warnings)
    return flagged(plain(), names, named, kept)


def flagged(result, names: list, named, kept: tuple = ()):
    """``result`` (of every capture, ``names`` in order) with the captures ``named``
    (``[(index, reason Note)]``) flagged: each capture's ``outlier`` and reason, ``outliers``
    (not dropped), the warning that the estimate includes them first, one per capture, then
    ``kept`` and the result's own."""
    why = dict(named)
    caps = tuple(replace(c, outlier=i in why, outlier_reason=why.get(i)) for i, c in enumerate(result.captures))
    listed = ", ".join(names[i] for i, _ in named)
    head = Note(OUTLIERS_INCLUDED, None,
                f"the estimate and its covariance INCLUDE the {len(named)} capture(s) named as outliers ({listed}): "
                "the estimate may be biased and its sigmas do not account for that; solve with outliers='drop' "
                "(--outliers drop, the default) to leave them out")
    warn = tuple(Note(OUTLIER_FLAGGED, names[i], f"capture {names[i]}: {w}") for i, w in named)
    return replace(result, captures=caps, outliers=tuple(Outlier(names[i], w, codes=tuple(w.code.split("+")))
                                                         for i, w in named),
                   warnings=(head,) + warn + tuple(kept) + tuple(result.warnings))



def correlated_errors_found(result: Result) -> bool:
    """Whether ``result``'s robot-error model found the robot's errors correlated: the field taken
    (``robot_errors="correlated"``, or ``"auto"`` accepting it), or ``auto`` refusing a field the evidence
    favours (its blocked check recorded).  The outlier test's robust fit is an independent-noise model,
    and neither noise of such a fit is that model's: the field's variance components (its independent
    part ``s sigma``, the PnP pixel sigma) leave the field's share of each capture's error unexplained,
    so the captures where the field is largest fail, and variance-component estimation under the
    independent model inflates the robot noise to cover the field and hides real outliers.  Such a
    solve's outlier test judges by the given noise, as without ``estimate_noise`` (the evidence has
    already estimated the variance components jointly with the field, which is all ``estimate_noise``
    then does)."""
    rec = result.extra.get("robot_errors") or {}
    return rec.get("model") == "correlated" or "predictive_check" in rec


def with_clean_noise_estimate(pb: Problem, solve, fits: dict | None = None,
                              first: Result | None = None) -> Problem | None:
    """``pb`` whose dataset noise is estimated from the data without its suspect captures; None where
    the fit without them finds the robot's errors correlated (:func:`correlated_errors_found`: its
    noise is the field's, not an independent model's), and the captures are then judged by the given
    noise.

    The robust fit that names outliers judges captures by the dataset's noise; with
    ``estimate_noise`` that must be the noise the data show, not the prior.  Gross outliers
    inflate a plain estimate (five times over, with 10 % outliers), so: estimate on all
    captures, name the suspects under that, estimate again without them.  ``fits`` (if given)
    receives both fits: ``fits[None]`` on all captures, ``fits[tuple(kept)]`` without the
    suspects (see :func:`with_outlier_decision`); ``first``: the plain fit of all captures, where
    the caller has it."""
    dataset, options = pb.dataset, pb.options
    plain = replace(options, outliers=None)
    if first is None:
        first = check_fit(dataset, fit(replace(pb, options=plain)))   # solve() without its set-up again
    if fits is not None:
        fits[None] = first
    pb1 = replace(pb, dataset=dataset.replace(noise=NoiseEstimate.from_dict(first.noise_estimated).applied_to(
        dataset.noise)))
    suspects = dict(robust_flags(pb1, start=first))
    keep = [i for i in range(len(dataset.captures)) if i not in suspects]
    if suspects and len(keep) >= max(3, len(dataset.captures) // 2):
        clean = solve(dataset.replace(captures=tuple(dataset.captures[i] for i in keep)), options=plain)
        if fits is not None:
            fits[tuple(keep)] = clean
        if correlated_errors_found(clean):
            return None
        est = clean.noise_estimated
        pb1 = replace(pb, dataset=dataset.replace(noise=NoiseEstimate.from_dict(est).applied_to(dataset.noise)))
    return pb1


OUTLIER_MAX_FRACTION = 0.3


def too_many_outliers(flagged, n: int) -> bool:
    """More than ``OUTLIER_MAX_FRACTION`` of the captures (and more than 2) flagged: those are
    not outliers, the noise model does not fit the data."""
    return len(flagged) > max(2, OUTLIER_MAX_FRACTION * n)


def noise_model_warning(flagged, n: int, options) -> Note:
    """The warning that too many captures fail for them to be outliers."""
    return Note(NOISE_MODEL_TOO_TIGHT, None,
                f"{len(flagged)} of {n} captures disagree with the noise model by more than "
                f"{options.outlier_threshold:g} sigma: too many to be outliers, so none is flagged or dropped; the "
                "noise model is too tight for this data (estimate it: estimate_noise=True, --estimate-noise; or give "
                "the robot's real accuracy), or the robot's errors are systematic")


def flag_outliers(pb: Problem, X, Z, B_corr, noise: Noise | None = None,
                  robot_sigmas: np.ndarray | None = None, residuals_px: list | None = None,
                  robot_reference: tuple | None = None) -> list[tuple[int, Note]]:
    """Captures whose standardised residuals exceed ``outlier_threshold`` sigmas: ``[(index, reason)]``,
    each reason a :class:`rwhe.result.Note` (its code: what disagrees, ``REASONS`` joined by "+").

    Robot reading: the norm of the whitened difference between the reading
    and the estimated robot pose (6 dof; stochastic), or of the whitened
    pose-chain error (nonlinear).  Corners: the capture's RMS whitened
    residual per coordinate, as a normal score of its chi-square
    (``residuals_px``: the per-capture corner residuals, if already computed).
    ``robot_reference``: ``(poses (n, 4, 4), scores (n,))`` the robot poses are compared with
    instead of the readings, and the standardised distances (a kinematic calibration:
    :func:`rwhe.estimation.kinematic.robot_reference`).
    """
    dataset, options = pb.dataset, pb.options
    noise = noise or dataset.noise
    setup = dataset.setup
    thr = options.outlier_threshold
    out = []
    from rwhe.factors.posechain import pose_residual, sqrt_information
    if options.method == "stochastic":
        sig = robot_sigmas if robot_sigmas is not None else model_robot_sigmas(setup, noise)
        if robot_reference is None:
            ref = dataset.tool_poses
            d = np.linalg.norm(se3_log(invert(ref) @ B_corr) / sig, axis=1)
        else:
            ref, d = robot_reference
        cam = dataset.camera
        k = cam.intrinsics_vector() if cam is not None else None
        if residuals_px is None and dataset.has_corners:
            residuals_px = capture_corner_residuals(dataset, X, Z, B_corr, k)
        board_R = sqrt_information(np.diag(noise.board_sigmas() ** 2))
        for i, c in enumerate(dataset.captures):
            reasons, codes = [], []
            if d[i] > thr:
                codes.append("robot_pose")
                dr, dt = pose_delta(ref[i], B_corr[i])
                reasons.append(f"robot pose inconsistent with the rest ({d[i]:.1f} sigma: {dr:.2f} deg, "
                               f"{dt * 1e3:.1f} mm from the reading)")
            if c.corners is not None:
                r = residuals_px[i] / noise.pixel_px
                if float(np.sum(r ** 2)) > corner_chi2_limit(r.size, thr):
                    codes.append("board_detection")
                    reasons.append(f"board detection inconsistent (corner RMS "
                                   f"{noise.pixel_px * math.sqrt(np.mean(r ** 2)):.2f} px, model "
                                   f"{noise.pixel_px:.2f} px)")
            elif c.board_pose is not None:
                implied = evaluate([X, B_corr[i], Z], [-1, setup.robot_sign, 1])[0]
                r = pose_residual([implied], [1], c.board_pose, board_R)
                if np.linalg.norm(r) > thr:
                    codes.append("board_pose")
                    dr, dt = pose_delta(c.board_pose, implied)
                    reasons.append(f"board pose inconsistent with the rest ({np.linalg.norm(r):.1f} sigma: "
                                   f"{dr:.2f} deg, {dt * 1e3:.1f} mm from the observed pose)")
            if reasons:
                out.append((i, Note("+".join(codes), c.name, "; ".join(reasons))))
    else:
        Sigma_B = np.diag(model_robot_sigmas(setup, noise) ** 2)
        for i in range(len(dataset.captures)):
            G = robot_to_board_jacobian(setup, X, dataset.tool_poses[i], Z)
            R = sqrt_information(pb.A_cov[i] + G @ Sigma_B @ G.T)
            r = pose_residual([X, dataset.tool_poses[i], Z], [-1, setup.robot_sign, 1], pb.A[i], R)
            if np.linalg.norm(r) > thr:
                out.append((i, Note("pose_chain", dataset.captures[i].name,
                                    f"pose chain inconsistent with the rest ({np.linalg.norm(r):.1f} sigma)")))
    return out



def pose_delta(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(rotation deg, translation m) between two poses."""
    dr = math.degrees(float(rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])))
    return dr, float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))

