"""Hand-eye accuracy on rendered chessboard images: the pixel noise the default assumes (issue 14, item 2).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/renders.py [--scenes 20] [--captures 20] [--no-cache]
        [--robot-deg 0.05 --robot-mm 0.5] [--priors generated|rwhe-default] [--camera 800x600|1280x960]

Per scene (seed 0 .. scenes-1): :func:`rwhe.datasets.synthetic.simulate` (eye-in-hand, its 11 x 8
chessboard of 20 mm squares, the hemisphere plan at 0.45 m cut to ``--captures`` views, independent
robot noise, by default at rwhe's default robot sigmas, 0.05 deg / 0.5 mm; the solve's priors are the
generated robot sigmas, or with ``--priors rwhe-default`` rwhe's ``Noise()`` whatever was generated,
and rwhe's default pixel prior of 0.5 px in both); every capture's true ``T_camera_board`` rendered by
:func:`rwhe.vision.render.render_board` (an 800 x 600 camera, f = 600 px, k1 = -0.10, or
with ``--camera 1280x960`` simulate()'s own camera; the renderer's
defaults: 3 x 3 supersampling, blur 0.6 px, lighting gradient 0.3, Gaussian image noise 2 grey levels,
the image's generator seeded with (scene, capture)), the corners detected by
:func:`rwhe.vision.detection.detect` (the CLI's chessboard detector, its default ``region`` accuracy)
and their symmetric order decided by :func:`rwhe.vision.resolve_symmetry` as the CLI does; those
corners replace simulate()'s.  A view that does not show the whole board, or whose board the detector
misses, is left out (the count is printed).

Variants, each X = T_tool_camera against the truth (translation error mm, rotation error deg; NEES/dof
of X from ``result.covariance[:6, :6]`` with the error ``Log(inv(X_true) X_est)``, GTSAM Pose3 tangent,
rotation first): the default ``solve(ds)``; ``estimate_noise=True``; ``robot_errors="auto"`` with and
without it; the independent model with the pixel prior set to the PnP pixel sigma
(:func:`rwhe.estimation.noise.pnp_pixel_sigma`), and (an oracle, for the diagnosis) to the scene's true
corner RMS; OpenCV's five closed forms through rwhe's linear
method (no outlier test, no covariance), the best single one in hindsight (lowest translation RMS over
the scenes) and the per-scene best.  Also per scene: the detector's corner error (RMS px against
:func:`rwhe.vision.render.true_corners`, each view in the nearer of its two orders) and the PnP sigma.

The detected corners are cached in /tmp/rwhe-renders/<key>.npz (key: every parameter above), so a
rerun only solves.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe import solve  # noqa: E402
from rwhe.datasets.synthetic import default_board, default_camera, simulate  # noqa: E402
from rwhe.estimation.noise import pnp_pixel_sigma  # noqa: E402
from rwhe.estimation.options import SolveOptions  # noqa: E402
from rwhe.geometry import inverse, pose_difference, se3_log  # noqa: E402
from rwhe.problem import Camera, Corners, Noise  # noqa: E402
from rwhe.setups import camera_board  # noqa: E402

CAMERAS = {"800x600": Camera(np.array([[600.0, 0, 400.0], [0, 600.0, 300.0], [0, 0, 1]]),
                np.array([-0.10, 0.05, 0.0005, -0.0003, 0.0]), (800, 600)),
           "1280x960": default_camera()}      # simulate()'s own camera
CAMERA = CAMERAS["800x600"]
BOARD = default_board()
RENDER = dict(supersample=3, blur_px=0.6, noise_sigma=2.0, gradient=0.3)
CLOSED = ("tsai", "park", "horaud", "andreff", "daniilidis")
VARIANTS = ("default", "estimate_noise", "auto", "auto + estimate_noise", "independent, PnP pixel sigma",
            "independent, true corner RMS (oracle)")


def cache_key(args) -> str:
    text = repr((CAMERA.K.tolist(), CAMERA.dist.tolist(), CAMERA.image_size, BOARD.cols, BOARD.rows, BOARD.square,
                 sorted(RENDER.items()), args.captures, "detect-region-v1"))
    # not the robot noise: simulate() draws the plan and the unknowns before it, so the true views are the same
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def noise(args) -> Noise:
    """The generated robot noise; the solve's priors unless ``--priors rwhe-default``."""
    return Noise(robot_rotation_rad=math.radians(args.robot_deg), robot_translation_m=args.robot_mm / 1e3)


