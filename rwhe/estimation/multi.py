"""Several cameras and boards in one graph: :func:`solve_multi`.

The model (keys, chains, the stochastic and pose-error graphs, held components) is
:mod:`rwhe.estimation.multi_model`; one fit by its method and the result
:mod:`rwhe.estimation.multi_fit`; the outlier test and decision
:mod:`rwhe.estimation.multi_outliers`; the structure and the closed-form start
:mod:`rwhe.estimation.multi_start`.  This module checks the options, sets the problem up and
re-exports the names users import from it.

A set of nodes that never meets the robot is held at its first node (named in a warning); the
covariance is the inverse of the reduced information (every robot pose eliminated,
:mod:`rwhe.estimation.degeneracy`) over all camera and board poses.  Camera-to-camera poses
``T_a_b = inv(T_p_a) @ T_p_b`` of cameras on one frame carry the covariance ``J S J^T``,
``J = [-Ad(inv(T_a_b)), I]`` on the two cameras' joint block ``S``.

Options (:class:`rwhe.estimation.options.SolveOptions`) as for one camera: the three methods,
``init``, ``max_iterations``, ``min_error``, ``covariance``, ``refine_intrinsics`` (every
camera's own), ``robust`` with ``robust_threshold``, ``estimate_noise`` with ``noise_rounds``,
``fix`` (``T_tool_left.tz`` or ``left.tz``), ``outliers`` with ``outlier_threshold``, ``start``.
Not with several cameras (InputError naming the option): ``robot_errors="correlated"`` (``auto``, the
default, is the independent model here), ``calibrate_kinematics``; SCARA setups are refused by the file reader.
"""

from __future__ import annotations

import numpy as np

from rwhe.errors import InputError
from rwhe.estimation.multi_fit import (
    FREE_GAUGE,
    LINEAR_COVARIANCE,
    UNDETERMINED,
    MultiProblem,
    fit_multi,
    held_nodes,
    relative_poses,
)
from rwhe.estimation.multi_model import (
    intrinsics_key,
    multi_graph,
    multi_information,
    multi_values,
    node_key,
    observation_links,
    parse_multi_fixed,
)
from rwhe.estimation.multi_start import closed_form_start, gauges, observed_poses
from rwhe.estimation.options import SolveOptions
from rwhe.result import Note
from rwhe.result.multi import MultiResult
from rwhe.rig import MultiDataset

__all__ = ["node_key", "intrinsics_key", "observation_links", "multi_graph", "multi_values", "solve_multi",
           "relative_poses", "multi_information", "check_multi_options", "FREE_GAUGE", "UNDETERMINED",
           "LINEAR_COVARIANCE"]


def check_multi_options(ds: MultiDataset, options: SolveOptions) -> None:
    """InputError (naming the option) for what a several-camera solve cannot do."""
    if options.robot_errors == "correlated":       # auto: the independent model, the one several cameras have
        raise InputError(f"robot_errors={options.robot_errors!r} is not available with several cameras yet (the "
                         "robot error field of docs/robot-errors.md is a single-camera model); use independent",
                         field="robot_errors")
    if options.calibrate_kinematics is not None:
        raise InputError("calibrate_kinematics is not available with several cameras yet (the kinematic factors "
                         "are a single-camera model)", field="calibrate_kinematics")
    if options.method != "stochastic":
        for name, bad in (("refine_intrinsics", options.refine_intrinsics), ("robust", options.robust),
                          ("estimate_noise", options.estimate_noise)):
            if bad:
                raise InputError(f"{name} needs the stochastic method, not {options.method!r}", field=name)
    has_corners = any(o.corners is not None for c in ds.captures for o in c.observations)
    if options.refine_intrinsics and not has_corners:
        raise InputError("refine_intrinsics needs corners: pose-only observations carry no pixel information",
                         field="refine_intrinsics")
    for k, _ in options.start:
        if k not in ds.pose_names:
            raise InputError(f"unknown start pose {k!r}; expected one of {', '.join(ds.pose_names)}", field="start")


def solve_multi(ds: MultiDataset, *, options: SolveOptions | None = None, start: dict | None = None
                ) -> MultiResult:
    """Calibrate every camera and board of ``ds`` in one graph (the module docstring says how).

    ``options``: default ``SolveOptions(outliers=None)`` (no outlier test; the command line's
    default runs it).  ``start``: start poses by name, used where given instead of the closed
    form's (as ``options.start``).
    """
    options = options or SolveOptions(outliers=None)
    check_multi_options(ds, options)
    if len(ds.captures) < 3:
        raise InputError(f"at least 3 captures are needed, got {len(ds.captures)}", field="captures")
    if ds.undetected:
        i, k = ds.undetected[0]
        raise InputError("an image not detected yet (read the file with detection, the default)", file=ds.source,
                         capture=i, field=f"observations[{k}].image")
    sets = gauges(ds)
    held = held_nodes(sets)
    fixed = parse_multi_fixed(ds, options.fix)
    obs = observed_poses(ds, fast=options.method == "stochastic")
    init, how = closed_form_start(ds, obs, options.init)
    for k, T in {**dict(options.start), **(start or {})}.items():
        init[k], how[k] = np.asarray(T, float), "start"
    notes = tuple(Note(FREE_GAUGE, None, g.message()) for g in sets if g.held is not None)
    pb = MultiProblem(ds, options, init, how, held, fixed, obs, notes)
    if not options.outliers or options.method == "linear":
        return fit_multi(pb)
    from rwhe.estimation.multi_outliers import with_multi_outlier_decision
    return with_multi_outlier_decision(pb, fit_multi, lambda d, o: solve_multi(d, options=o, start=start))
