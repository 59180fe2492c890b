"""bench/robot_errors_cost.py of this tree against a git ref, interleaved (issue 14's "Cost").

    python bench/robot_errors_cost_ab.py [--ref main] [--rounds 8] [--repeats 9]

The ref's tree is exported (``git archive``) into a temporary folder and imported in place of this one
through bench/ab_trees.py's meta path finder.  Each round runs bench/robot_errors_cost.py once per tree,
each in a fresh process with ``OPENBLAS_NUM_THREADS=1``, the order alternating from round to round; per
tree the median over rounds of each model's CPU median and of its ratio to the independent solve of the
same process, with the range over the rounds.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from ab_trees import FINDER, FOLDERS, extract_ref  # noqa: E402

ROW = re.compile(r"\| (\w+) \| \w+ \| [\d.]+ \| [\d.]+x \| ([\d.]+) \| ([\d.]+)x \|")
MODELS = ("independent", "correlated", "auto")


def run(root: str, repeats: int, extra: tuple = ()) -> dict:
    bench = root + "/bench/robot_errors_cost.py"
    argv = ["robot_errors_cost.py", "--repeats", str(repeats), *extra]
    code = FINDER.format(root=root, mapping=FOLDERS) + (
        f"import runpy, sys; sys.argv = {argv!r}; "
        f"runpy.run_path({bench!r}, run_name='__main__')")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root,
                         check=True).stdout
    return {m.group(1): (float(m.group(2)), float(m.group(3))) for m in map(ROW.match, out.splitlines()) if m}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ref", default="main")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--selection", default=None, help="this tree's robot_errors_cost.py --selection (the ref "
                    "runs with its own default)")
    args = ap.parse_args()
    extra = {"this tree": () if args.selection is None else ("--selection", args.selection)}
    with tempfile.TemporaryDirectory() as tmp:
        extract_ref(args.ref, Path(tmp))
        trees = {args.ref: tmp, "this tree": str(ROOT)}
        got = {t: [] for t in trees}
        for r in range(args.rounds):
            for t in (list(trees) if r % 2 == 0 else list(trees)[::-1]):
                got[t].append(run(trees[t], args.repeats, extra.get(t, ())))
                print(r, t, got[t][-1], flush=True)
    print("| tree | model | CPU (s), median (range) | CPU / independent, median (range) |")
    print("|---|---|---|---|")
    for t, rows in got.items():
        for m in MODELS:
            c, q = [x[m][0] for x in rows], [x[m][1] for x in rows]
            print(f"| {t} | {m} | {statistics.median(c):.3f} ({min(c):.3f}-{max(c):.3f}) | "
                  f"{statistics.median(q):.2f}x ({min(q):.2f}-{max(q):.2f}) |")


if __name__ == "__main__":
    main()
