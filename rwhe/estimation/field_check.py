"""Does the field predict beyond the training poses?  A blocked predictive check for ``auto``.

The evidence (:func:`rwhe.estimation.robot_field.log_evidences`) asks how probable the
training captures are under each model; it does not ask whether the field, fitted where
the robot was, holds where it was not.  A field absorbs whatever error is smooth over the
captures seen, the robot's or not (a camera model that does not fit, a board that flexes,
a clock offset): such an error is as smooth within the captures as a link a little long,
and nothing makes it extend to new poses.  A field the robot's kinematics causes does
extend, up to its length scale.  So ``auto`` asks that question too, of the training
captures alone and cheaply: the captures are cut into ``k`` spatially blocked folds
(:func:`rwhe.estimation.folds.make_folds`, slabs along the principal axis of the tool
positions) and each fold's observations are predicted from the other folds and its own
robot readings, once with the independent model with the given sigmas (what ``auto``
returns when it refuses the field) and once with the best field model of the evidence grid.

No refits: in the graph linearised at the independent optimum
(:func:`rwhe.estimation.robot_field.linearise`) each prediction is a conditional Gaussian
mean.  The training folds' robot poses are eliminated capture by capture (6x6 blocks),
the remaining system in (X, Z[, K], V) is solved once per fold, and a held-out capture's
robot pose is its reading corrected by the field's mean there, ``A_i^-1 (b_i + Phi_i V)``
(its robot prior, the only factor it keeps, says nothing about the others).  Its
observation rows' squared residual at that mean is the held-out error, in the whitening
the graph was built with: pixels over the graph's pixel sigma, board poses over the
board sigmas, the same units for both models.

``auto`` refuses the field where it predicts those held-out captures worse than the model
``auto`` returns otherwise (the independent model with the given sigmas), by at least one
standard error of the paired per-capture difference (:func:`accepts_field`,
:data:`REFUSE_T`).  A model that is better on folds of the training captures is not thereby
better at a user's next pose, but one that is clearly worse there has shown that what it
learned does not carry to new poses.  On a set of twenty captures the check is itself noisy,
and it cannot then tell a field that extends from one that does not (measured:
docs/benchmarks.md).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np

from rwhe.estimation.folds import make_folds

#: spatially blocked folds of the training captures
CHECK_FOLDS = 5
#: the paired t statistic (field minus independent, per held-out capture) from which the check refuses
#: the field: worse by one standard error of its own estimate.  The check is a small sample of
#: held-out poses (a set of 20 captures gives 20 paired differences, many of them of either sign);
#: one standard error keeps its noise from overruling the evidence, where the sign alone would
#: (docs/benchmarks.md, "Robot-error models: the blocked check, the cost, the default").
REFUSE_T = 1.0
#: fewest captures a fold may leave for training: below this the check cannot be made and ``auto``
#: keeps the independent model
MIN_TRAINING = 6


@dataclass(frozen=True)
class PredictiveCheck:
    """Squared held-out error (whitened units) of each capture over the blocked folds, for the model
    ``auto`` would otherwise return (``independent``) and the field (``field``)."""

    independent_ss: np.ndarray
    field_ss: np.ndarray
    folds: int

    @property
    def ratio(self) -> float:
        """RMS held-out error of the field over the independent model's (below 1: the field predicts better)."""
        a, b = float(np.sum(self.independent_ss)), float(np.sum(self.field_ss))
        return math.sqrt(b / a) if a > 0 else math.inf

    @property
    def t(self) -> float:
        """Paired t statistic of the per-capture difference field - independent (positive: the field worse)."""
        d = self.field_ss - self.independent_ss
        se = float(np.std(d, ddof=1)) / math.sqrt(len(d))
        return float(np.mean(d)) / se if se > 0 else 0.0

    def to_dict(self) -> dict:
        return {"independent": float(np.sum(self.independent_ss)), "field": float(np.sum(self.field_ss)),
                "folds": self.folds, "ratio": self.ratio, "t": self.t}


def posterior_mean(lin, train: np.ndarray, scale: float, board: float, phi: np.ndarray | None,
                   amplitude: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The linearised model's mean given the captures ``train`` (robot sigmas times ``scale``,
    observation sigmas times ``board``, the field of features ``phi`` (n, M) and amplitude
    ``amplitude``, or none): ``(x, db)`` with ``x`` the step of the globals (X, Z[, K]) followed by
    the field's weights over the robot sigmas ``V = W / sigma`` (index 6m + c), and ``db`` (t, 6)
    the training captures' robot-pose steps; None where they do not determine the unknowns."""
    red = reduced_system(lin, train, scale, board, phi, amplitude)
    if red is None:
        return None
    S, r, sol = red
    try:
        x = np.linalg.solve(S, r)
    except np.linalg.LinAlgError:
        return None
    return x, sol[:, :, -1] - sol[:, :, :-1] @ x


