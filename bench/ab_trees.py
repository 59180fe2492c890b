"""Interleaved A/B of this tree against a git ref (issue 16): the solve and `rwhe calibrate`.

    python bench/ab_trees.py [--ref main] [--rounds 10] [--what calibrate30,solve] [--solves 20]

The ref's tree is exported (``git archive``) into a temporary folder and imported in place of this
one through a meta path finder installed first (the package's folders ``rwhe``, ``factors``,
``datasets``, ``viz`` mapped as the editable install maps this tree's).  Every measurement is a
fresh process; the trees (and, for ``calibrate30``, the bare baseline: a Python process that imports
cv2 and gtsam and loads the same YAML with libyaml) take turns in rotating order, so a load that comes
and goes on a shared machine meets them alike.  Both trees are byte-compiled first and run without
PYTHONDONTWRITEBYTECODE, as bench/cli.py does.

- ``calibrate30``: ``rwhe calibrate`` of the 30-capture file of ``rwhe simulate --captures 30
  --seed 3`` (no ``--out``, as bench/cli.py); CPU (user + system of the child) and wall seconds,
  medians, and per round the ratio to the bare process of the same round.
- ``solve``: per process ``--solves`` repeats of bench/speed.py's rwhe solve and OpenCV's PnP + PARK,
  interleaved; the median CPU of each and their ratio, per process, then the median over processes.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def extract_ref(ref: str, folder: Path) -> None:
    """This repository's tree at git revision ``ref`` into the existing ``folder`` (``git archive`` | tar)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
FOLDERS = {"rwhe": "rwhe", "rwhe.factors": "factors", "rwhe.datasets": "datasets", "rwhe.viz": "viz"}

FINDER = '''
import importlib.util, sys
from importlib.machinery import PathFinder
ROOT = {root!r}
MAP = {mapping!r}
class Finder:
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name in MAP:
            return importlib.util.spec_from_file_location(name, ROOT + "/" + MAP[name] + "/__init__.py",
                                                          submodule_search_locations=[ROOT + "/" + MAP[name]])
        parent = name.rpartition(".")[0]
        if parent in MAP:
            return PathFinder.find_spec(name, [ROOT + "/" + MAP[parent]])
        return None
sys.meta_path.insert(0, Finder)
'''

BARE = 'import sys, cv2, gtsam, yaml\nyaml.load(open(sys.argv[1], encoding="utf-8").read(), Loader=yaml.CSafeLoader)'

SOLVE = r'''
import statistics, sys, time
sys.path.insert(0, sys.argv[2])
from speed import opencv_pipeline, rwhe_solve
from rwhe.datasets.synthetic import simulate
ds, _ = simulate("eye_in_hand", n_captures=30, seed=3)
rwhe_solve(ds), opencv_pipeline(ds)
a, b = [], []
for r in range(int(sys.argv[1])):
    for j in ((0, 1) if r % 2 == 0 else (1, 0)):
        c = time.process_time()
        (rwhe_solve if j == 0 else opencv_pipeline)(ds)
        (a if j == 0 else b).append(time.process_time() - c)
print(statistics.median(a) * 1e3, statistics.median(b) * 1e3)
'''


def _cpu_children() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _run(argv, env, cwd) -> tuple[float, float, str]:
    c, t = _cpu_children(), time.perf_counter()
    p = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {p.stderr[-2000:]}")
    return time.perf_counter() - t, _cpu_children() - c, p.stdout


def _med(xs) -> str:
    return f"{statistics.median(xs):.2f} ({min(xs):.2f}-{max(xs):.2f})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ref", default="main")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--what", default="calibrate30,solve")
    ap.add_argument("--solves", type=int, default=20)
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="rwhe-ab-") as tmp:
        other = Path(tmp) / "tree"
        other.mkdir()
        extract_ref(args.ref, other)
        site = Path(tmp) / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(FINDER.format(root=str(other), mapping=FOLDERS))
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        trees = {args.ref: dict(env, PYTHONPATH=str(site)), "this tree": env}
        for tree in (other, ROOT):
            subprocess.run([py, "-m", "compileall", "-q", *(str(tree / d) for d in FOLDERS.values())], env=env,
                           check=True, stdout=subprocess.DEVNULL)
        check = [py, "-c", "import rwhe, rwhe.factors.reprojection as f, rwhe.datasets.fields as d; "
                 "print(rwhe.__file__, f.__file__, d.__file__)"]
        for name, e in trees.items():
            print(f"{name}: rwhe from {_run(check, e, tmp)[2].strip()}")
        print(f"load average {' / '.join(f'{v:.1f}' for v in os.getloadavg())} at the start")
        what = set(args.what.split(","))
        if "calibrate30" in what:
            sim = os.path.join(tmp, "sim30.yaml")
            subprocess.run([py, "-m", "rwhe.cli", "simulate", "--captures", "30", "--seed", "3", "--out", sim],
                           env=env, cwd=tmp, check=True, stdout=subprocess.DEVNULL)
            cmds = {k: ([py, "-m", "rwhe.cli", "calibrate", sim], e) for k, e in trees.items()}
            cmds["bare"] = ([py, "-c", BARE, sim], env)
            names = list(cmds)
            res: dict = {k: [] for k in names}
            for r in range(args.rounds):
                for k in names[r % 3:] + names[:r % 3]:
                    res[k].append(_run(*cmds[k], tmp)[:2])
            print(f"rwhe calibrate sim30.yaml, {args.rounds} rounds (wall / CPU seconds: median (min-max))")
            for k in names:
                w, c = [x[0] for x in res[k]], [x[1] for x in res[k]]
                line = f"  {k:10s} wall {_med(w)}  CPU {_med(c)}"
                if k != "bare":
                    rc = [a[1] / b[1] for a, b in zip(res[k], res["bare"])]
                    rw = [a[0] / b[0] for a, b in zip(res[k], res["bare"])]
                    line += f"  ratio to bare per round: CPU {_med(rc)}, wall {_med(rw)}"
                print(line)
        if "solve" in what:
            per: dict = {k: [] for k in trees}
            for r in range(max(2, args.rounds // 2)):
                for k in (list(trees) if r % 2 == 0 else list(trees)[::-1]):
                    out = _run([py, "-c", SOLVE, str(args.solves), str(ROOT / "bench")], trees[k], tmp)[2].split()
                    per[k].append((float(out[0]), float(out[1])))
            print(f"the solve (bench/speed.py's data), {args.solves} interleaved repeats per process, "
                  f"{len(per[args.ref])} processes per tree (CPU ms)")
            for k, v in per.items():
                ratios = [a / b for a, b in v]
                print(f"  {k:10s} rwhe {statistics.median([a for a, _ in v]):.1f} ms, OpenCV "
                      f"{statistics.median([b for _, b in v]):.1f} ms; ratio {_med(ratios)}")
        print(f"load average {' / '.join(f'{v:.1f}' for v in os.getloadavg())} at the end")


if __name__ == "__main__":
    main()
