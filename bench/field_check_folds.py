"""Per outer fold: the final training solve's evidence and blocked check, beside the held-out RMS (issue 14).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/field_check_folds.py --sets calib_b --kinds blocked

For each outer fold (5-fold, seed 0, the folds of bench/robot_errors.py) the held-out RMS of
``robot_errors="independent"`` and ``"auto"`` (px for corner sets, mm at the board for pose-only sets),
and of auto's last training solve (after its outlier test): the captures it had (``n``), the log Bayes
factor, the blocked check's paired ``t`` and RMS ``ratio`` (rwhe.estimation.field_check), and for the best
field model its amplitude ``a``, noise scale ``s``, length ``l`` (workspace radii), the effective number
of field parameters ``p_eff = 6M - tr(C_V) / a^2`` (``C_V`` the weights' posterior covariance given all
training captures) and ``remaining``: the mean, over the check's held-out captures, of the field's
posterior variance there over its prior variance (1: the other folds say nothing about the field there).
Which of these, if any, tells the folds where the field loses from those where it wins?
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rwhe import SolveOptions, solve
from rwhe.estimation import field_check, robot_field
from rwhe.estimation.folds import make_folds
from rwhe.estimation.validation import held_out_errors

ROOT = Path(__file__).resolve().parents[1]


def posterior_weights_cov(lin, train, c, phi) -> np.ndarray:
    red = field_check.reduced_system(lin, train, c.scale, c.board, phi, c.amplitude)
    return np.linalg.inv(red[0])[lin.p:, lin.p:]


def field_statistics(lin, B, c, phi) -> dict:
    m6 = 6 * phi.shape[1]
    p_eff = m6 - np.trace(posterior_weights_cov(lin, np.arange(lin.n), c, phi)) / c.amplitude ** 2
    rem = []
    for test in make_folds(B, field_check.CHECK_FOLDS, "blocked"):
        C = posterior_weights_cov(lin, np.setdiff1d(np.arange(lin.n), test), c, phi)
        for i in test:
            P = np.kron(phi[i][None, :], np.eye(6))
            rem.append(np.trace(P @ C @ P.T) / (6 * c.amplitude ** 2 * float(phi[i] @ phi[i])))
    return {"p_eff": float(p_eff), "remaining": float(np.mean(rem))}


records: list = []


def _record():
    import gtsam

    inner = robot_field.add_robot_error_model

    def wrapped(graph, values, pb, noise, sigmas):
        out = inner(graph, values, pb, noise, sigmas)
        n = len(pb.dataset.captures)
        d = {"n": n, "model": out.model, "log_bf": out.best_field.log_evidence - out.best_independent.log_evidence}
        if out.check is not None and not pb.options.refine_intrinsics:
            c, B = out.best_field, pb.dataset.tool_poses
            ws = robot_field.workspace(B)
            phi = robot_field.make_basis(B, c.length * ws[2], c.lever * ws[2] / ws[3], ws=ws).features(B)
            lin = robot_field.linearise(graph, values, n, [gtsam.symbol("x", 0), gtsam.symbol("z", 0)], [6, 6])
            d.update(t=out.check.t, ratio=out.check.ratio, a=c.amplitude, s=c.scale, l=c.length,
                     **field_statistics(lin, B, c, phi))
        records.append(d)
        return out
    robot_field.add_robot_error_model = wrapped


def rms(rows) -> float:
    if rows[0].reprojection_rms_px is not None:
        return math.sqrt(sum(r.reprojection_rms_px ** 2 * r.n_corners for r in rows) / sum(r.n_corners for r in rows))
    return math.sqrt(float(np.mean([r.board_error_mm ** 2 for r in rows])))


def main():
    from holdout import cases, load

    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "datasets"))
    ap.add_argument("--sets", nargs="*", default=[])
    ap.add_argument("--kinds", nargs="*", default=["random", "blocked"])
    args = ap.parse_args()
    _record()
    shared = Path(args.shared)
    print("| dataset | folds | fold | independent | auto | n | model | log BF | t | ratio | a | s | l | p_eff "
          "| remaining |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, name, kw in cases(shared):
        if not any(w in label for w in args.sets):
            continue
        ds = load(shared, name, kw)
        for kind in args.kinds:
            for f, test in enumerate(make_folds(ds.tool_poses, 5, kind, 0)):
                held = set(test.tolist())
                train = ds.replace(captures=tuple(c for i, c in enumerate(ds.captures) if i not in held))
                fig = {}
                for model in ("independent", "auto"):
                    records.clear()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        fig[model] = rms(held_out_errors(solve(train, options=SolveOptions(robot_errors=model)), ds,
                                                         test, f))
                d = records[-1] if records else {}
                cell = lambda k, d=d: "–" if k not in d else (f"{d[k]:.3g}" if isinstance(d[k], float) else str(d[k]))
                print(f"| {label} | {kind} | {f} | {fig['independent']:.3g} | {fig['auto']:.3g} | "
                      + " | ".join(cell(k) for k in ("n", "model", "log_bf", "t", "ratio", "a", "s", "l", "p_eff",
                                                      "remaining")) + " |", flush=True)


if __name__ == "__main__":
    main()
