"""The k folds of a cross-validation: random, or spatially blocked (slabs along the principal axis of
the tool positions; :mod:`rwhe.estimation.validation` says why).  A leaf module: numpy only, so that
the cross-validation and the robot-error model's blocked check (:mod:`rwhe.estimation.field_check`)
cut the same folds.
"""

from __future__ import annotations

import numpy as np

FOLD_KINDS = ("random", "blocked")


def make_folds(tool_poses, k: int = 5, kind: str = "random", seed: int = 0) -> list[np.ndarray]:
    """k disjoint index arrays covering every capture once (sorted within each fold).

    ``random``: a seeded permutation cut into k parts.  ``blocked``: the
    captures sorted along the principal axis of their tool positions, cut
    into k contiguous slabs (see the module docstring for why).
    """
    B = np.asarray(tool_poses, dtype=float)
    n = len(B)
    if kind not in FOLD_KINDS:
        raise ValueError(f"unknown folds {kind!r}; expected random or blocked")
    if not 2 <= k <= n:
        raise ValueError(f"k must be between 2 and the number of captures ({n}), got {k}")
    if kind == "random":
        order = np.random.default_rng(seed).permutation(n)
    else:
        p = B[:, :3, 3] - B[:, :3, 3].mean(axis=0)
        axis = np.linalg.svd(p, full_matrices=False)[2][0]
        order = np.argsort(p @ axis, kind="stable")
    return [np.sort(f) for f in np.array_split(order, k)]


__all__ = ["FOLD_KINDS", "make_folds"]
