"""Split-half consistency: does each half of the workspace predict the other within its sigmas?

The covariance of a calibration holds only if the model holds, in particular
its model of the robot's errors. Errors that depend on where the robot is (its
kinematics) make what a calibration learned depend on which part of the
workspace the captures cover. This check solves the calibration twice, once
from each half of the captures split at the median tool position along a base
axis, and asks each half to predict the OTHER half's observations: the board
pose ``T_camera_board`` at each of the other half's robot readings, with its
covariance (X, Z, the robot-error field where the model has one, the robot
noise), against the observed board pose (PnP of the corners, or the given pose)
with its own covariance (:func:`rwhe.checks.split_prediction.cross_prediction`,
jointly over the captures: they share the errors of X, Z and the field).  The
prediction is what a user relies on; X and Z alone are not: with a field, the
part of the robot's error that is smooth over the workspace can sit in the field
or in X and Z, and the two halves may settle it differently and still predict
alike.  ``chi2`` is the sum of the two directions' joint chi-squares, with 6
degrees of freedom per predicted capture; a split beyond its 0.999/3 quantile
says the halves do not predict each other as their sigmas promise. An
interleaved split (even and odd captures) is the control: its halves cover the
same workspace, so it stays consistent where the spatial splits do not when the
model lacks a systematic error.

Results without a board pose (the motion-pair formulation) predict no
observation: for them the halves' X are compared, ``chi2 = d' (C1 + C2)^-1 d``
with ``d`` the 6-vector of their difference (own tangent of the first half's
estimate; held components left out).

``split_check(dataset, options)`` runs the four splits (``rwhe calibrate
--split-check``); each half is a full solve with the same options.  Several cameras
(``solve=solve_multi``): the same splits of the captures, and the halves' poses compared as
for the motion pairs, ``d`` over every camera's and board's pose of the joint solve (a rig has
no robot-error field, the case that makes the poses an unfit test; a free gauge's held pose is
left out as held components are).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rwhe.errors import RwheError
from rwhe.progress import track

QUANTILE_Z = 3.40          # upper normal quantile of p = 0.001 / 3 (three spatial splits)
MIN_HALF = 6               # captures per half


def chi2_threshold(dof: int, z: float = QUANTILE_Z) -> float:
    """Upper quantile of chi-square with ``dof`` degrees of freedom (Wilson-Hilferty; 36.1 against the
    exact 35.9 for 12 dof at p = 0.001/3)."""
    h = 2.0 / (9.0 * dof)
    return dof * (1.0 - h + z * math.sqrt(h)) ** 3


@dataclass(frozen=True, eq=False)
class SplitTest:
    """One split: its name, the sizes of its halves, chi-square and its limit.

    ``kind`` "prediction" (each half predicting the other's observations): ``components`` name the
    predicted captures, ``z`` their own NEES/dof.  ``kind`` "difference" (the halves' X, for motion
    pairs): ``components`` the free components of X, ``z`` the difference in combined sigmas."""

    name: str
    sizes: tuple[int, int]
    components: tuple[str, ...]
    z: np.ndarray
    chi2: float
    limit: float
    kind: str = "difference"
    dof: int = 0

    @property
    def consistent(self) -> bool:
        return self.chi2 <= self.limit

    def worst(self) -> tuple[str, float]:
        k = int(np.argmax(np.abs(self.z)))
        return self.components[k], float(self.z[k])

    def describe_worst(self) -> str:
        name, z = self.worst()
        if self.kind == "prediction":
            return f"capture {name} NEES/dof {z:.1f}"
        return f"{name} {z:+.1f} sigma"

    def to_dict(self) -> dict:
        d = {"split": self.name, "kind": self.kind, "sizes": list(self.sizes), "chi2": self.chi2,
             "limit": self.limit, "consistent": self.consistent}
        if self.kind == "prediction":
            return {**d, "dof": self.dof, "nees_dof": self.chi2 / self.dof,
                    "capture_nees_dof": dict(zip(self.components, map(float, self.z)))}
        return {**d, "difference_sigma": dict(zip(self.components, map(float, self.z)))}


@dataclass(frozen=True, eq=False)
class SplitReport:
    tests: tuple[SplitTest, ...]
    skipped: tuple[str, ...] = ()

    @property
    def spatial(self) -> tuple[SplitTest, ...]:
        return tuple(t for t in self.tests if t.name != "interleaved")

    def warning(self) -> str:
        """One sentence when a spatial split disagrees, else ""."""
        bad = [t for t in self.spatial if not t.consistent]
        if not bad:
            return ""
        parts = []
        for t in bad:
            parts.append(f"{t.name} (chi2 {t.chi2:.0f} against {t.limit:.0f}; {t.describe_worst()})")
        inter = next((t for t in self.tests if t.name == "interleaved"), None)
        control = "" if inter is None else (
            f"; the interleaved halves agree (chi2 {inter.chi2:.0f})" if inter.consistent else
            f"; the interleaved halves disagree too (chi2 {inter.chi2:.0f}): the noise model is too tight")
        what = (": each half predicts the other's board poses worse than its sigmas say"
                if bad[0].kind == "prediction" else "")
        return ("the halves of the workspace disagree beyond their sigmas when split at the median "
                + ", ".join(parts) + control + what + ": the result depends on where the robot was, so the "
                "reported covariance understates the uncertainty")

    def format(self) -> str:
        pred = any(t.kind == "prediction" for t in self.tests)
        what = ("each half predicting the other's board poses; chi2 of the errors" if pred
                else "chi2 of their difference")
        lines = [f"split check (two halves of the captures, each solved alone; {what}):",
                 f"  {'split':12s} {'halves':>9s} {'chi2':>8s} {'limit':>6s}  "
                 f"worst {'capture' if pred else 'component'}"]
        for t in self.tests:
            lines.append(f"  {t.name:12s} {t.sizes[0]:>4d}/{t.sizes[1]:<4d} {t.chi2:8.1f} {t.limit:6.1f}  "
                         f"{t.describe_worst()}{'' if t.consistent else '  DISAGREE'}")
        for s in self.skipped:
            lines.append(f"  skipped: {s}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"tests": [t.to_dict() for t in self.tests], "skipped": list(self.skipped)}


def halves(dataset) -> list[tuple[str, np.ndarray]]:
    """The four splits of :func:`split_check`: (name, mask of the first half), at the median tool position
    along base x, y, z (the lower half first), then the interleaved control (even captures)."""
    p = dataset.tool_poses[:, :3, 3]
    n = len(p)
    out = []
    for k, axis in enumerate("xyz"):
        order = np.argsort(p[:, k], kind="stable")
        mask = np.zeros(n, bool)
        mask[order[: n // 2]] = True
        out.append((f"base {axis}", mask))
    out.append(("interleaved", np.arange(n) % 2 == 0))
    return out


def split_check(dataset, options=None, *, solve=None) -> SplitReport:
    """Solve each half of the four splits with ``options`` and test their agreement (see the module).

    ``solve(dataset, options=...)``: the solver of each half (default :func:`rwhe.estimation.batch.solve`;
    several cameras: :func:`rwhe.estimation.multi.solve_multi`, whose result holds every camera's and
    board's pose, so ``d`` has 6 per pose; the poses a free gauge holds (``result.held``) are left out
    as held components are)."""
    from rwhe.estimation.batch import SolveOptions
    from rwhe.poses import se3_log
    from rwhe.setups import invert

    if solve is None:
        from rwhe.estimation.batch import solve
    options = options or SolveOptions()
    if options.outliers != "drop":
        options = replace(options, outliers=None)
    tests, skipped = [], []
    if len(dataset.captures) < 2 * MIN_HALF:
        return SplitReport((), (f"{len(dataset.captures)} captures: a split needs {MIN_HALF} per half",))
    splits = list(halves(dataset))
    for name, mask in track(splits, len(splits), "split check (halves)"):
        results = []
        for m in (mask, ~mask):
            sub = dataset.replace(captures=tuple(c for c, keep in zip(dataset.captures, m) if keep))
            try:
                r = solve(sub, options=options)
            except RwheError as e:
                r = None
                skipped.append(f"{name}: a half cannot be solved ({e})")
            if r is not None and (r.covariance is None or r.degenerate):
                skipped.append(f"{name}: a half leaves components undetermined")
                r = None
            if r is None:
                break
            results.append(r)
        if len(results) < 2:
            continue
        a, b = results
        size = (int(mask.sum()), int((~mask).sum()))
        if len(a.covariance_order) == 2 and hasattr(a, "Z"):     # board poses: each half predicts the other's
            test = _prediction_test(name, size, a, b, dataset, mask)
            if test is None:
                skipped.append(f"{name}: a half predicts none of the other's captures")
            else:
                tests.append(test)
            continue
        order = a.covariance_order            # (X,) for the motion-pair formulation; every pose of a rig
        d = np.concatenate([se3_log(invert(a.poses[k]) @ b.poses[k]) for k in order])
        C = a.covariance + b.covariance
        names = [f"{pose}.{c}" for pose in order for c in ("rx", "ry", "rz", "tx", "ty", "tz")]
        held = set(a.fixed) | set(b.fixed) | {f"{p}.{c}" for r in (a, b) for p in getattr(r, "held", ())
                                               for c in ("rx", "ry", "rz", "tx", "ty", "tz")}
        free = [k for k, nm in enumerate(names) if nm not in held]
        d, C = d[free], C[np.ix_(free, free)]
        chi2 = float(d @ np.linalg.solve(C, d))
        tests.append(SplitTest(name, size, tuple(names[k] for k in free),
                               d / np.sqrt(np.diag(C)), chi2, chi2_threshold(len(free))))
    return SplitReport(tuple(tests), tuple(skipped))


def _prediction_test(name: str, size: tuple[int, int], a, b, dataset, mask: np.ndarray) -> SplitTest | None:
    """The split ``name`` as each half (results ``a`` on ``mask``, ``b`` on the rest) predicting the other."""
    from rwhe.checks.split_prediction import cross_prediction

    ab = cross_prediction(a, dataset, np.flatnonzero(~mask))
    ba = cross_prediction(b, dataset, np.flatnonzero(mask))
    if ab is None or ba is None:
        return None
    dof = ab.dof + ba.dof
    return SplitTest(name, size, ab.names + ba.names, np.concatenate([ab.nees_dof, ba.nees_dof]),
                     ab.chi2 + ba.chi2, chi2_threshold(dof), kind="prediction", dof=dof)