def detect_scene(seed: int, args):
    """The scene's detected corners: (uv (n, 88, 2) in the detector's canonical order, NaN where the
    view is left out), and the true corners (n, 88, 2)."""
    from rwhe.vision import detection as V
    from rwhe.vision.render import render_board, true_corners

    ds, truth = simulate("eye_in_hand", n_captures=args.captures, seed=seed, noise=noise(args), camera=CAMERA,
                         board=BOARD)
    T = camera_board(ds.setup, truth.tool_poses, truth.X, truth.Z)
    n, m = len(T), len(BOARD.ids)
    uv = np.full((n, m, 2), np.nan)
    true_uv = np.full((n, m, 2), np.nan)
    for i, t in enumerate(T):
        tc = true_corners(BOARD, CAMERA, t)
        if len(tc.ids) < m:
            continue
        true_uv[i] = tc.uv
        img = render_board(BOARD, CAMERA, t, rng=np.random.default_rng([seed, i]), **RENDER)
        rep = V.detect(img, BOARD, camera=CAMERA)
        if rep.found and rep.n_corners == m:
            uv[i] = rep.corners.uv
    return uv, true_uv


def scene_corners(seed: int, args):
    path = Path("/tmp/rwhe-renders") / f"{cache_key(args)}-{seed}.npz"
    if not args.no_cache and path.exists():
        z = np.load(path)
        return z["uv"], z["true_uv"]
    uv, true_uv = detect_scene(seed, args)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, uv=uv, true_uv=true_uv)
    return uv, true_uv


def x_errors(truth_X, res):
    rot, dt = pose_difference(truth_X, res.X)
    nees = float("nan")
    if res.covariance is not None:
        e = se3_log(inverse(truth_X) @ res.X)
        nees = float(e @ np.linalg.solve(res.covariance[:6, :6], e)) / 6
    return 1e3 * dt, math.degrees(rot), nees


