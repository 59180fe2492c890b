"""The command line's one argument grammar, shared by every subcommand.

- **Quantities** carry their unit (:mod:`rwhe.units`): a bare number for a
  length or an angle is refused, naming the option and the form expected
  (``argument --size: '50' has no unit: give the length in mm, m or um, e.g.
  25mm or 0.025m``).  Pixels may be bare; an option whose help names its unit
  (``--pixel-noise``: px; a pose's numbers: ``--units`` / ``--length-unit``)
  takes plain numbers.  :data:`UNITLESS` lists the float options that are
  not quantities (ratios, thresholds in sigmas, dots per inch).
- **Boards**: ``--board TYPE:key=value,...`` (:func:`add_board_spec`).
- **Pose formats**: ``--pose-format`` / ``--euler-order`` and one reader
  of a pose given as numbers on the command line (:func:`pose_from_text`).
- **Files**: each subcommand declares the paths it reads (:func:`add_input`)
  and writes (:func:`add_output`) where it registers them; ``rwhe`` checks
  them before any work (:func:`output_paths`, :func:`input_paths`).
- **Solve options**: generated from the fields of
  :class:`rwhe.estimation.options.SolveOptions` (:func:`add_solve_options`,
  :func:`solve_options`), so a new field is an option of every solving
  subcommand at once.

Nothing here imports OpenCV, Rerun or GTSAM: ``rwhe SUB --help`` stays quick.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rwhe.errors import InputError
from rwhe.units import (  # noqa: F401
    angle_arg,
    angle_list_arg,
    fix_arg,
    length_arg,
    pixel_arg,
    pixel_list_arg,
    sigma_pair_arg,
    stop_at_arg,
)

EXIT_INPUT = 2          # bad input: one line naming file, capture and field
EXIT_DEGENERATE = 3     # the data cannot determine the unknowns


class Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block): ``rwhe board: error: argument --square: ...``."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message}\n")


# --------------------------------------------------------------------------- subcommands and their files

def command(subparsers, name: str, func, **kw) -> argparse.ArgumentParser:
    """A subcommand's parser, running ``func(args)``; its files are declared with :func:`add_input`
    and :func:`add_output`."""
    p = subparsers.add_parser(name, **kw)
    p.set_defaults(func=func, outputs=[], inputs=[])
    return p


def _declared(p: argparse.ArgumentParser, key: str) -> list:
    decl = p.get_default(key)
    if decl is None:                    # a parser made without command(): declare on it all the same
        decl = []
        p.set_defaults(**{key: decl})
    return decl


def add_output(p: argparse.ArgumentParser, *names: str, kind: str = "file", path=None, check_first: bool = False,
               **kw) -> argparse.Action:
    """An option (or positional) naming a file the command writes; ``kind``: file, folder or any.
    ``path(args)`` gives the path where it is not the option's value (a default made from another
    option, or None when another option turns the output off).  Outputs are checked in the order
    declared (the first refusal is the one reported); ``check_first`` puts this one before the others."""
    a = p.add_argument(*names, **kw)
    option = a.option_strings[0] if a.option_strings else a.dest
    decl = _declared(p, "outputs")
    decl.insert(0 if check_first else len(decl), (a.dest, option, kind, path))
    return a


def add_input(p: argparse.ArgumentParser, *names: str, **kw) -> argparse.Action:
    """An option (or positional) naming a file or folder the command reads: never an output too."""
    a = p.add_argument(*names, **kw)
    _declared(p, "inputs").append(a.dest)
    return a


def output_paths(args) -> list:
    """(path, option, kind) of each output the command line names, for
    :func:`rwhe.io.atomic.check_output_paths`."""
    outs = []
    for dest, option, kind, path in getattr(args, "outputs", ()):
        value = path(args) if path is not None else getattr(args, dest, None)
        if isinstance(value, str):
            outs.append((value, option, kind))
    return outs


def input_paths(args) -> list:
    """The paths the command reads; a folder adds its dataset.yaml."""
    ins = []
    for dest in getattr(args, "inputs", ()):
        v = getattr(args, dest, None)
        for x in (v if isinstance(v, list) else [v]):
            if isinstance(x, str) and x:
                ins.append(x)
                if Path(x).is_dir():        # a dataset folder: its dataset.yaml is read too
                    ins.append(str(Path(x) / "dataset.yaml"))
    return ins


# --------------------------------------------------------------------------- quantities

#: Float options that are not lengths or angles (so take a bare number); any other float option
#: must take a unit (tests/test_cli_grammar.py holds every subcommand to it).
UNITLESS = frozenset({"--min-error", "--robust-threshold", "--outlier-threshold", "--outliers", "--ratio", "--dpi",
                      "--max-skew", "--settle"})          # the last two: seconds, as their help says


def pose_covariance(sigmas):
    """A sigma pair (rotation rad, translation m, per axis; :func:`sigma_pair_arg`) as the 6x6 diagonal
    covariance of a pose, in GTSAM's Pose3 tangent order (rx ry rz, tx ty tz)."""
    import numpy as np
    rot, trans = sigmas
    return np.diag(np.r_[np.full(3, rot), np.full(3, trans)] ** 2)


