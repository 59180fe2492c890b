"""Held-out prediction with the robot-error models (issue 14, items 1 and 2).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors.py --sets kuka_1 tabb_ds1 ... [--opencv]
    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors.py --synthetic ur5e --seeds 3 --opencv [--joints]
    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors.py --synthetic independent --seeds 20
    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors.py --synthetic ur5e --seeds 3 --opencv --model

Per dataset, random and spatially blocked 5-fold held-out RMS (rwhe.estimation.validation.cross_validate,
seed 0): ``robot_errors="independent"`` (the previous default solve), with and without
``estimate_noise``, ``"correlated"``, ``"auto"`` (with and without ``estimate_noise``), the robot held
nearly exact (0.001 deg / 0.01 mm) and, with ``--opencv``, the best of OpenCV's five closed forms in
hindsight (rwhe's linear method, covariance off: its RMS is the same, its NEES is not computed).
``--split-check``: the spatial split check (rwhe.checks.consistency) of the previous default and of auto;
it passes where every spatial split it could run agrees within its chi-square limit (each half predicting the
other's board poses).  ``--split-only``: that check alone, without the held-out runs (``--split-summary FILES``
prints its table: each split's chi2 / limit and NEES/dof).
Figures: px for corner sets, mm at the board for pose-only sets (RMS over the board's points of the
predicted-vs-observed 3D distance; the board origin for pose-only sets), and the mean NEES/dof.
``--basis exact|rff``: the field's basis (rwhe.estimation.field_basis; rwhe's default: exact), recorded in
each JSON line.

Synthetic sets: ``ur5e``: a UR5e (eye-in-hand, the views of the hemisphere plan at 0.3 m that its
inverse kinematics reaches on one branch, shoulder, wrist and elbow, of 40) whose DH a, d are
off by +-0.5 mm and alpha, theta by +-0.05 deg (signs seeded), the tool poses reported by the nominal
model (plus 0.05 mm / 0.005 deg independent noise), the solve given rwhe's default priors (``--joints``: the
captures carry their joint readings, 0.005 deg of noise each, the tool poses their nominal forward kinematics,
and the dataset the nominal chain; ``--model``: the same tool poses and chain without the readings);
``independent``:
simulate()'s data (independent robot noise only, 25 captures): how often ``auto`` picks the field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rwhe import Noise, SolveOptions, solve
from rwhe.estimation.validation import cross_validate

ROOT = Path(__file__).resolve().parents[1]
EXACT = {"robot_rotation_rad": math.radians(0.001), "robot_translation_m": 1e-5}
CLOSED_FORMS = ("tsai", "park", "horaud", "andreff", "daniilidis")


# --------------------------------------------------------------------------- synthetic UR5e

#: the UR5e's IK branch every capture keeps (rwhe.robot.ik.BRANCHES: shoulder, wrist, elbow signs). A robot
#: program does not flip branches between neighbouring views; a DH error is smooth over the tool poses only
#: within one branch.  (Before 2026-12-21 only the elbow and wrist were held, by a numerical IK from the
#: previous view, and 2 of seed 0's 29 views took the other shoulder.)
BRANCH = (-1, 1, -1)


def _ik(kin, T_target):
    """Joint values on :data:`BRANCH` whose forward kinematics through ``kin`` (the true table, near
    the UR5e's) is ``T_target``, or None."""
    from rwhe.robot import ik
    from rwhe.robot.kinematics import MODELS

    q = ik.joints_from_tool_poses(kin.chain, T_target[None], BRANCH, table=MODELS["UR5e"])[0]
    return q if np.all(np.isfinite(q)) else None


def ur5e_dataset(seed: int = 0, n: int = 40, dh_m: float = 0.5e-3, dh_deg: float = 0.05, joints: bool = False,
                 model: bool = False, true_priors: bool = False):
    """(dataset, truth, (rms tool error mm, deg)): see the module docstring.  ``joints``: the captures
    carry their joint readings (the true joint values plus 0.005 deg of noise per joint) and the dataset
    the nominal chain; the tool poses are the nominal forward kinematics of those readings (for
    bench/kinematic_holdout.py: the same robot, calibrated from its joints).  ``model``: the same
    tool poses and the nominal chain named, the joint readings left out (what a controller's tool
    poses are, with the robot's model: rwhe.robot.ik recovers the readings)."""
    from rwhe.datasets.synthetic import simulate
    from rwhe.poses import se3_exp, se3_log
    from rwhe.robot.kinematics import Joint, Kinematics, robot
    from rwhe.setups import invert

    rng = np.random.default_rng(seed)
    nominal = robot("UR5e")
    sgn = lambda: rng.choice([-1.0, 1.0])
    true = Kinematics(tuple(Joint(j.a + sgn() * dh_m, j.alpha + sgn() * math.radians(dh_deg), j.d + sgn() * dh_m,
                                  j.theta + sgn() * math.radians(dh_deg)) for j in nominal.joints), "standard")
    Z = np.eye(4)
    Z[:3, 3] = [0.3, 0.0, -0.05]                   # the board on the table in front of the robot, within reach
    gen = Noise(robot_rotation_rad=math.radians(0.005), robot_translation_m=5e-5, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", n_captures=n, seed=seed, noise=gen, Z=Z, distance_m=0.3)
    caps, Ts = [], []
    for cap, T_true in zip(ds.captures, truth.tool_poses):
        q = _ik(true, T_true)
        if q is None:
            continue
        if joints or model:
            q_read = q + rng.normal(0.0, math.radians(0.005), 6)
            caps.append(replace(cap, tool_pose=nominal.forward(q_read), joints=None if model else q_read))
        else:
            noise = se3_log(invert(T_true) @ cap.tool_pose)          # the generator's independent noise
            caps.append(replace(cap, tool_pose=nominal.forward(q) @ se3_exp(noise)))
        Ts.append(T_true)
    d = np.stack([se3_log(invert(c.tool_pose) @ T) for c, T in zip(caps, Ts)])
    rms = np.sqrt(np.mean(np.sum(d ** 2 * np.r_[0, 0, 0, 1, 1, 1], 1))), np.sqrt(np.mean(np.sum(d[:, :3] ** 2, 1)))
    err = (1e3 * float(rms[0]), math.degrees(float(rms[1])))
    priors = Noise()
    if true_priors:
        priors = Noise(robot_rotation_rad=gen.robot_rotation_rad, robot_translation_m=gen.robot_translation_m,
                       pixel_px=gen.pixel_px, joint_rad=math.radians(0.005))
    if joints or model:
        return ds.replace(captures=tuple(caps), noise=priors, kinematics=nominal.chain), truth, err
    return ds.replace(captures=tuple(caps), noise=priors), truth, err


# --------------------------------------------------------------------------- runs

#: the rows the robot-error field does not touch (kept by ``--reuse``); every other row is solved again
FIELD_FREE = ("independent (previous default)", "independent + estimate-noise", "robot exact")
IND = SolveOptions(robot_errors="independent")


def variants(ds, opencv: bool):
    out = [("independent (previous default)", ds, IND),
           ("independent + estimate-noise", ds, replace(IND, estimate_noise=True)),
           ("correlated", ds, SolveOptions(robot_errors="correlated")),
           ("auto", ds, SolveOptions(robot_errors="auto")),
           ("auto + estimate-noise", ds, SolveOptions(robot_errors="auto", estimate_noise=True)),
           ("robot exact", ds.replace(noise=replace(ds.noise, **EXACT)), IND)]
    if opencv:
        out += [(f"opencv {m}", ds, SolveOptions(method="linear", init=m, outliers=None, covariance=False))
                for m in CLOSED_FORMS]
    return out


#: --NAME-grid: the evidence grid's attribute of rwhe.estimation.robot_field it sets, and what it holds
GRIDS = {"board": ("GRID_BOARD", "board-sigma scales (pose-only data)"),
         "lever": ("GRID_LEVER", "orientation levers"),
         "scale": ("GRID_SCALE", "independent robot-noise scales")}

#: the models whose spatial split check (rwhe.checks.consistency.split_check) the bench runs
SPLIT_MODELS = ("independent (previous default)", "auto")


def split_passes(ds, options) -> dict:
    """The split check of ``ds`` with ``options``: passes where every spatial split it could run agrees."""
    from rwhe.checks.consistency import split_check

    rep = split_check(ds, options)
    run_ = rep.spatial
    return {"passes": bool(run_) and all(t.consistent for t in run_),
            "chi2": [round(t.chi2, 1) for t in run_], "limit": run_[0].limit if run_ else None,
            "nees_dof": [round(t.chi2 / t.dof, 2) if t.dof else None for t in run_],
            "limits": [round(t.limit, 1) for t in run_], "splits": [t.name for t in run_],
            "interleaved": next(([round(t.chi2, 1), round(t.limit, 1)] for t in rep.tests
                                 if t.name == "interleaved"), None),
            "skipped": list(rep.skipped)}


def split_only(label: str, ds) -> dict:
    """The split check alone of :data:`SPLIT_MODELS` (``--split-only``)."""
    t0 = time.perf_counter()
    opts = {name: opt for name, _, opt in variants(ds, False)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        splits = {name: split_passes(ds, opts[name]) for name in SPLIT_MODELS}
    return {"label": label, "n": len(ds), "seconds": time.perf_counter() - t0, "split": splits}


def split_table(results: list[dict]) -> str:
    """One row per dataset and model: each spatial split's chi2 / limit (NEES/dof), and whether all pass."""
    out = ["| dataset | model | base x | base y | base z | interleaved (control) | passes |",
           "|---|---|---|---|---|---|---|"]
    for r in results:
        for name, sp in r["split"].items():
            cells = {}
            for nm, c, lim, nd in zip(sp.get("splits", []), sp["chi2"], sp.get("limits", []), sp.get("nees_dof", [])):
                cells[nm] = f"{c:.0f} / {lim:.0f}" + (f" ({nd:.2f})" if nd is not None else "")
            inter = sp.get("interleaved")
            out.append(f"| {r['label']} ({r['n']}) | {name} | "
                       + " | ".join(cells.get(f"base {a}", "skipped") for a in "xyz")
                       + f" | {'–' if inter is None else f'{inter[0]:.0f} / {inter[1]:.0f}'} | "
                       + f"{'yes' if sp['passes'] else 'no'} |")
    return "\n".join(out)


def figure(s: dict) -> float:
    return s["rms_px"] if s["rms_px"] is not None else s["rms_mm"]


picks: list = []            # the model each solve's add_robot_error_model chose (one call per solve)


def _recording():
    from rwhe.estimation import robot_field

    inner = robot_field.add_robot_error_model
    if getattr(inner, "recording", False):
        return

    def wrapped(*a, **kw):
        out = inner(*a, **kw)
        picks.append(out.model)
        return out
    wrapped.recording = True
    robot_field.add_robot_error_model = wrapped


def run(label: str, ds, opencv: bool, k: int = 5, reuse: dict | None = None, split: bool = False,
        field_free: bool = False, solve_all: bool = False) -> dict:
    """``reuse``: rows of an earlier run of this dataset to keep for the models the field does not touch
    (:data:`FIELD_FREE`, OpenCV); the others are solved again.  ``split``: the spatial split check of
    :data:`SPLIT_MODELS` too.  ``field_free``: only the rows the field does not touch (for a later ``reuse``).
    ``solve_all``: solve "auto + estimate-noise" in every fold, also where auto took the field in all of
    them (else its rows are auto's: the same solve, rwhe.estimation.outliers.correlated_errors_found)."""
    t0 = time.perf_counter()
    _recording()
    rows, auto_picks, splits = {}, {}, {}
    kept = lambda name: reuse is not None and (name in FIELD_FREE or name.startswith("opencv ")) \
        and name in reuse["rows"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, d, opt in variants(ds, opencv):
            if field_free and not (name in FIELD_FREE or name.startswith("opencv ")):
                continue
            if name == "correlated":
                continue                        # after auto: where auto took the field in every fold it is the same
            if name == "auto + estimate-noise" and not solve_all and all(
                    auto_picks[kd] == ["correlated"] * k for kd in auto_picks):
                rows[name] = rows["auto"]       # the same solve where the field is taken (correlated_errors_found)
                continue
            if kept(name):
                rows[name] = reuse["rows"][name]
                continue
            rows[name] = {}
            for kind in ("random", "blocked"):
                picks.clear()
                rows[name][kind] = cross_validate(d, opt, k, kind).summary()
                if name == "auto":
                    auto_picks[kind] = list(picks)
        rows["correlated"] = {}
        for kind in ("random", "blocked") if not field_free else ():
            if auto_picks[kind] == ["correlated"] * k:
                rows["correlated"][kind] = rows["auto"][kind]
            else:
                opt = SolveOptions(robot_errors="correlated")
                rows["correlated"][kind] = cross_validate(ds, opt, k, kind).summary()
        rows = {name: rows[name] for name, _, _ in variants(ds, opencv) if name in rows}
        if field_free:
            del rows["correlated"]
        if split:
            opts = {name: opt for name, _, opt in variants(ds, False)}
            for name in SPLIT_MODELS:
                if field_free and name not in FIELD_FREE:
                    continue
                old = (reuse or {}).get("split", {}).get(name)
                splits[name] = old if old is not None and name in FIELD_FREE else split_passes(ds, opts[name])
        full = {} if field_free else solve(ds, robot_errors="auto").extra.get("robot_errors", {})
    if opencv:
        for kind in ("random", "blocked"):
            best = min(CLOSED_FORMS, key=lambda m: figure(rows[f"opencv {m}"][kind]))
            rows.setdefault("opencv best in hindsight", {})[kind] = dict(rows[f"opencv {best}"][kind], method=best)
    keep = {k2: v for k2, v in full.items() if k2 not in ("basis", "weights", "covariance_xzw")}
    return {"label": label, "n": len(ds), "corners": ds.has_corners, "seconds": time.perf_counter() - t0,
            "rows": rows, "auto_on_all": keep, "auto_picks": auto_picks, "split": splits}


def _split_cell(r: dict, name: str) -> str:
    sp = (r.get("split") or {}).get(name)
    if sp is None:
        return "–"
    chi2 = ", ".join(f"{c:.0f}" for c in sp["chi2"])
    return f"{'passes' if sp['passes'] else 'fails'} (chi2 {chi2} vs {sp['limit']:.0f})" if sp["chi2"] else "skipped"


def table(r: dict) -> str:
    unit = "px" if r["corners"] else "mm"
    ev = r["auto_on_all"]
    bf = ev.get("log_evidence_field", float("nan")) - ev.get("log_evidence_independent", float("nan"))
    took = [sum(p == "correlated" for p in r["auto_picks"].get(k, ())) for k in ("random", "blocked")]
    check = ev.get("predictive_check") or ev.get("predictive_check_positive")
    check = "" if check is None else (f", training-capture blocked check field / independent "
                                      f"{check['ratio']:.2f}")
    bk = ev.get("log_bayes_factor_kinematics")
    kin = "" if bk is None else f", log BF of the calibrated kinematics {bk:.1f}"
    head = (f"**{r['label']}** ({r['n']} captures, {r['seconds']:.0f} s; auto on all captures: {ev.get('model')}, "
            f"log BF {bf:.1f}{check}{kin}; auto took the field in {took[0]} / {took[1]} of the random / blocked folds)")
    second = "mm" if r["corners"] else "deg"          # pose-only sets: the board-pose error in mm and deg
    cols = (f"| model | random {unit} | random {second} | random NEES/dof | blocked {unit} | blocked {second} "
            "| blocked NEES/dof | spatial split check |")
    lines = [head, "", cols, "|---|---|---|---|---|---|---|---|"]
    for name, per in r["rows"].items():
        if name.startswith("opencv ") and name != "opencv best in hindsight":
            continue
        cells = []
        for kind in ("random", "blocked"):
            s = per[kind]
            nees = s.get("mean_nees_dof")
            cells += [f"{figure(s):.3f}", f"{s['rms_mm']:.2f}" if r["corners"] else f"{s['rms_deg']:.3f}",
                      "–" if nees is None or nees != nees else f"{nees:.3g}"]
        if name == "opencv best in hindsight":
            name += f" ({per['random']['method']} / {per['blocked']['method']})"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {_split_cell(r, name)} |")
    return "\n".join(lines)


def summary(results: list[dict]) -> str:
    """One line per dataset: random / blocked held-out figure of each model, auto's ratios, split checks."""
    prev, best = "independent (previous default)", "opencv best in hindsight"
    lines = [("| dataset | unit | independent (previous default) | + estimate-noise | auto | auto + estimate-noise | "
              "OpenCV best | auto / previous | auto / OpenCV | auto took the field (folds) | split check passes "
              "(independent / auto) |"),
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        rows = r["rows"]

        def pair(name, rows=rows):
            return " / ".join(f"{figure(rows[name][k]):.3g}" for k in ("random", "blocked")) if name in rows else "–"

        def ratio(den, rows=rows):
            if den not in rows:
                return "–"
            return " / ".join(f"{figure(rows['auto'][k]) / figure(rows[den][k]):.2f}" for k in ("random", "blocked"))
        picks_ = r.get("auto_picks") or {}
        took = " / ".join(str(sum(p == "correlated" for p in picks_[k])) if k in picks_ else "–"
                          for k in ("random", "blocked"))
        sp = r.get("split") or {}
        split = " / ".join("–" if m not in sp else ("yes" if sp[m]["passes"] else "no") for m in SPLIT_MODELS)
        lines.append(f"| {r['label']} ({r['n']}) | {'px' if r['corners'] else 'mm'} | {pair(prev)} | "
                     f"{pair('independent + estimate-noise')} | {pair('auto')} | {pair('auto + estimate-noise')} | "
                     f"{pair(best)} | {ratio(prev)} | {ratio(best)} | {took} | {split} |")
    return "\n".join(lines)


def main():
    global SPLIT_MODELS
    ap = argparse.ArgumentParser()
    ap.add_argument("--summary", nargs="*", default=None, help="print the summary table of these JSON-lines files")
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "datasets"))
    ap.add_argument("--sets", nargs="*", default=[], help="label substrings of bench/holdout.py's cases")
    ap.add_argument("--synthetic", choices=("ur5e", "independent"), default=None)
    ap.add_argument("--estimate-noise", action="store_true",
                    help="--synthetic independent: solve with estimate_noise (auto then takes the field on positive "
                         "evidence, rwhe.estimation.field_check.auto_bar)")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--opencv", action="store_true")
    ap.add_argument("--field-free", action="store_true", help="only the rows the field does not touch")
    ap.add_argument("--split-check", action="store_true", help="the spatial split check of " + ", ".join(SPLIT_MODELS))
    ap.add_argument("--split-only", action="store_true", help="only the split check of " + ", ".join(SPLIT_MODELS))
    ap.add_argument("--split-summary", nargs="*", default=None, help="print the split table of these JSON-lines files")
    ap.add_argument("--out", default=None, help="append JSON lines here")
    ap.add_argument("--solve-all", action="store_true", help="solve auto + estimate-noise in every fold, also where "
                    "auto took the field in all of them")
    ap.add_argument("--reuse", default=None, help="JSON lines of an earlier run: keep its rows of the models "
                    "that do not use the field (independent, robot exact, OpenCV), solve auto and correlated again")
    ap.add_argument("--basis", choices=("exact", "rff"), default=None,
                    help="the field's basis (rwhe.estimation.field_basis.BASIS; default rwhe's): the exact kernel "
                    "at the training readings or the 40 random Fourier features")
    ap.add_argument("--selection", choices=("evidence", "cv", "tiebreak"), default=None,
                    help="how the field's hyperparameters are chosen (rwhe.estimation.robot_field.SELECTION; default "
                    "rwhe's): the evidence's mode, the blocked CV predictive log density (rwhe.estimation."
                    "field_select), or that density among the models within TIE_WINDOW of the evidence's mode")
    ap.add_argument("--split-models", nargs="*", default=None,
                    help="with --split-only: only these of " + ", ".join(SPLIT_MODELS))
    ap.add_argument("--joints", action="store_true", help="--synthetic ur5e: the captures carry their joint "
                    "readings and the dataset the nominal chain (auto may then calibrate the kinematics)")
    ap.add_argument("--true-priors", action="store_true", help="--synthetic ur5e: the dataset's priors the "
                    "generator's noise instead of rwhe's defaults")
    ap.add_argument("--model", action="store_true", help="--synthetic ur5e: tool poses only, and the dataset "
                    "names the nominal chain (auto recovers the joint readings by its inverse kinematics)")
    for name, (attr, what) in GRIDS.items():
        ap.add_argument(f"--{name}-grid", default=None, help=f"comma-separated {what} the evidence tries "
                        f"(rwhe.estimation.robot_field.{attr}; default rwhe's)")
    args = ap.parse_args()
    from rwhe.estimation import field_basis, robot_field
    field_basis.BASIS = args.basis or field_basis.BASIS
    robot_field.SELECTION = args.selection or robot_field.SELECTION
    if args.split_models:
        SPLIT_MODELS = tuple(m for m in SPLIT_MODELS if m in args.split_models)
    for name, (attr, _) in GRIDS.items():
        if getattr(args, f"{name}_grid"):
            setattr(robot_field, attr, tuple(float(x) for x in getattr(args, f"{name}_grid").split(",")))
    if args.summary:
        print(summary([json.loads(line) for f in args.summary for line in Path(f).read_text().splitlines()]))
        return
    if args.split_summary:
        print(split_table([json.loads(line) for f in args.split_summary for line in Path(f).read_text().splitlines()]))
        return
    results = []
    if args.synthetic == "ur5e":
        for s in range(args.seeds):
            ds, _, err = ur5e_dataset(s, joints=args.joints, model=args.model, true_priors=args.true_priors)
            tag = (", joints" if args.joints else ", tool poses and the model" if args.model else "") + \
                (", true priors" if args.true_priors else "")
            if args.split_only:
                r = {**split_only(f"UR5e DH errors seed {s}{tag}", ds), "basis": field_basis.BASIS,
                     "selection": robot_field.SELECTION}
                print(split_table([r]), f"({r['seconds']:.0f} s)", flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(r) + "\n")
                continue
            label = f"UR5e DH errors seed {s}{tag} (tool error {err[0]:.2f} mm / {err[1]:.3f} deg)"
            r = {**run(label, ds, args.opencv),
                 "basis": field_basis.BASIS, "selection": robot_field.SELECTION}
            results.append(r)
            print(table(r) + "\n", flush=True)
    elif args.synthetic == "independent":
        from rwhe.datasets.synthetic import simulate
        picks = []
        for s in range(args.seeds):
            ds = simulate(seed=100 + s)[0]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rec = solve(ds, robot_errors="auto", estimate_noise=args.estimate_noise).extra["robot_errors"]
            picks.append(rec["model"])
            bf = rec.get("log_evidence_field", float("nan")) - rec["log_evidence_independent"]
            print(s, rec["model"], round(bf, 2),
                  flush=True)
        print(f"auto{' + estimate-noise' if args.estimate_noise else ''} picked independent in "
              f"{picks.count('independent')} of {len(picks)} trials")
    from holdout import cases, load
    shared = Path(args.shared)
    for label, name, kw in cases(shared):
        if not any(w in label for w in args.sets):
            continue
        ds = load(shared, name, kw)
        old = None
        if args.reuse:
            old = [json.loads(x) for x in Path(args.reuse).read_text().splitlines()]
            old = next((o for o in old if o["label"] == label), None)
        if args.split_only:
            r = {**split_only(label, ds), "basis": field_basis.BASIS, "selection": robot_field.SELECTION}
            results.append(r)
            print(split_table([r]), f"({r['seconds']:.0f} s)", flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(r) + "\n")
            continue
        r = {**run(label, ds, args.opencv, reuse=old, split=args.split_check, field_free=args.field_free,
                   solve_all=args.solve_all), "basis": field_basis.BASIS, "selection": robot_field.SELECTION}
        results.append(r)
        print(table(r) + "\n", flush=True)
    if args.out and not args.split_only:
        with open(args.out, "a") as f:
            for r in results:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()