def reduced_system(lin, train: np.ndarray, scale: float, board: float, phi: np.ndarray | None,
                   amplitude: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The normal equations of :func:`posterior_mean` with the training captures' robot poses
    eliminated: ``(S, r, sol)``, ``S x = r`` over the globals and the field's weights (``S`` the
    posterior information, symmetric), ``sol`` (t, 6, p + 6M + 1) each capture's eliminated block;
    None where a capture's block is singular."""
    p = lin.p
    w, ib = 1.0 / scale ** 2, 1.0 / board ** 2
    A = lin.A_rob[train]
    AT = np.swapaxes(A, 1, 2)
    m6 = 0 if phi is None else 6 * phi.shape[1]
    H_ii = lin.N_ii[train] * ib + w * AT @ A                                   # (t, 6, 6)
    g_i = lin.g_i[train] * ib + w * np.einsum("nab,nb->na", AT, lin.b_rob[train])
    H_ib = np.swapaxes(lin.N_gi[train], 1, 2) * ib                             # (t, 6, p)
    H = np.zeros((p + m6, p + m6))
    g = np.zeros(p + m6)
    H[:p, :p] = lin.N_gg_i[train].sum(axis=0) * ib + lin.N_fix
    g[:p] = lin.g_g_i[train].sum(axis=0) * ib + lin.g_fix
    if phi is not None:
        ph = phi[train]
        # V = W / sigma; capture i's robot rows carry -Phi_i V, Phi_i = kron(phi_i^T, I6), index 6m + c
        H_iv = -w * (AT[:, :, None, :] * ph[:, None, :, None]).reshape(len(train), 6, m6)
        H_ib = np.concatenate([H_ib, H_iv], axis=2)
        H[p:, p:] = w * np.kron(ph.T @ ph, np.eye(6)) + np.eye(m6) / amplitude ** 2
        g[p:] = -w * (ph.T @ lin.b_rob[train]).reshape(-1)
    try:
        sol = np.linalg.solve(H_ii, np.concatenate([H_ib, g_i[:, :, None]], axis=2))
    except np.linalg.LinAlgError:
        return None
    F = H_ib.reshape(-1, p + m6)
    S = H - F.T @ sol[:, :, :-1].reshape(-1, p + m6)
    r = g - F.T @ sol[:, :, -1].reshape(-1)
    return 0.5 * (S + S.T), r, sol


def held_out_squared_error(lin, train: np.ndarray, test: np.ndarray, scale: float, board: float,
                           phi: np.ndarray | None, amplitude: float) -> np.ndarray:
    """Per capture of ``test``, its observations' squared whitened residual, predicted by the
    linearised model (as :func:`posterior_mean`) conditioned on the captures ``train`` and the
    readings of ``test``.  NaN where the training captures do not determine the unknowns."""
    mean = posterior_mean(lin, train, scale, board, phi, amplitude)
    if mean is None:
        return np.full(len(test), math.nan)
    x, _ = mean
    p = lin.p
    dg = x[:p]
    corr = lin.b_rob[test] if phi is None else lin.b_rob[test] + phi[test] @ x[p:].reshape(phi.shape[1], 6)
    db = np.linalg.solve(lin.A_rob[test], corr[:, :, None])[:, :, 0]          # the readings, field-corrected
    q = (np.einsum("a,nab,b->n", dg, lin.N_gg_i[test], dg) + 2 * np.einsum("a,nab,nb->n", dg, lin.N_gi[test], db)
         + np.einsum("na,nab,nb->n", db, lin.N_ii[test], db))
    lin_ = np.einsum("na,a->n", lin.g_g_i[test], dg) + np.einsum("na,na->n", lin.g_i[test], db)
    return q - 2 * lin_ + lin.c_i[test]


