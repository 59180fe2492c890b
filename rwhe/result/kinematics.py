"""The calibrated kinematics a result carries (``Result.kinematics``) and its file form.

The file's ``kinematics`` entry (metres, radians)::

    kinematics:
      mode: geometric                     # or offsets
      chain: [{origin: 4x4, axis: [x, y, z], offset: rad, type: revolute}, ...]   # calibrated
      flange_to_tool: 4x4
      parameters: [{name: "joint 2 offset", value: ..., sigma: ..., held: false}, ...]   # all 7 per joint
      held: [{name: "joint 1 offset", reason: "absorbed by T_base_board"}, ...]
      weak: ["joint 4 origin translation y", ...]
      nominal: {chain: [...], flange_to_tool: 4x4}
      joint_noise: {revolute_deg: 0.01, prismatic_m: 1e-05}
      covariance_xzp: {order: [X, Z, free parameters...], matrix: [[...]]}

so that ``T_base_tool(q) = prod_i origin_i @ Rot(axis_i, q_i + offset_i) @ flange_to_tool``
(:meth:`rwhe.robot.chain.Chain.forward`).  Values are the local-POE error parameters
(:mod:`rwhe.robot.chain`) on the nominal chain; a held parameter has value 0 and no sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class KinematicsResult:
    """What a kinematic calibration found.

    ``nominal``: the chain the solve started from (:class:`rwhe.robot.chain.Chain`);
    ``params`` (7 dof,): the error parameters (held ones 0); ``free`` (7 dof,) bool;
    ``covariance`` (k, k): of the free parameters, in their order (None: degenerate);
    ``held``: (name, reason) of the parameters held at nominal; ``weak``: names of free
    parameters the data alone determine worse than their prior tolerance;
    ``covariance_xzp`` (12 + k, 12 + k): joint covariance of [X, Z, free parameters]
    for prediction; ``joint_rad``, ``joint_m``: the joint-reading sigmas the solve used;
    ``tolerance`` (7 dof,): every parameter's prior sigma about nominal (None: not recorded).
    """

    nominal: object
    mode: str
    params: np.ndarray
    free: np.ndarray
    covariance: np.ndarray | None
    held: tuple[tuple[str, str], ...] = ()
    weak: tuple[str, ...] = ()
    covariance_xzp: np.ndarray | None = None
    joint_rad: float = math.radians(0.01)
    joint_m: float = 1e-5
    tolerance: np.ndarray | None = None

    @property
    def chain(self):
        """The calibrated chain, ``nominal.perturbed(params)``."""
        return self.nominal.perturbed(self.params)

    @property
    def free_names(self) -> list[str]:
        names = self.nominal.param_names()
        return [names[i] for i in np.flatnonzero(self.free)]

    @property
    def sigmas(self) -> np.ndarray:
        """Sigma of every parameter (7 dof,): NaN where held or without a covariance."""
        s = np.full(len(self.params), np.nan)
        if self.covariance is not None:
            s[self.free] = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return s

    def to_dict(self, unknown_names=("X", "Z")) -> dict:
        cal = self.chain.to_dict()
        d = {"mode": self.mode, "chain": cal["chain"], "flange_to_tool": cal["flange_to_tool"]}
        sig = self.sigmas
        tol = [None] * len(self.params) if self.tolerance is None else [float(t) for t in self.tolerance]
        d["parameters"] = [{"name": n, "value": float(v), "sigma": float(s) if np.isfinite(s) else None,
                            "tolerance": t, "held": not bool(f)}
                           for n, v, s, t, f in zip(self.nominal.param_names(), self.params, sig, tol, self.free)]
        d["held"] = [{"name": n, "reason": r} for n, r in self.held]
        d["weak"] = list(self.weak)
        d["nominal"] = self.nominal.to_dict()
        d["joint_noise"] = {"revolute_deg": math.degrees(self.joint_rad), "prismatic_m": self.joint_m}
        if self.covariance_xzp is not None:
            d["covariance_xzp"] = {"order": list(unknown_names) + self.free_names,
                                   "matrix": np.asarray(self.covariance_xzp).tolist()}
        return d

    @staticmethod
    def from_dict(d: dict, *, source: str | None = None) -> KinematicsResult:
        from rwhe.errors import InputError
        from rwhe.robot.chain import Chain

        try:
            nominal = Chain.from_dict(d["nominal"])
            params = np.array([p["value"] for p in d["parameters"]], dtype=float)
            free = np.array([not p.get("held", False) for p in d["parameters"]], dtype=bool)
            if params.shape != (nominal.n_params,):
                raise InputError(f"expected {nominal.n_params} parameters, got {params.size}", file=source,
                                 field="kinematics.parameters")
            sig = [p.get("sigma") for p in d["parameters"]]
            cxzp = d.get("covariance_xzp")
            cxzp = None if cxzp is None else np.asarray(cxzp["matrix"], dtype=float)
            k = int(free.sum())
            if cxzp is not None and cxzp.shape != (12 + k, 12 + k):
                raise InputError(f"must be {12 + k}x{12 + k}, got {cxzp.shape}", file=source,
                                 field="kinematics.covariance_xzp")
            if cxzp is not None:
                cov = cxzp[12:, 12:]
            elif all(s is not None for s, f in zip(sig, free) if f):
                cov = np.diag([float(s) ** 2 for s, f in zip(sig, free) if f])
            else:
                cov = None
            noise = d.get("joint_noise", {})
            tol = [p.get("tolerance") for p in d["parameters"]]
            tol = None if any(t is None for t in tol) else np.array(tol, dtype=float)
            return KinematicsResult(nominal, str(d.get("mode", "geometric")), params, free, cov,
                                    tuple((h["name"], h["reason"]) for h in d.get("held", [])),
                                    tuple(d.get("weak", [])), cxzp,
                                    math.radians(float(noise.get("revolute_deg", 0.01))),
                                    float(noise.get("prismatic_m", 1e-5)), tol)
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, InputError):
                raise
            raise InputError(f"malformed kinematics ({type(e).__name__}: {e})", file=source,
                             field="kinematics") from None


__all__ = ["KinematicsResult"]
