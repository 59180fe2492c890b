"""Held-out prediction from joint readings alone, with and without kinematic calibration (issue 15).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/kinematic_holdout.py [--sets fr3 positioner ur5e] [--out X.jsonl]
        [--kinematic-tolerance 1mm,0.1deg,1deg] [--only-kinematics] [--modes geometric]
        [--auto] [--split-check] [--split-models LABEL ...] [--split-only]

The two public sets with joint angles (``../shared/datasets``): franka_fr3_philnad (FR3 eye-in-hand, 114
captures, board poses from the camera) and positioner_industrial_calibration (two-axis positioner, static
sensor, 205 captures, target poses).  Per set, random and spatially blocked 5-fold held-out
(:func:`rwhe.estimation.validation.cross_validate`, seed 0): each held-out capture's ``T_camera_board`` is
predicted from its joint readings alone by a solve on the other folds, and compared with the camera's
board pose: RMS over the board's origin of the 3D distance (mm), the rotation angle (deg) and the mean
NEES/dof of the error against the predicted covariance plus the observation's: over every capture, and
over the inliers (the captures the model's own solve on all captures does not name outliers, as
``rwhe calibrate``'s cross-validation scores them: no model predicts a gross error).

``ur5e`` / ``ur5e-seed1``: issue 14's synthetic robot (``bench/robot_errors.py``'s ``ur5e_dataset``: a UR5e
whose DH a, d are off by +-0.5 mm and alpha, theta by +-0.05 deg, 29 / 26 eye-in-hand views) with its
joint readings (0.005 deg of noise) and the nominal chain; corners, so px too.  ``--split-check``: the
spatial split check (``rwhe.checks.consistency.split_check``) of the nominal and the geometric model.

Models: the nominal chain (the tool poses are its forward kinematics: today's default solve), the same
with ``estimate_noise``, the best in hindsight of OpenCV's five closed forms (rwhe's linear method), and
``calibrate_kinematics`` ``offsets`` / ``geometric`` without and with ``estimate_noise``.  ``--auto``: also
``robot_errors="auto"`` (the field over the tool pose) on the nominal chain and on each kinematic mode, each
without and with ``estimate_noise`` (a combination rwhe refuses is a row that says so).  ``--split-models``:
the models whose split check ``--split-check`` runs (default the nominal and the geometric);
``--split-only``: the split check alone, without the held-out folds.  ``--auto-after-kinematics``: auto's
choice (evidence, blocked check) on the tool poses the geometric calibration of all captures gives (the
calibrated chain's forward kinematics of the readings): does a field remain once the kinematics are fitted?
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rwhe import SolveOptions, solve
from rwhe.estimation.validation import cross_validate

ROOT = Path(__file__).resolve().parents[1]
CLOSED_FORMS = ("tsai", "park", "horaud", "andreff", "daniilidis")
SETS = {"fr3": ("franka_fr3_philnad", "load_franka_fr3"),
        "positioner": ("positioner_industrial_calibration", "load_positioner"),
        # issue 14's synthetic robot (bench/robot_errors.py's ur5e_dataset, seeds 0 and 1) with its joints
        "ur5e": (None, 0), "ur5e-seed1": (None, 1)}


def models(tolerance=None, only_kinematics=False, modes=("offsets", "geometric"), auto=False):
    out = []
    if not only_kinematics:
        out += [("nominal (today's default)", SolveOptions()),
                ("nominal, estimate_noise", SolveOptions(estimate_noise=True))]
        if auto:
            out += [("nominal, auto", SolveOptions(robot_errors="auto")),
                    ("nominal, auto, estimate_noise", SolveOptions(robot_errors="auto", estimate_noise=True))]
        out += [(f"opencv {m}", SolveOptions(method="linear", init=m, outliers=None, covariance=False))
                for m in CLOSED_FORMS]
    for mode in modes:
        kw = dict(calibrate_kinematics=mode, kinematic_tolerance=tolerance)
        out += [(f"kinematics {mode}", SolveOptions(**kw)),
                (f"kinematics {mode}, estimate_noise", SolveOptions(**kw, estimate_noise=True))]
        if auto:
            out += [(f"kinematics {mode}, auto", SolveOptions(**kw, robot_errors="auto")),
                    (f"kinematics {mode}, auto, estimate_noise",
                     SolveOptions(**kw, robot_errors="auto", estimate_noise=True))]
    return out


#: the models ``--split-check`` runs unless ``--split-models`` names others
SPLIT_DEFAULT = ("nominal (today's default)", "kinematics geometric")


def auto_after_kinematics(ds, tolerance=None) -> dict:
    """Auto's choice on the tool poses of the geometric calibration of all of ``ds`` (the calibrated
    chain's forward kinematics of each reading), the readings' noise as the robot noise: the model
    record (evidence of field and independent, the blocked predictive check), or the error."""
    from dataclasses import replace

    full = solve(ds, options=SolveOptions(calibrate_kinematics="geometric", kinematic_tolerance=tolerance))
    k = full.kinematics
    Q = np.stack([c.joints for c in ds.captures])
    F = k.nominal.forward(Q, k.params)
    caps = tuple(replace(c, tool_pose=T, joints=None) for c, T in zip(ds.captures, F))
    cal = ds.replace(captures=caps, kinematics=None)
    try:
        rec = solve(cal, robot_errors="auto").extra.get("robot_errors", {})
    except Exception as e:            # noqa: BLE001  a solve that fails is an answer that says so
        return {"error": str(e)}
    nom = solve(ds, robot_errors="auto").extra.get("robot_errors", {})
    keep = lambda r: {key: r.get(key) for key in ("model", "log_evidence_field", "log_evidence_independent",
                                                   "predictive_check", "reason") if key in r}
    return {"calibrated chain": keep(rec), "nominal chain": keep(nom)}


def load(name: str, shared: Path):
    from rwhe.datasets import public_more

    folder, fn = SETS[name]
    if folder is None:
        from robot_errors import ur5e_dataset

        return ur5e_dataset(fn, joints=True)[0]
    return getattr(public_more, fn)(shared / folder)


def run(name: str, shared: Path, tolerance=None, only_kinematics=False, modes=("offsets", "geometric"),
        split: bool = False, auto: bool = False, split_models=SPLIT_DEFAULT, split_only: bool = False,
        after: bool = False) -> dict:
    ds = load(name, shared)
    t0 = time.perf_counter()
    rows, notes = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, opt in models(tolerance, only_kinematics, modes, auto) if not split_only else ():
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
            outliers = {o.name for o in getattr(full, "outliers", ()) or ()}
            rows[label] = {"solve_s": solve_s, "outliers": sorted(outliers)}
            for kind in ("random", "blocked"):
                cv = cross_validate(ds, opt, 5, kind)
                inl = [r.nees_dof for r in cv.rows if r.name not in outliers and np.isfinite(r.nees_dof)]
                rows[label][kind] = {"mm": cv.rms_mm, "deg": cv.rms_deg, "px": cv.rms_px, "nees": cv.mean_nees_dof,
                                     "nees_inliers": float(np.mean(inl)) if inl else float("nan"),
                                     "failed": len(cv.failed)}
    for kind in ("random", "blocked"):
        ok = [m for m in CLOSED_FORMS if kind in rows.get(f"opencv {m}", {})]
        if ok:
            best = min(ok, key=lambda m: rows[f"opencv {m}"][kind]["mm"])
            rows.setdefault("opencv best in hindsight", {})[kind] = dict(rows[f"opencv {best}"][kind], method=best)
    out = {"set": name, "n": len(ds), "seconds": time.perf_counter() - t0, "rows": rows, "kinematics": notes}
    if split or split_only:
        from robot_errors import split_passes

        out["split"] = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for label, opt in models(tolerance, False, ("offsets", "geometric"), True):
                if label not in split_models:
                    continue
                t = time.perf_counter()
                try:
                    sp = split_passes(ds, opt)
                except Exception as e:         # noqa: BLE001  a refused combination is a row that says so
                    sp = {"error": str(e)}
                if not sp.get("splits", True) and sp["skipped"] and all("cannot be solved" in x for x in sp["skipped"]):
                    sp["error"] = sp["skipped"][0].split("cannot be solved (", 1)[-1].rstrip(")")
                out["split"][label] = sp
                out["split"][label]["seconds"] = time.perf_counter() - t
    if after:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out["auto_after_kinematics"] = auto_after_kinematics(ds, tolerance)
    out["seconds"] = time.perf_counter() - t0
    return out


def split_table(results: list[dict]) -> str:
    """One row per set and model: each spatial split's chi2 / limit (NEES/dof), the control, pass or not
    (bench/robot_errors.py's table), then the models rwhe refused."""
    from robot_errors import split_table as rows

    out = [rows([{"label": r["set"], "n": r["n"],
                  "split": {k: v for k, v in r.get("split", {}).items() if "error" not in v}} for r in results])]
    out += [f"| {r['set']} ({r['n']}) | {label} | refused: {sp['error'][:90]} ||||  |"
            for r in results for label, sp in r.get("split", {}).items() if "error" in sp]
    return "\n".join(out)


def table(r: dict) -> str:
    lines = [f"**{r['set']}** ({r['n']} captures, {r['seconds']:.0f} s)", "",
             "| model | random mm | random deg | random NEES/dof (inliers) | blocked mm | blocked deg "
             "| blocked NEES/dof (inliers) | solve s | outliers | free / held / weak |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, row in r["rows"].items():
        if label.startswith("opencv ") and label != "opencv best in hindsight":
            continue
        if "error" in row:
            lines.append(f"| {label} | refused: {row['error'][:90]} |||||||||")
            continue
        cells = []
        for kind in ("random", "blocked"):
            s = row[kind]
            nees = "-" if label.startswith("opencv") else f"{s['nees']:.2f} ({s['nees_inliers']:.2f})"
            mm = f"{s['mm']:.3f}" if s.get("px") is None else f"{s['mm']:.3f} ({s['px']:.2f} px)"
            cells += [mm, f"{s['deg']:.3f}", nees]
        name = label
        if label == "opencv best in hindsight":
            name += f" ({row['random']['method']} / {row['blocked']['method']})"
        k = r["kinematics"].get(label)
        kin = f"{k['free']} / {k['held']} / {k['weak']}" if k else ""
        solve_s = f"{row['solve_s']:.2f}" if "solve_s" in row else ""
        n_out = str(len(row["outliers"])) if "outliers" in row else ""
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {solve_s} | {n_out} | {kin} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="+", default=["fr3", "positioner"], choices=list(SETS))
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "datasets")
    ap.add_argument("--out", type=Path, help="append one JSON line per set")
    ap.add_argument("--kinematic-tolerance", help="SolveOptions.kinematic_tolerance of the kinematic models")
    ap.add_argument("--only-kinematics", action="store_true", help="the kinematic models only")
    ap.add_argument("--modes", nargs="+", default=["offsets", "geometric"], choices=["offsets", "geometric"],
                    help="the calibrate_kinematics modes of the kinematic models")
    ap.add_argument("--split-check", action="store_true", help="the split check of --split-models")
    ap.add_argument("--split-models", nargs="+", default=list(SPLIT_DEFAULT),
                    help="labels of the models whose split check runs (as in the tables; default: %(default)s)")
    ap.add_argument("--split-only", action="store_true", help="the split check alone (no held-out folds)")
    ap.add_argument("--auto", action="store_true", help="the robot_errors='auto' rows too")
    ap.add_argument("--auto-after-kinematics", action="store_true",
                    help="auto's choice on the tool poses of the geometric calibration of all captures")
    ap.add_argument("--split-summary", nargs="*", default=None, help="print the split table of these JSON lines")
    args = ap.parse_args()
    if args.split_summary:
        print(split_table([json.loads(x) for f in args.split_summary for x in Path(f).read_text().splitlines()]))
        return
    for name in args.sets:
        r = run(name, args.shared, args.kinematic_tolerance, args.only_kinematics, tuple(args.modes), args.split_check,
                args.auto, tuple(args.split_models), args.split_only, args.auto_after_kinematics)
        if r["rows"]:
            print(table(r), flush=True)
        if r.get("split"):
            print(split_table([r]), flush=True)
        if "auto_after_kinematics" in r:
            print("auto after the kinematics:", json.dumps(r["auto_after_kinematics"]), flush=True)
        print()
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    sys.exit(main())
