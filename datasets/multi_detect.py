"""Image observations of a several-camera file through the single-camera detection front end
(:func:`rwhe.vision.detection.detect_captures`: the cache beside the file, the detectors, the
symmetric-board resolution).

The image observations of each camera-board pair are detected together as one single-camera
dataset (:meth:`rwhe.rig.MultiDataset.pair_dataset`'s setup for a pair through the robot, so a
symmetric board's corner order is resolved by the robot motion as for one camera; a pair on one
frame is detected without that resolution).  An image whose board is not found drops that
observation only (one :class:`rwhe.vision.detection.DetectionWarning` naming the image, the
capture and the camera); an image that cannot be read is bad input naming the capture and
``observations[k].image`` (``bad_images="skip"``: dropped with a warning too).
"""

from __future__ import annotations

import warnings
from dataclasses import replace

from rwhe.errors import InputError
from rwhe.rig import MultiDataset

__all__ = ["detect_multi"]


def detect_multi(ds: MultiDataset, *, bad_images: str = "error", log=None) -> MultiDataset:
    """``ds`` with every image observation detected (the module docstring)."""
    from rwhe.problem import Capture, Dataset
    from rwhe.setups import Setup
    from rwhe.vision.detection import DetectionWarning, detect_captures

    todo = ds.undetected
    if not todo:
        return ds
    groups: dict = {}
    for i, k in todo:
        o = ds.captures[i].observations[k]
        groups.setdefault((o.camera, o.board), []).append((i, k))
    found: dict = {}                 # (capture, observation) -> corners, or None where dropped
    for (cam, board), where in groups.items():
        rc, rb = ds.camera(cam), ds.board(board)
        through = rc.on != rb.on
        setup = Setup.EYE_IN_HAND if rc.on == "tool" else Setup.EYE_TO_HAND
        caps = tuple(Capture(tool_pose=ds.captures[i].tool_pose, image=ds.captures[i].observations[k].image,
                             name=ds.captures[i].name) for i, k in where)
        single = Dataset(setup=setup, captures=caps, camera=rc.camera, board=rb.board, noise=ds.noise,
                         source=ds.source)
        lines: list = []
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DetectionWarning)      # said below, with the file's capture
                out, reports = detect_captures(single, resolve=through, bad_images=bad_images, log=lines.append)
        except InputError as e:
            i, k = where[int(e.capture)] if isinstance(e.capture, int) else (None, None)
            raise InputError(f"camera {cam}: {e.reason}", file=ds.source, capture=i,
                             field=f"observations[{k}].image" if k is not None else "observations") from None
        if log is not None:
            for line in lines:                  # "detections: 12 from cache", per camera and board
                log(f"camera {cam}, board {board}: {line}")
        kept = iter(out.captures)
        for (i, k), rep in zip(where, reports):
            if rep is not None and rep.found:
                found[(i, k)] = next(kept).corners              # resolved order where the board is symmetric
            else:
                found[(i, k)] = None
                warnings.warn(f"{rep.image}: capture {i}: observations[{k}] (camera {cam}): dropped: {rep.reason}",
                              DetectionWarning, stacklevel=2)
    captures = []
    for i, c in enumerate(ds.captures):
        obs = []
        for k, o in enumerate(c.observations):
            if (i, k) not in found:
                obs.append(o)
            elif found[(i, k)] is not None:
                obs.append(replace(o, corners=found[(i, k)]))
        captures.append(replace(c, observations=tuple(obs)))
    return ds.replace(captures=tuple(captures))
