"""The one optimiser and the covariance of its estimate.

:func:`levenberg_marquardt` is the Levenberg-Marquardt driver of every estimator that
solves a GTSAM graph here (batch, session start-up and finish, motion pairs);
:func:`covariance_and_diagnosis` gives the joint covariance of the unknowns from the
reduced information (the robot poses eliminated, :mod:`rwhe.estimation.degeneracy`) and
the diagnosis of what the data leave undetermined.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from rwhe.estimation.degeneracy import diagnose, reduced_information
from rwhe.estimation.model import keys


def levenberg_marquardt(graph, values, options, *, linear_solver=None, model_stop: bool = False,
                        curvature=None, gaussian: bool = False):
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

    ``linear_solver``: where given, ``linear_solver(lin)`` for each linearisation ``lin`` gives the
    function ``lam -> step`` (a VectorValues, or None where the damped system is indeterminate) that
    takes the place of the damped graph's ``optimize`` (:func:`local_schur_solver`); the same steps,
    the same decisions.

    ``model_stop``: also converged after an accepted step whose actual decrease equals the linear model's
    predicted decrease to within ``options.min_error * err``: the graph is then quadratic to within the
    tolerance over that step, so the step reached the minimum the next linearisation would find (up to
    the damping), and that linearisation, its solve and its error are skipped.  For the robot-error
    field's solve, which starts at the linearised model's mean (on the bench data: actual and predicted
    decrease 9.76466e-7 and 9.76485e-7 at an error of 1293, the next step's decrease 4e-12, X and Z
    within 8e-11 of the full run).

    ``curvature``: where given, ``curvature(lin)`` gives linear factors (zero at zero) that the
    linearisation ``lin`` lacks for a model of the graph's curvature (:func:`loss_curvature`: the
    second-order term of robust losses, which GTSAM's reweighting leaves out).  Each iteration first
    tries one step of that model at the current lambda (the graph's own solve); taken where its system
    is positive definite and the step passes the same fidelity test, else the iteration goes on as
    without it; after a failed trial it pauses 1, 2, 4, ... iterations (the model is mostly indefinite
    far from the minimum).  Where a step meets the tolerance, one more iteration tries it (it converges
    quadratically: its step leaves the fit at the minimum to the rounding; not where some robust factors
    get no curvature term: the corners with refined intrinsics, four variables, which GTSAM's Python
    HessianFactor cannot hold, keep their reweighted model, and the convergence there is between the
    two).  Not with ``linear_solver``.

    ``gaussian``: the graph has no robust loss, so its error at a linearisation point is its linearisation's
    at zero (``|b|^2 / 2``, every factor's whitened residual): the start's error is read from the first
    linearisation instead of a pass of its own over every factor (the same number to the rounding of the sum).
    """
    import gtsam

    lam, lam_factor, lam_max, min_fidelity = 1e-5, 10.0, 1e5, 1e-3
    first = graph.linearize(values) if gaussian else None
    err = graph.error(values) if first is None else first.error(values.zeroVectors())
    history = [err]
    zero = values.zeroVectors()
    dims = [(k, zero.at(k).size) for k in values.keys()]
    units = {d: gtsam.noiseModel.Unit.Create(d) for _, d in dims}
    eyes = {d: np.eye(d) for _, d in dims}
    zeros = {d: np.zeros(d) for _, d in dims}
    damping: dict[float, list] = {}        # lambda -> its sqrt(lambda) I factors, built once per lambda
    polished = False                       # a last step of the curvature's model taken (see below)
    skip_full, backoff = 0, 1              # iterations without the curvature's model, and the next such pause

    def damping_factors(lam):
        if lam not in damping:
            s = math.sqrt(lam)
            damping[lam] = [gtsam.JacobianFactor(k, s * eyes[d], zeros[d], units[d]) for k, d in dims]
        return damping[lam]

    for _ in range(options.max_iterations):
        if err <= 0.0:
            break
        lin = graph.linearize(values) if first is None else first
        first = None
        lin_err0 = lin.error(zero)
        step = None if linear_solver is None else linear_solver(lin)
        # the full model, except for 1, 2, 4, ... iterations after each failed trial in a row: away from the
        # minimum it is mostly indefinite (a far outlier's negative curvature), and a trial costs a solve
        full = None
        tried = curvature is not None and skip_full == 0
        if tried:
            full = _full_step(lin, curvature(lin), damping_factors(lam))
        elif curvature is not None:
            skip_full -= 1
        if full is not None:
            delta = full[0]
            predicted = lin_err0 - full[1].error(delta)
            new_values = values.retract(delta)
            new_err = graph.error(new_values)
            if not (predicted >= 0.0 and err - new_err > min_fidelity * predicted):
                full = None
        if tried:
            skip_full, backoff = (0, 1) if full is not None else (backoff, 2 * backoff)
        while full is None:
            if step is not None:
                delta = step(lam)
            else:
                damped = lin.clone()
                for f in damping_factors(lam):
                    damped.push_back(f)
                try:
                    delta = damped.optimize()
                except RuntimeError:        # indeterminate system: more damping, as GTSAM's LM does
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
        if converged and curvature is not None and not polished:
            # one more iteration, trying the full model whatever the pause: it converges quadratically, so
            # its step leaves the fit at the minimum to the rounding, where the tolerance alone leaves it up
            # to sqrt(min_error) off along a flat direction (a refined principal point: 3e-4 px)
            polished, converged, skip_full = True, False, 0
        if model_stop and abs((err - new_err) - predicted) < options.min_error * err:
            converged = True
        values, err = new_values, new_err
        history.append(err)
        if converged:
            break
    return values, tuple(float(e) for e in history)


