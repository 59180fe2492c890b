"""The one optimiser and the covariance of its estimate.

:func:`levenberg_marquardt` is the Levenberg-Marquardt driver of every estimator that
solves a GTSAM graph here (batch, session start-up and finish, motion pairs);
:func:`covariance_and_diagnosis` gives the joint covariance of the unknowns from the
reduced information (the robot poses eliminated, :mod:`rwhe.estimation.degeneracy`) and
the diagnosis of what the data leave undetermined.
"""

from __future__ import annotations

import math

import numpy as np

from rwhe.estimation.degeneracy import diagnose, reduced_information
from rwhe.estimation.model import keys


def levenberg_marquardt(graph, values, options):
    """Levenberg-Marquardt, driven from Python; returns ``(values, errors)``.

    GTSAM's C++ optimizers keep their Values in C++, and every call of a
    Python CustomFactor then receives a copy of the whole Values: one
    linearisation costs O(n^2) in the captures.  Here the Values stay Python
    objects (passed by reference) and only the linear algebra
    (``GaussianFactorGraph.optimize``: COLAMD ordering and multifrontal
    Cholesky) runs in C++.  The steps are GTSAM's LM with its defaults:
    lambda 1e-5, factor 10, upper bound 1e5, minimum model fidelity 1e-3,
    damping ``lambda * I``; more damping where the system is indeterminate.
    ``errors`` holds the error before the first and after each iteration
    (HALCON's error per iteration); stops after ``options.max_iterations`` or
    when the relative decrease falls below ``options.min_error`` (any object
    with those two fields: :class:`rwhe.estimation.options.SolveOptions`,
    :class:`rwhe.estimation.session.SessionOptions`).
    """
    import gtsam

    lam, lam_factor, lam_max, min_fidelity = 1e-5, 10.0, 1e5, 1e-3
    err = graph.error(values)
    history = [err]
    zero = values.zeroVectors()
    dims = [(k, zero.at(k).size) for k in values.keys()]
    units = {d: gtsam.noiseModel.Unit.Create(d) for _, d in dims}
    eyes = {d: np.eye(d) for _, d in dims}
    zeros = {d: np.zeros(d) for _, d in dims}
    damping: dict[float, list] = {}        # lambda -> its sqrt(lambda) I factors, built once per lambda

    def damping_factors(lam):
        if lam not in damping:
            s = math.sqrt(lam)
            damping[lam] = [gtsam.JacobianFactor(k, s * eyes[d], zeros[d], units[d]) for k, d in dims]
        return damping[lam]

    for _ in range(options.max_iterations):
        if err <= 0.0:
            break
        lin = graph.linearize(values)
        lin_err0 = lin.error(zero)
        while True:
            damped = lin.clone()
            for f in damping_factors(lam):
                damped.push_back(f)
            try:
                delta = damped.optimize()
            except RuntimeError:            # indeterminate system: more damping, as GTSAM's LM does
                delta = None
            if delta is not None:
                predicted = lin_err0 - lin.error(delta)
                new_values = values.retract(delta)
                new_err = graph.error(new_values)
                if predicted >= 0.0 and err - new_err > min_fidelity * predicted:
                    break
                if predicted < options.min_error * err:
                    # the linear model itself promises less than the tolerance, and more damping only
                    # shrinks the step: converged (each further try would cost a solve of the whole system)
                    return values, tuple(float(e) for e in history)
            lam *= lam_factor
            if lam > lam_max:
                return values, tuple(float(e) for e in history)
        lam /= lam_factor
        converged = err - new_err < options.min_error * err
        values, err = new_values, new_err
        history.append(err)
        if converged:
            break
    return values, tuple(float(e) for e in history)



def covariance_and_diagnosis(graph, values, pb, with_intrinsics: bool, *, normal: list | None = None):
    """Joint covariance of (X, Z[, K]) from the reduced information, and the diagnosis,
    for the problem ``pb`` (:class:`rwhe.estimation.model.Problem`: its held components and
    advice name what is undetermined); the covariance is None where the information is singular.
    ``normal`` (a list, if given) receives each factor's normal equations at ``values``
    (:func:`rwhe.estimation.degeneracy.linear_system`)."""
    kx, kz, _, kk = keys()
    unknowns, dims = [kx, kz], [6, 6]
    if with_intrinsics:
        unknowns.append(kk)
        dims.append(9)
    from rwhe.factors.field import field_weights_key
    kw = field_weights_key()
    if values.exists(kw):                          # the robot-error field's weights: eliminated like K
        unknowns.append(kw)
        dims.append(values.atVector(kw).size)
    from rwhe.estimation.kinematic import params_key
    if values.exists(params_key()):                # the kinematic error parameters: eliminated like K
        unknowns.append(params_key())
        dims.append(values.atVector(params_key()).size)
    Lam = reduced_information(graph, values, unknowns, dims, normal=normal)
    L12 = Lam[:12, :12]
    if len(unknowns) > 2:
        L12 = L12 - Lam[:12, 12:] @ np.linalg.solve(Lam[12:, 12:], Lam[12:, :12])
    diag = diagnose(L12, pb.dataset.setup.unknown_names, fixed=tuple(f.name for f in pb.fixed),
                    advice=pb.advice)
    w = np.linalg.eigvalsh(Lam)
    if w[0] <= 1e-13 * w[-1]:             # singular: no covariance can be given
        return None, diag
    return np.linalg.inv(Lam), diag

