"""The cold ``rwhe demo`` (detection cache deleted, recording on) of this tree against another tree
(main by default), with OpenCV's own pipeline as the baseline, all in the same run (issue 16).

    nice -n 10 python bench/cold_demo.py [--repeats 5] [--ref main | --other DIR] [--no-rrd]

Each repeat runs, in an order that rotates from repeat to repeat: this tree's ``rwhe demo``, the
other tree's, and bench/cli.py's OpenCV pipeline on the 88 demo images (imread,
``findChessboardCorners`` + ``cornerSubPix``, ``solvePnP``, ``calibrateHandEye`` PARK), each a
fresh process under ``/usr/bin/time`` (wall, user and system seconds; CPU = user + system, every
thread).  Before each demo run its tree's ``datasets/demo/.rwhe-cache`` is deleted.  ``--ref``: a
git revision of this repository, extracted with ``git archive`` into a temporary folder;
``--other``: a tree already extracted.  Each tree is imported through its own finder (the
editable install points at one worktree only), from bytecode (``compileall`` first,
``PYTHONDONTWRITEBYTECODE`` removed), and a first run prints which files it imported.  The
1-minute load average is read before every run.  Prints a markdown table (medians, and every
run); writes nothing into docs/.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from cli import OPENCV  # noqa: E402  (bench/cli.py's baseline, the same script)

# Imports one tree's packages (its pyproject's package-dir) ahead of the editable install, then runs
# ``rwhe.cli`` as ``python -m rwhe.cli`` would; ``--where`` prints what it imported instead.
LAUNCHER = """
import runpy, sys, tomllib
from importlib.util import spec_from_file_location
from pathlib import Path
root = Path(sys.argv.pop(1))
dirs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
mapping = {name: root / d for name, d in dirs.items()}
class TreeFinder:
    @staticmethod
    def find_spec(name, path=None, target=None):
        return spec_from_file_location(name, mapping[name] / "__init__.py") if name in mapping else None
sys.meta_path.insert(0, TreeFinder)
if sys.argv[1:] == ["--where"]:
    import rwhe.cli, rwhe.datasets.demo, rwhe.factors, rwhe.vision.detectors, rwhe.viz
    for m in (rwhe.cli, rwhe.datasets.demo, rwhe.factors, rwhe.vision.detectors, rwhe.viz):
        print(m.__file__)
    sys.exit(0)
sys.argv[0] = "rwhe"
runpy.run_module("rwhe.cli", run_name="__main__", alter_sys=True)
"""


def _timed(argv, env, cwd) -> tuple[float, float, float]:
    """(wall, user, system) seconds of one process, from /usr/bin/time."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as t:
        p = subprocess.run(["/usr/bin/time", "-o", t.name, "-f", "%e %U %S", *argv], env=env, cwd=cwd,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, argv))} failed ({p.returncode}): {p.stderr[-2000:]}")
        wall, user, system = (float(x) for x in t.read().split()[-3:])
    return wall, user, system


def other_tree(args, tmp: Path) -> tuple[Path, str]:
    """``(folder, name)`` of the tree to compare with: ``args.other`` as it is, else ``args.ref`` of this
    repository extracted by ``git archive`` into ``tmp/other``."""
    if args.other:
        return Path(args.other).resolve(), str(args.other)
    from ab_trees import extract_ref

    other = tmp / "other"
    other.mkdir()
    extract_ref(args.ref, other)
    return other, args.ref


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ref", default="main", help="git revision to compare against (git archive)")
    ap.add_argument("--other", help="an extracted tree to compare against instead of --ref")
    ap.add_argument("--no-rrd", action="store_true", help="run `rwhe demo --no-rrd` (no recording)")
    ap.add_argument("--warm", action="store_true",
                    help="the warm demo instead: each tree detects once, untimed, and keeps its cache")
    args = ap.parse_args()
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="rwhe-cold-demo-") as tmp:
        tmp = Path(tmp)
        other, other_name = other_tree(args, tmp)
        launcher = tmp / "launch_tree.py"
        launcher.write_text(LAUNCHER)
        trees = {"this tree": ROOT, other_name: other}
        for name, tree in trees.items():
            folders = [str(tree / d) for d in ("rwhe", "factors", "datasets", "viz")]
            subprocess.run([py, "-m", "compileall", "-q", *folders], env=env, check=True, stdout=subprocess.DEVNULL)
            where = subprocess.run([py, str(launcher), str(tree), "--where"], env=env, check=True,
                                   stdout=subprocess.PIPE, text=True).stdout.split()
            print(f"{name}: imports {', '.join(where)}", flush=True)
            if not all(w.startswith(str(tree)) for w in where):
                raise SystemExit(f"{name} does not import its own files")
        demo_args = ["demo", "--no-rrd"] if args.no_rrd else ["demo"]
        if args.warm:
            for tree in trees.values():
                subprocess.run([py, str(launcher), str(tree), *demo_args], env=env, cwd=tmp, check=True,
                               stdout=subprocess.DEVNULL)
        runs = {name: [] for name in (*trees, "OpenCV pipeline")}
        names = list(runs)
        for r in range(args.repeats):
            for k in range(len(names)):
                name = names[(k + r) % len(names)]
                load = os.getloadavg()[0]
                cwd = tmp / f"run-{k}"
                cwd.mkdir(exist_ok=True)
                if name in trees:
                    tree = trees[name]
                    if not args.warm:
                        subprocess.run(["rm", "-rf", str(tree / "datasets" / "demo" / ".rwhe-cache")], check=True)
                    t = _timed([py, str(launcher), str(tree), *demo_args], env, cwd)
                    if not (tree / "datasets" / "demo" / ".rwhe-cache").is_dir():
                        raise SystemExit(f"{name}: its demo did not write its own detection cache")
                else:
                    t = _timed([py, "-c", OPENCV, str(ROOT / "datasets" / "demo" / "dataset.yaml")], env, cwd)
                runs[name].append((*t, load))
                print(f"repeat {r} {name}: wall {t[0]:.2f} s, CPU {t[1] + t[2]:.2f} s (user {t[1]:.2f}, "
                      f"system {t[2]:.2f}); load before {load:.2f}", flush=True)
    cmd = "rwhe demo --no-rrd" if args.no_rrd else "rwhe demo"
    kind = "warm" if args.warm else "cold"
    print(f"\n| `{cmd}`, {kind} | wall s: median (min-max) | CPU s (user + system): median (min-max) "
          "| 1-min load before the runs |")
    print("|---|---|---|---|")
    for name, rs in runs.items():
        wall = [x[0] for x in rs]
        cpu = [x[1] + x[2] for x in rs]
        load = [x[3] for x in rs]
        print(f"| {name} | {statistics.median(wall):.2f} ({min(wall):.2f}-{max(wall):.2f}) | "
              f"{statistics.median(cpu):.2f} ({min(cpu):.2f}-{max(cpu):.2f}) | {min(load):.1f}-{max(load):.1f} |")
    print("\nEvery run (wall / CPU s, in the order run):")
    for name, rs in runs.items():
        print(f"- {name}: " + ", ".join(f"{x[0]:.2f} / {x[1] + x[2]:.2f}" for x in rs))


if __name__ == "__main__":
    main()
