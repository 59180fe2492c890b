"""The curvature a block robust loss adds to its factor's linearisation.

A factor under a robust loss on the norm ``e`` of its whole whitened residual ``r`` (GTSAM's
``noiseModel.Robust``, Block reweight scheme: the outlier test's Cauchy on every robot prior and
board pose, :func:`rwhe.estimation.model.capture_kernel` on each capture's corners) costs
``phi(s) = loss(sqrt(s))``, ``s = |r|^2``.  Its gradient is ``w J^T r`` with the IRLS weight
``w = 2 phi'(s)``; its Gauss-Newton Hessian (the residual's own second derivatives left out, as
always) is

    J^T (w I + 4 phi''(s) r r^T) J  =  A^T (I - (1 - m) u u^T) A,    m = 1 + 2 s phi''(s) / phi'(s),

with ``A = sqrt(w) J`` and ``b = -sqrt(w) r`` GTSAM's reweighted linearisation and ``u = b / |b|``.
GTSAM linearises by the reweighting alone (IRLS): the right gradient, but the curvature ``A^T A``,
which along the residual is ``1 / m`` times the loss's.  For the Cauchy loss of threshold ``c``,
``m = 1 - 2 |b|^2 / c^2 = (c^2 - s) / (c^2 + s)`` (``|b|^2 = w s``); for the capture kernel ``m = 1``
in its quadratic part and ``-1`` past its bend ``tau^2`` (``|b|^2 = tau^2`` there).  A robot reading
at 2.4 sigma (``s = 6``, the mean of its six whitened components) under the 3-sigma Cauchy has
``m = 0.2``: the reweighted model assumes five times the loss's curvature there, every step is too
short, and LM converges linearly (about 0.7 a step on the demo's outlier test).

:func:`curvature_factor` is the missing term ``-(1 - m) (A^T u)(A^T u)^T`` as a linear factor: added
to the reweighted linearisation it gives the loss's Gauss-Newton model, whose steps converge
quadratically near the minimum.  Beyond ``c`` a Cauchy factor's curvature is negative (``m < 0``:
the non-convex part), so that model need not be positive definite away from the minimum; its
caller (:func:`rwhe.estimation.optimize.levenberg_marquardt`, ``curvature``) falls back to the
reweighted model, a majoriser of the loss, wherever the full one does not give an accepted step.
(Triggs et al., "Bundle adjustment - a modern synthesis", 2000, sec. 4.3, and Ceres' corrector write
the same term as a rescaling of ``A`` and ``b``, which needs ``m >= 0``; Ceres leaves it out where
``phi'' < 0``, that is everywhere for the Cauchy loss.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BlockLoss:
    """A robust loss on a factor's whole whitened residual norm, as its curvature needs it:
    ``kind`` "cauchy" (threshold ``sqrt(c2)``: GTSAM's ``mEstimator.Cauchy``) or "log" (the capture
    kernel: quadratic up to ``s = c2``, then logarithmic)."""

    kind: str
    c2: float

    def __post_init__(self):
        if self.kind not in ("cauchy", "log"):
            raise ValueError(f"unknown block loss {self.kind!r}; expected 'cauchy' or 'log'")

    @staticmethod
    def cauchy(c: float) -> "BlockLoss":
        return BlockLoss("cauchy", float(c) * float(c))

    def curvature(self, b2: float) -> float:
        """``m``: the loss's curvature along the residual relative to the reweighted model's, at the
        squared norm ``b2`` of the reweighted residual (``w s``)."""
        if self.kind == "cauchy":
            return 1.0 - 2.0 * b2 / self.c2
        # the kernel's weight c2 / s makes w s = c2 past the bend (to the rounding), s itself before it
        return 1.0 if b2 < self.c2 * (1.0 - 1e-9) else -1.0


def curvature_term(A: np.ndarray, b: np.ndarray, loss: BlockLoss) -> np.ndarray | None:
    """``g`` with ``-g g^T`` the term the reweighted linearisation ``(A, b)`` of one factor lacks
    (module docstring): ``sqrt(1 - m) A^T u``; None where it lacks none (``m == 1``, a zero residual)."""
    b2 = float(b @ b)
    if b2 == 0.0:
        return None
    m = loss.curvature(b2)
    if m >= 1.0:
        return None
    return (math.sqrt((1.0 - m) / b2) * b) @ A


def curvature_factor(jf, loss: BlockLoss, dims: dict):
    """The missing curvature of GTSAM's reweighted linearisation ``jf`` (a JacobianFactor) of a factor
    under ``loss``, as a HessianFactor (information ``-g g^T``, no linear term: zero at zero); None where
    there is none, or where ``jf`` has more than three variables (GTSAM's Python HessianFactor is built
    on up to three: such a factor keeps its reweighted model).  ``dims``: each variable's dimension."""
    import gtsam

    keys = list(jf.keys())
    if len(keys) > 3 or (loss.kind == "log" and loss.curvature(float(np.dot(b := jf.getb(), b))) >= 1.0):
        return None         # (the kernel's quadratic part, most captures: no need to copy the Jacobian)
    g = curvature_term(*jf.jacobian(), loss)
    if g is None:
        return None
    parts, o = [], 0
    for k in keys:
        parts.append(g[o:o + dims[k]])
        o += dims[k]
    zero = [np.zeros(p.size) for p in parts]
    if len(keys) == 1:
        return gtsam.HessianFactor(keys[0], -np.outer(parts[0], parts[0]), zero[0], 0.0)
    if len(keys) == 2:
        a, b = parts
        return gtsam.HessianFactor(keys[0], keys[1], -np.outer(a, a), -np.outer(a, b), zero[0], -np.outer(b, b),
                                   zero[1], 0.0)
    a, b, c = parts
    return gtsam.HessianFactor(keys[0], keys[1], keys[2], -np.outer(a, a), -np.outer(a, b), -np.outer(a, c),
                               zero[0], -np.outer(b, b), -np.outer(b, c), zero[1], -np.outer(c, c), zero[2], 0.0)
