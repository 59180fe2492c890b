"""The single-camera solve options on several cameras, measured (issue 18).

    nice -n 10 python bench/multi_options.py --trials 50

Scenes ``stereo`` and ``cell`` of :mod:`rwhe.datasets.synthetic_multi` (25 captures, seed =
trial index, robot 0.05 deg / 0.2 mm, corners 0.3 px).  Per trial:

- the three methods (``linear``, ``nonlinear``, ``stochastic``) and ``--robust huber`` on clean
  data with the true priors: RMS error over trials against the CRB per pose (the worst pose's
  ratio and the mean ratio), and the mean NEES against each method's own covariance;
- ``--estimate-noise`` from priors 6.7x (pixel), 10x (robot) too large: the estimated sigmas
  against the truth (mean and spread over trials), the RMS / CRB and NEES after;
- the outlier test (``--outliers drop``, the default) on the clean data (false alarms) and with
  two gross errors put in (one robot reading turned 3 deg about x; one view's corners moved
  by (12, -9) px in another capture): how often exactly those two are named, the captures
  named wrongly, and the RMS / CRB and NEES after the drop.

Prints the tables and writes them into docs/benchmarks.md under the heading below (only that
section).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from benchdoc import write_section  # noqa: E402

from support import crb_multi  # noqa: E402

HEADING = "## Several cameras: the single-camera solve options (issue 18)"
SCENES = ("stereo", "cell")
WRONG = dict(robot_rotation_rad=math.radians(0.5), robot_translation_m=0.002, pixel_px=2.0)
TRUE = dict(robot_rotation_deg=0.05, robot_translation_m=0.0002, pixel_px=0.3)
METHODS = (("linear", {}), ("nonlinear", {}), ("stochastic", {}), ("stochastic + huber", {"robust": "huber"}))


def corrupt(ds, rng):
    """Two gross errors: a robot reading turned 3 deg, one view's corners moved by (12, -9) px."""
    from rwhe.geometry import make_transform, so3_exp
    from rwhe.problem import Corners
    from rwhe.rig import Observation

    a, b = rng.choice(len(ds.captures), 2, replace=False)
    caps = list(ds.captures)
    caps[a] = replace(caps[a], tool_pose=caps[a].tool_pose @ make_transform(so3_exp([math.radians(3.0), 0, 0]),
                                                                            [0, 0, 0]))
    obs = list(caps[b].observations)
    k = int(rng.integers(len(obs)))
    o = obs[k]
    obs[k] = Observation(o.camera, o.board, corners=Corners(o.corners.ids, o.corners.uv + [12.0, -9.0]))
    caps[b] = replace(caps[b], observations=tuple(obs))
    return ds.replace(captures=tuple(caps)), {ds.captures[a].name, ds.captures[b].name}


def run_trial(args):
    from rwhe.estimation.multi import solve_multi
    from rwhe.estimation.options import SolveOptions
    from rwhe.problem import Noise

    scene, seed = args
    ds, truth = crb_multi.scene(scene, seed)
    crb = crb_multi.model_crb(ds, truth)
    out = {"scene": scene, "crb": crb, "names": tuple(ds.pose_names)}

    def record(key, res):
        e = crb_multi.pose_errors({k: truth.poses[k] for k in res.poses}, res.poses)
        out[key] = (e, float(e @ np.linalg.solve(res.covariance, e)))

    for label, kw in METHODS:
        method = label.split()[0]
        record(label, solve_multi(ds, options=SolveOptions(method=method, outliers=None, **kw)))
    res = solve_multi(ds.replace(noise=Noise(**WRONG)), options=SolveOptions(outliers=None, estimate_noise=True))
    record("estimate_noise", res)
    out["noise"] = dict(res.noise_estimated)
    clean = solve_multi(ds, options=SolveOptions())
    out["clean_named"] = {o.name for o in clean.outliers}
    rng = np.random.default_rng(1000 + seed)
    bad, planted = corrupt(ds, rng)
    res = solve_multi(bad, options=SolveOptions())
    out["planted"], out["named"] = planted, {o.name for o in res.outliers}
    record("outliers dropped", res)
    out["n_captures"] = len(ds.captures)
    return out


def ratios(trials, key):
    """(worst pose's rotation and translation RMS / CRB, mean over poses, mean NEES, dof)."""
    names = trials[0]["names"]
    E = np.stack([t[key][0] for t in trials])
    rs = []
    for k, _ in enumerate(names):
        r, tr = slice(6 * k, 6 * k + 3), slice(6 * k + 3, 6 * k + 6)
        cr = math.sqrt(np.mean([np.trace(t["crb"][r, r]) for t in trials]))
        ct = math.sqrt(np.mean([np.trace(t["crb"][tr, tr]) for t in trials]))
        rs.append((crb_multi.rms(E[:, r]) / cr, crb_multi.rms(E[:, tr]) / ct))
    rs = np.array(rs)
    return rs.max(axis=0), rs.mean(axis=0), float(np.mean([t[key][1] for t in trials])), E.shape[1]


