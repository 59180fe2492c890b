"""``robot_errors="auto"`` where the captures carry joint readings: the kinematics, or the nominal chain.

Where every capture has its joint readings and the dataset the robot's nominal chain, the robot's
correlated error has a physical model: the chain's own geometry (issue 15,
:mod:`rwhe.estimation.kinematic`).  A field over the tool pose describes it only as far as the error is
smooth over the captures seen; a link a little long or an encoder zero a little off gives errors that
follow the joint angles, which the chain's parameters carry to poses the robot has not been at
(measured: docs/benchmarks.md, "Auto with the kinematics").

So ``auto`` first calibrates the kinematics (``calibrate_kinematics="geometric"``, the independent
joint-reading noise, the parameters' prior tolerances) and asks the data whether the chain differs from
nominal: the log Bayes factor of the calibrated chain against the nominal one, both with the same joint
noise, by the Savage-Dickey density ratio of the nested models at the Laplace approximation,

    log BF = log N(0; 0, P) - log N(0; mu, S) = (mu^T S^-1 mu - log det(P S^-1)) / 2,

``mu``, ``S`` the free parameters' estimate and posterior covariance, ``P`` their prior (the tolerances).
Above :data:`rwhe.estimation.robot_field.AUTO_LOG_BF` the kinematic result is returned; otherwise the
solve goes on with the nominal chain's tool poses as without joints (the field or the independent model,
as ``auto`` chooses there), and the record carries the factor.  Where the kinematics cannot be
calibrated (too few captures to identify a parameter, a degenerate solve, no covariance), the nominal
solve is returned and the record says why.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rwhe.errors import DegenerateError, InputError

#: the kinematic calibration ``auto`` tries (rwhe.estimation.kinematic.MODES)
AUTO_KINEMATICS_MODE = "geometric"


def auto_kinematics_applies(dataset, options) -> bool:
    """``auto`` chooses between the kinematics and the nominal chain: a stochastic single-board solve
    without a kinematic calibration asked for, on a non-SCARA dataset whose every capture has joints and
    which has the nominal chain."""
    return (options.robot_errors == "auto" and options.calibrate_kinematics is None
            and options.method == "stochastic" and not dataset.setup.scara
            and getattr(dataset, "formulation", "fixed_target") == "fixed_target"
            and getattr(dataset, "kinematics", None) is not None and len(dataset.captures) > 0
            and all(c.joints is not None for c in dataset.captures))


def log_bayes_factor(kin) -> float | None:
    """The module docstring's log Bayes factor of a :class:`rwhe.result.kinematics.KinematicsResult` (the
    calibrated chain against the nominal one); None without a covariance or a prior tolerance."""
    if kin is None or kin.covariance is None or kin.tolerance is None:
        return None
    mu = np.asarray(kin.params, float)[kin.free]
    if mu.size == 0:
        return 0.0
    S = 0.5 * (kin.covariance + kin.covariance.T)
    P = np.asarray(kin.tolerance, float)[kin.free] ** 2
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return None
    z = np.linalg.solve(L, mu)
    logdet_S = 2.0 * float(np.sum(np.log(np.diag(L))))
    return 0.5 * (float(z @ z) - (float(np.sum(np.log(P))) - logdet_S))


def auto_with_kinematics(dataset, options, solve_one):
    """:func:`rwhe.estimation.batch.solve` under ``auto`` with joints (module docstring); ``solve_one`` is
    the solve for given options (no choice again)."""
    kin_options = replace(options, robot_errors="independent", calibrate_kinematics=AUTO_KINEMATICS_MODE,
                          covariance=True)
    why = None
    try:
        kin_result = solve_one(dataset, kin_options)
    except (InputError, DegenerateError) as e:
        kin_result, why = None, f"the kinematics could not be calibrated: {e}"
    bf = None
    if kin_result is not None:
        bf = log_bayes_factor(kin_result.kinematics)
        if bf is None:
            why = "the kinematic calibration gave no covariance of its parameters"
    from rwhe.estimation.robot_field import AUTO_LOG_BF
    if bf is not None and bf > AUTO_LOG_BF:
        rec = {"model": "kinematics", "kinematics_mode": AUTO_KINEMATICS_MODE,
               "log_bayes_factor_kinematics": float(bf)}
        out = kin_result
        if not options.covariance:
            out = replace(out, covariance=None)
        return replace(out, extra={**out.extra, "robot_errors": rec})
    result = solve_one(dataset, options)
    rec = dict(result.extra.get("robot_errors") or {"model": "independent"})
    rec["log_bayes_factor_kinematics"] = None if bf is None else float(bf)
    if why:
        rec["kinematics_refused"] = why
    return replace(result, extra={**result.extra, "robot_errors": rec})


__all__ = ["AUTO_KINEMATICS_MODE", "auto_kinematics_applies", "auto_with_kinematics", "log_bayes_factor"]
