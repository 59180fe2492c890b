"""Held-out prediction, the split check and the outlier test's parity on several cameras (issue 18).

    nice -n 10 python bench/multi_holdout.py --trials 10

Scenes of :mod:`rwhe.datasets.synthetic_multi` (25 captures, seed = trial index, robot 0.05 deg /
0.2 mm, corners 0.3 px, the true priors):

- **held-out prediction** (``rwhe calibrate --cross-validate``, :mod:`rwhe.estimation.multi_validation`):
  random and blocked 5-fold folds over captures; every held-out view through the robot predicted
  from its capture's robot reading by the joint solve of the other folds, per camera: RMS error of
  the board's points in the camera (mm), corner RMS (px), mean NEES/dof.  Beside it the same held-out
  views predicted by a single-camera calibration of that camera's own training views (the same
  folds), which is what a user calibrating each camera alone gets;
- **split check** (``--split-check``) on the stereo rig: how often a spatial split disagrees on clean
  data (false alarms; the limit is set for 0.1 % over the three spatial splits), and with every
  reading moved 0.5 mm along base x, one way on each side of the median x (detections, and how
  often the interleaved control disagrees);
- **outlier parity**: single-camera datasets with 15 % and 25 % gross readings (0.3-3 deg, 1-10 mm)
  and priors 3x too loose, ``--estimate-noise``: the captures the single-camera solve and a
  one-camera rig of the same data drop (the same?), and how many of the injected ones they find.

Prints the tables and writes them into docs/benchmarks.md under the heading below (only that section).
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

HEADING = "## Several cameras: held-out prediction and the split check (issue 18)"
SCENES = ("stereo", "stereo_apart", "cell", "mixed")
READING = """
What it says: the held-out error of a view predicted from the robot reading is set by the robot's own
noise (0.2 mm, 0.05 deg at 0.45 m from the board: about 0.77 mm at the board for the cameras on the tool),
not by the calibration: one graph predicts as well as a calibration per camera, and 0.5-1.7 % better
where it has more to share (stereo_apart, the cell); its gain is in the camera-to-camera poses ("Several
cameras in one graph"). The sigmas are honest out of sample (NEES/dof 0.92-1.01 per camera, random and
blocked alike: independent robot errors make the two fold kinds agree). The split check raised no false
alarm on clean data and found the 0.5 mm field in every trial, with the interleaved control quiet. The
rig's outlier test now names exactly the single camera's captures (24 of 24 cases); against the injected
readings that test misses small gross errors once they are many (24 of 72 at 25 %, with no sound
reading named): measured before the parity (commit 35559da, the rig judging each round by the noise of
the captures left) the rig found 17 more of them, in 12 of these 24 cases, also without a wrong name, a
question for the single-camera test (issue 16), not one of several cameras.
"""


def holdout_trial(scene: str, seed: int, kind: str) -> dict:
    """Per camera: joint and separate held-out (sum of mm^2, sum of px^2 weighted by corners, corners, NEES list)."""
    from rwhe.errors import RwheError
    from rwhe.estimation.batch import solve
    from rwhe.estimation.folds import make_folds
    from rwhe.estimation.multi import solve_multi
    from rwhe.estimation.multi_validation import multi_held_out_errors
    from rwhe.estimation.options import SolveOptions
    from rwhe.estimation.validation import held_out_errors

    ds, _ = crb_multi.scene(scene, seed, n_captures=25)
    opts = SolveOptions(outliers=None)
    out: dict = {}
    for f, test in enumerate(make_folds(ds.tool_poses, 5, kind, seed)):
        held = set(test.tolist())
        train = ds.replace(captures=tuple(c for i, c in enumerate(ds.captures) if i not in held))
        joint = solve_multi(train, options=opts)
        for r in multi_held_out_errors(joint, ds, test, f):
            out.setdefault((r.camera, "joint"), []).append(r)
        for cam, board in ds.through_robot_pairs():
            full = ds.pair_dataset(cam, board)
            names = {ds.captures[i].name for i in held}
            idx = [j for j, c in enumerate(full.captures) if c.name in names]
            if not idx:               # no view of this camera in the held-out captures
                continue
            try:
                alone = solve(train.pair_dataset(cam, board), options=opts)
            except RwheError:
                continue
            out.setdefault((cam, "alone"), []).extend(held_out_errors(alone, full, idx, f))
    return out


def pooled(rows) -> tuple[float, float, float]:
    mm = math.sqrt(np.mean([r.board_error_mm ** 2 for r in rows]))
    px = math.sqrt(sum(r.reprojection_rms_px ** 2 * r.n_corners for r in rows) / sum(r.n_corners for r in rows))
    return mm, px, float(np.mean([r.nees_dof for r in rows]))


def holdout_table(trials: int) -> str:
    lines = ["| scene | folds | camera | mm joint | mm alone | px joint | px alone | NEES/dof joint | NEES/dof alone |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scene in SCENES:
        for kind in ("random", "blocked"):
            rows: dict = {}
            for s in range(trials):
                for k, v in holdout_trial(scene, s, kind).items():
                    rows.setdefault(k, []).extend(v)
            for cam in dict.fromkeys(c for c, _ in rows):
                j, a = pooled(rows[(cam, "joint")]), pooled(rows[(cam, "alone")])
                lines.append(f"| {scene} | {kind} | {cam} | {j[0]:.3f} | {a[0]:.3f} | {j[1]:.3f} | {a[1]:.3f} | "
                             f"{j[2]:.2f} | {a[2]:.2f} |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def shifted(ds, mm: float):
    x0 = np.median(ds.tool_poses[:, 0, 3])
    caps = []
    for c in ds.captures:
        T = c.tool_pose.copy()
        T[0, 3] += (1e-3 * mm) * (1 if T[0, 3] > x0 else -1)
        caps.append(replace(c, tool_pose=T))
    return ds.replace(captures=tuple(caps))


def split_table(trials: int) -> str:
    from rwhe.checks.consistency import split_check
    from rwhe.datasets.synthetic_multi import stereo_rig
    from rwhe.estimation.multi import solve_multi
    from rwhe.estimation.options import SolveOptions

    opts = SolveOptions(outliers=None)
    lines = ["| data | trials | a spatial split disagrees | interleaved disagrees | median chi2 base x (limit) |",
             "|---|---|---|---|---|"]
    for label, mm in (("clean", 0.0), ("0.5 mm flip at median x", 0.5)):
        spatial = inter = 0
        chi = []
        for s in range(trials):
            ds, _ = stereo_rig(s, n_captures=25)
            rep = split_check(shifted(ds, mm) if mm else ds, opts, solve=solve_multi)
            by = {t.name: t for t in rep.tests}
            spatial += any(not t.consistent for t in rep.spatial)
            inter += not by["interleaved"].consistent
            chi.append(by["base x"].chi2)
            limit = by["base x"].limit
        lines.append(f"| stereo, {label} | {trials} | {spatial} | {inter} | {np.median(chi):.0f} ({limit:.0f}) |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def parity_table(cases: int) -> str:
    from test_multi_outliers import rig_of

    from rwhe import Noise, solve
    from rwhe.datasets.synthetic import simulate
    from rwhe.estimation.multi import solve_multi
    from rwhe.estimation.options import SolveOptions

    true = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    loose = Noise(robot_rotation_rad=math.radians(0.15), robot_translation_m=0.0006, pixel_px=0.9)
    lines = ["| gross readings | cases | rig names = single names | injected | found | named wrongly |",
             "|---|---|---|---|---|---|"]
    for frac in (0.15, 0.25):
        same = injected = found = wrong = 0
        for seed in range(cases):
            ds, truth = simulate("eye_in_hand", n_captures=24, seed=seed, noise=true, outlier_fraction=frac,
                                 outlier_rotation_deg=(0.3, 3.0), outlier_translation_m=(0.001, 0.01))
            ds = ds.replace(noise=loose)
            a = {n for n, _ in solve(ds, estimate_noise=True).outliers}
            b = {n for n, _ in solve_multi(rig_of(ds), options=SolveOptions(estimate_noise=True)).outliers}
            t = {ds.captures[i].name for i in truth.outliers}
            same += a == b
            injected += len(t)
            found += len(b & t)
            wrong += len(b - t)
        lines.append(f"| {100 * frac:.0f} % | {cases} | {same} | {injected} | {found} | {wrong} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--no-write", action="store_true", help="print only; leave docs/benchmarks.md alone")
    a = ap.parse_args(argv)
    t0 = time.time()
    hold = holdout_table(a.trials)
    split = split_table(a.trials)
    par = parity_table(12)
    text = f"""{HEADING}

