"""Wall time of whole rwhe commands, each beside a baseline measured in the same run (issue 16).

    python bench/cli.py [--repeats 3] [--no-write] [--only calibrate30,solve]

Every command runs as a fresh process (``python -m rwhe.cli ...``), as a user
starts it, interleaved with its baseline (who goes first alternates); the
table gives the median and the spread of the repeats, and the CPU seconds (user +
system, every thread) of the same runs: on a machine other jobs share, the CPU
ratio moves less than the wall ratio.  Baselines:

- ``bare``: a Python process that imports cv2 and gtsam and loads the same
  dataset file with PyYAML's C loader (what no calibration tool can beat);
- ``opencv``: OpenCV's own pipeline on the same images, in one process
  (imports, the YAML file, per image ``imread``, ``findChessboardCorners`` +
  ``cornerSubPix`` as OpenCV's calibration tutorial does, ``solvePnP``, then
  ``calibrateHandEye`` PARK).

Commands: ``rwhe demo`` cold (its detection cache deleted before each run)
and warm; ``rwhe calibrate`` of a 30-capture corners file written by
``rwhe simulate``, by default (``auto``) and with ``--robot-errors independent``;
``rwhe calibrate`` of the demo's 88 Tabb captures (warm
cache); ``rwhe compare`` of the same.  Then the in-process solve of
``bench/speed.py`` (30 captures) against OpenCV's PnP + PARK, by default and with the independent model.
``--only`` runs some of these (``demo-cold``, ``demo-warm``, ``calibrate30``, ``calibrate30i``,
``calibrate88``, ``compare``, ``solve``;
comma-separated) and implies ``--no-write``.

The processes run with ``PYTHONDONTWRITEBYTECODE`` removed and rwhe's
folders byte-compiled first (``compileall``), so modules are imported from
bytecode as in any installed copy (this machine's environment sets
PYTHONDONTWRITEBYTECODE, which recompiles rwhe on every start).  Writes the section
"Whole commands (issue 16)" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

BARE = """
import sys, cv2, gtsam, yaml
yaml.load(open(sys.argv[1], encoding="utf-8").read(), Loader=yaml.CSafeLoader)
"""

OPENCV = """
import sys, os, cv2, numpy as np, yaml
doc = yaml.load(open(sys.argv[1], encoding="utf-8").read(), Loader=yaml.CSafeLoader)
folder = os.path.dirname(os.path.abspath(sys.argv[1]))
b = doc["board"]
size, sq = (b["cols"], b["rows"]), float(b["square"])
obj = np.zeros((size[0] * size[1], 3), np.float32)
obj[:, :2] = np.mgrid[0:size[0], 0:size[1]].T.reshape(-1, 2) * sq
K, dist = np.array(doc["camera"]["K"], float), np.array(doc["camera"]["dist"], float)
Rg, tg, Rt, tt = [], [], [], []
for c in doc["captures"]:
    img = cv2.imread(os.path.join(folder, c["image"]), cv2.IMREAD_GRAYSCALE)
    ok, pts = cv2.findChessboardCorners(img, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        continue
    pts = cv2.cornerSubPix(img, pts, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3))
    ok, rvec, tvec = cv2.solvePnP(obj, pts, K, dist)
    T = np.array(c["tool_pose"], float)
    Rt.append(cv2.Rodrigues(rvec)[0]); tt.append(tvec); Rg.append(T[:3, :3]); tg.append(T[:3, 3:4])
