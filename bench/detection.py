"""Detection benchmarks on synthetic renders (rwhe.vision.render): throughput and robustness to image noise.

    python bench/detection.py throughput [--images 20] [--repeats 15]
    python bench/detection.py noise [--views 25]
    python bench/detection.py accuracy [--views 25] [--no-write]
    python bench/detection.py stages [--images 88]
    python bench/detection.py locators
    python bench/detection.py pool [--repeats 3]

``throughput``: images per second for 1280x960 ChArUco renders (12 x 9
squares, 30 / 22 mm, DICT_5X5_100, hemisphere views at 0.5 m) through
``rwhe.vision.detection.detect`` and through plain OpenCV (one ``CharucoDetector``,
``detectBoard``) on the same images in the same run, interleaved image by
image (who goes first alternates); per image the best (and the median) of
the repeats; the wrapper's overhead in percent.

``noise``: the Gaussian-noise experiment of the second thesis among our
references (its section 5.2: zero-mean noise of growing sigma added to the
grey values until calibration fails; it reached sigma 65) on our renders:
per sigma, for a chessboard (9 x 6 inner corners, 25 mm) and a ChArUco
board, the detection rate, the RMS of the detected corners against the
truth, and a camera calibration (rwhe.vision.intrinsics) from the detected views:
its overall reprojection RMS and its fx / cx errors.  The noise is added to
one clean render per view (blur 0.6 px, lighting gradient 0.3), then
clipped to 0-255 and rounded.

``accuracy``: the chessboard detector's two accuracy modes side by side in
one run (``rwhe.vision.detection.detect(..., accuracy="full")``: OpenCV's
``findChessboardCornersSB`` with ``CALIB_CB_ACCURACY`` on the whole image;
``"region"``, the default: a fast detector finds the board, the accurate one
runs on its region).  On renders (the ``noise`` chessboard, some sigmas):
corner RMS against the truth.  On the real chessboard datasets: the
stochastic solve's reprojection RMS and estimated pixel sigma
(``estimate_noise``, the figure docs/benchmarks.md uses to judge corner
refinements on real images) and how far the two modes' corners differ.
Detection time per image for both, interleaved image by image.  Writes the
section "Chessboard detection: region accuracy" of docs/benchmarks.md.

``stages``: per demo image (88 Tabb images, 640x480), CPU milliseconds of
each stage of a ``region`` detection with one OpenCV thread: decoding, the
locators (the classic detector at half resolution, the default's first try;
the sector detector at half resolution, its fallback and the locator before
issue 16's fourth part), the accurate pass on the region, and for scale the
accurate detector on the whole image; how many boards each finds.

``locators``: the candidates for the ``region`` mode's locator on every
chessboard set the ``accuracy`` benchmark uses (the demo's Tabb images, the
real sets, the 1280x960 renders at noise sigma 0, 20 and 65): the sector
detector at half resolution (pyrDown) and at 0.4 (INTER_AREA), the classic
detector at half resolution with and without ``CALIB_CB_FAST_CHECK`` and at
full resolution with it; boards found, mean and worst CPU ms per image (one
OpenCV thread).

``pool``: whether cv2 releases the GIL while detecting (a counter thread's
rate), then the 88 demo images detected serially, in a pool of two threads and
in a pool of two processes (fork), each with one and with two OpenCV threads,
repeats interleaved: wall and CPU seconds (every thread and child), the
1-minute load average, and whether the corners are the same.  On a loaded
machine wall time says little; run it in a quiet window.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe import vision as V  # noqa: E402
from rwhe.datasets.synthetic import default_camera, hemisphere_plan  # noqa: E402
from rwhe.setups import invert  # noqa: E402
from rwhe.vision.intrinsics import calibrate_intrinsics  # noqa: E402
from rwhe.vision.render import render_board, true_corners  # noqa: E402

CHARUCO = V.make_board("charuco", cols=12, rows=9, square=0.03, marker=0.022, dictionary="DICT_5X5_100")
CHESS = V.make_board("chessboard", cols=9, rows=6, square=0.025)


def renders(board, n, distance_m, noise_sigma, seed=0):
    camera = default_camera()
    views = hemisphere_plan(board.center, distance_m)
    views = views[np.linspace(0, len(views) - 1, n).round().astype(int)] if n < len(views) else views
    rng = np.random.default_rng(seed)
    T = [invert(v) for v in views]
    return camera, T, [render_board(board, camera, t, noise_sigma=noise_sigma, rng=rng) for t in T]


def throughput(args):
    _, _, imgs = renders(CHARUCO, args.images, 0.5, 2.0)
    det = cv2.aruco.CharucoDetector(V.opencv_board(CHARUCO))
    plain = lambda im: det.detectBoard(im)
    ours = lambda im: V.detect(im, CHARUCO)
    found = [V.detect(im, CHARUCO).n_corners for im in imgs]
    n = len(imgs)
    t = np.full((2, args.repeats, n), np.inf)               # [plain, ours], repeat, image
    for r in range(args.repeats):
        for k, im in enumerate(imgs):
            order = (0, 1) if (r + k) % 2 == 0 else (1, 0)  # alternate who goes first
            for j in order:
                fn = plain if j == 0 else ours
                s = time.perf_counter()
                fn(im)
                t[j, r, k] = time.perf_counter() - s
    best = t.min(axis=1).sum(axis=1)                        # per image, the best of the repeats
    med = np.median(t, axis=1).sum(axis=1)
    print(f"{n} ChArUco renders 1280x960, {np.mean(found):.1f} corners per image on average, "
          f"{args.repeats} interleaved repeats")
    print(f"plain OpenCV CharucoDetector.detectBoard: {n / best[0]:.1f} images/s (best), {n / med[0]:.1f} (median)")
    print(f"rwhe.vision.detection.detect:                       {n / best[1]:.1f} images/s (best), "
          f"{n / med[1]:.1f} (median)")
    print(f"overhead of rwhe: {100 * (best[1] / best[0] - 1):+.1f} % (best), {100 * (med[1] / med[0] - 1):+.1f} % "
          "(median)")


def noise(args):
    sigmas = [0, 5, 10, 20, 30, 40, 50, 65, 80]
    print("| board | noise sigma (grey levels) | detected | corner RMS vs truth (px) | calibration RMS (px) "
          "| fx error (%) | cx error (px) |")
    print("|---|---|---|---|---|---|---|")
    for board, name in ((CHESS, "chessboard 9x6"), (CHARUCO, "charuco 12x9")):
        camera, T, clean = renders(board, args.views, 0.5, 0.0)
        truth = [true_corners(board, camera, t) for t in T]
        rng = np.random.default_rng(1)
        for s in sigmas:
            imgs = [np.clip(np.round(im + rng.normal(0, s, im.shape)), 0, 255).astype(np.uint8) if s else im
                    for im in clean]
            reps = [V.detect(im, board) for im in imgs]
            err = []
            for rep, tr in zip(reps, truth):
                if not rep.found:
                    continue
                m = dict(zip(tr.ids.tolist(), tr.uv))
                uv = rep.corners.uv
                if board.type == "chessboard":       # the order of a symmetric board: the nearer of the two
                    e1 = uv - tr.uv
                    e2 = uv[::-1] - tr.uv
                    err.append(e1 if np.sum(e1 ** 2) < np.sum(e2 ** 2) else e2)
                else:
                    err.append(np.array([p - m[i] for i, p in zip(rep.corners.ids.tolist(), uv)]))
            n_found = len(err)
            rms = np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1))) if err else float("nan")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    res = calibrate_intrinsics([r.corners for r in reps if r.found], board, camera.image_size)
                    cal = (f"{res.rms_px:.3f} | {100 * (res.camera.fx / camera.fx - 1):+.3f} | "
                           f"{res.camera.cx - camera.cx:+.2f}")
                except Exception as e:  # noqa: BLE001 - the table says it failed
                    cal = f"failed ({type(e).__name__}) | - | -"
            print(f"| {name} | {s} | {n_found}/{len(imgs)} | {rms:.3f} | {cal} |", flush=True)


def _chess_errors(reps, truth):
    err = []
    for rep, tr in zip(reps, truth):
        if rep.found:                        # the order of a symmetric board: the nearer of the two
            e1, e2 = rep.corners.uv - tr.uv, rep.corners.uv[::-1] - tr.uv
            err.append(e1 if np.sum(e1 ** 2) < np.sum(e2 ** 2) else e2)
    return err


def _timed_detect(imgs, board, modes, camera=None):
    """Per mode: the reports and the summed time, the modes interleaved image by image."""
    reps = {m: [] for m in modes}
    secs = {m: 0.0 for m in modes}
    for k, im in enumerate(imgs):
        for m in (modes if k % 2 == 0 else modes[::-1]):
            s = time.perf_counter()
            reps[m].append(V.detect(im, board, camera=camera, accuracy=m))
            secs[m] += time.perf_counter() - s
    return reps, secs


REAL_CHESSBOARDS = [
    ("tabb_ds1 (88 images, 640x480)", "tabb_ds1", {}),
    ("rwhe_calib_kuka_1 (13 images)", "rwhe_calib_kuka_1", dict(source="images")),
    ("koide3 calib_a", "koide3_st_handeye_graph_pr8", dict(session="calib_a")),
    ("koide3 calib_b", "koide3_st_handeye_graph_pr8", dict(session="calib_b")),
    ("ur5e_visp (images)", "ur5e_visp_jih189", dict(source="images")),
]


def accuracy(args):
    from rwhe import solve
    from rwhe.datasets import public

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    modes = ("full", "region")
    lines = [f"Produced by `python bench/detection.py accuracy --views {args.views}` (one run, 2 cores, "
             "machine shared with other jobs: the times are inflated, the ratios hold).", ""]
    lines += ["Renders (the `noise` experiment's chessboard 9x6, 25 mm, 1280x960, hemisphere views at 0.5 m):",
              "", "| noise sigma | detected full / region | corner RMS vs truth full (px) | region (px) | "
              "region / full | ms per image full | region |", "|---|---|---|---|---|---|---|"]
    camera, T, clean = renders(CHESS, args.views, 0.5, 0.0)
    truth = [true_corners(CHESS, camera, t) for t in T]
    rng = np.random.default_rng(1)
    worst = 0.0
    for s in (0, 5, 20, 65):
        imgs = [np.clip(np.round(im + rng.normal(0, s, im.shape)), 0, 255).astype(np.uint8) if s else im
                for im in clean]
        reps, secs = _timed_detect(imgs, CHESS, modes)
        rms = {}
        for m in modes:
            err = _chess_errors(reps[m], truth)
            rms[m] = float(np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1)))) if err else float("nan")
        n = {m: sum(r.found for r in reps[m]) for m in modes}
        worst = max(worst, rms["region"] / rms["full"])
        lines.append(f"| {s} | {n['full']}/{len(imgs)} / {n['region']}/{len(imgs)} | {rms['full']:.4f} | "
                     f"{rms['region']:.4f} | {rms['region'] / rms['full']:.3f} | "
                     f"{1e3 * secs['full'] / len(imgs):.1f} | {1e3 * secs['region'] / len(imgs):.1f} |")
        print(lines[-1], flush=True)
    lines += ["", "Real chessboard images (stochastic solve, robot and pixel noise estimated; the same solve "
              "on each mode's corners):", "",
              "| dataset | images | detected full / region | reprojection RMS full (px) | region (px) | "
              "region / full | pixel sigma estimated full / region (px) | corner shift median / max (px) | "
              "ms per image full | region | speed-up |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    shared = Path(args.shared)
    for label, name, kw in REAL_CHESSBOARDS:
        folder = shared / name
        if not folder.is_dir():
            lines.append(f"| {label} | missing | | | | | | | | | |")
            continue
        base = public.load_public(folder, detect=False, **kw)
        paths = [V.image_path(c, base) for c in base.captures]
        imgs = [V.read_image(p) for p in paths]
        reps, secs = _timed_detect(imgs, base.board, modes, camera=base.camera)
        out = {}
        for m in modes:
            caps = [_with(c, r.corners) for c, r in zip(base.captures, reps[m]) if r.found]
            ds, _ = V.resolve_symmetry(base.replace(captures=tuple(caps)))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = solve(ds, "stochastic", estimate_noise=True)
            out[m] = (len(caps), res.errors.reprojection_rms_px, res.noise_estimated.get("pixel_px"))
        shift = [np.min([np.abs(a.corners.uv - b.corners.uv).max(), np.abs(a.corners.uv - b.corners.uv[::-1]).max()])
                 for a, b in zip(reps["full"], reps["region"]) if a.found and b.found]
        ratio = out["region"][1] / out["full"][1]
        worst = max(worst, ratio)
        lines.append(f"| {label} | {len(imgs)} | {out['full'][0]} / {out['region'][0]} | {out['full'][1]:.4f} | "
                     f"{out['region'][1]:.4f} | {ratio:.3f} | {out['full'][2]:.4f} / {out['region'][2]:.4f} | "
                     f"{np.median(shift):.3f} / {np.max(shift):.3f} | {1e3 * secs['full'] / len(imgs):.1f} | "
                     f"{1e3 * secs['region'] / len(imgs):.1f} | {secs['full'] / secs['region']:.1f}x |")
        print(lines[-1], flush=True)
    lines += ["", f"Worst ratio region / full over all rows: {worst:.3f} (acceptance, issue 16: at most 1.05)."]
    print(lines[-1])
    if not args.no_write:
        from benchdoc import write_section
        heading = "## Chessboard detection: region accuracy (issue 16)"
        write_section(heading, "\n".join([heading, ""] + lines) + "\n")


def _with(capture, corners):
    from dataclasses import replace
    return replace(capture, corners=corners)


def _demo_images():
    from rwhe.datasets.demo import demo_dataset_path
    from rwhe.datasets.format import read_dataset

    ds = read_dataset(demo_dataset_path(), detect=False)
    return ds, [V.image_path(c, ds) for c in ds.captures]


def stages(args):
    from rwhe.vision import detectors

    ds, paths = _demo_images()
    paths = paths[:args.images]
    size = (ds.board.cols, ds.board.rows)
    cv2.setNumThreads(1)
    flags_classic = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    steps = {
        "decode (read_image)": lambda p, im: V.read_image(p) is not None,
        "locator: classic detector, half resolution": lambda p, im: cv2.findChessboardCorners(
            cv2.pyrDown(im), size, flags=flags_classic)[0],
        "locator: sector detector, half resolution": lambda p, im: cv2.findChessboardCornersSB(
            cv2.pyrDown(im), size, flags=0)[0],
        "locator as run (rwhe.vision.detectors)": lambda p, im: detectors.locate_chessboard(im, size) is not None,
        "whole-image accurate detector (accuracy=\"full\")": lambda p, im: cv2.findChessboardCornersSB(
            im, size, flags=cv2.CALIB_CB_ACCURACY)[0],
    }
    imgs = [V.read_image(p) for p in paths]
    rough = [detectors.locate_chessboard(im, size) for im in imgs]
    print(f"{len(paths)} demo images {imgs[0].shape[1]}x{imgs[0].shape[0]}, one OpenCV thread, CPU of the "
          "calling thread (time.thread_time)")
    # the region pass from the locator's corners found beforehand: its time alone
    steps["accurate pass on the region"] = lambda k, im: detectors.chessboard_in_region(im, size, rough[k]) is not None
    print("| stage | found | CPU ms per image: mean | median | max |")
    print("|---|---|---|---|---|")
    for name, fn in steps.items():
        ms, found = [], 0
        for k, (p, im) in enumerate(zip(paths, imgs)):
            t0 = time.thread_time()
            found += bool(fn(k if name.startswith("accurate") else p, im))
            ms.append(1e3 * (time.thread_time() - t0))
        print(f"| {name} | {found}/{len(paths)} | {np.mean(ms):.1f} | {np.median(ms):.1f} | {np.max(ms):.1f} |",
              flush=True)


def locators(args):
    from rwhe.datasets import public

    cv2.setNumThreads(1)
    ad, fast = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE, cv2.CALIB_CB_FAST_CHECK
    cands = {
        "sector, half": lambda im, sz: cv2.findChessboardCornersSB(cv2.pyrDown(im), sz, flags=0)[0],
        "sector, 0.4": lambda im, sz: cv2.findChessboardCornersSB(
            cv2.resize(im, None, fx=0.4, fy=0.4, interpolation=cv2.INTER_AREA), sz, flags=0)[0],
        "classic, half (the default)": lambda im, sz: cv2.findChessboardCorners(cv2.pyrDown(im), sz, flags=ad)[0],
        "classic, half, FAST_CHECK": lambda im, sz: cv2.findChessboardCorners(cv2.pyrDown(im), sz, flags=ad | fast)[0],
        "classic, full, FAST_CHECK": lambda im, sz: cv2.findChessboardCorners(
            im, sz, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | fast)[0],
    }
    ds, paths = _demo_images()
    sets = [("Tabb demo, 640x480", [V.read_image(p) for p in paths], ds.board)]
    for label, name, kw in REAL_CHESSBOARDS[1:]:
        if (Path(args.shared) / name).is_dir():
            base = public.load_public(Path(args.shared) / name, detect=False, **kw)
            sets.append((label, [V.read_image(V.image_path(c, base)) for c in base.captures], base.board))
    _, _, clean = renders(CHESS, 12, 0.5, 0.0)
    rng = np.random.default_rng(1)
    for s in (0, 20, 65):
        sets.append((f"renders 1280x960, sigma {s}", [np.clip(np.round(im + rng.normal(0, s, im.shape)), 0, 255)
                                                      .astype(np.uint8) if s else im for im in clean], CHESS))
    print("| images | " + " | ".join(cands) + " |")
    print("|---|" + "---|" * len(cands))
    print("| | " + " | ".join("found, CPU ms mean / max" for _ in cands) + " |")
    for label, imgs, board in sets:
        size, cells = (board.cols, board.rows), []
        for fn in cands.values():
            ms, found = [], 0
            for im in imgs:
                t0 = time.thread_time()
                found += bool(fn(im, size))
                ms.append(1e3 * (time.thread_time() - t0))
            cells.append(f"{found}/{len(imgs)}, {np.mean(ms):.1f} / {np.max(ms):.1f}")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


def pool(args):
    import multiprocessing as mp
    import os
    import resource
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    ds, paths = _demo_images()

    def cpu():
        a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    # Does cv2 hold the GIL while it detects?  A pure-Python counter in a second thread, alone and while
    # the main thread runs the detector: the same rate (shared with the detector by the OS) means not.
    import threading
    cv2.setNumThreads(1)
    imgs = [V.read_image(p) for p in paths[:20]]
    rates = []
    for work in (lambda: time.sleep(1.0), lambda: [V.detect(im, ds.board) for im in imgs]):
        count, stop = [0], threading.Event()

        def spin(count=count, stop=stop):
            while not stop.is_set():
                count[0] += 1
        t = threading.Thread(target=spin)
        w0 = time.perf_counter()
        t.start()
        work()
        stop.set()
        t.join()
        rates.append(count[0] / (time.perf_counter() - w0))
    print(f"GIL: a Python counter thread ran {rates[0]:.3g} steps/s alone, {rates[1]:.3g} steps/s while the main "
          "thread detected 20 images (the same order: cv2 releases the GIL)", flush=True)
    kinds = [("serial", 1), ("serial", 2), ("2 threads", 1), ("2 threads", 2), ("2 processes", 1),
             ("2 processes", 2)]
    ref, res = None, {k: [] for k in kinds}
    for r in range(args.repeats):
        for kind, n_cv in (kinds if r % 2 == 0 else kinds[::-1]):
            cv2.setNumThreads(n_cv)
            load, c0, w0 = os.getloadavg()[0], cpu(), time.perf_counter()
            if kind == "serial":
                out = [_detect_uv(p, ds.board) for p in paths]
            elif kind == "2 threads":
                with ThreadPoolExecutor(2) as ex:
                    out = list(ex.map(_detect_uv, paths, [ds.board] * len(paths)))
            else:
                with ProcessPoolExecutor(2, mp_context=mp.get_context("fork")) as ex:
                    out = list(ex.map(_detect_uv, paths, [ds.board] * len(paths), chunksize=4))
            wall, secs = time.perf_counter() - w0, cpu() - c0
            same = ref is None or all(np.array_equal(a, b) for a, b in zip(ref, out))
            ref = ref or out
            res[(kind, n_cv)].append((wall, secs, load))
            print(f"repeat {r}: {kind}, {n_cv} OpenCV thread(s): wall {wall:.2f} s, CPU {secs:.2f} s, load {load:.1f}, "
                  f"corners {'the same' if same else 'DIFFERENT'}", flush=True)
    print(f"\n| 88 demo images, detect() each | OpenCV threads | wall s (median of {args.repeats}) | CPU s | "
          "CPU / wall | 1-min load |")
    print("|---|---|---|---|---|---|")
    for (kind, n_cv), v in res.items():
        w, c, ld = np.median(np.array(v), axis=0)
        print(f"| {kind} | {n_cv} | {w:.2f} | {c:.2f} | {c / w:.2f} | {ld:.1f} |")


def _detect_uv(path, board):
    rep = V.detect(path, board)
    return rep.corners.uv if rep.found else None


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="what", required=True)
    t = sub.add_parser("throughput")
    t.add_argument("--images", type=int, default=20)
    t.add_argument("--repeats", type=int, default=15)
    n = sub.add_parser("noise")
    n.add_argument("--views", type=int, default=25)
    a = sub.add_parser("accuracy")
    a.add_argument("--views", type=int, default=25)
    a.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "datasets"))
    a.add_argument("--no-write", action="store_true")
    st = sub.add_parser("stages")
    st.add_argument("--images", type=int, default=88)
    lo = sub.add_parser("locators")
    lo.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "datasets"))
    po = sub.add_parser("pool")
    po.add_argument("--repeats", type=lambda x: max(1, int(x)), default=3)
    args = ap.parse_args()
    {"throughput": throughput, "noise": noise, "accuracy": accuracy, "stages": stages, "locators": locators,
     "pool": pool}[args.what](args)


if __name__ == "__main__":
    main()
