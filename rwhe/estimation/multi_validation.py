"""Held-out prediction for several cameras: what a rig calibration says about captures it has
not seen (``rwhe calibrate rig.yaml --cross-validate``), as :mod:`rwhe.estimation.validation`
does for one camera.

The folds are cut over captures (:func:`rwhe.estimation.folds.make_folds`, random or blocked
along the principal axis of the tool positions): a held-out capture leaves the training solve
with every view taken there.  Each fold's training captures are solved by
:func:`rwhe.estimation.multi.solve_multi`; every held-out view whose camera and board ride on
different frames is then predicted from the capture's robot reading alone, through the chain
of that camera and board with the covariance of the joint solve
(:meth:`rwhe.result.multi.MultiResult.pair_result`, the single-camera view of the pair), and
scored as one camera's held-out capture is (:func:`rwhe.estimation.validation.held_out_errors`:
the corners' RMS in px, the RMS 3D error of the board's points in the camera in mm, the
rotation in degrees, NEES/dof against the view's own PnP pose).  A view whose camera and
board share a frame does not depend on the robot reading: it is not scored here.

Rows are per view (:class:`ViewHeldOut`: a :class:`rwhe.estimation.validation.HeldOut` that
names its camera and board); the summary gives the figures over every view and per camera.
A one-camera rig gives the single-camera cross-validation, row by row
(tests/test_multi_validation.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rwhe.estimation.folds import FOLD_KINDS, make_folds
from rwhe.estimation.validation import (
    CrossValidation,
    HeldOut,
    cross_validation_summary,
    fold_rows,
    format_cross_validation,
    held_out_errors,
)
from rwhe.rig import MultiDataset

__all__ = ["ViewHeldOut", "MultiCrossValidation", "multi_held_out_errors", "multi_cross_validate",
           "multi_cross_validation_summary", "format_multi_cross_validation"]


@dataclass(frozen=True)
class ViewHeldOut(HeldOut):
    """One held-out view: the errors of :class:`rwhe.estimation.validation.HeldOut` (``index`` and
    ``name`` are the capture's) and the ``camera`` and ``board`` it was taken with."""

    camera: str = ""
    board: str = ""


@dataclass(frozen=True)
class MultiCrossValidation(CrossValidation):
    """:class:`rwhe.estimation.validation.CrossValidation` over held-out views; ``per_camera()``
    the same figures for each camera's views alone."""

    cameras: tuple[str, ...] = ()

    def camera_rows(self, camera: str) -> CrossValidation:
        return CrossValidation(self.folds, self.k, self.seed, tuple(r for r in self.rows if r.camera == camera))

    def summary(self) -> dict:
        out = super().summary()
        out["held_out_captures"] = len({r.index for r in self.rows})
        out["per_camera"] = {}
        for c in self.cameras:
            s = self.camera_rows(c).summary()
            out["per_camera"][c] = {k: s[k] for k in ("held_out", "rms_px", "rms_mm", "rms_deg", "mean_nees_dof")}
        return out


def multi_held_out_errors(result, dataset: MultiDataset, indices, fold: int = 0) -> list[ViewHeldOut]:
    """The rows of :class:`MultiCrossValidation` for captures ``indices`` of ``dataset``: every
    view through the robot of those captures, predicted by ``result`` (a
    :class:`rwhe.result.multi.MultiResult`) from the capture's robot reading."""
    rows = []
    for i in (int(i) for i in indices):
        c = dataset.captures[i]
        for o in c.observations:
            rc, rb = dataset.camera(o.camera), dataset.board(o.board)
            if rc.on == rb.on or rc.pose_name not in result.poses or rb.pose_name not in result.poses:
                continue
            one = MultiDataset(cameras=(rc,), boards=(rb,), captures=(replace(c, observations=(o,)),),
                               noise=dataset.noise, source=dataset.source).pair_dataset(o.camera, o.board)
            (r,) = held_out_errors(result.pair_result(o.camera, o.board), one, [0], fold)
            rows.append(ViewHeldOut(**{**r.__dict__, "index": i, "name": c.name}, camera=o.camera, board=o.board))
    return rows


def multi_cross_validate(dataset: MultiDataset, options=None, k: int = 5, folds: str = "random", seed: int = 0,
                         exclude=(), **overrides) -> MultiCrossValidation:
    """k-fold held-out prediction of a several-camera ``dataset`` under ``options``
    (rwhe.SolveOptions, default the command line's; keywords override), folds over captures.
    A fold whose training solve fails is listed in ``failed``; ``exclude``: capture names not
    scored (the outliers the calibration of all captures dropped), as for one camera."""
    from rwhe.estimation.multi import solve_multi
    from rwhe.estimation.options import SolveOptions

    options = options or SolveOptions()
    if overrides:
        options = replace(options, **overrides)
    rows, failed = fold_rows(dataset, options, make_folds(dataset.tool_poses, k, folds, seed), solve_multi,
                             multi_held_out_errors, exclude)
    order = {c.name: j for j, c in enumerate(dataset.cameras)}
    rows.sort(key=lambda r: (r.index, order[r.camera]))
    return MultiCrossValidation(folds, k, seed, tuple(rows), tuple(failed), tuple(c.name for c in dataset.cameras))


def multi_cross_validation_summary(dataset: MultiDataset, options=None, k: int = 5, seed: int = 0,
                                   exclude=()) -> dict:
    """Random and blocked k-fold :func:`multi_cross_validate`, as the result file's
    ``cross_validation`` entry (:func:`rwhe.estimation.validation.cross_validation_summary`'s keys,
    and per fold kind ``per_camera`` and ``held_out_captures``; ``held_out`` counts views)."""
    return cross_validation_summary(dataset, options, k, seed, exclude, run=multi_cross_validate)


def format_multi_cross_validation(cv: dict, result=None) -> str:
    """The printed table: the single-camera one over every view (``held out`` counts views), then
    one line per camera and fold kind."""

    def num(v, f):
        return f"{v:{f}}" if v is not None and np.isfinite(v) else f"{'-':>{f.split('.')[0]}s}"

    lines = format_cross_validation(cv, result).split("\n")
    lines[0] = lines[0].replace("each capture predicted from its robot pose alone",
                                "each view through the robot predicted from its capture's robot pose alone")
    per = ["  per camera:"]
    for kind in FOLD_KINDS:
        for cam, s in cv[kind].get("per_camera", {}).items():
            per.append(f"  {kind:8s} {cam:>8s} {s['held_out']:4d} views {num(s['rms_px'], '8.3f')} px "
                       f"{num(s['rms_mm'], '8.3f')} mm {num(s['rms_deg'], '8.4f')} deg "
                       f"NEES/dof {num(s['mean_nees_dof'], '6.2f')}")
    return "\n".join(lines[:2 + len(FOLD_KINDS)] + per + lines[2 + len(FOLD_KINDS):])
