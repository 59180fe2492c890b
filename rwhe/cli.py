"""The ``rwhe`` command line.

Exit status: 0 success; 2 bad input (one message naming file, capture and
field; nothing is written); 3 the data cannot determine the unknowns (a
diagnosis on stderr says which components and what motion is missing;
nothing is written unless ``--force``, which writes the result marked
``"degenerate": true``); 1 anything unexpected.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .errors import DegenerateError, InputError, RwheError
from .units import fix_arg, pixel_arg, sigma_pair_arg, stop_at_arg

EXIT_INPUT = 2
EXIT_DEGENERATE = 3


def _add_solve_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", default="stochastic", choices=["linear", "nonlinear", "stochastic"],
                   help="HALCON's method names; default stochastic")
    p.add_argument("--init", default="auto", help="closed form for the initial value: auto, tsai, park, horaud, "
                   "andreff, daniilidis, shah, li")
    p.add_argument("--max-iterations", type=int, default=100, help="HALCON's MaxIterations")
    p.add_argument("--min-error", type=float, default=1e-10,
                   help="HALCON's MinError: stop when the relative error decrease is below this")
    p.add_argument("--refine-intrinsics", action="store_true", help="estimate fx fy cx cy k1 k2 p1 p2 k3 too")
    p.add_argument("--robust", choices=["huber", "cauchy"], default=None, help="robust loss on each corner")
    p.add_argument("--estimate-noise", action="store_true",
                   help="estimate the robot, pixel and board-pose sigmas from the residuals (stochastic)")
    p.add_argument("--outliers", choices=["flag", "drop", "off"], default="flag",
                   help="whole captures inconsistent with the rest: flag them (default), drop them and "
                        "solve again, or skip the test")
    p.add_argument("--fix", action="append", default=[], metavar="NAME[=VALUE]", type=fix_arg(),
                   help="hold a pose component, at a value with its unit (T_tool_camera.tz=0.12m, =120mm, "
                        "board.rx=2deg) or at its start (board.rx); repeatable")


def _options(args):
    from .solve import SolveOptions
    return SolveOptions(method=args.method, init=args.init, max_iterations=args.max_iterations,
                        min_error=args.min_error, refine_intrinsics=args.refine_intrinsics, robust=args.robust,
                        estimate_noise=args.estimate_noise,
                        outliers=None if args.outliers == "off" else args.outliers, fix=_parse_fix(args.fix))


def _parse_fix(items):
    """The ``--fix`` items, already (name, metres or radians or None) through rwhe.units.fix_arg."""
    return tuple(items)


def cmd_calibrate(args) -> int:
    from .datasets import load
    from .report import format_result

    options = _options(args)
    dataset = load(args.dataset)
    if not args.no_check:
        from .check import calibrate_warnings
        for w in calibrate_warnings(args.dataset, dataset):
            print(f"rwhe: warning: {w}", file=sys.stderr)
    if args.incremental:
        from .session import calibrate_incremental
        result = calibrate_incremental(dataset, options, rrd=args.rrd, spawn=args.spawn, stop_at=args.stop_at)
    else:
        from .solve import solve
        result = solve(dataset, options=options)
    if args.split_check and not result.degenerate:
        from dataclasses import replace

        from .consistency import split_check
        split = split_check(dataset, options)
        w = split.warning()
        result = replace(result, warnings=result.warnings + ((w,) if w else ()),
                         extra={**result.extra, "split_check": split.to_dict()})
    print(format_result(result))
    if args.split_check and not result.degenerate:
        print(split.format())
    if args.out and (not result.degenerate or args.force):
        result.write(args.out)
        print(f"wrote {args.out}" + (" (marked degenerate)" if result.degenerate else ""))
    elif args.out:
        print(f"not written: {args.out} (the data leaves components undetermined; --force writes it, "
              "marked degenerate)")
    if not args.incremental and (args.rrd or args.spawn):
        from .viz import record_result
        record_result(result, dataset, args.rrd, spawn=args.spawn)
    if args.rrd:
        print(f"wrote {args.rrd}")
    if result.degenerate:
        print(f"rwhe: cannot fully calibrate: {result.diagnosis.message()}", file=sys.stderr)
        return EXIT_DEGENERATE
    return 0


def cmd_simulate(args) -> int:
    from .datasets.format import write_dataset
    from .datasets.synthetic import simulate
    from .problem import Noise
    from .fileio import write_atomic
    from .result import dumps_result

    rot, trans = args.robot_noise
    noise = Noise(robot_rotation_rad=rot, robot_translation_m=trans, pixel_px=args.pixel_noise)
    ds, truth = simulate(args.setup, n_captures=args.captures, seed=args.seed, noise=noise,
                         observe=args.observe, outlier_fraction=args.outliers, noise_free=args.noise_free)
    ds = ds.replace(units=("mm", "deg") if args.mm else ("m", "deg"), pose_format=args.pose_format,
                    euler_order=args.euler_order)
    write_dataset(ds, args.out)
    truth_path = Path(args.truth) if args.truth else Path(args.out).with_suffix(".truth.json")
    names = ds.setup.unknown_names
    write_atomic(truth_path, dumps_result({
        "format": "rwhe-truth/1", "setup": ds.setup.value,
        "poses": {names[0]: truth.X.tolist(), names[1]: truth.Z.tolist()},
        "tool_poses_true": truth.tool_poses.tolist(), "outliers": list(truth.outliers)}))
    print(f"wrote {args.out} ({len(ds)} captures) and {truth_path}")
    return 0


def cmd_demo(args) -> int:
    from .datasets.demo import demo_dataset_path
    from .datasets import load
    from .report import format_result
    from .solve import solve

    path = demo_dataset_path()
    print("demo: Tabb & Ahmad Yousef dataset 1 (88 captures, MIT), eye-in-hand, chessboard images;\n"
          "      stochastic method, robot and pixel noise estimated from the data")
    dataset = load(path)
    result = solve(dataset, "stochastic", estimate_noise=True)
    print(format_result(result))
    out = Path(args.out)
    result.write(out)
    print(f"wrote {out}")
    if not args.no_rrd:
        from .viz import record_result
        record_result(result, dataset, args.rrd)
        print(f"wrote {args.rrd} (open it with: rerun {args.rrd})")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block): ``rwhe board: error: argument --square: ...``."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="rwhe", description="Robot-world and hand-eye calibration")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("calibrate", help="solve a dataset")
    c.add_argument("dataset", help="rwhe-dataset/1 file or a public dataset folder")
    c.add_argument("--out", help="result file (.json, or .yaml)")
    c.add_argument("--rrd", help="write a Rerun recording")
    c.add_argument("--spawn", action="store_true", help="open the Rerun viewer live")
    c.add_argument("--no-check", action="store_true", help="skip the convention check (rwhe check)")
    c.add_argument("--force", action="store_true",
                   help="write the result file even when the data leaves components undetermined")
    c.add_argument("--incremental", action="store_true",
                   help="replay the captures one by one through an iSAM2 Session (agrees with the batch solve)")
    c.add_argument("--stop-at", default=None, metavar="0.2mm,0.05deg", type=stop_at_arg(),
                   help="with --incremental: report when the worst sigmas of both unknowns are below these")
    c.add_argument("--split-check", action="store_true",
                   help="also solve halves of the workspace (split at the median tool position along base x, y, "
                        "z, and interleaved) and test that they agree within their sigmas (docs/design.md)")
    _add_solve_options(c)
    c.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("simulate", help="write a synthetic dataset with known truth")
    s.add_argument("--setup", default="eye_in_hand",
                   choices=["eye_in_hand", "eye_to_hand", "scara_eye_in_hand", "scara_eye_to_hand"])
    s.add_argument("--captures", type=int, default=None, help="default: the 25-view hemisphere plan (SCARA 20)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--robot-noise", default="0.05deg,0.2mm", type=sigma_pair_arg(),
                   help="rotation,translation sigma per axis, with units (default 0.05deg,0.2mm)")
    s.add_argument("--pixel-noise", type=pixel_arg(), default=0.3, help="corner sigma per coordinate, px")
    s.add_argument("--observe", choices=["corners", "board_pose"], default="corners")
    s.add_argument("--outliers", type=float, default=0.0, help="fraction of captures with gross robot errors")
    s.add_argument("--noise-free", action="store_true")
    s.add_argument("--pose-format", default="matrix",
                   choices=["matrix", "xyz_quat_wxyz", "xyz_quat_xyzw", "xyz_rotvec", "xyz_euler"])
    s.add_argument("--euler-order", default=None, help="with xyz_euler, e.g. ZYX (intrinsic) or xyz (extrinsic)")
    s.add_argument("--mm", action="store_true", help="write lengths in millimetres")
    s.add_argument("--truth", help="where to write the truth (default: OUT with .truth.json)")
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="calibrate the bundled real dataset")
    d.add_argument("--out", default="demo_result.json")
    d.add_argument("--rrd", default="demo.rrd")
    d.add_argument("--no-rrd", action="store_true")
    d.set_defaults(func=cmd_demo)

    for module in COMMAND_MODULES:
        import importlib
        importlib.import_module(f"rwhe.{module}").register(sub)
    return p


# Modules that add subcommands through register(subparsers); none imports cv2 or rerun at import.
COMMAND_MODULES = ("scara_cmd", "markers", "viz", "exchange", "boards", "detect_cmd", "intrinsics", "plan",
                   "compare", "study", "locate", "check")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        print(f"rwhe: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except DegenerateError as e:
        print(f"rwhe: cannot calibrate: {e}", file=sys.stderr)
        return EXIT_DEGENERATE
    except RwheError as e:
        print(f"rwhe: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
