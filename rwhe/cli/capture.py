"""``rwhe capture``: run a Session from a camera and a robot (docs/capture.md).

The capture folder ``--out`` is created, or continued when it holds a
journal already (after a crash: the same command resumes it, every
acknowledged capture kept).  At the end the session's result is written to
``--result`` (default ``FOLDER/result.json``); ``rwhe calibrate FOLDER`` solves
the same captures in one batch and agrees with it.

Exit status: 0 finished (a warning when the stop-at target was not met), 2
bad input, 3 the captures do not determine the unknowns, 130 interrupted
(every acknowledged capture is in the folder).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def read_plan(path: str):
    """The tool poses (n, 4, 4), metres, of an ``rwhe-plan/1`` file (``rwhe plan``)."""
    import numpy as np
    import yaml

    from rwhe.errors import InputError
    from rwhe.poses import to_matrix
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", file=path) from None
    except yaml.YAMLError as e:
        raise InputError(f"not YAML ({e})", file=path) from None
    if not isinstance(doc, dict) or doc.get("format") != "rwhe-plan/1":
        raise InputError("not an rwhe-plan/1 file (write one with rwhe plan)", file=path, field="format")
    units = doc.get("units") or {}
    robot = doc.get("robot") or {}
    poses = doc.get("tool_poses")
    if not isinstance(poses, list) or not poses:
        raise InputError("no tool poses", file=path, field="tool_poses")
    out = []
    for i, v in enumerate(poses):
        try:
            out.append(to_matrix(v, robot.get("pose_format", "xyz_quat_wxyz"), euler_order=robot.get("euler_order"),
                                 length_unit=units.get("length", "m"), angle_unit=units.get("angle", "deg"),
                                 field="tool_poses"))
        except InputError as e:
            raise e.located(file=path, capture=i) from None
    return np.stack(out)


def _ask(question: str) -> str:
    try:
        with open("/dev/tty") as tty:          # stdin may be the robot's pose stream
            print(question, end="", file=sys.stderr, flush=True)
            return tty.readline() or "q"
    except OSError:
        try:
            return input(question)
        except EOFError:
            return "q"


def cmd_capture(args) -> int:
    from dataclasses import replace

    from rwhe.capture.loop import Limits, run_capture
    from rwhe.capture.sim import SimCell
    from rwhe.capture.specs import open_sources
    from rwhe.cli.report import format_result
    from rwhe.errors import InputError
    from rwhe.estimation.session import Session, SessionOptions
    from rwhe.io.journal import JOURNAL, read_journal

    if args.max_captures is not None and args.max_captures < 1:
        raise InputError(f"must be at least 1, got {args.max_captures}", field="--max-captures")
    for option, v in (("--max-skew", args.max_skew), ("--settle", args.settle)):
        if not v >= 0:
            raise InputError(f"must be a time in seconds, 0 or more, got {v}", field=option)
    if args.yes and not args.move:
        raise InputError("only means something with --move (it confirms each move)", field="--yes")
    folder = Path(args.out)
    resuming = (folder / JOURNAL).exists()
    header = None
    if args.header:
        from rwhe.datasets import load
        from rwhe.rig import one_camera
        header = one_camera(load(args.header, detect=False), "rwhe capture", field="--header")
    opts = SessionOptions(stop_at=args.stop_at, rrd=args.rrd, spawn=args.spawn,
                          outliers=None if args.outliers == "off" else args.outliers)
    cell = None
    if args.camera == "sim":
        src = None
        if resuming:
            from rwhe.io.journal import journal_dataset
            src = journal_dataset(folder)
        elif header is not None:
            src = header
        if src is not None:
            cell = SimCell(src.setup, seed=args.seed, camera=src.camera, board=src.board, noise=src.noise)
        else:
            cell = SimCell(seed=args.seed)
    elif header is None and not resuming:
        raise InputError("a real camera needs its intrinsics, the board and the setup: --header DATASET (a dataset "
                         "file; its captures are ignored)", field="--header")
    elif header is not None and not resuming and (header.camera is None or header.board is None):
        raise InputError("needs a camera: and a board: block (images are detected as they arrive)",
                         file=args.header, field="camera" if header.camera is None else "board")
    candidates = read_plan(args.plan) if args.plan else None          # bad input: refused before any writing
    ask = None if args.yes else _ask
    camera, robot, clock = open_sources(args.camera, args.robot, move=args.move, cell=cell, ask=_ask)
    try:
        if resuming:
            n = len(read_journal(folder).records)
            print(f"resuming {folder}: {n} captures in the journal")
            session = Session.resume(folder, options=opts)
            robot.resume({c["name"] for c in read_journal(folder).records})
        else:
            base = cell if cell is not None else header
            session = Session.create(folder, base.setup, base.camera, base.board, base.noise, options=opts)
            print(f"capturing into {folder}")
        limits = Limits(max_skew_s=args.max_skew, window_s=args.settle, max_speed_m_s=args.max_speed[0],
                        max_rate_rad_s=args.max_speed[1])
        try:
            summary = run_capture(session, camera, robot, clock=clock, limits=limits, move=args.move, ask=ask,
                                  candidates=candidates, max_captures=args.max_captures)
        except BaseException:
            session.abort_recording()        # no half-written recording left beside the journal
            session.close()
            raise
        session.close()
        print(f"stopped: {summary.stopped}; {len(read_journal(folder).records)} captures in {folder / JOURNAL}"
              + (f", {len(summary.refused)} samples refused" if summary.refused else ""))
        result = session.finish()
        result = replace(result, extra={**result.extra, "capture": {
            "folder": os.fspath(folder), "stopped": summary.stopped,
            "refused": [{"at": a, "reason": r} for a, r in summary.refused]}})
        print(format_result(result))
        st = summary.status
        if args.stop_at is not None and not (st is not None and st.done):
            print("rwhe: warning: the stop-at target was not met", file=sys.stderr)
        out = args.result_out or os.fspath(folder / "result.json")
        result.write(out)
        print(f"wrote {out}")
    finally:
        camera.close()
        if robot is not camera:
            robot.close()
    return 0


def register(subparsers) -> None:
    """Add ``rwhe capture``."""
    from rwhe.cli import args as A
    p = A.command(subparsers, "capture", cmd_capture,
                  help="calibrate live from a camera and a robot (incremental Session)")
    A.add_input(p, "--camera", required=True, metavar="SPEC",
                   help="opencv:INDEX|URL, folder:PATH (image + pose files dropped by a robot program), or sim")
    p.add_argument("--robot", default=None, metavar="SPEC",
                   help="ur-rtde:HOST (pip install 'rwhe[ur]'), stdin (one JSON pose per line), or sim; "
                        "none with --camera folder:PATH")
    A.add_output(p, "--out", kind="folder", required=True, metavar="FOLDER",
                   help="the capture folder; continued (resumed) when it holds a journal already")
    p.add_argument("--header", metavar="DATASET",
                   help="dataset file whose setup, camera, board and noise the session uses (captures ignored); "
                        "needed for a real camera, optional for sim")
    p.add_argument("--stop-at", default=None, metavar="0.5mm,0.05deg", type=A.stop_at_arg(),
                   help="stop when the worst sigmas of both unknowns are below these")
    p.add_argument("--max-captures", type=int, default=None, help="stop after this many new captures")
    p.add_argument("--move", action="store_true",
                   help="move the robot to the suggested next pose, after a confirmation (ur-rtde, sim)")
    p.add_argument("--yes", action="store_true", help="with --move: confirm every move (unattended)")
    p.add_argument("--plan", metavar="FILE", help="candidate poses (rwhe-plan/1, from rwhe plan) to suggest from")
    p.add_argument("--max-skew", type=float, default=0.05, metavar="SECONDS",
                   help="refuse a sample whose pose was read more than this from the image (default 0.05)")
    p.add_argument("--settle", type=float, default=0.2, metavar="SECONDS",
                   help="watch the robot this long before each image (default 0.2)")
    p.add_argument("--max-speed", type=A.stop_at_arg(), default="2mm,0.2deg", metavar="2mm,0.2deg",
                   help="refuse a sample when the tool moves faster than these per second (default 2mm,0.2deg)")
    p.add_argument("--outliers", choices=["flag", "drop", "off"], default="drop",
                   help="at the end, as rwhe calibrate (default drop)")
    p.add_argument("--seed", type=int, default=0, help="sim: the seed of the simulated cell")
    A.add_output(p, "--rrd", help="write a Rerun recording of the session")
    A.add_output(p, "--result", dest="result_out", metavar="FILE", help="result file (default FOLDER/result.json)")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer live")


__all__ = ["cmd_capture", "read_plan", "register"]
