"""``rwhe compare DATASET``: every method on one dataset, tabulated (:mod:`rwhe.checks.compare`)."""

from __future__ import annotations

import argparse
import time

from rwhe.cli import args as A


def register(subparsers) -> None:
    """Add ``rwhe compare DATASET [--reference NAME|FILE] [--methods a,b] [--json FILE]``."""
    p = A.command(subparsers, "compare", run, help="run every method on one dataset and tabulate them",
                  description="OpenCV's closed forms and rwhe's graph methods on the same data: "
                              "poses, pose-chain and reprojection errors, sigmas, distances.")
    A.add_input(p, "dataset", help="rwhe-dataset/1 file or a public dataset folder")
    p.add_argument("--reference", default="stochastic",
                   help="the row to measure distances against (default stochastic), or a result / truth "
                        "file whose poses are a measurement")
    p.add_argument("--methods", default=None, help="comma-separated subset of the rows")
    A.add_output(p, "--json", default=None, metavar="FILE", help="write the comparison as JSON")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from rwhe.checks.compare import compare, format_comparison, read_reference_poses
    from rwhe.datasets import load
    from rwhe.io.atomic import write_atomic
    from rwhe.result import dumps_result

    t0 = time.perf_counter()
    from rwhe.rig import one_camera
    dataset = one_camera(load(args.dataset), "rwhe compare")
    ref_poses = None
    if Path(args.reference).is_file():
        ref_poses = read_reference_poses(args.reference, dataset.setup)
    methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
    c = compare(dataset, reference=args.reference, reference_poses=ref_poses, methods=methods)
    print(format_comparison(c))
    print(f"{time.perf_counter() - t0:.1f} s in all ({c.seconds:.1f} s for the methods)")
    if args.json:
        write_atomic(args.json, dumps_result(c.to_dict()))
        print(f"wrote {args.json}")
    if c.diagnosis is not None:
        print(f"rwhe: cannot fully calibrate: {c.diagnosis}", file=sys.stderr)
        return A.EXIT_DEGENERATE                      # as rwhe calibrate: the data cannot determine the unknowns
    return 0