R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=cv2.CALIB_HAND_EYE_PARK)
print(len(Rt), "views", t.ravel())
"""


def _env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _children_cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _run(argv, env, cwd, before=None) -> tuple[float, float]:
    """Wall seconds of one run of ``argv`` and its CPU seconds (user + system, every thread)."""
    if before:
        before()
    c = _children_cpu()
    t = time.perf_counter()
    p = subprocess.run(argv, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, argv))} failed ({p.returncode}): {p.stderr[-2000:]}")
    return dt, _children_cpu() - c


def _pair(name, cmd, base, env, cwd, repeats, before=None):
    """Interleaved repeats of a command and its baseline: (command wall times, baseline wall times,
    command CPU times, baseline CPU times)."""
    a, b = [], []
    for r in range(repeats):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for j in order:
            if j == 0:
                a.append(_run(cmd, env, cwd, before))
            else:
                b.append(_run(base, env, cwd))
    wa, ca = [x[0] for x in a], [x[1] for x in a]
    wb, cb = [x[0] for x in b], [x[1] for x in b]
    print(f"{name}: {statistics.median(wa):.2f} s vs {statistics.median(wb):.2f} s (CPU "
          f"{statistics.median(ca):.2f} s vs {statistics.median(cb):.2f} s)", flush=True)
    return wa, wb, ca, cb


def _fmt(xs) -> str:
    return f"{statistics.median(xs):.2f} ({min(xs):.2f}-{max(xs):.2f})"


def _load() -> str:
    try:
        return " / ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "?"


PARTS = ("demo-cold", "demo-warm", "calibrate30", "calibrate30i", "calibrate88", "compare", "solve")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated: " + ", ".join(PARTS))
    args = ap.parse_args()
    only = set(PARTS) if args.only is None else set(args.only.split(","))
    if only - set(PARTS):
        ap.error(f"--only: unknown {', '.join(sorted(only - set(PARTS)))}; expected {', '.join(PARTS)}")
    if args.only is not None:
        args.no_write = True
    py = sys.executable
    from rwhe.datasets.demo import demo_dataset_path

    demo = demo_dataset_path()
    cache = demo.parent / ".rwhe-cache"
    clear = lambda: shutil.rmtree(cache, ignore_errors=True)  # noqa: E731
    load0 = _load()
    t_start = time.time()
    with tempfile.TemporaryDirectory(prefix="rwhe-bench-cli-") as tmp:
        env = _env()
        cwd = tmp
        subprocess.run([py, "-m", "compileall", "-q", *(str(ROOT / d) for d in ("rwhe", "factors", "datasets", "viz"))],
                       env=env, check=True, stdout=subprocess.DEVNULL)
        sim = os.path.join(tmp, "sim30.yaml")
        subprocess.run([py, "-m", "rwhe.cli", "simulate", "--captures", "30", "--seed", "3", "--out", sim],
                       env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
        bare = lambda f: [py, "-c", BARE, str(f)]  # noqa: E731
        opencv = [py, "-c", OPENCV, str(demo)]
        rwhe = [py, "-m", "rwhe.cli"]
        n_demo = max(2, args.repeats - 1)
        rows = []
        if "demo-cold" in only:
            rows.append(("`rwhe demo`, cold (cache deleted)", "OpenCV pipeline, 88 images",
                         *_pair("demo cold", rwhe + ["demo"], opencv, env, cwd, n_demo, clear)))
        if "demo-warm" in only:
            rows.append(("`rwhe demo`, warm", "OpenCV pipeline, 88 images",
                         *_pair("demo warm", rwhe + ["demo"], opencv, env, cwd, n_demo)))
        if "calibrate30" in only:
            rows.append(("`rwhe calibrate sim30.yaml` (30 captures, 2,627 corners)", "bare Python: imports + YAML",
                         *_pair("calibrate 30", rwhe + ["calibrate", sim], bare(sim), env, cwd, args.repeats)))
        if "calibrate30i" in only:
            rows.append(("`rwhe calibrate sim30.yaml --robot-errors independent` (the model before auto)",
                         "bare Python: imports + YAML",
                         *_pair("calibrate 30 independent", rwhe + ["calibrate", sim, "--robot-errors", "independent"],
                                bare(sim), env, cwd, args.repeats)))
        if "calibrate88" in only:
            rows.append(("`rwhe calibrate` demo dataset (88 Tabb captures, warm cache)", "bare Python: imports + YAML",
                         *_pair("calibrate 88", rwhe + ["calibrate", str(demo)], bare(demo), env, cwd, n_demo)))
        if "compare" in only:
            rows.append(("`rwhe compare` demo dataset (88 captures, 13 methods, warm cache)",
                         "OpenCV pipeline, 88 images", *_pair("compare 88", rwhe + ["compare", str(demo)], opencv,
                                                              env, cwd, 1)))
    # the solve alone, in process, as bench/speed.py
    import numpy as np
    from speed import opencv_pipeline, rwhe_solve, timed_pair

    from rwhe.datasets.synthetic import simulate

    ds, _ = simulate("eye_in_hand", n_captures=30, seed=3)
    if "solve" not in only:
        for name, base, a, b, ca, cb in rows:
            print(f"{name}: {_fmt(a)} s against {base} {_fmt(b)} s: ratio "
                  f"{statistics.median(a) / statistics.median(b):.2f}; CPU {statistics.median(ca):.2f} / "
                  f"{statistics.median(cb):.2f} s: {statistics.median(ca) / statistics.median(cb):.2f}")
        print(f"load average {load0} at the start, {_load()} at the end")
        return
    (ours, ours_cpu), (cv, cv_cpu) = timed_pair(lambda: rwhe_solve(ds), lambda: opencv_pipeline(ds), 15)
    (ind, _), (cv_i, _) = timed_pair(lambda: rwhe_solve(ds, "independent"), lambda: opencv_pipeline(ds), 15)
    q = lambda xs, p: float(np.percentile(xs, p)) * 1e3  # noqa: E731
    solve_ratio = statistics.median(ours) / statistics.median(cv)
    cpu_ratio = statistics.median(ours_cpu) / statistics.median(cv_cpu)
    ind_ratio = statistics.median(ind) / statistics.median(cv_i)
    print(f"solve: {q(ours, 50):.1f} ms vs {q(cv, 50):.1f} ms: {solve_ratio:.2f} (CPU {cpu_ratio:.2f}); "
          f"independent {q(ind, 50):.1f} ms vs {q(cv_i, 50):.1f} ms: {ind_ratio:.2f}")
    load1 = _load()
    lines = [
        "## Whole commands (issue 16)", "",
        f"Produced by `python bench/cli.py --repeats {args.repeats}` in {time.time() - t_start:.0f} s on the 2-core "
        f"machine while other jobs ran on it (load average 1 / 5 / 15 min: {load0} at the start, {load1} at "
        "the end): absolute times are inflated and vary; the ratios, each against a baseline run interleaved "
        "with the command in the same run, are what count. Fresh processes, modules from bytecode, "
        "times in seconds: median (min-max).", "",
        "| command | seconds | baseline | seconds | ratio (medians) | CPU s: command / baseline | CPU ratio |",
        "|---|---|---|---|---|---|---|"]
    for name, base, a, b, ca, cb in rows:
        ca, cb = statistics.median(ca), statistics.median(cb)
        lines.append(f"| {name} | {_fmt(a)} | {base} | {_fmt(b)} | "
                     f"{statistics.median(a) / statistics.median(b):.2f} | {ca:.2f} / {cb:.2f} | {ca / cb:.2f} |")
    lines += ["", f"The solve alone (`bench/speed.py`'s data, 30 captures, 2,627 corners, in process, 15 repeats): "
              f"rwhe stochastic median {q(ours, 50):.1f} ms (p90 {q(ours, 90):.1f}), OpenCV solvePnP per capture + "
              f"calibrateHandEye PARK {q(cv, 50):.1f} ms (p90 {q(cv, 90):.1f}): ratio **{solve_ratio:.2f}**; CPU "
              f"{q(ours_cpu, 50):.1f} / {q(cv_cpu, 50):.1f} ms: {cpu_ratio:.2f} (repeats interleaved).  The "
              f"independent model alone (`robot_errors=\"independent\"`, the default before auto), timed the same "
              f"way beside OpenCV: {q(ind, 50):.1f} ms against {q(cv_i, 50):.1f} ms, ratio {ind_ratio:.2f}."]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        from benchdoc import write_section
        write_section(lines[0], text)


if __name__ == "__main__":
    main()
