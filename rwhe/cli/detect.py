"""``rwhe detect DATASET``: the detection report, one row per image.

Per image capture: board found or not, corners found, sub-pixel refined, and
why a failed image failed (:class:`rwhe.vision.detection.DetectionReport`).  Images
that fail or have too few corners are listed as skipped, each with a warning
naming it on stderr; nothing is dropped silently.  Exit status 0 when at
least one image gave corners, 1 when none did, 2 on bad input.
"""

from __future__ import annotations

import json
import sys
import warnings


def detection_rows(dataset, *, min_corners: int = 6) -> list[dict]:
    """One dict per image capture: capture, name, image, found, n_corners, refined, reason, readable.

    Runs :func:`rwhe.vision.detection.detect_captures` (unreadable images are skipped,
    not fatal, so that the report covers every image).
    """
    from rwhe.vision.detection import DetectionWarning, detect_captures
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DetectionWarning)       # the rows say it; the command warns once each
        _, reports = detect_captures(dataset, min_corners=min_corners, resolve=False, bad_images="skip")
    rows = []
    for i, (cap, rep) in enumerate(zip(dataset.captures, reports)):
        if rep is None:
            continue
        rows.append({"capture": i, "name": cap.name or str(i), "image": rep.image, "found": rep.found,
                     "n_corners": rep.n_corners, "refined": rep.refined, "reason": rep.reason,
                     "readable": rep.readable})
    return rows


def format_rows(rows: list[dict]) -> str:
    w = max([5] + [len(str(r["image"])) for r in rows])
    lines = [f"{'capture':>7}  {'image':<{w}}  {'found':<5}  {'corners':>7}  {'subpix':<6}  reason"]
    for r in rows:
        lines.append(f"{r['capture']:>7}  {str(r['image']):<{w}}  {'yes' if r['found'] else 'no':<5}  "
                     f"{r['n_corners']:>7}  {'yes' if r['refined'] else 'no':<6}  {r['reason']}")
    ok = sum(r["found"] for r in rows)
    lines.append(f"{ok} of {len(rows)} images detected, {len(rows) - ok} skipped")
    return "\n".join(lines)


def multi_detection_rows(ds, *, min_corners: int = 6) -> list[dict]:
    """:func:`detection_rows` of a several-camera file: per camera-board pair with image
    observations, its images as one single-camera dataset; each row also names the ``camera``,
    the ``board`` and the ``observation`` index, ``capture`` the file's capture index."""
    from rwhe.problem import Capture, Dataset
    from rwhe.setups import Setup

    rows = []
    for cam in ds.cameras:
        for board in ds.boards:
            where = [(i, k) for i, k in ds.undetected if ds.captures[i].observations[k].camera == cam.name
                     and ds.captures[i].observations[k].board == board.name]
            if not where:
                continue
            caps = tuple(Capture(tool_pose=ds.captures[i].tool_pose, image=ds.captures[i].observations[k].image,
                                 name=ds.captures[i].name) for i, k in where)
            one = Dataset(setup=Setup.EYE_IN_HAND, captures=caps, camera=cam.camera, board=board.board,
                          noise=ds.noise, source=ds.source)
            for r in detection_rows(one, min_corners=min_corners):
                i, k = where[r["capture"]]
                rows.append({**r, "capture": i, "camera": cam.name, "board": board.name, "observation": k})
    return sorted(rows, key=lambda r: (r["capture"], r["observation"]))


def cmd_detect(args) -> int:
    from rwhe.datasets import load
    from rwhe.io.atomic import write_atomic
    from rwhe.rig import MultiDataset
    dataset = load(args.dataset, detect=False)
    if isinstance(dataset, MultiDataset):
        rows = multi_detection_rows(dataset, min_corners=args.min_corners)
        board_type = {b.name: b.board.type for b in dataset.boards}
        shown = [{**r, "image": f"{r['image']} ({r['camera']} on {r['board']})"} for r in rows]
    elif dataset.board is None:
        from rwhe.errors import InputError
        raise InputError("a board is needed to detect images", file=dataset.source, field="board")
    else:
        rows = shown = detection_rows(dataset, min_corners=args.min_corners)
        board_type = dataset.board.type
    print(format_rows(shown))
    for r in shown:
        if not r["found"]:
            print(f"rwhe: warning: {r['image']}: capture {r['capture']}: skipped: {r['reason']}", file=sys.stderr)
    if args.json:
        write_atomic(args.json, json.dumps({"format": "rwhe-detections/1", "dataset": str(args.dataset),
                                            "board": board_type, "images": rows}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0 if any(r["found"] for r in rows) else 1


def register(subparsers) -> None:
    """Add ``rwhe detect``."""
    from rwhe.cli import args as A
    p = A.command(subparsers, "detect", cmd_detect, help="detect the board in a dataset's images and report per image")
    A.add_input(p, "dataset", help="rwhe-dataset/1 file or a public dataset folder")
    p.add_argument("--min-corners", type=int, default=6, help="fewer corners than this skip an image")
    A.add_output(p, "--json", help="write the report as JSON")


__all__ = ["detection_rows", "multi_detection_rows", "format_rows", "cmd_detect", "register"]
