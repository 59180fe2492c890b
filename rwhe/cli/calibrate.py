"""``rwhe calibrate DATASET``: solve a dataset (batch, or replayed through an iSAM2 session)."""

from __future__ import annotations

import math
import sys

from rwhe.cli import args as A
from rwhe.errors import InputError


def register(subparsers) -> None:
    c = A.command(subparsers, "calibrate", cmd_calibrate, help="solve a dataset")
    A.add_input(c, "dataset", help="rwhe-dataset/1 file or a public dataset folder")
    A.add_output(c, "--out", help="result file (.json, or .yaml)")
    A.add_output(c, "--rrd", help="write a Rerun recording")
    c.add_argument("--spawn", action="store_true", help="open the Rerun viewer live")
    c.add_argument("--no-check", action="store_true", help="skip the convention check (rwhe check)")
    c.add_argument("--force", action="store_true",
                   help="write the result file even when the data leaves components undetermined")
    c.add_argument("--incremental", action="store_true",
                   help="replay the captures one by one through an iSAM2 Session (agrees with the batch solve)")
    c.add_argument("--stop-at", default=None, metavar="0.2mm,0.05deg", type=A.stop_at_arg(),
                   help="with --incremental: report when the worst sigmas of both unknowns are below these")
    c.add_argument("--split-check", action="store_true",
                   help="also solve halves of the workspace (split at the median tool position along base x, y, "
                        "z, and interleaved) and test that they agree within their sigmas (docs/design.md)")
    c.add_argument("--cross-validate", action="store_true",
                   help="also predict each capture from its robot pose alone by solves on the others: random and "
                        "blocked 5-fold held-out RMS (px, mm at the board, deg) and the mean NEES/dof, printed and "
                        "written to the result file (docs/predict.md; costs 10 more solves)")
    A.add_solve_options(c)
    c.set_defaults(before_work=check_calibrate)


def check_calibrate(args) -> None:
    """Refused before any work: --stop-at without --incremental."""
    if args.stop_at is not None and not args.incremental:
        raise InputError("only means something with --incremental (it reports the capture at which the worst "
                         "sigmas fall below the target)", field="--stop-at")


def cmd_calibrate(args) -> int:
    from rwhe.viz import recording_worker

    # a batch recording to a file: its writer imports Rerun while this process loads and solves
    with recording_worker(bool(args.rrd) and not args.incremental and not args.spawn) as worker:
        return _calibrate(args, worker)


def _calibrate(args, worker) -> int:
    from rwhe import progress
    from rwhe.cli.report import format_result, write_result
    from rwhe.datasets.format import read_dataset_document

    options = A.solve_options(args)
    progress.stage(f"loading {args.dataset}")
    # one parse: the convention check gets the document the dataset was built from
    dataset, doc = read_dataset_document(args.dataset, log=print)   # "detections: 88 from cache"
    rig = sys.modules.get("rwhe.rig")               # a MultiDataset exists only where its module was imported
    if rig is not None and isinstance(dataset, rig.MultiDataset):   # several cameras: one graph (rwhe.cli.multi)
        from rwhe.cli.multi import calibrate_multi
        if worker is not None:      # the several-camera recording is written here (rwhe.viz.multi)
            worker.cancel()
        return calibrate_multi(args, dataset, options)
    if not args.no_check:
        from rwhe.checks.conventions import calibrate_warnings
        progress.stage("checking conventions")
        for w in calibrate_warnings(doc if doc is not None else args.dataset, dataset):
            print(f"rwhe: warning: {w}", file=sys.stderr)
    progress.stage("solving")
    if args.incremental:
        from rwhe.estimation.session import calibrate_incremental
        result = calibrate_incremental(dataset, options, rrd=args.rrd, spawn=args.spawn, stop_at=args.stop_at)
    else:
        from rwhe.estimation.batch import solve
        result = solve(dataset, options=options)
    if args.split_check and not result.degenerate:
        from dataclasses import replace

        from rwhe.checks.consistency import split_check
        progress.stage("split check")
        split = split_check(dataset, options)
        w = split.warning()
        result = replace(result, warnings=result.warnings + ((w,) if w else ()),
                         extra={**result.extra, "split_check": split.to_dict()})
    if args.cross_validate and not result.degenerate:
        from dataclasses import replace

        from rwhe.estimation.validation import cross_validation_summary, format_cross_validation
        progress.stage("cross-validating")
        cv = cross_validation_summary(dataset, options, exclude=[n for n, _ in result.outliers])
        result = replace(result, extra={**result.extra, "cross_validation": cv})
    progress.stage("reporting")
    print(format_result(result))
    if args.split_check and not result.degenerate:
        print(split.format())
    if args.cross_validate and not result.degenerate:
        print(format_cross_validation(cv, result))
    _print_stop_at(result, len(dataset.captures))
    write_result(args, result)
    if not args.incremental and (args.rrd or args.spawn):
        from rwhe.viz import record_result
        progress.stage(f"recording {args.rrd}" if args.rrd else "streaming to the viewer")
        record_result(result, dataset, args.rrd, spawn=args.spawn, worker=worker)
    if args.rrd:
        print(f"wrote {args.rrd}")
    if result.degenerate:
        print(f"rwhe: cannot fully calibrate: {result.diagnosis.message()}", file=sys.stderr)
        return A.EXIT_DEGENERATE
    return 0


def _print_stop_at(result, n_captures: int) -> None:
    stop = result.extra.get("incremental", {}).get("stop_at")
    if stop is None:
        return
    n = result.extra["incremental"].get("captures", n_captures)
    target = f"{1000 * stop['translation_m']:g} mm, {math.degrees(stop['rotation_rad']):g} deg"
    if stop["met_at_capture"] is not None:
        print(f"stop-at {target}: met after capture {stop['met_at_capture']} of {n}")
    else:
        worst = (f" (worst sigmas at the end: {1000 * stop['worst_translation_sigma_m']:.3g} mm, "
                 f"{math.degrees(stop['worst_rotation_sigma_rad']):.3g} deg)"
                 if "worst_translation_sigma_m" in stop else "")
        print(f"stop-at {target}: not met with all {n} captures{worst}")
