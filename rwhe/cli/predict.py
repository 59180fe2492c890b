"""``rwhe predict RESULT CAPTURES.yaml --out pred.json``: board poses at robot poses a calibration has not seen.

For each capture of a dataset file, read for its robot reading alone (its
``tool_pose``, or ``joints`` through the file's kinematics; corners, images
and board poses are ignored and need not be there), the predicted
``T_camera_board`` (4x4, metres) and its 6x6 covariance (GTSAM Pose3 tangent
of ``T_camera_board``, right perturbation, ``[rx ry rz (rad), tx ty tz (m)]``)
from :func:`rwhe.estimation.validation.predict`: X and Z with their joint covariance and
the robot noise the result says its solve used.  The file
(``rwhe-prediction/1``, see docs/predict.md)::

    {"format": "rwhe-prediction/1", "camera": {"K": [[...]], "dist": [...]},
     "captures": [{"name": ..., "T_camera_board": [[...]], "covariance": [[...]]}]}

in the dataset's capture order, written atomically.  ``camera`` is the
result's refined intrinsics where it refined them, else the dataset's
(``null`` where neither has intrinsics: pose-only data).

A several-camera result (:class:`rwhe.result.multi.MultiResult`) predicts for one camera,
``--camera-name NAME``, and one board on the other frame (``--board-name``, default the first):
its single-camera view (:meth:`rwhe.result.multi.MultiResult.pair_result`); the document then
also names them (``camera_name``, ``board_name``).  CAPTURES.yaml may be a several-camera file
(its captures' tool poses) or a single-camera one of that camera's setup.
"""

from __future__ import annotations

import json

import numpy as np

from rwhe.errors import InputError

FORMAT = "rwhe-prediction/1"


def prediction_document(result, dataset) -> dict:
    """The ``rwhe-prediction/1`` dict for the robot readings of ``dataset`` under ``result``.

    InputError (naming the dataset file and field) where the dataset's setup
    is not the result's; naming the result's ``covariance`` where it has none
    or only a camera-pose one (a motion-pair result: no board pose).  A
    result file that records no noise (written before rwhe recorded it)
    predicts with the dataset's ``noise`` section.
    """
    from rwhe.estimation.validation import predict

    if dataset.setup != result.setup:
        raise InputError(f"the result is {result.setup.value}, the dataset {dataset.setup.value}: "
                         "predict with the setup the result was calibrated in", file=dataset.source, field="setup")
    cov = result.covariance
    if cov is None or np.shape(cov) != (12, 12):
        what = "has no covariance" if cov is None else "has no board pose (a motion-pair result)"
        raise InputError(f"the result {what}: nothing to predict T_camera_board with",
                         file=result.source, field="covariance")
    noise = None if getattr(result, "noise", None) is not None else dataset.noise
    joints = None
    if getattr(result, "kinematics", None) is not None:       # calibrated kinematics: through the joints
        from rwhe.estimation.validation import recovered_readings, unreached

        missing = [i for i, c in enumerate(dataset.captures) if c.joints is None]
        readings = {}
        if missing:                           # where the result recovered its readings from tool poses: these too
            Q = recovered_readings(result, dataset.tool_poses[missing])
            if Q is None:
                raise InputError("the result calibrated the robot's kinematics: every capture needs joints",
                                 file=dataset.source, capture=missing[0], field="joints")
            miss = unreached(result, Q)
            if miss:
                raise InputError(f"no joint readings on the result's branch ({miss[1]}) give this tool pose (out "
                                 "of the arm's reach, on another branch, or not in the chain's frames: check its "
                                 "units); give the capture's joints", file=dataset.source, capture=missing[miss[0]],
                                 field="tool_pose")
            readings = dict(zip(missing, Q))
        joints = np.stack([readings[i] if c.joints is None else c.joints for i, c in enumerate(dataset.captures)])
    pred = predict(result, dataset.tool_poses, dataset.camera, noise=noise, joints=joints)
    cam = pred.camera
    return {"format": FORMAT,
            "camera": None if cam is None else {"K": np.asarray(cam.K).tolist(), "dist": np.asarray(cam.dist).tolist()},
            "captures": [{"name": c.name, "T_camera_board": T.tolist(), "covariance": P.tolist()}
                         for c, T, P in zip(dataset.captures, pred.T_camera_board, pred.covariance)]}


