"""``rwhe demo``: calibrate the bundled real dataset (Tabb & Ahmad Yousef, dataset 1)."""

from __future__ import annotations

from pathlib import Path

from rwhe.cli import args as A


def register(subparsers) -> None:
    d = A.command(subparsers, "demo", cmd_demo, help="calibrate the bundled real dataset")
    A.add_output(d, "--out", default="demo_result.json")
    A.add_output(d, "--rrd", default="demo.rrd", path=lambda args: None if args.no_rrd else args.rrd)
    d.add_argument("--no-rrd", action="store_true")


def cmd_demo(args) -> int:
    from rwhe.viz import recording_worker

    with recording_worker(not args.no_rrd) as worker:     # imports Rerun while this process solves
        return _demo(args, worker)


def _demo(args, worker) -> int:
    from rwhe import progress
    from rwhe.cli.report import format_result
    from rwhe.datasets import load
    from rwhe.datasets.demo import demo_dataset_path
    from rwhe.estimation.batch import solve

    path = demo_dataset_path()
    print("demo: Tabb & Ahmad Yousef dataset 1 (88 captures, MIT), eye-in-hand, chessboard images;\n"
          "      stochastic method, robot and pixel noise estimated from the data")
    progress.stage("loading the demo dataset")
    dataset = load(path, log=print)
    progress.stage("solving")
    result = solve(dataset, "stochastic", estimate_noise=True)
    print(format_result(result))
    out = Path(args.out)
    progress.stage(f"writing {out}")
    result.write(out)
    print(f"wrote {out}")
    if not args.no_rrd:
        from rwhe.viz import record_result
        progress.stage(f"recording {args.rrd}")
        record_result(result, dataset, args.rrd, worker=worker)
        print(f"wrote {args.rrd} (open it with: rwhe view {args.rrd}, or rwhe view {args.rrd} --web)")
    return 0
