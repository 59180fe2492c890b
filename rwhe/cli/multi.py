"""``rwhe calibrate`` on a file with several cameras (:mod:`rwhe.datasets.multi`): one graph
(:func:`rwhe.estimation.multi.solve_multi`), the report of every camera, the result file.

Every solve option of the single-camera command applies (``--method``, ``--robust``,
``--estimate-noise``, ``--fix``, ``--outliers``, ``--incremental`` with ``--stop-at``, ``--rrd``,
``--cross-validate``: :mod:`rwhe.estimation.multi_validation`, ``--split-check``:
:func:`rwhe.checks.consistency.split_check` with the joint solve);
the ones several cameras do not have yet are refused by name (exit 2): ``--robot-errors`` other
than independent and ``--calibrate-kinematics`` (:func:`rwhe.estimation.multi.check_multi_options`)."""

from __future__ import annotations

import math
import sys

from rwhe.cli.args import EXIT_DEGENERATE
from rwhe.errors import InputError


def flag_of(field: str | None) -> str | None:
    """The command-line flag of a SolveOptions field named by an InputError (``robot_errors`` ->
    ``--robot-errors``); other fields stay."""
    from rwhe.cli.args import solve_fields
    names = {f.name for f in solve_fields()}
    return "--" + field.replace("_", "-") if field in names else field


def calibrate_multi(args, dataset, options) -> int:
    """Solve, print, write ``args.out``; exit status as ``rwhe calibrate``'s (3: degenerate)."""
    from rwhe import progress
    from rwhe.cli.report import write_result
    from rwhe.estimation.multi import check_multi_options, solve_multi

    try:
        check_multi_options(dataset, options)
    except InputError as e:
        raise InputError(e.reason, file=args.dataset, field=flag_of(e.field)) from None
    if not args.no_check:
        from rwhe.checks.conventions_multi import multi_calibrate_warnings
        progress.stage("checking conventions")
        for w in multi_calibrate_warnings(dataset):
            print(f"rwhe: warning: {w}", file=sys.stderr)
    progress.stage("solving")
    try:
        if args.incremental:             # replayed through the several-camera iSAM2 session
            from rwhe.estimation.multi_session import calibrate_multi_incremental
            result = calibrate_multi_incremental(dataset, options, stop_at=args.stop_at)
        else:
            result = solve_multi(dataset, options=options)
    except InputError as e:
        raise InputError(e.reason, file=e.file or args.dataset, capture=e.capture, field=flag_of(e.field)) from None
    split = None
    if getattr(args, "split_check", False) and not result.degenerate:
        from dataclasses import replace

        from rwhe.checks.consistency import split_check
        progress.stage("split check")
        split = split_check(dataset, options, solve=solve_multi)
        w = split.warning()
        result = replace(result, warnings=result.warnings + ((w,) if w else ()),
                         extra={**result.extra, "split_check": split.to_dict()})
    if getattr(args, "cross_validate", False) and not result.degenerate:
        from dataclasses import replace

        from rwhe.estimation.multi_validation import multi_cross_validation_summary
        progress.stage("cross-validating")
        cv = multi_cross_validation_summary(dataset, options, exclude=[n for n, _ in result.outliers])
        result = replace(result, extra={**result.extra, "cross_validation": cv})
    print(result.format())
    if split is not None:
        print(split.format())
    if "cross_validation" in result.extra:
        from rwhe.estimation.multi_validation import format_multi_cross_validation
        print(format_multi_cross_validation(result.extra["cross_validation"], result))
    stop = result.extra.get("incremental", {}).get("stop_at")
    if stop is not None:
        n = result.extra["incremental"]["captures"]
        target = f"{1000 * stop['translation_m']:g} mm, {math.degrees(stop['rotation_rad']):g} deg"
        print(f"stop-at {target}: " + (f"met after capture {stop['met_at_capture']} of {n}"
                                        if stop["met_at_capture"] is not None else f"not met with all {n} captures"))
    write_result(args, result)
    if args.rrd or args.spawn:
        from rwhe.viz.multi import record_multi_result
        progress.stage(f"recording {args.rrd}" if args.rrd else "streaming to the viewer")
        record_multi_result(result, dataset, args.rrd, spawn=args.spawn)
        if args.rrd:
            print(f"wrote {args.rrd}")
    if result.degenerate:
        print(f"rwhe: cannot fully calibrate: {result.diagnosis.message()}", file=sys.stderr)
        return EXIT_DEGENERATE
    return 0


__all__ = ["flag_of", "calibrate_multi"]
