"""Speed of the batch solve, as a ratio to OpenCV's PnP + calibrateHandEye in the same run.

    python bench/speed.py [--captures 30] [--repeats 30]

Prints the median and p90 wall time of rwhe's stochastic solve (PnP
initialisation, closed form, Levenberg-Marquardt, marginal covariance) and
of OpenCV's pipeline (solvePnP per capture, then calibrateHandEye PARK) on
the same synthetic 30 x 88-corner eye-in-hand data, and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from rwhe import solve
from rwhe.datasets.synthetic import simulate
from rwhe.vision.pnp import clear_pnp_memo


def opencv_pipeline(ds):
    Rg, tg, Rt, tt = [], [], [], []
    for c in ds.captures:
        obj = ds.board.lookup(c.corners.ids)
        ok, rvec, tvec = cv2.solvePnP(obj, c.corners.uv, ds.camera.K, ds.camera.dist)
        Rt.append(cv2.Rodrigues(rvec)[0])
        tt.append(tvec)
        Rg.append(c.tool_pose[:3, :3])
        tg.append(c.tool_pose[:3, 3:4])
    return cv2.calibrateHandEye(Rg, tg, Rt, tt, method=cv2.CALIB_HAND_EYE_PARK)


def rwhe_solve(ds):
    """rwhe's default stochastic solve of ``ds`` as a first solve of these data: the PnP poses a
    process remembers (rwhe.vision.pnp) forgotten first, so every repeat pays for its PnP as
    OpenCV's pipeline does."""
    clear_pnp_memo()
    return solve(ds, "stochastic")


def timed(fn, repeats):
    fn()                                     # warm up (imports, caches)
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--captures", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    ds, _ = simulate("eye_in_hand", n_captures=args.captures, seed=3)
    n_corners = sum(len(c.corners) for c in ds.captures)
    ours = timed(lambda: rwhe_solve(ds), args.repeats)
    cv = timed(lambda: opencv_pipeline(ds), args.repeats)
    q = lambda xs, p: float(np.percentile(xs, p)) * 1e3
    print(f"data: eye_in_hand, {len(ds)} captures, {n_corners} corners")
    print(f"rwhe stochastic (init + LM + marginals): median {q(ours, 50):.1f} ms, p90 {q(ours, 90):.1f} ms")
    print(f"OpenCV PnP + calibrateHandEye PARK:      median {q(cv, 50):.1f} ms, p90 {q(cv, 90):.1f} ms")
    print(f"ratio rwhe / OpenCV (median): {statistics.median(ours) / statistics.median(cv):.2f}")


if __name__ == "__main__":
    main()