def predictive_check(lin, tool_poses, independent, field, phi: np.ndarray,
                     k: int = CHECK_FOLDS) -> PredictiveCheck | None:
    """The blocked check of the module docstring for the models ``independent`` and ``field``
    (:class:`rwhe.estimation.robot_field.Choice`) with the field's features ``phi`` at the readings
    ``tool_poses``; None where a fold leaves fewer than :data:`MIN_TRAINING` captures or the
    training captures of a fold do not determine the unknowns."""
    n = lin.n
    if n - math.ceil(n / k) < MIN_TRAINING:
        return None
    ss = np.full((2, n), math.nan)
    for test in make_folds(tool_poses, k, "blocked"):
        train = np.setdiff1d(np.arange(n), test)
        ss[0, test] = held_out_squared_error(lin, train, test, independent.scale, independent.board, None, 0.0)
        ss[1, test] = held_out_squared_error(lin, train, test, field.scale, field.board, phi, field.amplitude)
    if not np.all(np.isfinite(ss)):
        return None
    return PredictiveCheck(ss[0], ss[1], k)


def accepts_field(check: PredictiveCheck | None) -> bool:
    """``auto``'s second test: the blocked folds of the training captures do not show the field to
    predict worse than the given sigmas' independent model (paired t below :data:`REFUSE_T`)."""
    return check is not None and check.t < REFUSE_T


def kept_independent_notes(ind: list, best_field, check: PredictiveCheck | None, n: int, bar: float,
                           estimate_noise: bool) -> list[str]:
    """The warnings of ``auto`` keeping the independent model with the given sigmas (``ind``: the independent
    models' evidence, best first; ``best_field``: the best field model's; ``bar``: the log Bayes factor above
    which auto takes the field): where the evidence favours the field but the blocked check could not be made
    (too few captures for its folds), and where it puts the independent robot noise well above the given
    sigmas (by the same bar) while the noise is not estimated.  The covariance then assumes the given sigmas."""
    out = []
    if best_field is not None and check is None and best_field.log_evidence > ind[0].log_evidence + bar:
        out.append(f"robot errors: the evidence favours a correlated robot error (log Bayes factor "
                   f"{best_field.log_evidence - ind[0].log_evidence:.1f}), but with {n} captures the blocked check "
                   f"that must confirm it cannot be made (each of its {CHECK_FOLDS} folds needs {MIN_TRAINING} "
                   "training captures): the independent model is kept, and its sigmas may be optimistic")
    given = [c for c in ind if c.scale == 1.0 and c.board == ind[0].board]
    if (not estimate_noise and given and ind[0].scale > 1.0
            and ind[0].log_evidence > given[0].log_evidence + bar):
        out.append(f"robot errors: the evidence puts the robot's independent noise at {ind[0].scale:g}x the given "
                   f"sigmas (log Bayes factor {ind[0].log_evidence - given[0].log_evidence:.1f}); the covariance "
                   "assumes the given ones and understates the uncertainty (give larger robot sigmas, or "
                   "--estimate-noise)")
    return out


#: log Bayes factor above which ``auto`` takes the field (strong evidence; with ``estimate_noise`` where the
#: independent model needs more noise than given, :data:`POSITIVE_LOG_BF`: :func:`auto_bar`); also
#: :data:`rwhe.estimation.robot_field.AUTO_LOG_BF`
AUTO_LOG_BF = 3.0
#: the log Bayes factor of the field over the best independent model above which the evidence for a
#: correlated robot error counts as positive (Kass and Raftery's scale: 2 log BF above 2), if not as strong
#: as :data:`AUTO_LOG_BF`
POSITIVE_LOG_BF = 1.0


#: set while the outlier test names captures (:func:`strong_bar`): its fits choose by the strong bar alone
_STRONG_BAR_ONLY: ContextVar[bool] = ContextVar("strong_bar_only", default=False)


@contextmanager
def strong_bar():
    """Within it :func:`auto_bar` is the strong bar whatever the options: the outlier test's fits
    (:func:`rwhe.estimation.outliers.name_outliers`).  A field taken on positive evidence there would have the
    captures judged by the given noise (:func:`rwhe.estimation.outliers.correlated_errors_found`), too tight
    where the independent model needs more: on synthetic data with a weak smooth error and the robot priors
    half the noise, 4 of 20 good captures were dropped at 6-8 sigma.  The model is chosen with the lowered bar
    on the captures the test keeps (:func:`lowered_bar_applies`)."""
    token = _STRONG_BAR_ONLY.set(True)
    try:
        yield
    finally:
        _STRONG_BAR_ONLY.reset(token)


def lowered_bar_applies(result, options) -> bool:
    """Whether ``result``, solved with ``options`` under :func:`strong_bar` (the outlier test's fits, which the
    decision may reuse), would choose otherwise without it: ``auto`` kept the independent model with
    ``estimate_noise``, its best scale above 1 and the field's log Bayes factor between :data:`POSITIVE_LOG_BF`
    and the strong bar, no blocked check made."""
    rec = result.extra.get("robot_errors") or {}
    if not (options.estimate_noise and options.robot_errors == "auto" and rec.get("model") == "independent"
            and "predictive_check" not in rec and "log_evidence_field" in rec):
        return False
    bf = rec["log_evidence_field"] - rec["log_evidence_independent"]
    return rec.get("independent_scale", 1.0) > 1.0 and POSITIVE_LOG_BF < bf <= AUTO_LOG_BF


