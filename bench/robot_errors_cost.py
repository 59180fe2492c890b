"""What the correlated robot-error model costs beside today's independent solve (issue 14: "a 30 x 88
correlated solve within 3x of today's independent solve").

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors_cost.py [--repeats 7]

The data of bench/speed.py: ``simulate("eye_in_hand", n_captures=30, seed=3)`` (30 captures, 2,627
corners, about 88 a capture).  ``solve(ds, robot_errors=...)`` with "independent", "correlated" and
"auto", each repeated ``--repeats`` times interleaved (one of each per round, so a change of the
machine's load hits all three alike) after one warm-up round; the medians of the wall-clock and of the
process CPU time (``time.process_time``: on a machine shared with other jobs it counts this process's
work only), and their ratios to the independent solve, which are the figures.  ``auto`` picks the
independent model on these data (independent robot noise), so its extra cost is the evidence grid
and the blocked check alone.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

from rwhe import solve
from rwhe.datasets.synthetic import simulate

MODELS = ("independent", "correlated", "auto")


def measure(repeats: int) -> dict:
    ds = simulate("eye_in_hand", n_captures=30, seed=3)[0]
    wall = {m: [] for m in MODELS}
    cpu = {m: [] for m in MODELS}
    picked = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for m in MODELS:
            solve(ds, robot_errors=m)                   # warm-up: imports, first-call costs
        for _ in range(repeats):
            for m in MODELS:
                t0, c0 = time.perf_counter(), time.process_time()
                res = solve(ds, robot_errors=m)
                wall[m].append(time.perf_counter() - t0)
                cpu[m].append(time.process_time() - c0)
                picked[m] = res.extra.get("robot_errors", {}).get("model", "independent")
    corners = sum(len(c.corners.ids) for c in ds.captures)
    return {"captures": len(ds), "corners": corners, "picked": picked,
            "wall": {m: statistics.median(v) for m, v in wall.items()},
            "cpu": {m: statistics.median(v) for m, v in cpu.items()}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--basis", choices=("exact", "rff"), default=None, help="the field's basis (default rwhe's)")
    ap.add_argument("--selection", choices=("evidence", "cv", "tiebreak"), default=None,
                    help="how the field's hyperparameters are chosen (rwhe.estimation.robot_field.SELECTION)")
    args = ap.parse_args()
    from rwhe.estimation import field_basis, robot_field
    field_basis.BASIS = args.basis or field_basis.BASIS
    robot_field.SELECTION = args.selection or robot_field.SELECTION
    r = measure(args.repeats)
    print(f"{r['captures']} captures, {r['corners']} corners, field basis {field_basis.BASIS}, selection "
          f"{robot_field.SELECTION}; medians of the interleaved repeats")
    print("| model | model used | wall (s) | wall / independent | CPU (s) | CPU / independent |")
    print("|---|---|---|---|---|---|")
    for m in MODELS:
        print(f"| {m} | {r['picked'][m]} | {r['wall'][m]:.3f} | {r['wall'][m] / r['wall']['independent']:.2f}x | "
              f"{r['cpu'][m]:.3f} | {r['cpu'][m] / r['cpu']['independent']:.2f}x |")


if __name__ == "__main__":
    main()
