"""Held-out prediction on every public dataset with 12 or more captures.

    nice -n 10 python bench/holdout.py [--shared ../shared/datasets] [--workers 2] [--k 5] [--no-write]

Each capture is predicted from its robot reading alone by a solve on the
other folds (rwhe.estimation.validation.cross_validate), with random and with spatially
blocked folds (slabs along the principal axis of the tool positions).  Per
dataset and fold kind:

- rwhe default: ``rwhe.solve(ds)`` with whatever the current defaults are;
- previous default: ``solve(ds, outliers="flag")``;
- ``estimate_noise=True``;
- robot held (nearly) exact: robot sigmas 0.001 deg / 0.01 mm (Tabb's model);
- OpenCV's closed forms (tsai, park, horaud, andreff, daniilidis; rwhe's
  ``linear`` method, i.e. rwhe.estimation.closed_form.closed_form on the PnP poses or the given
  board poses), the best per dataset and fold kind by the held-out figure:
  chosen in hindsight, which flatters OpenCV.

Figures: reprojection RMS of the held-out corners (px), RMS error at the
board (mm: RMS over the board's points of the predicted-vs-observed 3D
distance in the camera frame; the board origin for pose-only sets), RMS
rotation error (deg), and mean NEES/dof of the 6-vector against the
predicted covariance plus the observation's (1 = honest sigmas).  The
observation is PnP of the capture's corners or its given board pose.

Images are read from the derived corner files where the dataset has them
(tabb_ds1, kuka_1, kuka_3: no detection, and kuka's cover all 30 / 29
captures where only 13 images are copied).  The two sets with joint angles
come through rwhe.datasets.public's readers too: franka_fr3_philnad (tool
poses by the nominal FR3 chain at the flange, board poses = inv(camera_poses);
the controller's TCP, which this page read before, is the same forward
kinematics turned 45 deg about the flange z, to 0.06 mm) and
positioner_industrial_calibration (eye-to-hand: T_base_tool by the nominal
classical-DH chain of nominal_kinematics.yaml, T_camera_target measured).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from benchdoc import write_section
from real_datasets import CASES, CV_METHODS

from rwhe import Dataset, SolveOptions
from rwhe.datasets import public
from rwhe.estimation.validation import cross_validate

ROOT = Path(__file__).resolve().parents[1]
MIN_CAPTURES = 12
EXACT = dict(robot_rotation_rad=math.radians(0.001), robot_translation_m=1e-5)
VARIANTS = ("rwhe default", "previous default (outliers=flag)", "estimate_noise", "robot exact (Tabb)")


EXTRA = [("franka_fr3 (board poses, nominal TCP)", "franka_fr3_philnad", public.load_franka_fr3),
         ("positioner (target poses, nominal DH)", "positioner_industrial_calibration", public.load_positioner)]


def cases(shared: Path):
    """(label, folder name, kwargs or reader) of every dataset to run; the image sets with a
    derived corner file run from that file."""
    out, seen = [], set()
    for label, name, kw in CASES:
        if kw.get("source") == "images" and (shared / name / "derived" / "corners_all_images.json").exists():
            kw = dict(kw, source="corners")
            label = f"{name} (corners)"
        if (name, tuple(sorted(kw.items()))) in seen:
            continue
        seen.add((name, tuple(sorted(kw.items()))))
        out.append((label, name, kw))
    return out + EXTRA


def load(shared: Path, name, kw, detect=True) -> Dataset:
    if callable(kw):
        return kw(shared / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        extra = {} if detect or kw.get("source") in ("corners", "poses") else {"detect": False}
        return public.load_public(shared / name, **kw, **extra)


def count(shared: Path, name, kw) -> int:
    """Captures of a dataset without detecting its images (cheap)."""
    if callable(kw):
        return len(kw(shared / name))
    try:
        return len(load(shared, name, kw, detect=False))
    except TypeError:
        return len(load(shared, name, kw))


# --------------------------------------------------------------------------- one dataset

def figure(cv) -> float:
    """The held-out figure a method is judged by: px with corners, else mm."""
    return cv.rms_px if cv.rms_px is not None else cv.rms_mm


def run_dataset(args) -> dict:
    label, name, kw, shared, k = args
    t0, c0 = time.perf_counter(), time.process_time()
    ds = load(Path(shared), name, kw)
    t_load = time.perf_counter() - t0
    exact = ds.replace(noise=replace(ds.noise, **EXACT))
    runs = {v: {} for v in VARIANTS}
    cvs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for kind in ("random", "blocked"):
            runs["rwhe default"][kind] = cross_validate(ds, SolveOptions(), k, kind)
            if SolveOptions() == SolveOptions(outliers="flag"):      # the defaults have not moved yet: same solve
                runs["previous default (outliers=flag)"][kind] = runs["rwhe default"][kind]
            else:
                runs["previous default (outliers=flag)"][kind] = cross_validate(ds, SolveOptions(outliers="flag"),
                                                                                k, kind)
            runs["estimate_noise"][kind] = cross_validate(ds, SolveOptions(estimate_noise=True), k, kind)
            runs["robot exact (Tabb)"][kind] = cross_validate(exact, SolveOptions(), k, kind)
            for m in CV_METHODS:
                cvs.setdefault(m, {})[kind] = cross_validate(ds, SolveOptions(method="linear", init=m, outliers=None),
                                                             k, kind)
    out = {"label": label, "n": len(ds), "setup": ds.setup.value, "corners": ds.has_corners,
           "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0, "load_seconds": t_load,
           "rows": {}, "opencv_all": {}}
    for v in VARIANTS:
        out["rows"][v] = {kind: _summ(cv) for kind, cv in runs[v].items()}
    for kind in ("random", "blocked"):
        ok = {m: cvs[m][kind] for m in CV_METHODS if cvs[m][kind].rows and not cvs[m][kind].failed}
        best = min(ok, key=lambda m: figure(ok[m])) if ok else None
        out["opencv_all"][kind] = {m: (_summ(cvs[m][kind])) for m in CV_METHODS}
        out.setdefault("opencv_best", {})[kind] = best
    return out


def _summ(cv) -> dict:
    s = cv.summary()
    s["failed_messages"] = [m for _, m in cv.failed]
    return s


# --------------------------------------------------------------------------- tables

def _cell(s, key, fmt):
    if s.get("held_out") == 0:
        return "failed"
    v = s.get(key)
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def _row(name, per_kind):
    cells = []
    for kind in ("random", "blocked"):
        s = per_kind[kind]
        fail = f" ({s['failed_folds']} folds failed)" if s["failed_folds"] else ""
        cells += [_cell(s, "rms_px", "{:.3f}"), _cell(s, "rms_mm", "{:.2f}"), _cell(s, "rms_deg", "{:.3f}"),
                  _cell(s, "mean_nees_dof", "{:.3g}") + fail]
    return f"| {name} | " + " | ".join(cells) + " |"


def table(r) -> str:
    head = (f"**{r['label']}** ({r['setup']}, {r['n']} captures; {r['seconds']:.0f} s)\n\n"
            "| model | random px | random mm | random deg | random NEES/dof | blocked px | blocked mm "
            "| blocked deg | blocked NEES/dof |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for v in VARIANTS:
        lines.append(_row(v, r["rows"][v]))
    best = r["opencv_best"]
    cv_row = {kind: (r["opencv_all"][kind][best[kind]] if best[kind] else {"failed_folds": 0})
              for kind in ("random", "blocked")}
    names = " / ".join(str(best[k]) for k in ("random", "blocked"))
    lines.append(_row(f"OpenCV best in hindsight ({names})", cv_row))
    key = "rms_px" if r["corners"] else "rms_mm"
    unit = "px" if r["corners"] else "mm"
    allcv = ", ".join(f"{m} " + "/".join(_cell(r["opencv_all"][k][m], key, "{:.3g}") for k in ("random", "blocked"))
                      for m in CV_METHODS)
    lines.append(f"\nOpenCV's five, random/blocked {unit}: {allcv}.")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "datasets"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--only", default=None, help="run only datasets whose label contains this")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    shared = Path(args.shared)
    t0 = time.perf_counter()
    jobs, skipped = [], []
    for label, name, kw in cases(shared):
        if args.only and args.only not in label:
            continue
        n = count(shared, name, kw)
        if n < MIN_CAPTURES:
            skipped.append(f"{label} ({n})")
            continue
        jobs.append((label, name, kw, str(shared), args.k))
    jobs.sort(key=lambda j: -count(shared, j[1], j[2]))          # longest first: two workers finish together
    results = {}
    with ProcessPoolExecutor(max_workers=max(1, min(2, args.workers))) as ex:
        for r in ex.map(run_dataset, jobs):
            results[r["label"]] = r
            print(f"{r['label']}: {r['seconds']:.0f} s (load {r['load_seconds']:.0f} s)", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    cpu = sum(r["cpu_seconds"] for r in results.values())
    order = [j[0] for j in sorted(jobs, key=lambda j: [c[0] for c in cases(shared)].index(j[0]))]
    tables = "\n\n".join(table(results[lab]) for lab in order)
    note = (f"Skipped (fewer than {MIN_CAPTURES} captures): {', '.join(skipped) or 'none'}. "
            f"Wall time {wall / 60:.1f} min with {min(2, args.workers)} processes, {cpu / 60:.1f} min CPU.")
    if SolveOptions() == SolveOptions(outliers="flag"):
        note += " The default is still outliers=\"flag\" in this run: the previous-default row is the same solve."

    print(tables)
    print(note)
    if not args.no_write and not args.only:
        write_section("## Held-out prediction", "## Held-out prediction\n\nProduced by `nice -n 10 python "
                      "bench/holdout.py` (rwhe.estimation.validation.cross_validate, 5 folds, seed 0). "
                      + DOC_INTRO + "\n\n"
                      + tables + "\n\n" + note + "\n")


DOC_INTRO = ("Each capture is predicted from its robot reading alone by a solve on the other four folds; random "
             "folds, and spatially blocked folds (slabs along the principal axis of the tool positions: the "
             "held-out captures lie beyond the training ones). px: reprojection RMS of the held-out corners; mm: "
             "RMS over the board's points of the distance between the predicted and the observed (PnP or given) "
             "board points in the camera frame (the board origin for pose-only sets); deg: RMS rotation error; "
             "NEES/dof: mean of e^T (P_pred + P_obs)^-1 e / 6 (1 when the sigmas predict the held-out errors). "
             "\"rwhe default\" is `solve(ds)` of the code at the time of the run, \"previous default\" "
             "`solve(ds, outliers=\"flag\")`; \"robot exact\" holds the robot at 0.001 deg / 0.01 mm (Tabb's "
             "model) and so its NEES is not meant to be honest. The OpenCV row is the best of its five closed "
             "forms per dataset and fold kind by the held-out figure (px with corners, else mm), chosen in "
             "hindsight.")


if __name__ == "__main__":
    main()
