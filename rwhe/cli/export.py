"""``rwhe export RESULT --out DIR``: the calibration as files ROS loads (docs/ros.md).

Writes easy_handeye2's ``.calib``, easy_handeye's ROS 1 YAML, a ROS 2 launch
file (static_transform_publisher with named flags), a URDF fixed-joint
snippet and a JSON sidecar (covariance, held-out accuracy, what each frame
means), for the optical frame or REP-103's camera_link (``--camera-frame``).
"""

from __future__ import annotations

from rwhe.errors import InputError


def cmd_export(args) -> int:
    from dataclasses import replace

    from rwhe.io.ros_export import ROS_FORMATS, RosFrames, export_all
    from rwhe.result import load_result

    result = load_result(args.result)
    if result.degenerate:
        raise InputError("the result is marked degenerate (undetermined components): not exported",
                         file=args.result, field="degenerate")
    from rwhe.result.multi import MultiResult
    if isinstance(result, MultiResult):
        return export_cameras(args, result)
    if args.camera_name:
        raise InputError("the result has one camera: --camera-name is for several-camera results",
                         file=args.result, field="--camera-name")
    if args.dataset:
        from rwhe import progress
        from rwhe.datasets import load
        from rwhe.estimation.validation import cross_validation_summary

        progress.stage("cross-validating")
        from rwhe.rig import one_camera
        ds = one_camera(load(args.dataset), "--dataset (held-out accuracy)", field="--dataset")
        cv = cross_validation_summary(ds, exclude=[n for n, _ in result.outliers])
        result = replace(result, extra={**result.extra, "cross_validation": cv})
    frames = RosFrames(base=args.base_frame, tool=args.tool_frame, camera=args.camera_frame_id,
                       board=args.board_frame, name=args.name)
    formats = tuple(args.format) if args.format else ROS_FORMATS
    for path in export_all(result, args.out, camera_frame=args.camera_frame, frames=frames, formats=formats):
        print(f"wrote {path}")
    parent = frames.tool if result.setup.moving_camera else frames.base
    print(f"transform: {parent} -> {frames.camera_name(args.camera_frame)} ({args.camera_frame} frame"
          + (", z forward)" if args.camera_frame == "optical" else ", REP-103 x forward)"))
    return 0


def export_cameras(args, result) -> int:
    """A several-camera result: every camera (or ``--camera-name``'s) as its own files
    ``NAME_<camera>.*`` with the child frame ``<camera>_optical_frame`` (``<camera>_link``),
    each from its single-camera view (:meth:`rwhe.result.multi.MultiResult.pair_result`)."""
    from rwhe.io.ros_export import ROS_FORMATS, RosFrames, export_all

    if args.dataset:                 # the held-out accuracy of every camera, into its sidecar
        from dataclasses import replace

        from rwhe import progress
        from rwhe.datasets import load
        from rwhe.estimation.multi_validation import multi_cross_validation_summary
        from rwhe.rig import MultiDataset
        progress.stage("cross-validating")
        ds = load(args.dataset)
        if not isinstance(ds, MultiDataset):
            raise InputError("the result has several cameras: give the several-camera dataset it was calibrated "
                             "from", file=args.dataset, field="--dataset")
        cv = multi_cross_validation_summary(ds, exclude=[n for n, _ in result.outliers])
        result = replace(result, extra={**result.extra, "cross_validation": cv})
    if args.camera_frame_id and not args.camera_name:
        raise InputError("names one camera's frame: give --camera-name too", field="--camera-frame-id")
    names = [args.camera_name] if args.camera_name else list(result.cameras)
    formats = tuple(args.format) if args.format else ROS_FORMATS
    suffix = "optical_frame" if args.camera_frame == "optical" else "link"
    for cam in names:
        one = result.pair_result(cam)
        frames = RosFrames(base=args.base_frame, tool=args.tool_frame, board=args.board_frame,
                           camera=args.camera_frame_id or f"{cam}_{suffix}", name=f"{args.name}_{cam}")
        for path in export_all(one, args.out, camera_frame=args.camera_frame, frames=frames, formats=formats):
            print(f"wrote {path}")
        parent = frames.tool if one.setup.moving_camera else frames.base
        print(f"transform: {parent} -> {frames.camera_name(args.camera_frame)} (camera {cam}, {args.camera_frame} "
              "frame)")
    return 0


def register(subparsers) -> None:
    from rwhe.cli import args as A
    from rwhe.io.ros_export import CAMERA_FRAMES, ROS_FORMATS
    p = A.command(
        subparsers, "export", cmd_export,
        help="write a result as ROS files: easy_handeye2 .calib, easy_handeye YAML, ROS 2 launch, URDF",
        description="The camera pose of an rwhe result (T_tool_camera or T_base_camera) as files ROS loads, "
                    "plus a JSON sidecar with its covariance and held-out accuracy. See docs/ros.md.")
    A.add_input(p, "result", help="an rwhe-result/1 file")
    A.add_output(p, "--out", kind="folder", required=True, help="folder to write into")
    p.add_argument("--format", action="append", choices=ROS_FORMATS, help="only these (repeatable; default all)")
    p.add_argument("--camera-frame", default="optical", choices=CAMERA_FRAMES,
                   help="export the optical frame's pose (z forward; default) or camera_link's (REP-103, x forward)")
    p.add_argument("--base-frame", default="base_link")
    p.add_argument("--tool-frame", default="tool0")
    p.add_argument("--camera-frame-id", default=None,
                   help="child frame name (default camera_color_optical_frame, or camera_link with "
                        "--camera-frame link)")
    p.add_argument("--board-frame", default="calibration_board", help="easy_handeye's tracking_marker_frame")
    p.add_argument("--name", default="rwhe_hand_eye", help="file stem and node/calibration name")
    A.add_input(p, "--dataset", help="the calibrated dataset: adds the held-out accuracy (5-fold) to the sidecar")
    p.add_argument("--camera-name", default=None, metavar="NAME",
                   help="with a several-camera result: export this camera only (default every camera, each as "
                        "NAME_<camera>.* with the frame <camera>_optical_frame)")
