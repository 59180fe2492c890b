"""Outlier captures: 10 % of the robot readings grossly wrong (5-10 deg, 2-5 cm).

    python bench/outliers.py [--trials 50] [--workers 2] [--no-write]

Per trial (seed = trial index), eye-in-hand and eye-to-hand, 20 captures,
robot noise 0.05 deg / 0.2 mm, corners 0.3 px: ``rwhe.solve(ds,
outliers="drop")``. Counts the trials where the flagged set equals the
injected set, and compares the RMS error of the final estimate (on the
kept captures) with the Cramer-Rao bound of the same data without the
outliers (bench/crb.py on the clean captures). A second regime: the robot
really errs 0.25 deg / 1 mm, the dataset's prior says 0.05 deg / 0.2 mm (5x too
tight), solved with ``estimate_noise=True`` (the bound uses the true noise).
Writes the section "Outliers (issue 3)" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crb  # noqa: E402
from benchdoc import write_section  # noqa: E402

from rwhe import Noise, solve  # noqa: E402
from rwhe.datasets.synthetic import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOISE = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
TRUE_LOOSE = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
REGIMES = ("prior right", "prior 5x too tight, noise estimated")


def trial(args):
    setup, seed, regime = args
    if regime == REGIMES[0]:
        ds, truth = simulate(setup, n_captures=20, seed=seed, noise=NOISE, outlier_fraction=0.1)
        res = solve(ds, outliers="drop")
    else:
        ds, truth = simulate(setup, n_captures=20, seed=seed, noise=TRUE_LOOSE, outlier_fraction=0.1)
        res = solve(ds.replace(noise=NOISE), outliers="drop", estimate_noise=True)
    flagged = {n for n, _ in res.outliers}
    injected = {ds.captures[i].name for i in truth.outliers}
    keep = [i for i in range(len(ds)) if i not in truth.outliers]
    clean = ds.replace(captures=tuple(ds.captures[i] for i in keep))
    clean_truth = type(truth)(X=truth.X, Z=truth.Z, tool_poses=truth.tool_poses[keep], camera=truth.camera)
    bound = crb.fisher_crb(clean, clean_truth)
    e = crb.estimation_error(truth.X, truth.Z, res.X, res.Z)
    return (setup, regime), flagged == injected, e, np.diag(bound)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    cases = [(s, g) for g in REGIMES for s in ("eye_in_hand", "eye_to_hand")]
    tasks = [(s, k, g) for s, g in cases for k in range(args.trials)]
    with get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(trial, tasks)
    lines = ["| regime | setup | exact flagged set | X rot RMS / CRB | X trans RMS / CRB | Z rot RMS / CRB | "
             "Z trans RMS / CRB |", "|---|---|---|---|---|---|---|"]
    ok = True
    for setup, regime in cases:
        rs = [r for r in rows if r[0] == (setup, regime)]
        exact = sum(r[1] for r in rs) / len(rs)
        E = np.array([r[2] for r in rs])
        Bd = np.array([r[3] for r in rs])
        ratios = []
        for o in (0, 3, 6, 9):
            rms = np.sqrt(np.mean(np.sum(E[:, o:o + 3] ** 2, axis=1)))
            bound = np.sqrt(np.mean(np.sum(Bd[:, o:o + 3], axis=1)))
            ratios.append(rms / bound)
        ok &= exact >= 0.95 and max(ratios) <= 1.5
        lines.append(f"| {regime} | {setup} | {exact * 100:.0f} % of {len(rs)} | " + " | ".join(f"{r:.3f}" for r in ratios) + " |")
    table = "\n".join(lines)
    print(table)
    print("PASS" if ok else "FAIL", "(>= 95 % exact, <= 1.5x the clean-data bound)")
    if not args.no_write:
        head = "## Outliers (issue 3)"
        write_section(head, f"{head}\n\nProduced by `python bench/outliers.py --trials {args.trials}`: 20 captures, "
                      "robot noise 0.05 deg / 0.2 mm, corners 0.3 px, 10 % of the captures with gross robot errors "
                      "(5-10 deg, 2-5 cm); `rwhe.solve(ds, outliers=\"drop\")`. \"exact\": the flagged set equals "
                      "the injected one; the ratios compare the RMS error of the final estimate with the "
                      "Cramer-Rao bound of the same data without the outliers. Second regime: the robot errs 0.25 deg / "
                      "1 mm, the prior says 0.05 deg / 0.2 mm, `solve(ds, outliers=\"drop\", estimate_noise=True)` "
                      "(the bound with the true noise).\n\n" + table + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