def run_scene(seed: int, args) -> dict:
    from rwhe.vision import resolve_symmetry

    t0 = time.perf_counter()
    uv, true_uv = scene_corners(seed, args)
    ds, truth = simulate("eye_in_hand", n_captures=args.captures, seed=seed, noise=noise(args), camera=CAMERA,
                         board=BOARD)
    if args.priors == "rwhe-default":
        ds = ds.replace(noise=Noise())
    from rwhe.vision.render import true_corners
    T = camera_board(ds.setup, truth.tool_poses, truth.X, truth.Z)
    keep = [i for i in range(len(uv)) if np.isfinite(uv[i]).all()]
    for i in keep[:1]:                         # the cache is this scene's
        assert np.allclose(true_corners(BOARD, CAMERA, T[i]).uv, true_uv[i], atol=1e-9), "stale cache"
    err, truth_order = [], []
    for i in keep:
        e1, e2 = uv[i] - true_uv[i], uv[i][::-1] - true_uv[i]
        truth_order.append(bool(np.sum(e2 ** 2) < np.sum(e1 ** 2)))     # True: the truth is the reversed order
        err.append(e2 if truth_order[-1] else e1)
    caps = tuple(dataclasses.replace(ds.captures[i], corners=Corners(BOARD.ids, uv[i])) for i in keep)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds, flipped = resolve_symmetry(ds.replace(captures=caps))
    # views whose resolved order differs from the truth's, up to the one global flip X does not see
    wrong = sum((k in flipped) != t for k, t in enumerate(truth_order))
    wrong = min(wrong, len(keep) - wrong)
    out = {"seed": seed, "views": len(keep), "of": len(uv), "symmetry_wrong": wrong,
           "corner_rms_px": float(np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1)))),
           "pnp_px": pnp_pixel_sigma(ds), "x": {}, "secs": {}}
    opts = {"default": {}, "estimate_noise": dict(estimate_noise=True), "auto": dict(robot_errors="auto"),
            "auto + estimate_noise": dict(robot_errors="auto", estimate_noise=True)}
    for name in VARIANTS + CLOSED:
        s = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if name in opts:
                    res = solve(ds, **opts[name])
                elif name in CLOSED:
                    res = solve(ds, options=SolveOptions(method="linear", init=name, outliers=None, covariance=False))
                else:
                    px = out["pnp_px"] if "PnP" in name else out["corner_rms_px"]
                    res = solve(ds.replace(noise=dataclasses.replace(ds.noise, pixel_px=px)))
        except Exception as e:  # noqa: BLE001 - a closed form that cannot fit the scene is reported, not fatal
            out["x"][name] = (float("nan"),) * 3
            out.setdefault("failed", []).append(f"{name}: {type(e).__name__}")
            continue
        out["secs"][name] = time.perf_counter() - s
        out["x"][name] = x_errors(truth.X, res)
        if name == "estimate_noise" and res.noise_estimated is not None:
            out["pixel_estimated"] = res.noise_estimated.get("pixel_px")
        if name.startswith("auto"):
            out.setdefault("auto_model", []).append(res.extra.get("robot_errors", {}).get("model", "?"))
        if name == "auto":
            out["auto_pnp_px"] = res.extra.get("robot_errors", {}).get("pixel_px_pnp")
    out["wall"] = time.perf_counter() - t0
    return out


def rms(v) -> float:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v ** 2))) if len(v) else float("nan")