# --------------------------------------------------------------------------- boards

BOARD_SPEC_EXAMPLE = "charuco:cols=12,rows=9,square=60mm,marker=45mm,dictionary=DICT_5X5_100"


def add_board_spec(p: argparse.ArgumentParser, *, help: str, **kw) -> argparse.Action:
    """``--board TYPE:key=value,...``; read with :func:`board_from_spec` (lengths with their units).
    Declared an input like every ``--board`` (``locate-object``'s may name a file): no output may be it."""
    return add_input(p, "--board", help=help, **kw)


def board_from_spec(text: str):
    """The :class:`rwhe.problem.Board` of a ``--board TYPE:key=value,...`` (InputError naming --board)."""
    from rwhe.vision.intrinsics import parse_board_spec
    return parse_board_spec(text)


def board_from_args(args):
    """The board of a command's ``--board TYPE:geometry`` or ``--board-file DATASET`` (exactly one)."""
    if bool(args.board) == bool(args.board_file):
        raise InputError("give exactly one of --board TYPE:geometry and --board-file DATASET", field="--board")
    if args.board:
        return board_from_spec(args.board)
    from rwhe.datasets import load
    from rwhe.rig import one_camera
    ds = one_camera(load(args.board_file, detect=False), "--board-file", field="--board-file")
    if ds.board is None:
        raise InputError("the dataset has no board", file=args.board_file, field="board")
    return ds.board


# --------------------------------------------------------------------------- poses

def pose_formats(*, halcon: bool = False) -> list[str]:
    """The pose formats of :mod:`rwhe.poses` (``halcon`` only where a command reads it)."""
    from rwhe.poses import POSE_FORMATS
    return [f for f in POSE_FORMATS if halcon or f != "halcon"]


EULER_HELP = "with xyz_euler, e.g. ZYX (intrinsic) or xyz (extrinsic)"


def add_pose_format(p: argparse.ArgumentParser, flag: str = "--pose-format", *, default="matrix",
                    halcon: bool = False, euler: bool = True, **kw) -> None:
    """``--pose-format`` (or ``flag``) and, with ``euler``, ``--euler-order``."""
    p.add_argument(flag, default=default, choices=pose_formats(halcon=halcon), **kw)
    if euler:
        p.add_argument("--euler-order", default=None, help=EULER_HELP)


def pose_from_text(text: str, fmt: str, *, euler_order, length_unit: str, angle_unit: str, field: str,
                   check: bool = True):
    """A pose given as numbers on the command line (spaces, commas or brackets between them) in
    ``fmt`` and the given units -> 4x4 in metres; InputError naming ``field``."""
    from rwhe.poses import check_transform, to_matrix
    try:
        values = [float(v) for v in text.replace(",", " ").replace("[", " ").replace("]", " ").split()]
    except ValueError:
        raise InputError(f"expected numbers, got {text!r}", field=field) from None
    T = to_matrix(values, fmt, euler_order=euler_order, length_unit=length_unit, angle_unit=angle_unit, field=field)
    return check_transform(T, field=field) if check else T


def pose_units(text: str) -> tuple[str, str]:
    """``--units LENGTH,ANGLE`` (``m,deg``, ``mm,rad``, ...) -> (length unit, angle unit)."""
    parts = [q.strip() for q in text.split(",")]
    if len(parts) != 2:
        raise InputError(f"expected LENGTH,ANGLE such as mm,deg, got {text!r}", field="--units")
    return parts[0], parts[1]


# --------------------------------------------------------------------------- solve options

def _kinematic_tolerance_arg():
    """argparse type of ``--kinematic-tolerance`` (:func:`rwhe.estimation.kinematic.parse_tolerance`)."""
    def convert(text):
        from rwhe.estimation.kinematic import parse_tolerance
        from rwhe.units import UnitError
        try:
            return parse_tolerance(text)
        except UnitError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    convert.__name__ = "tolerance"
    return convert