def _full_step(lin, extra, damping):
    """``(step, model)``: the damped step of ``lin`` with the factors ``extra`` and the undamped model,
    or None where there are none or the damped system is not positive definite."""
    if not extra:
        return None
    model = lin.clone()
    for f in extra:
        model.push_back(f)
    damped = model.clone()
    for f in damping:
        damped.push_back(f)
    try:
        return damped.optimize(), model
    except RuntimeError:            # indefinite: the loss's non-convex part dominates here
        return None


def loss_curvature(values, losses):
    """A ``curvature`` for :func:`levenberg_marquardt`: for a linearisation of a graph whose factors
    ``losses`` (``[(factor index, rwhe.factors.robust.BlockLoss)]``) are under block robust losses, the
    terms their reweighted linearisations lack (:func:`rwhe.factors.robust.curvature_factor`), so that
    the linearisation with them is the losses' Gauss-Newton model.  ``values``: the graph's variables."""
    from rwhe.factors.robust import curvature_factor

    zero = values.zeroVectors()
    dims = {k: zero.at(k).size for k in values.keys()}

    def curvature(lin):
        terms = (curvature_factor(lin.at(i), loss, dims) for i, loss in losses)
        return [t for t in terms if t is not None]

    return curvature


def _ordering(keys):
    import gtsam

    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    return ordering


@functools.lru_cache(maxsize=8)
def _off_block_diagonal(nb: int) -> np.ndarray:
    """The mask of the entries off the 6 x 6 diagonal blocks of a (6 nb, 6 nb) matrix (made once per size)."""
    mask = ~np.kron(np.eye(nb, dtype=bool), np.ones((6, 6), dtype=bool))
    mask.setflags(write=False)
    return mask


def _local_blocks(lin, keys, dims, nb: int, information=None):
    """``(H, eta, H_bb (nb, 6, 6), H_bg)`` of the dense information of ``lin`` in the order of ``keys`` (their
    ``dims``; the ``nb`` 6-dof locals first, then the globals), or None where two locals are tied to each
    other.  ``information``: ``(lin, keys, dims) -> (H, eta)`` in place of GTSAM's ``hessian``."""
    m = 6 * nb
    H, eta = lin.hessian(_ordering(keys)) if information is None else information(lin, keys, dims)
    if np.any(H[:m, :m][_off_block_diagonal(nb)]):
        return None
    idx = np.arange(nb)
    return H, eta, H[:m, :m].reshape(nb, 6, nb, 6)[idx, :, idx, :], H[:m, m:]


