"""The outlier test's robust fits of this tree against another tree's (main by default), in the same run (issue 16).

    nice -n 10 python bench/robust_fit.py [--repeats 3] [--ref main | --other DIR] [--quick] [--dump FILE]

Each repeat runs, in an order that alternates from repeat to repeat, one fresh process per tree (each
importing its own files, as bench/cold_demo.py's launcher does) that solves the same cases and records
every robust fit of ``rwhe.estimation.outliers.robust_flags`` (its iterations and seconds) and each
solve's seconds:

- the demo (Tabb's 88 captures) with ``estimate_noise=True`` (what ``rwhe demo`` solves), by default and
  with ``outliers="flag"``, and the default options;
- bench/outliers.py's regimes (tests/support/outliers.py), both setups, seeds 0-1, with the deletion
  screen off (``SCREEN = False``: every robust fit is made);
- gross robot outliers: 30 captures, 10, 20 and 30 % of the readings off by 5-10 deg / 2-5 cm, or far
  (15-40 deg / 5-20 cm), both setups, with and without ``estimate_noise``.

Prints the demo's robust fits and solve (medians over the repeats), the totals over the other cases, and
the field-by-field comparison of the two trees' results in every case (the captures named, their reasons,
every warning, X and Z); writes nothing into docs/.  ``--quick``: the demo only.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from cold_demo import LAUNCHER, other_tree  # noqa: E402  (the tree's own finder, the tree to compare with)

_RUN_CLI = 'sys.argv[0] = "rwhe"\nrunpy.run_module("rwhe.cli", run_name="__main__", alter_sys=True)\n'
assert LAUNCHER.endswith(_RUN_CLI)
RUN_SCRIPT = LAUNCHER[:-len(_RUN_CLI)] + 'runpy.run_path(sys.argv[1], run_name="__main__")\n'

WORKER = r'''
import json, sys, time, warnings
from pathlib import Path
import numpy as np
tree = Path(sys.argv[2])
sys.path.insert(0, str(tree / "tests"))
import rwhe.estimation.outliers as O
from rwhe import solve
from rwhe.datasets import load
from rwhe.datasets.demo import demo_dataset_path
from rwhe.datasets.synthetic import simulate
from support.outliers import NOISE, REGIMES, SETUPS, contaminated

FITS = []
lm = O.levenberg_marquardt
def timed(graph, v0, opts, **kw):
    t = time.perf_counter()
    values, errors = lm(graph, v0, opts, **kw)
    FITS.append((len(errors) - 1, time.perf_counter() - t))
    return values, errors
O.levenberg_marquardt = timed

def run(key, ds, **kw):
    FITS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        try:
            r = solve(ds, **kw)
        except Exception as e:           # the same failure in both trees is part of the comparison
            print(json.dumps({"key": key, "error": repr(e), "fits": FITS, "t": time.perf_counter() - t}))
            return
        t = time.perf_counter() - t
    print(json.dumps({"key": key, "t": t, "fits": FITS, "X": np.asarray(r.X).tolist(), "Z": np.asarray(r.Z).tolist(),
                      "outliers": [[o.name, str(o.reason), list(o.codes)] for o in r.outliers],
                      "warnings": [[getattr(w, "code", None), str(w)] for w in r.warnings]}), flush=True)

demo = load(demo_dataset_path(), log=lambda *a: None)
for kw in ({"estimate_noise": True}, {"estimate_noise": True, "outliers": "flag"}, {}):
    run("demo " + json.dumps(kw), demo, **kw)
if sys.argv[3] == "all":
    O.SCREEN = False
    for regime in REGIMES:
        for setup in SETUPS:
            for seed in (0, 1):
                ds, _, _, _ = contaminated(regime, setup, seed)
                kw = {"estimate_noise": True} if regime == "prior 5x too tight" else {}
                run(f"{regime} | {setup} | {seed}", ds, **kw)
    for setup in SETUPS:
        for frac in (0.1, 0.2, 0.3):
            for far in (False, True):
                extra = dict(outlier_rotation_deg=(15.0, 40.0), outlier_translation_m=(0.05, 0.2)) if far else {}
                ds, _ = simulate(setup, n_captures=30, seed=100, noise=NOISE, outlier_fraction=frac, **extra)
                for est in (False, True):
                    run(f"gross {int(frac * 100)} %{' far' if far else ''} | {setup} | estimate_noise={est}", ds,
                        estimate_noise=est)
'''


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ref", default="main", help="git revision to compare against (git archive)")
    ap.add_argument("--other", help="an extracted tree to compare against instead of --ref")
    ap.add_argument("--quick", action="store_true", help="the demo only")
    ap.add_argument("--dump", type=Path, help="also write every run's rows (JSON) here")
    args = ap.parse_args()
    env = dict(os.environ)
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="rwhe-robust-fit-") as tmp:
        tmp = Path(tmp)
        other, other_name = other_tree(args, tmp)
        (tmp / "run.py").write_text(RUN_SCRIPT)
        (tmp / "worker.py").write_text(WORKER)
        trees = {"this tree": ROOT, other_name: other}
        runs: dict = {name: [] for name in trees}
        names = list(trees)
        for r in range(args.repeats):
            for k in range(len(names)):
                name = names[(k + r) % len(names)]
                load = os.getloadavg()[0]
                p = subprocess.run([py, str(tmp / "run.py"), str(trees[name]), str(tmp / "worker.py"), str(trees[name]),
                                    "demo" if args.quick else "all"], env=env, cwd=tmp, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
                if p.returncode != 0:
                    raise SystemExit(f"{name} failed: {p.stderr[-3000:]}")
                rows = [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]
                runs[name].append(rows)
                print(f"repeat {r} {name}: {len(rows)} cases, {sum(x['t'] for x in rows):.2f} s of solves; "
                      f"load before {load:.2f}", flush=True)
    if args.dump:
        args.dump.write_text(json.dumps(runs))
    report(runs, names)


def report(runs, names):
    med = statistics.median
    print("\n| tree | demo (estimate_noise): robust fits, iterations | seconds each (median) | solve s (median) |")
    print("|---|---|---|---|")
    for name in names:
        reps = [next(x for x in rows if x["key"] == 'demo {"estimate_noise": true}') for rows in runs[name]]
        its = [f[0] for f in reps[0]["fits"]]
        secs = [med(rep["fits"][j][1] for rep in reps) for j in range(len(its))]
        print(f"| {name} | {', '.join(map(str, its))} | {', '.join(f'{s:.3f}' for s in secs)} | "
              f"{med(rep['t'] for rep in reps):.3f} |")
    rest = [k["key"] for k in runs[names[0]][0] if not k["key"].startswith("demo")]
    if rest:
        print(f"\n| tree | {len(rest)} simulated cases: robust fits | iterations | robust-fit s (median of the sums) "
              "| solve s (median of the sums) |")
        print("|---|---|---|---|---|")
        for name in names:
            sims = [[x for x in rows if x["key"] in rest] for rows in runs[name]]
            fits = [f for x in sims[0] for f in x["fits"]]
            print(f"| {name} | {len(fits)} | {sum(f[0] for f in fits)} | "
                  f"{med(sum(f[1] for x in s for f in x['fits']) for s in sims):.2f} | "
                  f"{med(sum(x['t'] for x in s) for s in sims):.2f} |")
    a, b = ({x["key"]: x for x in runs[n][0]} for n in names)
    same, differ, dmax = 0, [], 0.0
    for key, x in a.items():
        y = b[key]
        bad = [f for f in ("outliers", "warnings", "error") if x.get(f) != y.get(f)]
        if "X" in x and "X" in y:
            d = max(float(abs(u - v)) for M, N in ((x["X"], y["X"]), (x["Z"], y["Z"]))
                    for p, q in zip(M, N) for u, v in zip(p, q))
            dmax = max(dmax, d)
            if d > 1e-9:
                bad.append(f"X/Z {d:.2g}")
        if bad:
            differ.append((key, bad))
        else:
            same += 1
    print(f"\nField by field ({len(a)} cases: the captures named, their reasons and codes, every warning, X and Z): "
          f"{same} the same, {len(differ)} differ; largest X/Z element difference {dmax:.2g}")
    for key, bad in differ:
        print(f"- {key}: {', '.join(bad)}")


if __name__ == "__main__":
    main()
