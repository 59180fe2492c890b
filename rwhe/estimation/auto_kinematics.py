"""``robot_errors="auto"`` where the captures carry joint readings: the kinematics, or the nominal chain.

Where every capture has its joint readings and the dataset the robot's nominal chain, the robot's
correlated error has a physical model: the chain's own geometry (issue 15,
:mod:`rwhe.estimation.kinematic`).  A field over the tool pose describes it only as far as the error is
smooth over the captures seen; a link a little long or an encoder zero a little off gives errors that
follow the joint angles, which the chain's parameters carry to poses the robot has not been at
(measured: docs/benchmarks.md, "The noise never below the given sigmas, and `auto` with the kinematics").

So ``auto`` first calibrates the kinematics (``calibrate_kinematics="geometric"``, the independent
joint-reading noise, the parameters' prior tolerances) and asks the data whether the chain differs from
nominal: the log Bayes factor of the calibrated chain against the nominal one, both with the same joint
noise, by the Savage-Dickey density ratio of the nested models at the Laplace approximation,

    log BF = log N(0; 0, P) - log N(0; mu, S) = (mu^T S^-1 mu - log det(P S^-1)) / 2,

``mu``, ``S`` the free parameters' estimate and posterior covariance, ``P`` their prior (the tolerances).
Above :data:`rwhe.estimation.robot_field.AUTO_LOG_BF` the kinematic result is returned; otherwise the
solve goes on with the nominal chain's tool poses as without joints (the field or the independent model,
as ``auto`` chooses there), and the record carries the factor.

The factor is that of the calibrated chain *under the joint noise it is solved with*: where the given
joint sigmas are too small for the data, any chain explains the readings better than the nominal one
and the factor says "calibrate" for a chain that is exact (measured: 0.03 deg of joint noise against
the 0.005 deg given, an exact UR5e chain, log BF +160, X 1.3-2.0 mm off against 0.3-0.4 mm with the
nominal chain). So, without ``estimate_noise``, the joint noise is first raised to what the kinematic
fit's robot rows show (:func:`joint_fit`: their chi-square per degree of freedom, where it is above 1 by
more than three of its own standard deviations), at most :data:`JOINT_NOISE_ROUNDS` times, and never
lowered (the floor of :mod:`rwhe.estimation.robot_field`'s grid, for the same reason); with
``estimate_noise`` the kinematic solve estimates it.  Where the kinematics cannot be
calibrated (too few captures to identify a parameter, a degenerate solve, no covariance), the nominal
solve is returned and the record says why.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rwhe.errors import DegenerateError, InputError
from rwhe.result.base import Note

#: the kinematic calibration ``auto`` tries (rwhe.estimation.kinematic.MODES)
AUTO_KINEMATICS_MODE = "geometric"
#: how often the joint noise may be raised to what the kinematic fit's robot rows show (:func:`joint_fit`)
JOINT_NOISE_ROUNDS = 2
#: the Note code of the warning that a dataset's kinematics section was not used (:func:`kinematics_unused`)
KINEMATICS_UNUSED = "kinematics_unused"


def _auto_could(dataset, options) -> bool:
    """``auto`` could calibrate the kinematics of this solve: stochastic, single board, not SCARA, no
    kinematic calibration asked for, the dataset with its nominal chain and captures."""
    return (options.robot_errors == "auto" and options.calibrate_kinematics is None
            and options.method == "stochastic" and not dataset.setup.scara
            and getattr(dataset, "formulation", "fixed_target") == "fixed_target"
            and getattr(dataset, "kinematics", None) is not None and len(dataset.captures) > 0)


def auto_kinematics_applies(dataset, options) -> bool:
    """``auto`` chooses between the kinematics and the nominal chain: a stochastic single-board solve
    without a kinematic calibration asked for, on a non-SCARA dataset which has the nominal chain and
    whose every capture has joints, or none has and the chain is a Universal Robots model whose
    inverse kinematics recovers them (:func:`readings_from_tool_poses`)."""
    if not _auto_could(dataset, options):
        return False
    if all(c.joints is not None for c in dataset.captures):
        return True
    from rwhe.robot.ik import ur_table
    return all(c.joints is None for c in dataset.captures) and ur_table(dataset.kinematics) is not None


def kinematics_unused(dataset, options) -> tuple[str, str] | None:
    """(how the captures were solved, why) where ``auto`` could calibrate a dataset's kinematics
    (:func:`_auto_could`) but its captures do not allow it: some have joints and others not, or none has and
    the chain is not a Universal Robots arm's (no readings from a tool pose); None otherwise
    (:func:`with_kinematics_unused` says it)."""
    if not _auto_could(dataset, options) or auto_kinematics_applies(dataset, options):
        return None
    missing = [i for i, c in enumerate(dataset.captures) if c.joints is None]
    if len(missing) < len(dataset.captures):
        return ("the captures with joints through the nominal chain, the others' tool poses as read",
                f"{len(missing)} of {len(dataset.captures)} captures give tool poses, not joints (capture "
                f"{dataset.captures[missing[0]].name or missing[0]} the first); the kinematics are calibrated where "
                "every capture gives joints")
    return ("the tool poses as read", "the captures give tool poses, and joint readings are recovered from tool "
            "poses for Universal Robots arms only; give the captures' joints")


def with_kinematics_unused(result, how: str, why: str):
    """``result`` with the warning that its kinematics were not calibrated (``how`` its captures were solved
    instead, ``why``) and the reason in its record (``kinematics_refused``)."""
    rec = {**(result.extra.get("robot_errors") or {"model": "independent"}), "kinematics_refused": why}
    note = Note(KINEMATICS_UNUSED, None, f"the kinematics are not calibrated ({how}): {why}")
    return replace(result, warnings=result.warnings + (note,), extra={**result.extra, "robot_errors": rec})


def readings_from_tool_poses(dataset) -> list[tuple[tuple[int, int, int], object]]:
    """``[(branch, the dataset with each capture's joints on that branch)]`` of a dataset whose
    captures have tool poses only and whose chain is a Universal Robots model: the joint readings the
    controller's forward kinematics turned into those tool poses (:mod:`rwhe.robot.ik`), for each of
    the eight branches on which every capture has a solution."""
    return _branches(dataset)[0]


def _branches(dataset):
    """(:func:`readings_from_tool_poses`, the InputError naming the first capture that the branch reaching
    most captures misses, or None where some branch reaches every one)."""
    from rwhe.robot.ik import BRANCHES, branch_name, joints_from_tool_poses

    T = np.stack([c.tool_pose for c in dataset.captures])
    out, reached = [], []
    for b in BRANCHES:
        Q = joints_from_tool_poses(dataset.kinematics, T, b)
        ok = np.zeros(len(T), bool) if Q is None else np.all(np.isfinite(Q), axis=1)
        reached.append((int(ok.sum()), b, ok))
        if ok.all():
            out.append((b, dataset.replace(captures=tuple(replace(c, joints=q) for c, q in zip(dataset.captures, Q)))))
    if out:
        return out, None
    n, b, ok = max(reached, key=lambda r: r[0])
    i = int(np.flatnonzero(~ok)[0])
    return out, InputError(f"no branch of the chain's inverse kinematics reaches every capture's tool pose (the one "
                           f"reaching most, {branch_name(b)}, reaches {n} of {len(T)}; not this one): give the "
                           "captures' joints, or the TCP the tool poses are of as flange_to_tool",
                           file=dataset.source, capture=i, field="tool_pose")


def log_bayes_factor(kin) -> float | None:
    """The module docstring's log Bayes factor of a :class:`rwhe.result.kinematics.KinematicsResult` (the
    calibrated chain against the nominal one); None without a covariance, a prior tolerance or a free
    parameter."""
    if kin is None or kin.covariance is None or kin.tolerance is None:
        return None
    mu = np.asarray(kin.params, float)[kin.free]
    if mu.size == 0:
        return None
    S = 0.5 * (kin.covariance + kin.covariance.T)
    P = np.asarray(kin.tolerance, float)[kin.free] ** 2
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return None
    z = np.linalg.solve(L, mu)
    logdet_S = 2.0 * float(np.sum(np.log(np.diag(L))))
    return 0.5 * (float(z @ z) - (float(np.sum(np.log(P))) - logdet_S))


def joint_fit(result, dataset) -> tuple[float, int] | None:
    """(chi2, dof) of a kinematic result's robot rows: each capture's corrected tool pose against the
    calibrated chain's forward kinematics of its readings, ``e = Log(inv(F(q)) @ T)``, whitened by the
    joint noise carried to the tool (:func:`rwhe.estimation.kinematic.residual_covariances`, the factor's own);
    dof ``6n`` less the globals' 12 and the free parameters (at least 1): an upper bound (the observations
    share the tool poses' variables), so a noise too small is raised somewhat less than the data would
    have it.  None where the kept captures cannot be told apart (some dropped, names not unique)."""
    from rwhe.estimation.kinematic import residual_covariances, standardised_distances

    k = result.kinematics
    names = [c.name for c in dataset.captures]
    if len(result.captures) == len(names):                  # nothing dropped: capture by capture
        Q = np.stack([c.joints for c in dataset.captures])
    elif len(set(names)) == len(names):                     # dropped ones: the kept by their (unique) names
        joints = {c.name: c.joints for c in dataset.captures}
        Q = np.stack([joints[c.name] for c in result.captures])
    else:
        return None
    T = np.stack([c.T_base_tool_corrected for c in result.captures])
    C = residual_covariances(k.nominal, Q, k)                   # k: the joint sigmas the solve used
    d = standardised_distances(k.nominal.forward(Q, k.params), T, C)
    return float(d @ d), max(1, 6 * len(T) - 12 - int(np.sum(k.free)))


def _first_fit(dataset, kin_options, solve_one):
    """(the kinematic result at the given joint noise or None, why not)."""
    try:
        return solve_one(dataset, kin_options), None
    except (InputError, DegenerateError) as e:
        return None, f"the kinematics could not be calibrated: {e}"


def _choose_branch(candidates, kin_options, solve_one):
    """(branch, its dataset, its first kinematic fit, why not, the record) of the branch whose calibrated
    chain reproduces the captures' corrected tool poses best: the smallest chi-square per degree of freedom
    of the kinematic fit's robot rows (:func:`joint_fit`), at the given joint noise, over the same captures
    on every branch (where a fit dropped captures as outliers, or they cannot be told apart, the branches
    are scored again without the outlier test, and the chosen one's fit is that with it); branch None where
    no branch could be calibrated.

    Not the largest Bayes factor: the branches of a UR arm fit the data nearly alike (their final graph
    errors within a few units), and the factor, the posterior's Gaussian carried from its mode to the nominal
    chain, differed between them by 4-100 where the fits did not, preferring the elbow opposite to the
    readings' on every synthetic set tried; the robot rows' misfit, what the branch's chain must explain,
    found the readings' branch on each (docs/benchmarks.md, "Tool poses and a named model")."""
    from rwhe.robot.ik import branch_name

    fits = [(b, ds) + _first_fit(ds, kin_options, solve_one) for b, ds in candidates]
    scoring = fits
    if any(f[2] is not None and len(f[2].captures) != len(f[1].captures) for f in fits):
        plain = replace(kin_options, outliers=None)              # every branch on all captures
        scoring = [(b, ds) + _first_fit(ds, plain, solve_one) for b, ds in candidates]
    misfit = [None if f[2] is None else joint_fit(f[2], f[1]) for f in scoring]
    scored = [i for i, m in enumerate(misfit) if m is not None and fits[i][2] is not None]
    factors = [log_bayes_factor(None if f[2] is None else f[2].kinematics) for f in fits]
    rec = {"branches": len(candidates),
           "joint_chi2_per_dof_branches": {branch_name(f[0]): None if m is None else m[0] / m[1]
                                           for f, m in zip(fits, misfit)},
           "log_bayes_factor_branches": {branch_name(f[0]): None if v is None else float(v)
                                         for f, v in zip(fits, factors)}}
    if not scored:
        return None, None, None, next((f[3] for f in fits if f[3]), "no branch could be calibrated"), \
            {"branch": None, "signs": None, **rec}
    order = sorted(scored, key=lambda i: misfit[i][0] / misfit[i][1])
    best = order[0]
    rec["scored_by"] = kin_options.calibrate_kinematics
    if len(order) > 1:                       # how clearly the data tell the best branch from the next
        rec["next_branch"] = branch_name(fits[order[1]][0])
        rec["next_misfit_ratio"] = (misfit[order[1]][0] / misfit[order[1]][1]) / (misfit[best][0] / misfit[best][1])
    return fits[best] + ({"branch": branch_name(fits[best][0]), "signs": [int(v) for v in fits[best][0]], **rec},)


def kinematics_from_tool_poses_applies(dataset, options) -> bool:
    """``calibrate_kinematics`` asked for on captures with tool poses only and a Universal Robots chain."""
    from rwhe.robot.ik import ur_table
    return (options.calibrate_kinematics is not None and getattr(dataset, "kinematics", None) is not None
            and len(dataset.captures) > 0 and all(c.joints is None for c in dataset.captures)
            and getattr(dataset, "formulation", "fixed_target") == "fixed_target"
            and ur_table(dataset.kinematics) is not None)


def kinematics_from_tool_poses(dataset, options, solve_one):
    """``calibrate_kinematics`` on tool poses and a Universal Robots chain: the readings recovered on each
    branch that reaches every capture (:func:`readings_from_tool_poses`), each calibrated as asked, the
    branch whose chain fits the corrected tool poses best returned (:func:`_choose_branch`), its record
    in ``extra["robot_errors"]["joints_from_tool_poses"]`` (so it predicts tool poses through them)."""
    candidates, unreached = _branches(dataset)
    if not candidates:
        raise unreached
    # the branch by the geometric chain whatever mode is asked: a chain that can describe the arm's error tells
    # the branches apart (the joint offsets alone chose the opposite elbow, measured), then the mode asked for
    geometric = replace(options, calibrate_kinematics=AUTO_KINEMATICS_MODE)
    _, ds, result, why, ik_rec = _choose_branch(candidates, geometric, solve_one)
    if result is not None and options.calibrate_kinematics != AUTO_KINEMATICS_MODE:
        try:
            result = solve_one(ds, options)
        except (InputError, DegenerateError) as e:
            result, why = None, f"the kinematics could not be calibrated: {e}"
    if result is None:
        raise InputError(f"calibrate_kinematics on the joint readings recovered from the tool poses: {why}",
                         file=dataset.source, field="joints")
    rec = dict(result.extra.get("robot_errors") or {})
    rec.update(model="kinematics", kinematics_mode=options.calibrate_kinematics, joints_from_tool_poses=ik_rec)
    return replace(result, extra={**result.extra, "robot_errors": rec})


def auto_with_kinematics(dataset, options, solve_one):
    """:func:`rwhe.estimation.batch.solve` under ``auto`` with joints (module docstring); ``solve_one`` is
    the solve for given options (no choice again).  Where the captures have tool poses only, each
    branch of the chain's inverse kinematics gives joint readings (:func:`readings_from_tool_poses`); the
    branch whose chain fits best is calibrated (:func:`_choose_branch`), and its factor is taken less
    ``log K`` over the ``K`` branches tried (each equally likely before the data, the factor of "some
    branch" is the mean of theirs, which is at least any one's over ``K``)."""
    kin_options = replace(options, robot_errors="independent", calibrate_kinematics=AUTO_KINEMATICS_MODE,
                          covariance=True)
    scale = 1.0
    ik_rec, penalty, nominal = None, 0.0, dataset
    if all(c.joints is not None for c in dataset.captures):
        kin_result, why = _first_fit(dataset, kin_options, solve_one)
    else:
        candidates, unreached = _branches(dataset)
        if candidates:
            _, dataset, kin_result, why, ik_rec = _choose_branch(candidates, kin_options, solve_one)
            penalty = math.log(len(candidates))
        else:
            kin_result, why = None, f"the joint readings could not be recovered from the tool poses: {unreached}"
    for _ in range(JOINT_NOISE_ROUNDS if kin_result is not None and not options.estimate_noise else 0):
        fitted = joint_fit(kin_result, dataset)
        if fitted is None or fitted[0] / fitted[1] <= 1.0 + 3.0 * math.sqrt(2.0 / fitted[1]):
            break                                    # the joint noise explains the fit (or cannot be judged)
        up = scale * math.sqrt(fitted[0] / fitted[1])                # raised to the fit's, never lowered
        noise = replace(dataset.noise, joint_rad=dataset.noise.joint_rad * up, joint_m=dataset.noise.joint_m * up)
        try:
            kin_result, scale = solve_one(dataset.replace(noise=noise), kin_options), up
        except (InputError, DegenerateError):
            break                                    # the last solve that worked stays
    bf = None
    if kin_result is not None:
        bf = log_bayes_factor(kin_result.kinematics)
        if bf is not None:
            bf -= penalty
        if bf is None:
            free = np.any(kin_result.kinematics.free)
            why = ("the kinematic calibration gave no covariance of its parameters" if free
                   else "no kinematic parameter is identifiable from these captures")
    from rwhe.estimation.robot_field import AUTO_LOG_BF
    from rwhe.result.base import options_to_dict
    if bf is not None and bf > AUTO_LOG_BF:
        rec = {"model": "kinematics", "kinematics_mode": AUTO_KINEMATICS_MODE,
               "log_bayes_factor_kinematics": float(bf), "joint_noise_scale": scale}
        if ik_rec is not None:
            rec["joints_from_tool_poses"] = ik_rec
        out = replace(kin_result, options=options_to_dict(options))        # what was asked: auto
        if not options.covariance:                   # as a kinematic solve without its covariance
            out = replace(out, covariance=None,
                          kinematics=replace(out.kinematics, covariance=None, covariance_xzp=None))
        return replace(out, extra={**out.extra, "robot_errors": rec})
    result = solve_one(nominal, options)
    if why:
        result = with_kinematics_unused(result, "the nominal chain's forward kinematics of the joints" if all(
            c.joints is not None for c in nominal.captures) else "the tool poses as read", why)
    rec = dict(result.extra.get("robot_errors") or {"model": "independent"})
    if ik_rec is not None:
        rec["joints_from_tool_poses"] = ik_rec
    rec["log_bayes_factor_kinematics"] = None if bf is None else float(bf)
    if bf is not None:
        rec["joint_noise_scale"] = scale                 # the joint noise the factor was made with
    return replace(result, extra={**result.extra, "robot_errors": rec})


__all__ = ["AUTO_KINEMATICS_MODE", "auto_kinematics_applies", "auto_with_kinematics", "joint_fit",
           "kinematics_from_tool_poses", "kinematics_from_tool_poses_applies", "kinematics_unused", "log_bayes_factor",
           "with_kinematics_unused", "KINEMATICS_UNUSED",
           "readings_from_tool_poses", "JOINT_NOISE_ROUNDS"]