`nice -n 10 python bench/multi_holdout.py --trials {a.trials}` ({time.time() - t0:.0f} s on the 2-core machine).
Scenes of `rwhe.datasets.synthetic_multi`, 25 captures, robot 0.05 deg / 0.2 mm, corners 0.3 px, the true
priors, seed = trial index.

**Held-out prediction** (`rwhe calibrate rig.yaml --cross-validate`): 5 folds over captures; every held-out
view through the robot predicted from its capture's robot reading alone. *joint*: the one-graph solve of
the other folds; *alone*: a single-camera calibration of that camera's own views in the same training
folds. mm: RMS 3D error of the board's points in the camera; px: corner RMS; NEES/dof near 1: the sigmas
predict the held-out errors. The camera on the stand of `mixed` sees the board on the base: no robot
chain, not scored.

{hold}

**Split check** (`--split-check`, the joint solve of each half; chi2 over 18 components):

{split}

**Outlier parity** (single-camera datasets, 24 captures, priors 3x too loose, `--estimate-noise`, gross
readings 0.3-3 deg and 1-10 mm; seeds 0-11): the single-camera solve and a one-camera rig of the same
data; found / named wrongly are the rig's against the injected readings.

{par}
"""
    if a.trials == 10:               # the reading of the figures measured at this size (docs/benchmarks.md)
        text += READING
    print(text)
    if not a.no_write:
        write_section(HEADING, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
