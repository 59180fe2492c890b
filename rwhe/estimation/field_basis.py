"""The robot-error field's basis: ``f(x) = kron(phi(x)^T, I6) W``, ``W ~ N(0, (a sigma)^2 I)``.

The field (:mod:`rwhe.estimation.robot_field`) is a Gaussian process per tangent
component with the squared-exponential kernel ``k(x, x') = exp(-|u(x) - u(x')|^2 /
(2 length^2))`` of the input ``u(x) = [p - p_mean, lever * Log(R_mean^T R)]`` (tool
position in metres, tool orientation as a rotation vector scaled by ``lever`` metres per
radian; ``lever = 0``: position only), written in weight space so that the factor
(:mod:`rwhe.factors.field`), the evidence and the predictive check take a matrix of
basis values ``phi`` (n, M).  Two bases:

- :class:`KernelBasis` (``"exact"``, the default :data:`BASIS`): the exact kernel at the
  N training readings.  ``K = k(X, X) = U diag(lam) U^T``; the eigenvalues above
  :data:`RANK_RTOL` times the largest are kept (rank M <= N) and
  ``phi(x) = k(x, X) U_r diag(lam_r)^-1/2``.  At the training readings
  ``phi(X) phi(X)^T = U_r diag(lam_r) U_r^T``, which is ``K`` up to the dropped
  eigenvalues (each below ``RANK_RTOL * lam_max``): ``W ~ N(0, a^2 I)`` is the Gaussian
  process there.  At a new reading ``phi(x)`` is the kernel's Nystrom extension: ``phi(x) W``
  is the process's conditional mean given its values at the training readings, and the
  process's conditional variance ``k(x, x) - phi(x) phi(x)^T`` is what the weights do not
  carry (:meth:`KernelBasis.remainder`; prediction adds it, times the field's variances; one
  reading at a time, its diagonal :meth:`KernelBasis.remainder_diag` without the (n, n) matrix).
  Deterministic: no seed.  By default (:data:`CENTRED`) ``k`` is the centred kernel
  ``k(x, x') - m(x) - m(x') + mean m``, ``m(x)`` the mean of ``k(x, X_j)`` over the training readings: the
  process less its mean there (rank M <= N - 1; far from the readings ``k(x, x) = 1 + mean m``), whose mean
  X or Z carries (:func:`make_basis`).
- :class:`FourierBasis` (``"rff"``): M random Fourier features
  ``sqrt(2/M) cos(omega_m . u(x) / length + beta_m)``, ``omega_m ~ N(0, I6)``,
  ``beta_m ~ U(0, 2 pi)`` (seeded).  The basis of result files written before the exact
  one; its remainder is taken as zero, so those files predict as they did.  Reduced-rank:
  40 features understate the process's posterior variance away from the data
  (docs/benchmarks.md, "The split check as prediction").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the basis :func:`make_basis` builds unless told: "exact" (:class:`KernelBasis`) or "rff" (:class:`FourierBasis`)
BASIS = "exact"
#: the exact basis keeps the training kernel's eigenvalues above this fraction of the largest
RANK_RTOL = 1e-10
#: the exact basis's process less its mean over the training readings: a field the same at every capture is
#: a different X (eye-in-hand) or Z (eye-to-hand), which the data cannot tell apart from the field; with its
#: mean in the field, X's and Z's covariances carried the field's prior variance of that mean (Tabb's demo:
#: T_tool_camera's sigmas 5.7-11 mm), although an X that absorbs it is what a user applies to the robot's
#: readings.  Centred, X and Z absorb it (flat priors) and every prediction is the same to first order.
CENTRED = True
#: random Fourier features of the "rff" basis (W has 6 * FEATURES components)
FEATURES = 40
SEED = 20261220


def workspace(tool_poses) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(mean position, mean rotation, RMS radius m, RMS rotation angle rad) of the readings."""
    from rwhe.poses import so3_log

    B = np.asarray(tool_poses, dtype=float)
    c = B[:, :3, 3].mean(axis=0)
    U, _, Vt = np.linalg.svd(B[:, :3, :3].sum(axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    radius = float(np.sqrt(np.mean(np.sum((B[:, :3, 3] - c) ** 2, axis=1))))
    angle = float(np.sqrt(np.mean(np.sum(so3_log(R.T @ B[:, :3, :3]) ** 2, axis=-1))))   # all at once: 1.5 ms -> 0.06
    return c, R, max(radius, 1e-3), max(angle, 1e-3)


def kernel_inputs(tool_poses, center_m: np.ndarray, R_mean: np.ndarray, lever_m: float) -> np.ndarray:
    """(n, 6) inputs ``[p - center, lever * Log(R_mean^T R)]`` (metres) of readings ``tool_poses`` (n, 4, 4)."""
    from rwhe.poses import so3_log

    B = np.asarray(tool_poses, dtype=float).reshape(-1, 4, 4)
    p = B[:, :3, 3] - center_m
    r = so3_log(R_mean.T @ B[:, :3, :3]) if lever_m else np.zeros_like(p)   # lever 0: position only
    return np.hstack([p, lever_m * r])


def se_kernel(u: np.ndarray, v: np.ndarray, length_m: float) -> np.ndarray:
    """Squared-exponential kernel matrix (len(u), len(v)) of unit variance between inputs ``u``, ``v`` (., 6)."""
    d2 = np.sum(u ** 2, 1)[:, None] + np.sum(v ** 2, 1)[None, :] - 2.0 * u @ v.T
    return np.exp(-0.5 * np.clip(d2, 0.0, None) / length_m ** 2)


def _centred(k: np.ndarray, row_mean: np.ndarray, col_mean: np.ndarray, mean: float) -> np.ndarray:
    """The centred kernel ``k(x, x') - m(x) - m(x') + mean m`` from ``k`` and the means of its two arguments'
    kernels over the training readings."""
    return k - row_mean[:, None] - col_mean[None, :] + mean


@dataclass(frozen=True, eq=False)
class KernelBasis:
    """The exact kernel's basis at the training readings; see the module docstring.  ``centred``: the kernel of
    the process less its mean over the training readings (:func:`make_basis`'s; files written before it: not)."""

    center_m: np.ndarray            # (3,) mean tool position, base frame
    R_mean: np.ndarray              # (3, 3) mean tool orientation
    length_m: float
    lever_m: float                  # metres per radian of tool rotation
    inputs_m: np.ndarray            # (N, 6) kernel inputs of the training readings (kernel_inputs)
    U: np.ndarray                   # (N, M) eigenvectors of the training kernel kept
    lam: np.ndarray                 # (M,) their eigenvalues
    centred: bool = False

    def _inputs(self, tool_poses) -> np.ndarray:
        return kernel_inputs(tool_poses, self.center_m, self.R_mean, self.lever_m)

    def _means(self) -> tuple[np.ndarray, float]:
        """(N,) each training reading's mean kernel over the training readings, and their mean."""
        if "_m" not in self.__dict__:
            m = se_kernel(self.inputs_m, self.inputs_m, self.length_m).mean(axis=1)
            object.__setattr__(self, "_m", (m, float(m.mean())))
        return self.__dict__["_m"]

    def _cross(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((n, N) the kernel between inputs ``u`` and the training readings, centred where the basis is;
        (n,) each input's mean kernel over the training readings, which the centring took off)."""
        k = se_kernel(u, self.inputs_m, self.length_m)
        mu = k.mean(axis=1)
        if not self.centred:
            return k, mu
        m, mbar = self._means()
        return _centred(k, mu, m, mbar), mu

    def _phi(self, cross: np.ndarray) -> np.ndarray:
        return cross @ (self.U / np.sqrt(self.lam))

    def features(self, tool_poses) -> np.ndarray:
        """(n, M) basis values ``k(x, X) U_r diag(lam_r)^-1/2`` (``k`` centred where the basis is) at readings
        ``tool_poses`` (n, 4, 4)."""
        return self._phi(self._cross(self._inputs(tool_poses))[0])

    def remainder(self, tool_poses) -> np.ndarray:
        """(n, n) covariance of the unit-variance process at readings ``tool_poses`` that the weights do
        not carry: ``k(x_i, x_j) - phi(x_i) phi(x_j)^T`` (the process's covariance given its values at the
        training readings, up to the truncation), its eigenvalues' rounding clipped at 0: 0 at the
        training readings; far from them ``k(x, x) = 1`` (centred: the conditional variance of the process less
        the training readings' mean, about ``1 + mean m``)."""
        u = self._inputs(tool_poses)
        cross, mu = self._cross(u)
        phi = self._phi(cross)
        k = se_kernel(u, u, self.length_m)
        if self.centred:
            k = _centred(k, mu, mu, self._means()[1])
        R = k - phi @ phi.T
        R = 0.5 * (R + R.T)
        s, V = np.linalg.eigh(R)
        return (V * np.clip(s, 0.0, None)) @ V.T

    def remainder_diag(self, tool_poses) -> np.ndarray:
        """(n,) the diagonal of :meth:`remainder` without its (n, n) matrix: each reading's own
        ``max(0, k(x, x) - |phi(x)|^2)`` (``k(x, x) = 1``, centred ``1 - 2 m(x) + mean m``; what prediction
        reading by reading needs)."""
        cross, mu = self._cross(self._inputs(tool_poses))
        own = 1.0 - 2.0 * mu + self._means()[1] if self.centred else np.ones(len(mu))
        return np.clip(own - np.sum(self._phi(cross) ** 2, axis=1), 0.0, None)

    def to_dict(self) -> dict:
        return {"kind": "exact", "center_m": self.center_m.tolist(), "R_mean": self.R_mean.tolist(),
                "length_m": self.length_m, "lever_m": self.lever_m, "inputs_m": self.inputs_m.tolist(),
                "U": self.U.tolist(), "lam": self.lam.tolist(), **({"centred": True} if self.centred else {})}


@dataclass(frozen=True, eq=False)
class FourierBasis:
    """M random Fourier features of the kernel; see the module docstring."""

    center_m: np.ndarray
    R_mean: np.ndarray
    length_m: float
    lever_m: float
    omega: np.ndarray               # (M, 6)
    beta: np.ndarray                # (M,)

    def features(self, tool_poses) -> np.ndarray:
        """(n, M) feature values at readings ``tool_poses`` (n, 4, 4)."""
        u = kernel_inputs(tool_poses, self.center_m, self.R_mean, self.lever_m) / self.length_m
        M = len(self.beta)
        return math.sqrt(2.0 / M) * np.cos(u @ self.omega.T + self.beta)

    def remainder(self, tool_poses) -> np.ndarray:
        """Zero (n, n): the features' own prior is the field's model, as results with this basis predicted."""
        n = len(np.asarray(tool_poses, dtype=float).reshape(-1, 4, 4))
        return np.zeros((n, n))

    def remainder_diag(self, tool_poses) -> np.ndarray:
        """Zero (n,): the diagonal of :meth:`remainder`."""
        return np.zeros(len(np.asarray(tool_poses, dtype=float).reshape(-1, 4, 4)))

    def to_dict(self) -> dict:
        # the keys of result files written before the exact basis (no "kind"): the same files again
        return {"center_m": self.center_m.tolist(), "R_mean": self.R_mean.tolist(), "length_m": self.length_m,
                "lever_m": self.lever_m, "omega": self.omega.tolist(), "beta": self.beta.tolist()}


FieldBasis = KernelBasis | FourierBasis


def basis_from_dict(d: dict) -> FieldBasis:
    """The basis of a result file's ``robot_errors.basis``: the exact kernel's (``"kind": "exact"``) or,
    without a kind (result files written before it), the random Fourier features."""
    common = (np.asarray(d["center_m"], float), np.asarray(d["R_mean"], float), float(d["length_m"]),
              float(d["lever_m"]))
    kind = d.get("kind", "rff")
    if kind == "exact":
        return KernelBasis(*common, np.asarray(d["inputs_m"], float).reshape(-1, 6), np.asarray(d["U"], float),
                           np.asarray(d["lam"], float), bool(d.get("centred", False)))
    if kind == "rff":
        return FourierBasis(*common, np.asarray(d["omega"], float), np.asarray(d["beta"], float))
    raise ValueError(f"robot_errors.basis: unknown kind {kind!r}; expected 'exact' or 'rff'")


def make_basis(tool_poses, length_m: float, lever_m: float, features: int = FEATURES, seed: int = SEED,
               ws: tuple | None = None, kind: str | None = None, centred: bool | None = None) -> FieldBasis:
    """The field's basis over the training readings ``tool_poses`` (n, 4, 4) of kind ``kind`` (default
    :data:`BASIS`); ``features``, ``seed``: the "rff" basis's.  ``ws``: :func:`workspace` of
    ``tool_poses`` where the caller has it.  ``centred`` (default :data:`CENTRED`): the exact basis of the
    process less its mean over ``tool_poses``, kernel ``k(x, x') - m(x) - m(x') + mean m`` with ``m(x)`` the
    mean of ``k(x, X_j)`` over the training readings."""
    kind = kind or BASIS
    c, R, _, _ = ws or workspace(tool_poses)
    if kind == "rff":
        rng = np.random.default_rng(seed)
        return FourierBasis(c, R, float(length_m), float(lever_m), rng.normal(size=(features, 6)),
                            rng.uniform(0.0, 2.0 * math.pi, size=features))
    if kind != "exact":
        raise ValueError(f"unknown field basis {kind!r}; expected 'exact' or 'rff'")
    u = kernel_inputs(tool_poses, c, R, float(lever_m))
    centred = CENTRED if centred is None else bool(centred)
    k = se_kernel(u, u, float(length_m))
    if centred:
        m = k.mean(axis=1)
        k = _centred(k, m, m, m.mean())
    lam, U = np.linalg.eigh(0.5 * (k + k.T))
    keep = lam > RANK_RTOL * lam[-1]
    return KernelBasis(c, R, float(length_m), float(lever_m), u, U[:, keep], lam[keep], centred)


def remainder_covariance(basis: FieldBasis, field_sigmas: np.ndarray, tool_poses) -> np.ndarray:
    """(6n, 6n) covariance of the field's correction at readings ``tool_poses`` (n, 4, 4) that its
    weights do not carry (tangent ``[w (rad), v (m)]`` per reading, reading-major):
    ``kron(basis.remainder, diag(field_sigmas^2))``.  Every prediction from a field's weights adds it."""
    return np.kron(basis.remainder(tool_poses), np.diag(np.asarray(field_sigmas, float) ** 2))


def remainder_variances(basis: FieldBasis, field_sigmas: np.ndarray, tool_poses) -> np.ndarray:
    """(n, 6) the diagonal of each reading's own 6x6 block of :func:`remainder_covariance` (the blocks are
    diagonal), ``basis.remainder_diag * field_sigmas^2``, in O(n) memory: what a prediction reading by
    reading adds, where the cross terms between readings are not needed."""
    return basis.remainder_diag(tool_poses)[:, None] * np.asarray(field_sigmas, float)[None, :] ** 2


__all__ = ["BASIS", "CENTRED", "FEATURES", "RANK_RTOL", "SEED", "FieldBasis", "FourierBasis", "KernelBasis",
           "basis_from_dict", "kernel_inputs", "make_basis", "remainder_covariance", "remainder_variances", "se_kernel",
           "workspace"]