def local_schur_solver(values, local_keys, information=None):
    """A ``linear_solver`` for :func:`levenberg_marquardt`: the damped step ``(H + lam I) d = eta`` of a
    graph whose ``local_keys`` (6-dof variables, the robot poses) are each tied to the other variables
    (the globals) only, never to each other, solved as the graph's own elimination would but densely:
    each local eliminated in its 6x6 block, then the globals' reduced system by a Cholesky factor of
    its Jacobi-scaled matrix.  For the robot-error field's graph, whose weights (one wide variable) are
    tied to every robot pose: GTSAM's multifrontal QR then carries the weights' columns through every
    capture's elimination and a root of 30 x 6 rows per capture (9-13 ms a solve at 30 x 88, against
    about 1 ms here from the dense information).  A linearisation whose locals are tied to each other
    takes the graph's own solve (the factory returns None).  ``information``: :func:`_local_blocks`'."""
    import gtsam

    local_keys = list(local_keys)
    is_local = set(local_keys)
    global_keys = [k for k in values.keys() if k not in is_local]
    zero = values.zeroVectors()
    gdims = [zero.at(k).size for k in global_keys]
    if any(zero.at(k).size != 6 for k in local_keys):
        raise ValueError("local_schur_solver: every local variable must have 6 dofs")
    order, order_dims = local_keys + global_keys, [6] * len(local_keys) + gdims
    nb, m = len(local_keys), 6 * len(local_keys)
    six = np.arange(6)

    def factory(lin):
        blocks = _local_blocks(lin, order, order_dims, nb, information)
        if blocks is None:                         # two locals tied: not this structure
            return None
        H, eta, Hbb0, Hbg = blocks
        product = _bound_product(information)      # this linearisation's coupling, whatever is made later
        p = H.shape[0] - m
        rhs = np.concatenate([Hbg, eta[:m, None]], axis=1).reshape(nb, 6, p + 1)
        gd = np.arange(p)

        def step(lam):
            from scipy.linalg import cho_factor, cho_solve

            Hbb = Hbb0.copy()
            Hbb[:, six, six] += lam
            try:
                sol = (np.linalg.inv(Hbb) @ rhs).reshape(m, p + 1)        # H_bb^-1 [H_bg, eta_b]
                T = product(Hbg, sol)
                S = H[m:, m:] - T[:, :p]
                S[gd, gd] += lam
                if not np.all(np.diag(S) > 0):
                    return None
                d = 1.0 / np.sqrt(np.diag(S))
                cf = cho_factor(S * d[:, None] * d[None, :], lower=True, check_finite=False)
                dg = cho_solve(cf, (eta[m:] - T[:, p]) * d, check_finite=False) * d
            except (np.linalg.LinAlgError, FloatingPointError):
                return None
            if not np.all(np.isfinite(dg)):
                return None
            db = (sol[:, p] - sol[:, :p] @ dg).reshape(nb, 6)
            delta = gtsam.VectorValues()
            for k, v in zip(local_keys, db):
                delta.insert(k, v)
            for k, o, dd in zip(global_keys, np.cumsum([0] + gdims[:-1]), gdims):
                delta.insert(k, dg[o:o + dd])
            return delta

        return step

    return factory


def local_schur_information(lin, values, global_keys, information=None) -> np.ndarray | None:
    """The information of ``global_keys`` (in that order) of the linearised graph ``lin`` with every other
    variable of ``values`` eliminated, from the dense information (:func:`local_schur_solver`'s
    structure: each other variable 6 dofs, tied to the globals only); None where it is not that
    structure (:func:`rwhe.estimation.degeneracy.reduced_information` then)."""
    zero = values.zeroVectors()
    is_global = set(global_keys)
    local_keys = [k for k in values.keys() if k not in is_global]
    if any(zero.at(k).size != 6 for k in local_keys):
        return None
    nb, m = len(local_keys), 6 * len(local_keys)
    order = local_keys + list(global_keys)
    blocks = _local_blocks(lin, order, [zero.at(k).size for k in order], nb, information)
    if blocks is None:
        return None
    H, _, Hbb, Hbg = blocks
    product = _bound_product(information)
    try:
        sol = (np.linalg.inv(Hbb) @ Hbg.reshape(nb, 6, -1)).reshape(m, -1)
    except np.linalg.LinAlgError:
        return None
    Lam = H[m:, m:] - product(Hbg, sol)
    return 0.5 * (Lam + Lam.T)


def _bound_product(information):
    """``(Hbg, sol) -> Hbg^T sol`` for the information :func:`_local_blocks` has just made: by its
    ``bound_product`` where the information knows the coupling's structure
    (:class:`rwhe.estimation.field_information.FieldInformation`, bound to that linearisation), else dense."""
    bound = getattr(information, "bound_product", None)
    return (lambda Hbg, sol: Hbg.T @ sol) if bound is None else bound()


