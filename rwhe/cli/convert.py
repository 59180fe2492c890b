"""``rwhe convert INPUT OUTPUT``: a result or camera file to or from HALCON, OpenCV, ViSP and the
thesis formats (:mod:`rwhe.io.exchange`, docs/exchange.md); with ``--kinematics ORIGINAL`` (or a
kinematics ``--to``) a robot's kinematics: a result's calibrated chain, or any kinematics source,
written back as the original's form (:mod:`rwhe.io.formats.kinematics`, docs/kinematics.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rwhe.cli import args as A


def register(subparsers) -> None:
    """Add ``rwhe convert INPUT OUTPUT [--to F] [--from F] [--pose T_a_b] [--setup S] [--camera FILE]``."""
    from rwhe.io.exchange import FORMATS
    from rwhe.robot.forms import OUTPUT_FORMATS
    from rwhe.setups import Setup
    p = A.command(
        subparsers, "convert", run,
        help="convert a result or camera file to or from HALCON, OpenCV, ViSP and thesis formats",
        description="Formats: " + ", ".join(FORMATS) + ". The input format is read from the content, the "
                    "output format from the name (.json/.yaml rwhe result, .yml/.xml OpenCV, .txt robot "
                    "poses, eMc.yaml ViSP, tool_in_cam_pose.dat HALCON); otherwise give --to. "
                    "See docs/exchange.md. Kinematics (" + ", ".join(OUTPUT_FORMATS) + "): "
                    "rwhe convert RESULT OUT --kinematics ORIGINAL writes the result's calibrated chain as the "
                    "original's form (URDF joint origins, UR kinematics YAML, DH table ...); see docs/kinematics.md.")
    A.add_input(p, "input", help="file or folder to read")
    A.add_output(p, "output", kind="any", help="file or folder to write")
    p.add_argument("--to", choices=[f for f in FORMATS if f != "aslam_camera"] + list(OUTPUT_FORMATS),
                   help="output format")
    p.add_argument("--from", dest="from_", choices=FORMATS, help="input format")
    p.add_argument("--pose", help="the pose a single-pose file holds or should hold, e.g. T_tool_camera")
    p.add_argument("--setup", choices=[s.value for s in Setup], help="setup where the input does not say")
    A.add_input(p, "--camera", help="a file whose camera intrinsics fill in where the input has none")
    p.add_argument("--camera-name", default=None, metavar="NAME",
                   help="the camera of a several-camera result to convert (docs/multi-camera.md)")
    p.add_argument("--halcon-code", type=int, default=0, help="HALCON pose type to write (0, 2, 4, 8, 10, 12)")
    p.add_argument("--halcon-sx", type=A.length_arg(), default="1um",
                   help="HALCON cell width Sx with its unit (default 1um)")
    A.add_input(p, "--kinematics", help="the robot's original kinematics (URDF, UR calibration file, dataset "
                                        "file ...): write INPUT's chain in its form")
    p.add_argument("--model", help="robot model of a calibration.conf (e.g. UR5e)")
    p.add_argument("--base-link", help="URDF base link (default: its root link)")
    p.add_argument("--tool-link", help="URDF tool link (default: its only leaf link)")


def _plain_result(path) -> bool:
    """Whether ``path`` is an rwhe result file without a calibrated chain (unreadable: not known to be one)."""
    from rwhe.errors import InputError
    from rwhe.io.documents import read_document

    if Path(path).is_dir():
        return False
    try:
        doc = read_document(path)
    except InputError:
        return False
    return isinstance(doc, dict) and str(doc.get("format", "")).startswith("rwhe-result") and not doc.get("kinematics")


def run(args: argparse.Namespace) -> int:
    from rwhe.io.exchange import FORMATS as EXCHANGE
    from rwhe.io.formats.kinematics import SUFFIX_FORMATS, convert_kinematics
    from rwhe.robot.forms import OUTPUT_FORMATS

    to = args.to or SUFFIX_FORMATS.get(Path(args.output).suffix.lower())
    # --to urdf is both a kinematics form and the exchange's camera mount (a fixed joint, docs/ros.md):
    # given for a result without a calibrated chain it is the exchange's, as before kinematics existed
    if args.kinematics is not None or (
            to in OUTPUT_FORMATS and not (args.to in EXCHANGE and _plain_result(args.input))):
        notes = convert_kinematics(args.input, args.output, like=args.kinematics, to=args.to, model=args.model,
                                   base=args.base_link, tool=args.tool_link)
        for n in notes:
            print(f"note: {n}")
        print(f"wrote {args.output}")
        return 0
    from rwhe.io.exchange import convert
    notes = convert(args.input, args.output, to=args.to, from_=args.from_, pose=args.pose, setup=args.setup,
                    camera=args.camera, halcon_code=args.halcon_code, sx=args.halcon_sx, camera_name=args.camera_name)
    for n in notes:
        print(f"note: {n}")
    print(f"wrote {args.output}")
    return 0