def auto_bar(estimate_noise: bool, bar: float, independent_scale: float) -> float:
    """The log Bayes factor above which ``auto`` takes the field: ``bar`` (strong evidence), or
    :data:`POSITIVE_LOG_BF` with ``estimate_noise`` where the independent model fits only with its robot noise
    above the given sigmas (``independent_scale``, the best independent model's scale on them, above 1).  The
    user who asks for the noise to be estimated has given up the given sigmas, and the choice is then between
    two models whose noise the data set: a correlated error, or independent noise inflated to cover it, which
    lets each capture's correction absorb what X and Z must explain.  The blocked check must still confirm
    the field; where it refuses one that only the lowered bar let through, the solve is the one below the bar
    (the variance components estimated).  Where the given sigmas fit the independent model there is nothing to
    inflate, and the strong bar keeps ``auto`` to the independent model on independent-noise data
    (docs/benchmarks.md, "--estimate-noise on positive evidence").  The outlier test chooses by ``bar``
    (:func:`strong_bar`)."""
    lowered = estimate_noise and independent_scale > 1.0 and not _STRONG_BAR_ONLY.get()
    return POSITIVE_LOG_BF if lowered else bar


def refused_on_positive_evidence(check: PredictiveCheck | None, best_field, best_independent) -> list[str]:
    """The warning where the blocked check refused a field that only :func:`auto_bar`'s lowered bar let through
    (``check`` that check, None where there is none); the independent model's noise is then estimated."""
    if check is None:
        return []
    return [f"robot errors: the evidence favours a correlated robot error (log Bayes factor "
            f"{best_field.log_evidence - best_independent.log_evidence:.1f}, above the {POSITIVE_LOG_BF:g} at which "
            f"auto takes the field with --estimate-noise where independent noise would have to grow) but the field "
            f"does not predict beyond the training poses (blocked check t = {check.t:+.1f}): the independent model "
            "is kept, its noise estimated"]


def leans_correlated(field) -> str | None:
    """The warning of an ``estimate_noise`` solve that estimates no variance component, or None: where ``auto``
    kept the independent model with the given sigmas fitting it (``field``:
    :class:`rwhe.estimation.robot_field.RobotErrorModel`; the best independent model's scale 1) and the
    evidence favours a correlated robot error besides, below the strong bar (log Bayes factor between
    :data:`POSITIVE_LOG_BF` and :data:`AUTO_LOG_BF`; above it, too few captures for the check made auto keep the
    independent model, and kept_independent_notes says so; where the blocked check refused a field
    the evidence strongly favours, :attr:`~rwhe.estimation.robot_field.RobotErrorModel.refused`, its own
    warning says the same).  The variance components under the independent model then have no noise to raise,
    only the robot's sigma to trade against the correlated error: on ethz they took its rotation sigma from
    0.1 towards 0 deg, and the unseen captures were predicted worse (docs/benchmarks.md, "--estimate-noise on
    positive evidence").  Where the independent model needs more noise than given, the variance components
    estimate it, as without the evidence (measured against the truth, that was the better X there)."""
    if (field is None or field.model != "independent" or field.best_field is None or field.best_independent is None
            or field.best_independent.scale > 1.0):
        return None
    bf = field.best_field.log_evidence - field.best_independent.log_evidence
    if not POSITIVE_LOG_BF < bf <= AUTO_LOG_BF:
        return None
    return (f"robot errors: the noise is not re-estimated: the evidence needs no more independent noise than the "
            f"given sigmas and favours a correlated robot error besides (log Bayes factor {bf:.1f}, not enough for "
            "the field), which variance-component estimation under the independent model would trade against the "
            "robot's sigmas; the given sigmas are used (if they are too large, the covariance is conservative)")


__all__ = ["AUTO_LOG_BF", "accepts_field", "auto_bar", "CHECK_FOLDS", "held_out_squared_error",
           "kept_independent_notes", "leans_correlated", "lowered_bar_applies", "MIN_TRAINING",
           "POSITIVE_LOG_BF", "posterior_mean", "predictive_check", "PredictiveCheck", "reduced_system",
           "refused_on_positive_evidence", "REFUSE_T", "strong_bar"]