def covariance_and_diagnosis(graph, values, pb, with_intrinsics: bool, *, normal: list | None = None,
                             linear=None, information=None):
    """Joint covariance of (X, Z[, K]) from the reduced information, and the diagnosis,
    for the problem ``pb`` (:class:`rwhe.estimation.model.Problem`: its held components and
    advice name what is undetermined); the covariance is None where the information is singular
    (:func:`inverse_information`).  ``normal`` (a list, if given) receives each factor's normal equations at ``values``
    (:func:`rwhe.estimation.degeneracy.linear_system`).  ``linear``: ``graph.linearize(values)`` where the
    caller has it (the robot-error field's graph: its dense information is read from it), ``information``: how
    (:func:`local_schur_information`)."""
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
    Lam = None
    if values.exists(kw):                          # the wide weights: the dense information's Schur complement
        # (``normal`` is then left empty: the deletion screen's normal equations are the independent graph's)
        Lam = local_schur_information(graph.linearize(values) if linear is None else linear, values, unknowns,
                                      information)
    if Lam is None:
        Lam = reduced_information(graph, values, unknowns, dims, normal=normal)
    L12 = Lam[:12, :12]
    if len(unknowns) > 2:
        L12 = L12 - Lam[:12, 12:] @ np.linalg.solve(Lam[12:, 12:], Lam[12:, :12])
    diag = diagnose(L12, pb.dataset.setup.unknown_names, fixed=tuple(f.name for f in pb.fixed),
                    advice=pb.advice)
    return inverse_information(Lam, from_factor=values.exists(kw)), diag


#: :func:`inverse_information`'s limit on the smallest eigenvalue of an information over its largest
SINGULAR_RATIO = 1e-13


def inverse_information(Lam: np.ndarray, from_factor: bool = False) -> np.ndarray | None:
    """The covariance ``Lam^-1`` of the symmetric information ``Lam``, None where it is singular: its smallest
    eigenvalue at most :data:`SINGULAR_RATIO` times its largest.  Decided without an eigendecomposition where
    a Cholesky factor exists and the inverse's norm settles it (then the same answer as ``eigvalsh``): the factor
    shows ``Lam`` positive definite, up to the rounding, and ``|Lam|_inf |Lam^-1|_inf`` bounds the
    condition number ``lambda_max / lambda_min`` from above (each norm bounds its matrix's largest eigenvalue),
    so where it is below ``1e-2 / SINGULAR_RATIO`` (a factor 100 kept for the rounding of the inverse, whose
    relative error is about the condition number times 1e-16) the information is regular.  The eigenvalues
    otherwise.  (The field's 192 x 192: ``eigvalsh`` 1.2 ms, the factor and the bound 0.25 ms.)
    ``from_factor``: the inverse from that Cholesky factor (LAPACK's ``potri``: 0.5 ms against ``inv``'s 1.5 at
    192; both backward stable, they differ by the rounding times the condition), for the robot-error field's
    information only: ``potri`` comes through scipy, whose import (0.2 s, more than the solve) the field's
    evidence has already made (its Cholesky factors), and which no other solve may pay for
    (tests/test_import.py)."""
    inv = None
    try:
        L = np.linalg.cholesky(Lam)                # positive definite (else the eigenvalues decide)
        with np.errstate(all="ignore"):
            if from_factor:
                from scipy.linalg.lapack import dpotri

                Li, info = dpotri(np.asfortranarray(L.T), lower=0)
                if info != 0:
                    raise np.linalg.LinAlgError("potri")
                inv = np.triu(Li) + np.triu(Li, 1).T
            else:
                inv = np.linalg.inv(Lam)
        bound = float(np.max(np.sum(np.abs(Lam), axis=1)) * np.max(np.sum(np.abs(inv), axis=1)))
        if math.isfinite(bound) and bound < 1e-2 / SINGULAR_RATIO:
            return inv
    except np.linalg.LinAlgError:
        inv = None
    w = np.linalg.eigvalsh(Lam)
    if w[0] <= SINGULAR_RATIO * w[-1]:             # singular: no covariance can be given
        return None
    return np.linalg.inv(Lam) if inv is None else inv
