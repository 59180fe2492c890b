"""Held-out prediction from joint readings alone, with and without kinematic calibration (issue 15).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/kinematic_holdout.py [--sets fr3 positioner] [--out X.jsonl]

The two public sets with joint angles (``../shared/datasets``): franka_fr3_philnad (FR3 eye-in-hand, 114
captures, board poses from the camera) and positioner_industrial_calibration (two-axis positioner, static
sensor, 205 captures, target poses).  Per set, random and spatially blocked 5-fold held-out
(:func:`rwhe.estimation.validation.cross_validate`, seed 0): each held-out capture's ``T_camera_board`` is
predicted from its joint readings alone by a solve on the other folds, and compared with the camera's
board pose: RMS over the board's origin of the 3D distance (mm), the rotation angle (deg) and the mean
NEES/dof of the error against the predicted covariance plus the observation's.

Models: the nominal chain (the tool poses are its forward kinematics: today's default solve), the same
with ``estimate_noise``, the best in hindsight of OpenCV's five closed forms (rwhe's linear method), and
``calibrate_kinematics`` ``offsets`` / ``geometric`` without and with ``estimate_noise``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from rwhe import SolveOptions, solve
from rwhe.estimation.validation import cross_validate

ROOT = Path(__file__).resolve().parents[1]
CLOSED_FORMS = ("tsai", "park", "horaud", "andreff", "daniilidis")
SETS = {"fr3": ("franka_fr3_philnad", "load_franka_fr3"),
        "positioner": ("positioner_industrial_calibration", "load_positioner")}


def models():
    out = [("nominal (today's default)", SolveOptions()),
           ("nominal, estimate_noise", SolveOptions(estimate_noise=True))]
    out += [(f"opencv {m}", SolveOptions(method="linear", init=m, outliers=None, covariance=False))
            for m in CLOSED_FORMS]
    for mode in ("offsets", "geometric"):
        out += [(f"kinematics {mode}", SolveOptions(calibrate_kinematics=mode)),
                (f"kinematics {mode}, estimate_noise", SolveOptions(calibrate_kinematics=mode, estimate_noise=True))]
    return out


def load(name: str, shared: Path):
    from rwhe.datasets import public_more

    folder, fn = SETS[name]
    return getattr(public_more, fn)(shared / folder)


def run(name: str, shared: Path) -> dict:
    ds = load(name, shared)
    t0 = time.perf_counter()
    rows, notes = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, opt in models():
            t = time.perf_counter()
            try:
                full = solve(ds, options=opt)
            except Exception as e:           # noqa: BLE001  a model that fails is a row that says so
                rows[label] = {"error": str(e)}
                continue
            solve_s = time.perf_counter() - t
            k = getattr(full, "kinematics", None)
            if k is not None:
                notes[label] = {"free": int(np.sum(k.free)), "held": len(k.held), "weak": len(k.weak)}
            rows[label] = {"solve_s": solve_s}
            for kind in ("random", "blocked"):
                cv = cross_validate(ds, opt, 5, kind)
                rows[label][kind] = {"mm": cv.rms_mm, "deg": cv.rms_deg, "nees": cv.mean_nees_dof,
                                     "failed": len(cv.failed)}
    for kind in ("random", "blocked"):
        ok = [m for m in CLOSED_FORMS if kind in rows.get(f"opencv {m}", {})]
        if ok:
            best = min(ok, key=lambda m: rows[f"opencv {m}"][kind]["mm"])
            rows.setdefault("opencv best in hindsight", {})[kind] = dict(rows[f"opencv {best}"][kind], method=best)
    return {"set": name, "n": len(ds), "seconds": time.perf_counter() - t0, "rows": rows, "kinematics": notes}


def table(r: dict) -> str:
    lines = [f"**{r['set']}** ({r['n']} captures, {r['seconds']:.0f} s)", "",
             "| model | random mm | random deg | random NEES/dof | blocked mm | blocked deg | blocked NEES/dof "
             "| solve s | free / held / weak |", "|---|---|---|---|---|---|---|---|---|"]
    for label, row in r["rows"].items():
        if label.startswith("opencv ") and label != "opencv best in hindsight":
            continue
        if "error" in row:
            lines.append(f"| {label} | failed: {row['error'][:80]} |||||||")
            continue
        cells = []
        for kind in ("random", "blocked"):
            s = row[kind]
            cells += [f"{s['mm']:.3f}", f"{s['deg']:.3f}", "-" if label.startswith("opencv") else f"{s['nees']:.2f}"]
        name = label
        if label == "opencv best in hindsight":
            name += f" ({row['random']['method']} / {row['blocked']['method']})"
        k = r["kinematics"].get(label)
        kin = f"{k['free']} / {k['held']} / {k['weak']}" if k else ""
        solve_s = f"{row['solve_s']:.2f}" if "solve_s" in row else ""
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {solve_s} | {kin} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "datasets")
    ap.add_argument("--out", type=Path, help="append one JSON line per set")
    args = ap.parse_args()
    for name in args.sets:
        r = run(name, args.shared)
        print(table(r), flush=True)
        print()
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    sys.exit(main())