def tables(trials) -> str:
    lines = ["| scene | solve | worst rot RMS/CRB | worst trans RMS/CRB | mean rot | mean trans | mean NEES (dof) |",
             "|---|---|---|---|---|---|---|"]
    for s in SCENES:
        ts = [t for t in trials if t["scene"] == s]
        for label in [m for m, _ in METHODS] + ["estimate_noise", "outliers dropped"]:
            worst, mean, nees, dof = ratios(ts, label)
            lines.append(f"| {s} | {label} | {worst[0]:.3f} | {worst[1]:.3f} | {mean[0]:.3f} | {mean[1]:.3f} | "
                         f"{nees:.2f} ({dof}) |")
    lines += ["", "Noise estimated from priors too large (pixel 2.0 px, robot 0.5 deg / 2 mm), "
              "mean +- standard deviation over trials:", "",
              "| scene | pixel (px), true 0.3 | robot rotation (deg), true 0.05 | robot translation (mm), true 0.2 |"
              " rounds |", "|---|---|---|---|---|"]
    for s in SCENES:
        ts = [t for t in trials if t["scene"] == s]

        def ms(key, scale=1.0):
            v = scale * np.array([t["noise"][key] for t in ts])
            return f"{v.mean():.4g} +- {v.std():.2g}"
        lines.append(f"| {s} | {ms('pixel_px')} | {ms('robot_rotation_deg')} | {ms('robot_translation_m', 1e3)} | "
                     f"{np.mean([t['noise']['rounds'] for t in ts]):.1f} |")
    lines += ["", "Outlier test (`--outliers drop`, threshold 6 sigma):", "",
              "| scene | trials | clean data: captures named (of all) | two planted: both named | "
              "planted: others named (of all) |", "|---|---|---|---|---|"]
    for s in SCENES:
        ts = [t for t in trials if t["scene"] == s]
        n_all = sum(t["n_captures"] for t in ts)
        clean = sum(len(t["clean_named"]) for t in ts)
        both = sum(t["planted"] <= t["named"] for t in ts)
        extra = sum(len(t["named"] - t["planted"]) for t in ts)
        lines.append(f"| {s} | {len(ts)} | {clean} of {n_all} | {both} of {len(ts)} | {extra} of "
                     f"{n_all - 2 * len(ts)} |")
    return "\n".join(lines)


def section(trials, command: str, seconds: float) -> str:
    return f"""{HEADING}

Produced by `{command}` ({seconds:.0f} s on 2 cores, shared with other jobs).

Scenes `stereo` (two cameras on the tool, board on the base) and `cell` (three cameras on the
base, board on the tool) of `rwhe.datasets.synthetic_multi`, 25 captures, seed = trial index, robot
0.05 deg / 0.2 mm, corners 0.3 px.  "RMS/CRB": per pose, the RMS error over trials against the
root mean trace of its Cramer-Rao block (all robot poses unknown with their prior,
`tests/support/crb_multi.py`); the worst pose and the mean over poses.  "mean NEES" against each
solve's own covariance (expected: dof).  `linear` is the closed-form start (its covariance is the
stochastic model's at that estimate, so its NEES is expected to be large); `nonlinear` holds the
robot poses at their readings; `estimate_noise` starts from priors 6.7x (pixel) and 10x (robot)
too large; `outliers dropped` is the default outlier test after two gross errors were put in
(a robot reading turned 3 deg; one view's corners moved by (12, -9) px, in another capture).
With 50 trials an RMS/CRB ratio itself scatters by about 6 % per block (`sqrt(1 / (2 * 50 * 3))`),
so a worst pose of 1.10-1.15 here is within that; the 1.1 x CRB acceptance at 100 trials is
`bench/multi_camera.py`'s (the section "Several cameras in one graph").

{tables(trials)}
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true", help="print only, leave docs/benchmarks.md alone")
    args = ap.parse_args(argv)
    t0 = time.time()
    tasks = [(s, seed) for s in SCENES for seed in range(args.trials)]
    if args.workers <= 1:
        trials = [run_trial(t) for t in tasks]
    else:
        import multiprocessing
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            trials = pool.map(run_trial, tasks)
    seconds = time.time() - t0
    command = "python bench/multi_options.py" + (f" --trials {args.trials}" if args.trials != 50 else "")
    print(tables(trials))
    if not args.no_write:
        write_section(HEADING, section(trials, command, seconds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
