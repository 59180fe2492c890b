"""The field's hyperparameters by how well they predict unseen parts of the workspace (issue 14).

The evidence (:mod:`rwhe.estimation.field_evidence`) scores a choice of the hyperparameters
``theta = (s_r, a, length, lever, board)`` by how probable the captures seen are.  A noise and a field
fitted to them may still be wrong where the robot has not been: a half of a workspace whose captures
happen to scatter little takes a small independent noise, and predicts the other half overconfidently
(docs/benchmarks.md, "The split check as prediction").  This module scores a choice by the blocked
cross-validated predictive log density instead: the captures cut into the spatial folds of
:func:`rwhe.estimation.field_check.predictive_check` (slabs along the principal axis of the tool
positions), and each fold's observations scored by their Gaussian log density given the other folds
and the fold's own robot readings, in the graph linearised at the independent optimum:

    CV(theta) = sum_k log p(y_k | y_-k, readings; theta).

The predictive density carries the predictive covariance, not only the mean: the held-out observation
rows' noise, and X, Z[, K], the field's weights and the held-out robot poses' independent noise as the
training folds leave them.  A choice whose sigmas are too small is penalised by its quadratic term, one
whose sigmas are too large by its log determinant: the proper score of a Gaussian prediction.

Closed form, no refits: in the linear model with flat priors on the globals and the robot poses, the
marginal likelihood of the held-out captures given the others is a ratio of two evidences,
``log p(y_k | y_-k) = log Z(all) - log Z(-k) + c_k`` (a held-out capture's robot prior without its
observation integrates to ``1 / |det A_k|`` over its robot pose, whatever theta: ``c_k`` is the same for
every choice).  ``log Z(all)`` is the grid's own evidence; ``log Z(-k)`` is the same evidence of the
linearised graph restricted to the training folds (:func:`rwhe.estimation.field_evidence.restrict`), the
field's basis unchanged (its features at the training readings alone are the process there, exactly).

:data:`SELECTIONS`: ``"evidence"`` (the evidence's mode, what rwhe did before), ``"cv"`` (the grid point of
the largest CV among all field models), ``"tiebreak"`` (the largest CV among the field models the evidence
cannot tell from its mode: within :data:`TIE_WINDOW` log-units).
"""

from __future__ import annotations

import math

import numpy as np

from rwhe.estimation.field_evidence import Choice, eliminate, field_evidences, field_features, restrict
from rwhe.estimation.folds import make_folds

#: how ``auto`` / ``correlated`` choose the field's hyperparameters among the grid's models
SELECTIONS = ("evidence", "cv", "tiebreak")
#: ``"tiebreak"``: the models within this many log-units of the evidence's mode are the plausible ones
#: (a Bayes factor of e^3, about 20: the same bar as ``auto``'s field against the independent model)
TIE_WINDOW = 3.0
#: the log-units below the best field model within which :func:`separable` asks whether the data separate field
#: and noise (the evidence grid evaluates exactly the models that may lie within it)
SEPARABLE_WINDOW = 2.0


def separable(field_models: list[Choice], window: float = SEPARABLE_WINDOW) -> tuple[bool, float, float]:
    """(separable, lowest, highest field share a^2 / (a^2 + s^2)) among the field models within
    ``window`` log-units of the best."""
    best = field_models[0].log_evidence
    share = [c.amplitude ** 2 / (c.amplitude ** 2 + c.scale ** 2) for c in field_models
             if c.log_evidence >= best - window]
    lo, hi = min(share), max(share)
    return not (lo < 0.3 and hi > 0.7), lo, hi


def fold_log_densities(lin, tool_poses, choices: list[Choice], features: dict, k: int = 5,
                       min_training: int = 6) -> np.ndarray | None:
    """(len(choices), k) log predictive density of each blocked fold's observations given the other folds
    (module docstring; up to a constant per fold common to every choice) for each of ``choices``, whose
    ``log_evidence`` must be the evidence of all captures of ``lin``.  ``features``: ``(length, lever)`` ->
    the field's features (n, M) at the readings.  A choice whose noise scale leaves a fold's training
    captures unable to determine the unknowns scores -inf on that fold (the other choices are still
    scored); None where a fold leaves fewer than ``min_training`` captures, or no choice can be scored
    on every fold."""
    n = lin.n
    if n - math.ceil(n / k) < min_training:
        return None
    out = np.full((len(choices), k), math.nan)
    groups: dict = {}                         # (board, scale) -> basis key -> [(row, amplitude)]
    for j, c in enumerate(choices):
        key = None if c.amplitude == 0 else (c.length, c.lever)
        groups.setdefault((c.board, c.scale), {}).setdefault(key, []).append((j, c.amplitude))
    for f, test in enumerate(make_folds(tool_poses, k, "blocked")):
        train = np.setdiff1d(np.arange(n), test)
        sub = restrict(lin, train)
        feats = {key: field_features(phi[train]) for key, phi in features.items()}
        for (board, scale), by_basis in groups.items():
            e = eliminate(sub, scale, board)
            if e is None:
                for rows in by_basis.values():
                    out[[j for j, _ in rows], f] = -math.inf
                continue
            for key, rows in by_basis.items():
                if key is None:
                    vals = [e.independent] * len(rows)
                else:
                    vals = field_evidences(sub, e, feats[key], [a for _, a in rows])
                for (j, _), v in zip(rows, vals):
                    out[j, f] = choices[j].log_evidence - v
    return out if np.any(np.all(np.isfinite(out), axis=1)) else None


def cv_log_density(lin, tool_poses, choices: list[Choice], features: dict, k: int = 5) -> np.ndarray | None:
    """Each choice's blocked cross-validated predictive log density, the sum over the folds of
    :func:`fold_log_densities` (None where that is None)."""
    d = fold_log_densities(lin, tool_poses, choices, features, k)
    return None if d is None else d.sum(axis=1)


def select(field_models: list[Choice], lin, tool_poses, features: dict, selection: str,
           k: int = 5) -> tuple[Choice, float | None]:
    """The field model of ``field_models`` (sorted by evidence, best first) that ``selection`` picks, and its
    CV score (None for ``"evidence"``, or where the folds cannot be scored: the evidence's mode is kept)."""
    if selection not in SELECTIONS:
        raise ValueError(f"unknown selection {selection!r}; expected one of {', '.join(SELECTIONS)}")
    best = field_models[0]
    if selection == "evidence":
        return best, None
    cands = field_models if selection == "cv" else [c for c in field_models
                                                    if c.log_evidence >= best.log_evidence - TIE_WINDOW]
    cands = [c for c in cands if math.isfinite(c.log_evidence)]     # a model the evidence could not score
    scores = cv_log_density(lin, tool_poses, cands, features, k) if cands else None
    if scores is None:
        return best, None
    j = int(np.argmax(scores))
    return cands[j], float(scores[j])


__all__ = ["SELECTIONS", "SEPARABLE_WINDOW", "TIE_WINDOW", "cv_log_density", "fold_log_densities", "select",
           "separable"]