#: How the fields of SolveOptions read on the command line; a field not here gets an option
#: from its default's type (--name-with-dashes, help naming the field).
SOLVE_ARGS = {
    "method": dict(choices=["linear", "nonlinear", "stochastic"], help="HALCON's method names; default stochastic"),
    "init": dict(help="closed form for the initial value: auto, tsai, park, horaud, andreff, daniilidis, shah, li"),
    "max_iterations": dict(help="HALCON's MaxIterations"),
    "min_error": dict(help="HALCON's MinError: stop when the relative error decrease is below this"),
    "refine_intrinsics": dict(help="estimate fx fy cx cy k1 k2 p1 p2 k3 too"),
    "robust": dict(choices=["huber", "cauchy"], help="robust loss on each corner"),
    "robust_threshold": dict(metavar="SIGMAS", help="with --robust: the loss's threshold in sigmas (default 3)"),
    "estimate_noise": dict(help="estimate the robot, pixel and board-pose sigmas from the residuals (stochastic); "
                                "under the default --robot-errors auto it may take the robot-error field instead of "
                                "inflating the robot noise, or estimate nothing (a warning says why)"),
    "noise_rounds": dict(metavar="N", help="with --estimate-noise: at most this many re-solves (default 6)"),
    "fix": dict(metavar="NAME[=VALUE]", type=fix_arg(),
                help="hold a pose component, at a value with its unit (T_tool_camera.tz=0.12m, =120mm, "
                     "board.rx=2deg) or at its start (board.rx); repeatable"),
    "outliers": dict(choices=["flag", "drop", "off"], off=None,
                     help="whole captures inconsistent with the rest: drop them and solve again (default), "
                          "flag them only (the estimate and its sigmas then include them), or skip the test"),
    "outlier_threshold": dict(metavar="SIGMAS",
                              help="a capture whose standardised residuals exceed this many sigmas is an outlier "
                                   "(default 6)"),
    "robot_errors": dict(choices=["independent", "correlated", "auto"],
                         help="the robot's pose errors: auto (default: the field where the evidence favours it; "
                              "with joints, the calibrated kinematics where the data favour them; otherwise, and "
                              "where only that model is available, independent), independent per reading, or "
                              "correlated (a smooth field over the workspace plus independent noise); see "
                              "docs/robot-errors.md"),
    "calibrate_kinematics": dict(choices=["offsets", "geometric"], nargs="?", const="geometric",
                                 help="calibrate the robot's kinematics from the captures' joint readings in the "
                                      "same graph: the joint offsets only, or every joint's geometry (local POE, "
                                      "the default without a value); "
                                      "needs joints on every capture; see docs/kinematic-calibration.md"),
    "kinematic_tolerance": dict(metavar="LENGTH,ANGLE[,OFFSET]", type=_kinematic_tolerance_arg(),
                                help="with --calibrate-kinematics: the prior tolerance of each joint origin's "
                                     "translation and rotation and of the joint offsets (the angle's unless "
                                     "given), e.g. 1mm,0.1deg or 1mm,0.1deg,1deg; default: see "
                                     "docs/kinematic-calibration.md"),
}
#: Fields without a command-line form, and why.
NOT_ON_COMMAND_LINE = {
    "covariance": "every command reports the sigmas",
    "start": "start poses are 4x4 matrices: the Python API's",
}
_OFF = "off"


def solve_fields() -> list:
    """The fields of SolveOptions that are options, in their order."""
    from rwhe.estimation.options import SolveOptions
    return [f for f in dataclasses.fields(SolveOptions) if f.name not in NOT_ON_COMMAND_LINE]


def add_solve_options(p: argparse.ArgumentParser) -> None:
    """One option per field of SolveOptions (``--max-iterations`` for ``max_iterations``), its default
    the field's."""
    for f in solve_fields():
        spec = dict(SOLVE_ARGS.get(f.name, {}))
        spec.setdefault("help", f"SolveOptions.{f.name} (default {f.default!r})")
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if "off" in spec:                           # a None default spelled as a word
            spec.pop("off")
            default = _OFF if default is None else default
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction if default else "store_true",
                           default=default, **spec)
        elif isinstance(default, tuple):
            p.add_argument(flag, action="append", default=[], **spec)
        else:
            if "choices" not in spec and "type" not in spec and default is not None:
                spec["type"] = type(default)
            p.add_argument(flag, default=default, **spec)


def solve_options(args):
    """The SolveOptions the parsed options of :func:`add_solve_options` mean."""
    from rwhe.estimation.options import SolveOptions
    kw = {}
    for f in solve_fields():
        v = getattr(args, f.name)
        if "off" in SOLVE_ARGS.get(f.name, {}) and v == _OFF:
            v = None
        kw[f.name] = tuple(v) if isinstance(f.default, tuple) else v
    return SolveOptions(**kw)


__all__ = ["EXIT_INPUT", "EXIT_DEGENERATE", "Parser", "command", "add_output", "add_input", "output_paths",
           "input_paths", "UNITLESS",
           "add_board_spec", "board_from_spec", "board_from_args", "BOARD_SPEC_EXAMPLE", "pose_formats",
           "add_pose_format", "pose_from_text", "pose_units", "EULER_HELP", "pose_covariance", "add_solve_options",
           "solve_options", "solve_fields",
           "SOLVE_ARGS", "NOT_ON_COMMAND_LINE", "length_arg", "angle_arg", "angle_list_arg", "pixel_arg",
           "pixel_list_arg", "sigma_pair_arg", "stop_at_arg", "fix_arg"]