def report(rows, wall, args) -> list[str]:
    tr = {k: np.array([r["x"][k][0] for r in rows]) for k in VARIANTS + CLOSED}
    rot = {k: np.array([r["x"][k][1] for r in rows]) for k in VARIANTS + CLOSED}
    nees = {k: np.array([r["x"][k][2] for r in rows]) for k in VARIANTS}
    best_name = min(CLOSED, key=lambda k: rms(tr[k]) if np.isfinite(tr[k]).all() else math.inf)
    per_best = np.array([np.nanmin([tr[k][j] for k in CLOSED]) for j in range(len(rows))])
    per_best_rot = np.array([rot[min((k for k in CLOSED if np.isfinite(tr[k][j])), key=lambda k: tr[k][j])][j]
                             for j in range(len(rows))])
    bt, br = rms(tr[best_name]), rms(rot[best_name])
    lines = ["| variant | X translation RMS (mm) | mean (mm) | X rotation RMS (deg) | translation / OpenCV's best | "
             "rotation / OpenCV's best | scenes with less translation error than OpenCV's best | "
             "mean NEES/dof of X (6) | mean s per solve |",
             "|---|---|---|---|---|---|---|---|---|"]
    for k in VARIANTS + CLOSED:
        ok = int(np.isfinite(tr[k]).sum())
        fails = "" if ok == len(rows) else f" (failed in {len(rows) - ok} of {len(rows)} scenes)"
        ne = f"{np.nanmean(nees[k]):.2f}" if k in nees else "-"
        secs = np.mean([r["secs"][k] for r in rows if k in r["secs"]]) if ok else float("nan")
        label = f"`solve(ds)` {k}" if k in VARIANTS else f"OpenCV {k}{' (best in hindsight)' if k == best_name else ''}"
        mean = float(np.mean(tr[k][np.isfinite(tr[k])])) if ok else float("nan")
        lines.append(f"| {label}{fails} | {rms(tr[k]):.3f} | {mean:.3f} | {rms(rot[k]):.4f} | "
                     f"{rms(tr[k]) / bt:.3f} | {rms(rot[k]) / br:.3f} | {int(np.sum(tr[k] < tr[best_name]))} | "
                     f"{ne} | {secs:.2f} |")
    lines.append(f"| OpenCV per-scene best (oracle) | {rms(per_best):.3f} | {per_best.mean():.3f} | "
                 f"{rms(per_best_rot):.4f} | "
                 f"{rms(per_best) / bt:.3f} | {rms(per_best_rot) / br:.3f} | - | - | - |")
    c = np.array([r["corner_rms_px"] for r in rows])
    p = np.array([r["pnp_px"] for r in rows])
    pe = np.array([r.get("pixel_estimated", np.nan) for r in rows], float)
    picks = [m for r in rows for m in r.get("auto_model", [])]
    lines += ["", f"Detector corner error against the truth: RMS over scenes {rms(c):.3f} px (per scene "
              f"{c.min():.3f} .. {c.max():.3f}); PnP pixel sigma mean {p.mean():.3f} px ({p.min():.3f} .. "
              f"{p.max():.3f}); `estimate_noise`'s pixel sigma mean {np.nanmean(pe):.3f} px. Views used "
              f"{sum(r['views'] for r in rows)} of {sum(r['of'] for r in rows)}; symmetric order resolved "
              f"wrongly in {sum(r['symmetry_wrong'] for r in rows)} views. `auto` chose "
              + ", ".join(f"{m} {picks.count(m)}x" for m in sorted(set(picks)))
              + f" (over both auto variants). Wall time of the whole bench {wall:.0f} s "
              f"({args.scenes} scenes, {args.captures} captures each)."]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--captures", type=int, default=20)
    ap.add_argument("--robot-deg", type=float, default=math.degrees(Noise().robot_rotation_rad))
    ap.add_argument("--robot-mm", type=float, default=1e3 * Noise().robot_translation_m)
    ap.add_argument("--priors", choices=("generated", "rwhe-default"), default="generated",
                    help="the solve's robot priors: the generated sigmas (default) or rwhe's Noise() whatever "
                         "was generated; the pixel prior is rwhe's default 0.5 px in both")
    ap.add_argument("--camera", choices=tuple(CAMERAS), default="800x600",
                    help="800x600 (f = 600 px, default) or simulate()'s 1280x960 camera (f = 1000 px)")
    ap.add_argument("--no-cache", action="store_true", help="render and detect again")
    args = ap.parse_args()
    global CAMERA
    CAMERA = CAMERAS[args.camera]
    t0 = time.perf_counter()
    rows = []
    short = {"default": "def", "estimate_noise": "en", "auto": "auto", "auto + estimate_noise": "auto+en",
             "independent, PnP pixel sigma": "pnp", "independent, true corner RMS (oracle)": "oracle"}
    print(f"robot noise {args.robot_deg:g} deg / {args.robot_mm:g} mm, priors {args.priors}, camera {args.camera}")
    print("scene views corner_px pnp_px | X translation error mm: " + " ".join(short.values()) + " "
          + " ".join(CLOSED) + " | rotation deg def en pnp daniilidis | auto model", flush=True)
    for seed in range(args.scenes):
        r = run_scene(seed, args)
        rows.append(r)
        t = " ".join(f"{r['x'][k][0]:.3f}" for k in VARIANTS + CLOSED)
        a = " ".join(f"{r['x'][k][1]:.4f}" for k in ("default", "estimate_noise", "independent, PnP pixel sigma",
                                                     "daniilidis"))
        print(f"{seed} {r['views']}/{r['of']} {r['corner_rms_px']:.3f} {r['pnp_px']:.3f} | {t} | {a} | "
              f"{'/'.join(r.get('auto_model', []))} {r.get('failed', '')} ({r['wall']:.1f} s)", flush=True)
    print("\n" + "\n".join(report(rows, time.perf_counter() - t0, args)))


if __name__ == "__main__":
    main()