def per_camera(result, args) -> tuple[object, dict]:
    """The single-camera view of a several-camera result for ``--camera-name`` / ``--board-name``
    and the names for the document; a single-camera result as it is (the options refused)."""
    from rwhe.result.multi import MultiResult

    cam, board = getattr(args, "camera_name", None), getattr(args, "board_name", None)
    if not isinstance(result, MultiResult):
        if cam or board:
            raise InputError("the result has one camera: --camera-name and --board-name are for several-camera "
                             "results", file=args.result, field="--camera-name" if cam else "--board-name")
        return result, {}
    if not cam:
        raise InputError(f"the result has several cameras: give --camera-name, one of {', '.join(result.cameras)}",
                         file=args.result, field="--camera-name")
    board = result.board_for(cam, board)
    return result.pair_result(cam, board), {"camera_name": cam, "board_name": board}


def robot_readings(dataset, result):
    """``dataset`` as the single-camera dataset of its robot readings where it is a several-camera
    file (in ``result``'s setup, its noise kept); any other dataset as it is."""
    from rwhe.problem import Capture, Dataset
    from rwhe.rig import MultiDataset

    if not isinstance(dataset, MultiDataset):
        return dataset
    return Dataset(setup=result.setup, captures=tuple(Capture(tool_pose=c.tool_pose, name=c.name)
                                                      for c in dataset.captures),
                   noise=dataset.noise, source=dataset.source, units=dataset.units)


def cmd_predict(args) -> int:
    from rwhe.datasets.format import read_dataset
    from rwhe.io.atomic import write_atomic
    from rwhe.result import load_result

    result = load_result(args.result)
    result, names = per_camera(result, args)
    if not hasattr(result, "Z"):
        raise InputError("a motion-pair result has no board pose: nothing to predict T_camera_board with",
                         file=args.result, field="formulation")
    dataset = robot_readings(read_dataset(args.dataset, robot_only=True), result)
    from rwhe.checks.conventions import refuse_unit_slips
    refuse_unit_slips(dataset, ("tool_pose",))      # one reading in mm inside an m file: a prediction metres away
    doc = {**prediction_document(result, dataset), **names}
    write_atomic(args.out, json.dumps(doc, indent=1) + "\n")
    worst = max(float(np.sqrt(np.max(np.diag(np.asarray(c["covariance"])[3:, 3:])))) for c in doc["captures"])
    rec = (getattr(result, "extra", None) or {}).get("robot_errors") or {}
    how = ""
    if getattr(result, "kinematics", None) is not None:
        ik = rec.get("joints_from_tool_poses") or {}
        how = "; through the calibrated kinematics" + (
            f", tool poses through their joint readings on branch {ik['branch']}"
            if ik.get("branch") and any(c.joints is None for c in dataset.captures) else "")
    elif rec.get("model") == "correlated":
        how = "; through the robot-error field"
    print(f"predicted T_camera_board at {len(doc['captures'])} robot poses of {args.dataset} "
          f"(largest translation sigma {worst * 1e3:.3f} mm{how})")
    print(f"wrote {args.out}")
    return 0


def register(subparsers) -> None:
    """Add ``rwhe predict``."""
    from rwhe.cli import args as A
    p = A.command(
        subparsers, "predict", cmd_predict,
        help="predict T_camera_board with its covariance at robot poses the calibration has not seen",
        description="For each capture of CAPTURES.yaml (its tool_pose, or joints through the file's kinematics; "
                    "corners, images and board poses are ignored) the board pose in the camera that the "
                    "calibration predicts, with its 6x6 covariance (GTSAM Pose3 tangent of T_camera_board: "
                    "rx ry rz rad, tx ty tz m) from X, Z and the robot noise the result used.")
    A.add_input(p, "result", help="rwhe-result/1 file (with a covariance)")
    A.add_input(p, "dataset", metavar="CAPTURES.yaml",
                help="rwhe-dataset/1 file or a dataset folder: the robot readings to predict at")
    A.add_output(p, "--out", required=True, help="rwhe-prediction/1 JSON file to write")
    p.add_argument("--camera-name", default=None, metavar="NAME",
                   help="with a several-camera result: the camera to predict for")
    p.add_argument("--board-name", default=None, metavar="NAME",
                   help="with a several-camera result: the board (on the other frame than the camera; default the "
                        "first)")


__all__ = ["FORMAT", "prediction_document", "per_camera", "robot_readings", "cmd_predict", "register"]
