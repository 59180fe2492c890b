"""``rwhe locate-object RESULT``: an object located in the robot base with its uncertainty
(:class:`rwhe.estimation.locate.Calibration`; docs/locate.md)."""

from __future__ import annotations

import math

import numpy as np

from rwhe.cli import args as A
from rwhe.errors import InputError


def register(subparsers) -> None:
    """Add ``rwhe locate-object``."""
    p = A.command(
        subparsers, "locate-object", cmd_locate, help="locate an object in the robot base with its uncertainty",
        description="T_base_object = T_base_tool T_tool_camera T_camera_object (eye-in-hand) or "
                    "T_base_camera T_camera_object (eye-to-hand), with the covariance propagated from the "
                    "calibration, the robot reading and the observation (GTSAM Pose3 tangent at T_base_object: "
                    "rx ry rz rad, tx ty tz m).")
    A.add_input(p, "result", help="rwhe-result/1 file (with a covariance)")
    p.add_argument("--tool-pose", help="T_base_tool at the image, in --pose-format (eye-in-hand), e.g. 16 numbers")
    p.add_argument("--joints", help="the joint readings at the image in place of --tool-pose (eye-in-hand, a result "
                                    "that calibrated the kinematics): revolute in --angle-unit, prismatic in "
                                    "--length-unit")
    A.add_pose_format(p, halcon=True)
    p.add_argument("--length-unit", default="m", choices=["m", "mm"])
    p.add_argument("--angle-unit", default="deg", choices=["deg", "rad"])
    A.add_input(p, "--image", help="image of the object board")
    A.add_input(p, "--board", help="board: a YAML/JSON file or inline mapping with the dataset file's board keys, "
                                   "e.g. '{type: chessboard, cols: 6, rows: 5, square: 0.03}' (lengths in metres, or "
                                   "in the unit of its units: length), or a dataset file")
    A.add_input(p, "--camera", help="intrinsics: a file or inline mapping {image_size, K, dist}, or a dataset file "
                                    "(default: the result's refined camera)")
    p.add_argument("--pixel-noise", type=A.pixel_arg(), default=0.5, help="corner sigma per coordinate, px")
    p.add_argument("--object-pose", help="T_camera_object in --pose-format, in place of --image")
    p.add_argument("--object-noise", default="0.1deg,1mm", type=A.sigma_pair_arg(),
                   help="sigma of --object-pose, rotation,translation with units (default 0.1deg,1mm)")
    p.add_argument("--robot-noise", default=None, type=A.sigma_pair_arg(),
                   help="sigma of the tool pose reading, e.g. 0.05deg,0.5mm (default: the result's estimate, "
                        "else rwhe's defaults)")
    p.add_argument("--camera-name", default=None, metavar="NAME",
                   help="with a several-camera result: the camera that saw the object")
    A.add_output(p, "--out", help="write T_base_object and its covariance as JSON (YAML where the name ends in .yaml)")


def cmd_locate(args) -> int:
    from rwhe.cli.predict import per_camera
    from rwhe.estimation.locate import Calibration, point_covariance, read_board_camera
    from rwhe.io.atomic import write_atomic
    from rwhe.result import TANGENT, dumps_result, load_result

    def pose(text, flag):
        return A.pose_from_text(text, args.pose_format, euler_order=args.euler_order, length_unit=args.length_unit,
                                angle_unit=args.angle_unit, field=flag)

    result, names = per_camera(load_result(args.result), args)        # one camera of a several-camera result
    cal = Calibration(result)
    robot_cov = None if args.robot_noise is None else A.pose_covariance(args.robot_noise)
    tool = pose(args.tool_pose, "--tool-pose") if args.tool_pose else None
    joints = _joints(args, cal) if args.joints else None
    if cal.setup.moving_camera and tool is None and joints is None:
        raise InputError("eye-in-hand: --tool-pose (the robot's pose at the image) is required", field="--tool-pose")
    if (args.image is None) == (args.object_pose is None):
        raise InputError("give exactly one of --image and --object-pose", field="--image")
    board, camera = read_board_camera(args.board, args.camera)
    if args.image is not None:
        from rwhe.vision.detection import detect
        if board is None:
            raise InputError("--image needs --board", field="--board")
        camera = camera or cal.camera
        if camera is None:
            raise InputError("--image needs --camera (the result holds no intrinsics)", field="--camera")
        rep = detect(args.image, board, camera=camera)
        if not rep.found:
            raise InputError(f"board not found: {rep.reason}", file=args.image, field="--image")
        T, cov = cal.locate(tool, corners=rep.corners, board=board, camera=camera, robot_cov=robot_cov,
                            pixel_px=args.pixel_noise, joints=joints)
        observed = f"{rep.n_corners} corners in {args.image}"
    else:
        T_co = pose(args.object_pose, "--object-pose")
        T, cov = cal.locate(tool, T_camera_object=T_co, object_cov=A.pose_covariance(args.object_noise),
                            robot_cov=robot_cov, joints=joints)
        observed = "the given object pose"
    s = np.sqrt(np.diag(cov))
    p, P = point_covariance(T, cov, np.zeros(3))
    sp = np.sqrt(np.diag(P))
    print(f"T_base_object from {observed} ({cal.setup.value}):")
    print("\n".join("  [" + " ".join(f"{v:12.6f}" for v in row) + "]" for row in T))
    print(f"  origin = [{p[0] * 1e3:.3f} {p[1] * 1e3:.3f} {p[2] * 1e3:.3f}] mm, sigma along base x y z "
          f"[{sp[0] * 1e3:.3f} {sp[1] * 1e3:.3f} {sp[2] * 1e3:.3f}] mm")
    print(f"  sigma (object frame): r = [{', '.join(f'{math.degrees(v):.4f}' for v in s[:3])}] deg, "
          f"t = [{', '.join(f'{v * 1e3:.3f}' for v in s[3:])}] mm")
    if args.out:
        write_atomic(args.out, dumps_result({
            "format": "rwhe-locate/1", "setup": cal.setup.value, "result": str(args.result), **names,
            "T_base_object": T.tolist(), "covariance": {"tangent": TANGENT, "matrix": cov.tolist()},
            "origin_in_base": p.tolist(), "origin_covariance_base": P.tolist(),
            "T_base_tool": None if tool is None else tool.tolist()},
            yaml_out=str(args.out).endswith((".yaml", ".yml"))))
        print(f"wrote {args.out}")
    return 0


def _joints(args, cal):
    """``--joints`` in SI (revolute in --angle-unit, prismatic in --length-unit)."""
    kin = getattr(cal.result, "kinematics", None)
    if kin is None:
        raise InputError("--joints needs a result that calibrated the robot's kinematics", field="--joints")
    try:
        q = np.array([float(v) for v in args.joints.replace(",", " ").replace("[", " ").replace("]", " ").split()])
    except ValueError:
        raise InputError(f"expected numbers, got {args.joints!r}", field="--joints") from None
    if q.shape != (kin.nominal.dof,):
        raise InputError(f"expected {kin.nominal.dof} joint values, got {q.size}", field="--joints")
    revolute = np.array([j.type == "revolute" for j in kin.nominal.joints])
    q[revolute] *= math.pi / 180 if args.angle_unit == "deg" else 1.0
    q[~revolute] *= 1e-3 if args.length_unit == "mm" else 1.0
    return q
