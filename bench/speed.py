"""Speed of the batch solve, as a ratio to OpenCV's PnP + calibrateHandEye in the same run.

    python bench/speed.py [--captures 30] [--repeats 30] [--seed 3] [--screen-ab]

Prints the median and p90 wall time of rwhe's stochastic solve (PnP
initialisation, closed form, Levenberg-Marquardt, marginal covariance, the
outlier test) and of OpenCV's pipeline (solvePnP per capture, then
calibrateHandEye PARK) on the same synthetic 30 x 88-corner eye-in-hand data,
their repeats interleaved, and their ratios of wall and of CPU time (the CPU
ratio moves less when other jobs share the machine).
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


def rwhe_solve(ds, robot_errors=None):
    """rwhe's default stochastic solve of ``ds`` (``robot_errors``: that model instead of the default's) as a
    first solve of these data: the PnP poses a process remembers (rwhe.vision.pnp) forgotten first, so every
    repeat pays for its PnP as OpenCV's pipeline does."""
    clear_pnp_memo()
    return solve(ds, "stochastic", **({} if robot_errors is None else {"robot_errors": robot_errors}))


def timed(fn, repeats):
    fn()                                     # warm up (imports, caches)
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def timed_pair(fa, fb, repeats):
    """Wall and CPU seconds (process time: every thread of this process) of ``fa`` and ``fb``, their
    repeats interleaved so that a load that comes and goes on a shared machine meets both alike:
    ``((wall a, cpu a), (wall b, cpu b))``, lists."""
    fa(), fb()                               # warm up (imports, caches)
    out = ([], [], [], [])
    for r in range(repeats):
        for j in ((0, 1) if r % 2 == 0 else (1, 0)):
            f = (fa, fb)[j]
            t, c = time.perf_counter(), time.process_time()
            f()
            out[2 * j].append(time.perf_counter() - t)
            out[2 * j + 1].append(time.process_time() - c)
    return (out[0], out[1]), (out[2], out[3])


def rwhe_solve_unscreened(ds):
    """:func:`rwhe_solve` with the outlier test's deletion screen off (rwhe.estimation.deletion):
    the robust fit always runs, as before issue 16's screen."""
    import rwhe.estimation.outliers as O

    O.SCREEN = False
    try:
        return rwhe_solve(ds)
    finally:
        O.SCREEN = True


def screen_ab(ds, repeats):
    """rwhe with and without the deletion screen and OpenCV's pipeline, repeats interleaved in
    rotating order; prints medians and the ratios to OpenCV of the same run."""
    fns = {"rwhe, screen on": lambda: rwhe_solve(ds), "rwhe, screen off": lambda: rwhe_solve_unscreened(ds),
           "OpenCV PnP + PARK": lambda: opencv_pipeline(ds)}
    for f in fns.values():
        f()                                  # warm up
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    names = list(fns)
    for r in range(repeats):
        for k in names[r % 3:] + names[:r % 3]:
            t, c = time.perf_counter(), time.process_time()
            fns[k]()
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    cv, cvc = statistics.median(wall[names[2]]), statistics.median(cpu[names[2]])
    for k in names:
        w, c = statistics.median(wall[k]), statistics.median(cpu[k])
        print(f"{k:22s} median {w * 1e3:6.1f} ms wall, {c * 1e3:6.1f} ms CPU; ratio to OpenCV {w / cv:.2f} wall, "
              f"{c / cvc:.2f} CPU")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--captures", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--screen-ab", action="store_true",
                    help="time rwhe with and without the outlier test's deletion screen beside OpenCV")
    args = ap.parse_args()
    ds, _ = simulate("eye_in_hand", n_captures=args.captures, seed=args.seed)
    n_corners = sum(len(c.corners) for c in ds.captures)
    if args.screen_ab:
        print(f"data: eye_in_hand, {len(ds)} captures, {n_corners} corners, seed {args.seed}; {args.repeats} "
              "repeats each, interleaved")
        screen_ab(ds, args.repeats)
        return
    (ours, ours_cpu), (cv, cv_cpu) = timed_pair(lambda: rwhe_solve(ds), lambda: opencv_pipeline(ds), args.repeats)
    q = lambda xs, p: float(np.percentile(xs, p)) * 1e3
    print(f"data: eye_in_hand, {len(ds)} captures, {n_corners} corners; {args.repeats} repeats each, interleaved")
    print(f"rwhe stochastic (init + LM + marginals): median {q(ours, 50):.1f} ms, p90 {q(ours, 90):.1f} ms "
          f"(CPU median {q(ours_cpu, 50):.1f} ms)")
    print(f"OpenCV PnP + calibrateHandEye PARK:      median {q(cv, 50):.1f} ms, p90 {q(cv, 90):.1f} ms "
          f"(CPU median {q(cv_cpu, 50):.1f} ms)")
    print(f"ratio rwhe / OpenCV (median): {statistics.median(ours) / statistics.median(cv):.2f} wall, "
          f"{statistics.median(ours_cpu) / statistics.median(cv_cpu):.2f} CPU")


if __name__ == "__main__":
    main()
