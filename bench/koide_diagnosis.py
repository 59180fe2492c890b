"""Why Koide's chessboard sets (koide3_st_handeye_graph_pr8 calib_a, calib_b) predict held-out captures at
8-10 px against 0.3 px of corner noise (issue 14): measurements, one part per hypothesis.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/koide_diagnosis.py [--parts ...] [--out koide.json]

Parts (``--parts``, default all):

- ``pnp``: each capture's PnP reprojection RMS (px) with the given intrinsics (camera_info.yaml), with
  its distortion set to zero, and with intrinsics calibrated from the two sessions' own chessboard views
  (OpenCV calibrateCamera, the given K as the start); the image's sharpness in the board's box (variance
  of the Laplacian) and the board's distance.  A wrong camera model shows as a PnP residual above the
  corner noise, or as a depth-dependent error of the board pose that PnP does not see.
- ``motion``: the hand-eye invariants of every pair of captures, which no X can change: a tool motion
  ``M = inv(B_j) B_i`` and the camera motion ``N = C_j inv(C_i)`` it makes (``M X = X N``) share their
  rotation angle and their translation along the rotation axis.  Per capture the median over its pairs
  of the angle and axial-translation mismatch: a few bad captures stand out, a robot that errs
  everywhere (or a pose recorded at another time than the image) does not.
  Also: the signed angle mismatch fitted as a rotation scale error (slope on the motion's angle), and the
  mismatch by the captures' index gap (a drift over the session makes captures far apart in time err more).
- ``heldout``: random and blocked 5-fold held-out RMS (px) and NEES/dof, per capture too, with the
  given intrinsics, with ``refine_intrinsics``, with ``estimate_noise``, with the intrinsics of ``pnp``'s
  calibration and with the robot sigmas x5; the spatial split check of each.
- ``scales``: the default solve with the loader's robot sigmas scaled by each of ``--scales``: split check,
  held-out RMS and NEES/dof, ``estimate_noise``'s robot noise; then X of calib_a and calib_b, each at the
  scale whose split check is nearest NEES/dof 1, compared (chi-square of their difference, 6 dof).
- ``sessions``: X (T_tool_camera) from each session alone (the two chessboard sets and the two small
  ChArUco sets, which have their own camera files), with sigmas: a camera that moved on its mount
  between sessions shows as X differing beyond them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT.parent / "shared" / "datasets" / "koide3_st_handeye_graph_pr8"
CHESS = ("calib_a", "calib_b")


def load(session: str):
    from rwhe.datasets.public_more import load_koide

    return load_koide(FOLDER, session=session)


def _pnp_rms(cv2, obj, uv, K, dist):
    ok, rvec, tvec = cv2.solvePnP(obj, uv, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - uv) ** 2, 1)))), float(np.linalg.norm(tvec))


def self_calibration(sets: dict):
    """Intrinsics from the chessboard sessions' own corners (OpenCV calibrateCamera, 5 distortion
    coefficients, the given K as the start): (K, dist, RMS px)."""
    import cv2

    obj, img, size, K0, d0 = [], [], None, None, None
    for ds in sets.values():
        K0, d0, size = ds.camera.K, ds.camera.dist, ds.camera.image_size
        for c in ds.captures:
            obj.append(ds.board.lookup(c.corners.ids).astype(np.float32))
            img.append(c.corners.uv.astype(np.float32))
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, tuple(int(v) for v in size), K0.copy(), d0.copy().reshape(1, -1),
                                             flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    return K, dist.reshape(-1), float(rms)


def part_pnp(sets: dict, K_self, d_self) -> dict:
    import cv2

    out = {}
    for s, ds in sets.items():
        rows = []
        for c in ds.captures:
            obj = ds.board.lookup(c.corners.ids).astype(float)
            uv = c.corners.uv.astype(float)
            given, dist_m = _pnp_rms(cv2, obj, uv, ds.camera.K, ds.camera.dist)
            nodist, _ = _pnp_rms(cv2, obj, uv, ds.camera.K, np.zeros(5))
            own, _ = _pnp_rms(cv2, obj, uv, K_self, d_self)
            gray = cv2.imread(c.image, cv2.IMREAD_GRAYSCALE)
            x0, y0 = np.floor(uv.min(0)).astype(int)
            x1, y1 = np.ceil(uv.max(0)).astype(int)
            sharp = float(cv2.Laplacian(gray[max(y0, 0):y1, max(x0, 0):x1], cv2.CV_64F).var())
            rows.append({"name": c.name, "given_px": given, "no_distortion_px": nodist, "self_calibrated_px": own,
                         "sharpness": sharp, "distance_m": dist_m, "corners": len(uv)})
        out[s] = rows
    return out


def _invariants(T):
    """(rotation angle rad, translation along the rotation axis m) of a rigid motion."""
    from rwhe.geometry import so3_log

    w = so3_log(T[:3, :3])
    th = float(np.linalg.norm(w))
    return th, float(T[:3, 3] @ (w / th)) if th > 1e-9 else 0.0


def part_motion(sets: dict) -> dict:
    from rwhe.estimation.observations import observed_board_poses
    from rwhe.setups import invert

    out = {}
    for s, ds in sets.items():
        B = ds.tool_poses
        C, _ = observed_board_poses(ds)
        n = len(B)
        dth = np.full((n, n), np.nan)
        dd = np.full((n, n), np.nan)
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                tm, dm = _invariants(invert(B[j]) @ B[i])
                tn, dn = _invariants(C[j] @ invert(C[i]))
                if tm < math.radians(5):           # the axis (and the axial translation) poorly defined
                    continue
                dth[i, j] = math.degrees(tm - tn)
                dd[i, j] = 1e3 * (dm - dn)
        # smooth or not: a kinematic error makes near poses err alike (small mismatch for small motions)
        size = np.array([[math.degrees(_invariants(invert(B[j]) @ B[i])[0]) for j in range(n)] for i in range(n)])
        gap = np.linalg.norm(B[:, None, :3, 3] - B[None, :, :3, 3], axis=-1)
        iu = np.triu_indices(n, 1)
        ok = np.isfinite(dth[iu])
        bins = {}
        for lo, hi in ((5, 15), (15, 30), (30, 60), (60, 180)):
            sel = ok & (size[iu] >= lo) & (size[iu] < hi)
            if sel.any():
                bins[f"{lo}-{hi} deg"] = {"pairs": int(sel.sum()),
                                          "rms_angle_deg": float(np.sqrt(np.mean(dth[iu][sel] ** 2))),
                                          "rms_axial_mm": float(np.sqrt(np.mean(dd[iu][sel] ** 2))),
                                          "median_gap_mm": float(1e3 * np.median(gap[iu][sel]))}
        rows = [{"name": c.name, "median_angle_deg": float(np.nanmedian(np.abs(dth[i]))),
                 "median_axial_mm": float(np.nanmedian(np.abs(dd[i])))} for i, c in enumerate(ds.captures)]
        # a rotation scale error would make the signed angle mismatch proportional to the motion's angle
        th, sg = size[iu][ok], dth[iu][ok]
        k = float(np.sum(th * sg) / np.sum(th ** 2))
        scale = {"slope_percent": 100 * k, "rms_deg": float(np.sqrt(np.mean(sg ** 2))),
                 "rms_after_deg": float(np.sqrt(np.mean((sg - k * th) ** 2)))}
        idx = np.array([int(c.name[:3]) for c in ds.captures])
        lag = np.abs(idx[:, None] - idx[None, :])[iu][ok]
        by_gap = {}
        for lo, hi in ((1, 3), (3, 8), (8, 1000)):
            sel = (lag >= lo) & (lag < hi)
            if sel.any():
                by_gap[f"{lo}-{hi - 1}"] = {"pairs": int(sel.sum()), "median_motion_deg": float(np.median(th[sel])),
                                            "rms_angle_deg": float(np.sqrt(np.mean(sg[sel] ** 2)))}
        out[s] = {"rows": rows, "by_motion": bins, "scale_fit": scale, "by_index_gap": by_gap,
                  "all_pairs_rms_angle_deg": float(np.sqrt(np.nanmean(dth ** 2))),
                  "all_pairs_rms_axial_mm": float(np.sqrt(np.nanmean(dd ** 2)))}
    return out


def part_heldout(sets: dict, K_self, d_self, split: bool = True) -> dict:
    from rwhe import SolveOptions
    from rwhe.checks.consistency import split_check
    from rwhe.estimation.validation import cross_validate
    from rwhe.problem import Camera

    out = {}
    for s, ds in sets.items():
        own = ds.replace(camera=Camera(K_self, d_self, ds.camera.image_size))
        variants = {"given intrinsics": (ds, SolveOptions()),
                    "refine_intrinsics": (ds, SolveOptions(refine_intrinsics=True)),
                    "estimate_noise": (ds, SolveOptions(estimate_noise=True)),
                    "self-calibrated intrinsics": (own, SolveOptions()),
                    "given, robot sigmas x5": (scaled(ds, 5.0), SolveOptions())}
        out[s] = {}
        for label, (d, opt) in variants.items():
            t0 = time.perf_counter()
            rec = {}
            for kind in ("random", "blocked"):
                cv = cross_validate(d, opt, 5, kind)
                rec[kind] = {"px": cv.rms_px, "mm": cv.rms_mm, "nees": cv.mean_nees_dof,
                             "per_capture_px": {r.name: r.reprojection_rms_px for r in cv.rows}}
            full = __import__("rwhe").solve(d, options=opt)
            rec["X_t_mm"] = (1e3 * full.X[:3, 3]).tolist()
            rec["outliers"] = [o.name for o in getattr(full, "outliers", ()) or ()]
            if split:
                rep = split_check(d, opt)
                rec["split"] = [(t.name, round(t.chi2, 1), round(t.limit, 1), round(t.chi2 / t.dof, 2) if t.dof
                                 else None) for t in rep.tests]
            rec["seconds"] = time.perf_counter() - t0
            out[s][label] = rec
    return out


def scaled(ds, f: float):
    """``ds`` with the robot sigmas of its noise scaled by ``f``."""
    n = ds.noise
    return ds.replace(noise=replace(n, robot_rotation_rad=f * n.robot_rotation_rad,
                                    robot_translation_m=f * n.robot_translation_m))


def part_scales(sets: dict, scales) -> dict:
    from rwhe import solve
    from rwhe.checks.consistency import split_check
    from rwhe.estimation.validation import cross_validate
    from rwhe.geometry import se3_log

    out, best = {}, {}
    for s, ds in sets.items():
        en = solve(ds, estimate_noise=True).noise
        out[s] = {"estimate_noise": {"robot_deg": math.degrees(en.robot_rotation_rad),
                                     "robot_mm": 1e3 * en.robot_translation_m, "pixel_px": en.pixel_px}}
        for f in scales:
            d = scaled(ds, f)
            rep = split_check(d)
            cv = {kind: cross_validate(d, None, 5, kind) for kind in ("random", "blocked")}
            out[s][f"x{f:g}"] = {"split": [(t.name, round(t.chi2, 1), round(t.limit, 1), round(t.chi2 / t.dof, 2))
                                           for t in rep.tests],
                                 "passes": all(t.consistent for t in rep.spatial),
                                 "px": [cv[k].rms_px for k in cv], "nees": [cv[k].mean_nees_dof for k in cv]}
            nees = np.mean([t.chi2 / t.dof for t in rep.spatial])
            if s not in best or abs(np.log(nees)) < best[s][0]:
                best[s] = (abs(np.log(nees)), f)
    if len(sets) == 2:
        (sa, fa), (sb, fb) = [(s, best[s][1]) for s in sets]
        ra, rb = solve(scaled(sets[sa], fa)), solve(scaled(sets[sb], fb))
        dx = se3_log(np.linalg.inv(ra.X) @ rb.X)
        C = ra.covariance[:6, :6] + rb.covariance[:6, :6]
        out["X difference"] = {"scales": [fa, fb], "deg": np.degrees(dx[:3]).tolist(), "mm": (1e3 * dx[3:]).tolist(),
                               "chi2": float(dx @ np.linalg.solve(C, dx))}
    return out


def part_sessions() -> dict:
    from rwhe import solve
    from rwhe.geometry import so3_log

    out = {}
    ref = None
    for s in ("calib_a", "calib_b", "20231006", "20230920"):
        ds = load(s)
        r = solve(ds)
        sig = np.sqrt(np.diag(r.covariance))[:6] if r.covariance is not None else np.full(6, np.nan)
        rec = {"n": len(ds), "X_t_mm": (1e3 * r.X[:3, 3]).tolist(), "sigma_t_mm": (1e3 * sig[3:]).tolist(),
               "sigma_r_deg": np.degrees(sig[:3]).tolist()}
        if ref is None:
            ref = r.X
        else:
            d = np.linalg.inv(ref) @ r.X
            rec["vs_calib_a_mm"] = float(1e3 * np.linalg.norm(d[:3, 3]))
            rec["vs_calib_a_deg"] = float(np.degrees(np.linalg.norm(so3_log(d[:3, :3]))))
        out[s] = rec
    return out


def report(res: dict) -> str:
    lines = []
    if "self_calibration" in res:
        sc = res["self_calibration"]
        lines.append(f"self-calibration: RMS {sc['rms_px']:.3f} px, K {np.round(sc['K'], 2).tolist()}, "
                     f"dist {np.round(sc['dist'], 4).tolist()}")
    for s, rows in res.get("pnp", {}).items():
        g = np.array([[r["given_px"], r["no_distortion_px"], r["self_calibrated_px"]] for r in rows])
        lines.append(f"{s} PnP RMS px (median / max over captures): given {np.median(g[:, 0]):.3f} / "
                     f"{g[:, 0].max():.3f}, no distortion {np.median(g[:, 1]):.3f} / {g[:, 1].max():.3f}, "
                     f"self-calibrated {np.median(g[:, 2]):.3f} / {g[:, 2].max():.3f}")
    for s, m in res.get("motion", {}).items():
        worst = sorted(m["rows"], key=lambda r: -r["median_angle_deg"])[:4]
        lines.append(f"{s} motion invariants, all pairs RMS: angle {m['all_pairs_rms_angle_deg']:.3f} deg, axial "
                     f"{m['all_pairs_rms_axial_mm']:.2f} mm; worst captures (median over pairs): "
                     + ", ".join(f"{r['name']} {r['median_angle_deg']:.3f} deg / {r['median_axial_mm']:.2f} mm"
                                 for r in worst))
        lines.append(f"{s} mismatch by the tool motion's angle: " + "; ".join(
            f"{k} ({b['pairs']} pairs, gap {b['median_gap_mm']:.0f} mm): {b['rms_angle_deg']:.3f} deg / "
            f"{b['rms_axial_mm']:.2f} mm" for k, b in m["by_motion"].items()))
        sf = m["scale_fit"]
        lines.append(f"{s} as a rotation scale error: slope {sf['slope_percent']:+.2f} %, RMS {sf['rms_deg']:.3f} -> "
                     f"{sf['rms_after_deg']:.3f} deg; by index gap: " + "; ".join(
                         f"{k} ({b['pairs']} pairs, motion {b['median_motion_deg']:.0f} deg): "
                         f"{b['rms_angle_deg']:.3f} deg" for k, b in m["by_index_gap"].items()))
    for s, per in res.get("heldout", {}).items():
        for label, rec in per.items():
            lines.append(f"{s} {label}: random {rec['random']['px']:.2f} px (NEES/dof {rec['random']['nees']:.2f}), "
                         f"blocked {rec['blocked']['px']:.2f} px ({rec['blocked']['nees']:.2f}); X t mm "
                         f"{np.round(rec['X_t_mm'], 1).tolist()}; outliers {rec['outliers']}; split "
                         f"{rec.get('split')}")
    for s, per in res.get("scales", {}).items():
        if s == "X difference":
            lines.append(f"X of the two sets at robot sigmas x{per['scales'][0]:g} / x{per['scales'][1]:g}: "
                         f"{np.round(per['deg'], 2).tolist()} deg, {np.round(per['mm'], 1).tolist()} mm, "
                         f"chi2 {per['chi2']:.1f} (6 dof)")
            continue
        en = per["estimate_noise"]
        lines.append(f"{s} estimate_noise: robot {en['robot_deg']:.3f} deg / {en['robot_mm']:.2f} mm, pixel "
                     f"{en['pixel_px']:.3f} px")
        for k, rec in per.items():
            if k != "estimate_noise":
                lines.append(f"{s} robot sigmas {k}: split {rec['split']} ({'passes' if rec['passes'] else 'fails'}); "
                             f"held-out {rec['px'][0]:.2f} / {rec['px'][1]:.2f} px, NEES/dof {rec['nees'][0]:.2f} / "
                             f"{rec['nees'][1]:.2f}")
    for s, rec in res.get("sessions", {}).items():
        lines.append(f"{s} ({rec['n']}): X t mm {np.round(rec['X_t_mm'], 1).tolist()} +- "
                     f"{np.round(rec['sigma_t_mm'], 1).tolist()}"
                     + (f"; vs calib_a {rec['vs_calib_a_mm']:.1f} mm / {rec['vs_calib_a_deg']:.2f} deg"
                        if "vs_calib_a_mm" in rec else ""))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["pnp", "motion", "heldout", "scales", "sessions"],
                    choices=["pnp", "motion", "heldout", "scales", "sessions"])
    ap.add_argument("--scales", nargs="+", type=float, default=[3.0, 4.0, 5.0],
                    help="the robot-sigma scales of the scales part")
    ap.add_argument("--no-split", action="store_true", help="heldout without the split check")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    sets = {s: load(s) for s in CHESS}
    K, d, rms = self_calibration(sets)
    res = {"self_calibration": {"K": K.tolist(), "dist": d.tolist(), "rms_px": rms}}
    if "pnp" in args.parts:
        res["pnp"] = part_pnp(sets, K, d)
    if "motion" in args.parts:
        res["motion"] = part_motion(sets)
    if "sessions" in args.parts:
        res["sessions"] = part_sessions()
    print(report(res), flush=True)
    if "scales" in args.parts:
        res["scales"] = part_scales(sets, args.scales)
        print(report({"scales": res["scales"]}), flush=True)
    if "heldout" in args.parts:
        res["heldout"] = part_heldout(sets, K, d, not args.no_split)
        print(report({"heldout": res["heldout"]}), flush=True)
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    sys.exit(main())
