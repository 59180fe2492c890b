"""Per half of the split check: the robot-error model each half chose and how it predicts the other half.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/split_halves.py kuka_1 [--model auto] [--basis rff --features 40]
        [--selection evidence|cv|tiebreak [--scores]]

For the base x and base y splits of a public set (label substring of bench/holdout.py's cases), each half
solved with ``robot_errors=MODEL`` (outlier test off, as the split check solves its halves): the model it
took, its hyperparameters (independent noise scale, field amplitude, length, on the given sigmas and the
workspace radius), the robot sigmas it predicts with (on the given ones), and the joint NEES/dof of its
predictions of the other half ("other") and of its own captures ("own";
rwhe.checks.split_prediction.cross_prediction).  ``--basis``: the field's basis (rwhe.estimation.field_basis;
rwhe's default: exact); ``--features``: the "rff" basis's random features (a patched default of
rwhe.estimation.field_basis.make_basis; 40 in rwhe); ``--selection``: how the field's hyperparameters are chosen
(rwhe.estimation.robot_field.SELECTION; rwhe's default: the evidence's mode).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rwhe import SolveOptions, solve  # noqa: E402
from rwhe.checks.consistency import halves  # noqa: E402
from rwhe.checks.split_prediction import cross_prediction  # noqa: E402
from rwhe.estimation import field_basis  # noqa: E402
from rwhe.estimation.validation import robot_sigmas  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("scale", "amplitude", "length_radius", "lever", "board_scale", "pixel_px_pnp")


def _print_scores():
    """Wrap rwhe.estimation.field_select.cv_log_density (what select() calls) to print, per independent-noise
    scale, its best CV score and that model's evidence, both relative to the best (log-units)."""
    from rwhe.estimation import field_select
    inner = field_select.cv_log_density

    def wrapped(lin, tool_poses, choices, features, k=5):
        cv = inner(lin, tool_poses, choices, features, k)
        if cv is None:
            return cv
        best = {}
        for c, v in zip(choices, cv):
            if c.scale not in best or v > best[c.scale][0]:
                best[c.scale] = (v, c)
        top, mode = max(cv), max(c.log_evidence for c in choices)
        print("    scale: CV - best, evidence - mode (amplitude, length) of its best CV model: " + "; ".join(
            f"{sc:g}: {v - top:.1f}, {c.log_evidence - mode:.1f} ({c.amplitude:g}, {c.length:g})"
            for sc, (v, c) in sorted(best.items())))
        return cv
    field_select.cv_log_density = wrapped


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("set", help="label substring of bench/holdout.py's cases")
    ap.add_argument("--model", default="auto", choices=("auto", "correlated", "independent"))
    ap.add_argument("--basis", choices=("exact", "rff"), default=field_basis.BASIS)
    ap.add_argument("--features", type=int, default=field_basis.FEATURES)
    ap.add_argument("--selection", choices=("evidence", "cv", "tiebreak"), default=None,
                    help="how the field's hyperparameters are chosen (rwhe.estimation.robot_field.SELECTION)")
    ap.add_argument("--scores", action="store_true", help="with --selection cv|tiebreak: per half, the best CV score "
                    "and evidence of each independent-noise scale among the models the selection scored")
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "datasets"))
    args = ap.parse_args()
    field_basis.BASIS = args.basis
    from rwhe.estimation import robot_field
    robot_field.SELECTION = args.selection or robot_field.SELECTION
    if args.scores:
        _print_scores()
    field_basis.make_basis.__defaults__ = (args.features,) + field_basis.make_basis.__defaults__[1:]
    from holdout import cases, load
    shared = Path(args.shared)
    label, name, kw = next(c for c in cases(shared) if args.set in c[0])
    ds = load(shared, name, kw)
    print(f"{label}: {len(ds)} captures, robot_errors={args.model}, basis {args.basis}"
          + (f", {args.features} features" if args.basis == "rff" else ""))
    for split, mask in halves(ds)[:2]:
        for half, m in (("lower", mask), ("upper", ~mask)):
            sub = ds.replace(captures=tuple(c for c, keep in zip(ds.captures, m) if keep))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = solve(sub, options=SolveOptions(robot_errors=args.model, outliers=None))
            rec = r.extra.get("robot_errors", {})
            other = cross_prediction(r, ds, np.flatnonzero(~m))
            own = cross_prediction(r, ds, np.flatnonzero(m))
            hyper = ", ".join(f"{k} {rec[k]:.3g}" for k in KEYS if rec.get(k) is not None)
            sig = robot_sigmas(r) / ds.noise.robot_sigmas()
            print(f"  {split} {half}: {rec.get('model', 'independent')} ({hyper}); robot sigmas x{sig[3]:.2f}; "
                  f"NEES/dof other {other.chi2 / other.dof:.2f}, own {own.chi2 / own.dof:.2f}", flush=True)


if __name__ == "__main__":
    main()
