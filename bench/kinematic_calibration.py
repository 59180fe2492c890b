"""Monte Carlo acceptance of the kinematic calibration (issue 15, item 2) and its solve time.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/kinematic_calibration.py --trials 100
    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/kinematic_calibration.py --timing

Per robot (UR5e, FR3) and setup (eye-in-hand, eye-to-hand), ``--trials`` seeded scenes of
:func:`rwhe.datasets.synthetic_kinematics.simulate_kinematic` (true parameters off the nominal by
+-0.5 mm / 0.05 deg each, joint noise 0.005 deg, corners 0.3 px, 30 captures), each solved with
``calibrate_kinematics="geometric"`` (default options otherwise).  Per trial:

- the free parameters against the truth in the calibration's terms
  (:func:`rwhe.datasets.synthetic_kinematics.equivalent_parameters`): ``|z| <= 3`` per parameter and the
  NEES/dof of all of them;
- held-out prediction at 30 new joint configurations of the same scene (readings with the same
  noise): RMS over them of the board points' 3D error (mm, camera frame) against the TRUE
  ``T_camera_board``, for the calibrated kinematics, the floor (today's solve given the TRUE
  chain's tool poses, the robot sigmas those of the joint noise at the tool) and today's solve
  with the nominal chain; and the prediction's NEES/dof.

The public sets with joints (random and blocked folds, beside OpenCV's closed forms): bench/kinematic_holdout.py.

``--timing``: 100 captures (UR5e, eye-in-hand), the geometric solve against today's hand-eye
solve on the same captures (best of 3, outliers on as by default, and off).

The trial, the summary and the acceptance are ``tests/support/kinematic_trials.py`` (shared with
``tests/test_kinematic_calibration.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rwhe import SolveOptions, solve  # noqa: E402
from rwhe.datasets.synthetic_kinematics import simulate_kinematic  # noqa: E402
from support.kinematic_trials import CASES, passes, summary, trial  # noqa: E402


def timing(n: int = 100, repeats: int = 3) -> dict:
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=n, seed=0)
    out = {"captures": n}
    for label, opts in (("default", SolveOptions()), ("outliers_off", SolveOptions(outliers=None))):
        for kind, o in (("hand_eye", opts), ("geometric", replace(opts, calibrate_kinematics="geometric"))):
            best = math.inf
            for _ in range(repeats):
                t = time.perf_counter()
                solve(ds, options=o)
                best = min(best, time.perf_counter() - t)
            out[f"{label}_{kind}_s"] = best
        out[f"{label}_ratio"] = out[f"{label}_geometric_s"] / out[f"{label}_hand_eye_s"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--cases", nargs="*", default=[f"{r}:{s}" for r, s in CASES])
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--out", help="write every trial's row and the summaries (JSON)")
    a = ap.parse_args(argv)
    if a.timing:
        print(json.dumps(timing(), indent=1))
        return 0
    doc = {}
    for case in a.cases:
        robot, setup = case.split(":")
        t = time.perf_counter()
        rows = [trial(robot, setup, seed) for seed in range(a.trials)]
        s = summary(rows)
        s["seconds"] = time.perf_counter() - t
        s["passes"] = passes(s)
        doc[case] = {"summary": s, "rows": rows}
        print(case, json.dumps(s), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(doc, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
