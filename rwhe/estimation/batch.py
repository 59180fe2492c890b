"""Batch calibration: :func:`solve`, one GTSAM factor graph per calibration.

The model (keys, chain, factors, graphs) is :mod:`rwhe.estimation.model`; the options
:mod:`rwhe.estimation.options`; the checks of the input and the observed board poses
:mod:`rwhe.estimation.observations`; one fit and its result :mod:`rwhe.estimation.fit`;
the optimiser and covariance :mod:`rwhe.estimation.optimize`; the noise estimate
:mod:`rwhe.estimation.noise`; the outlier test and decision
:mod:`rwhe.estimation.outliers`.  This module sets a problem up (validation, start,
outliers) and re-exports the names users import from it.

Methods (HALCON's names):

- ``linear``: closed form only (:mod:`rwhe.estimation.closed_form`).  Its covariance is that of
  the ``nonlinear`` model evaluated at the closed-form estimate.
- ``nonlinear``: pose-error refinement with the robot poses held at their
  readings.  Each capture's observed ``T_camera_board`` (PnP from corners, or
  a 3D sensor's pose) gets the covariance of that observation plus the robot
  reading's noise carried through the chain.
- ``stochastic``: the full graph: a prior per capture on ``T_base_tool_i`` from
  the reading with the robot noise model, and reprojection factors for every
  corner (or pose factors for board poses), optionally the intrinsics.

SCARA setups hold the unobservable translation (z of ``T_base_board``, resp.
``T_tool_board``, in its parent frame) at 0 with a component prior, and the
robot poses' tilts at their readings (the robot rotates about base z only);
they start from a 4-DOF closed form (:func:`rwhe.estimation.closed_form.scara_closed_form`).
Any of the 12 pose components can be held the same way (``fix``, HALCON's
ToEstimate).

The covariance is the inverse of the information of (X, Z) with the robot
poses eliminated (:mod:`rwhe.estimation.degeneracy`); where that information is singular
the result carries a diagnosis instead of a covariance.
"""

from __future__ import annotations

from dataclasses import replace

from rwhe.errors import DegenerateError, InputError
from rwhe.estimation.auto_kinematics import (
    auto_kinematics_applies,
    auto_with_kinematics,
    kinematics_from_tool_poses,
    kinematics_from_tool_poses_applies,
    kinematics_unused,
    with_kinematics_unused,
)
from rwhe.estimation.closed_form import Initial, initialise, motion_advice
from rwhe.estimation.field_check import lowered_bar_applies
from rwhe.estimation.fit import (
    ABSURD_REPROJECTION_PX,
    LINEAR_COVARIANCE_DIRECTIONS,
    chain_errors,
    check_fit,
    closed_form_covariance,
    fit,
    make_result,
    without_outlier_test,
)
from rwhe.estimation.model import (
    Fixed,
    Problem,
    capture_factors,
    capture_kernel,
    corner_chi2_limit,
    links_for,
    parse_fixed,
)
from rwhe.estimation.motion_pairs import solve_motion_pairs
from rwhe.estimation.observations import (
    MOTION_MISMATCH_DEG,
    check_motion,
    motion_mismatch,
    observed_board_poses,
    validate,
)
from rwhe.estimation.options import INIT_METHODS, METHODS, SolveOptions
from rwhe.estimation.outliers import (
    OUTLIER_MAX_FRACTION,
    OUTLIER_ROUNDS,
    flag_outliers,
    name_outliers,
    pose_delta,
    shared_with_neighbours,
    with_outlier_decision,
)
from rwhe.problem import Dataset
from rwhe.result import Result

#: The names users and tests import from here (the model lives in the modules named above).
__all__ = ["solve", "solve_as_given", "SolveOptions",
           "METHODS", "INIT_METHODS", "validate", "observed_board_poses", "check_motion",
           "motion_mismatch", "MOTION_MISMATCH_DEG", "Fixed", "parse_fixed", "Problem", "links_for",
           "capture_factors", "capture_kernel", "corner_chi2_limit", "chain_errors", "make_result", "check_fit",
           "fit", "closed_form_covariance", "ABSURD_REPROJECTION_PX", "LINEAR_COVARIANCE_DIRECTIONS",
           "flag_outliers", "name_outliers", "pose_delta", "shared_with_neighbours", "with_outlier_decision",
           "OUTLIER_MAX_FRACTION", "OUTLIER_ROUNDS", "solve_motion_pairs"]


def solve(dataset: Dataset, method: str | None = None, *, options: SolveOptions | None = None,
          **overrides) -> Result:
    """Calibrate ``dataset``; see the module docstring for the methods.

    ``solve(ds, "nonlinear")``, ``solve(ds, options=SolveOptions(...))`` or
    ``solve(ds, max_iterations=20)`` all work.  Raises InputError for data
    the method cannot use, DegenerateError where no estimate can be formed;
    a result whose unknowns are only partly determined has
    ``result.diagnosis.degenerate`` set; its covariance is still given where
    the information can be inverted (with the huge sigmas that say so) and is
    None where it cannot.
    """
    options = options or SolveOptions()
    if method is not None:
        overrides["method"] = method
    if overrides:
        options = replace(options, **overrides)
    if auto_kinematics_applies(dataset, options):
        return auto_with_kinematics(dataset, options, solve_as_given)
    if kinematics_from_tool_poses_applies(dataset, options):
        return kinematics_from_tool_poses(dataset, options, solve_as_given)
    result = solve_as_given(dataset, options)
    unused = kinematics_unused(dataset, options)
    return result if unused is None else with_kinematics_unused(result, *unused)


def solve_as_given(dataset: Dataset, options: SolveOptions) -> Result:
    """:func:`solve` for its options as they are: ``robot_errors="auto"`` does not choose the kinematics
    (the tool poses as read, or the kinematics where ``calibrate_kinematics`` asks)."""
    if getattr(dataset, "formulation", "fixed_target") == "motion_pairs":
        if options.calibrate_kinematics is not None:
            raise InputError("calibrate_kinematics needs the fixed-target formulation (a board seen by every "
                             "capture), not motion_pairs", file=dataset.source, field="calibrate_kinematics")
        if options.robot_errors == "correlated":                    # auto: the independent model there
            raise InputError("robot_errors='correlated' needs the fixed-target formulation (a board seen by every "
                             "capture), not motion_pairs", file=dataset.source, field="robot_errors")
        return solve_motion_pairs(dataset, options=options)          # AX=XB between capture pairs, X alone
    if dataset.camera is None and dataset.has_corners:
        from rwhe.vision.intrinsics import with_estimated_camera
        dataset = with_estimated_camera(dataset)
    if dataset.camera_estimated and options.method == "stochastic" and not dataset.setup.scara:
        # HALCON's stochastic method for articulated robots: calibrate the camera first, then refine all
        options = replace(options, refine_intrinsics=True)
    validate(dataset, options)
    kinematic = None
    if options.calibrate_kinematics is not None:     # joints through the kinematics (issue 15)
        from rwhe.estimation.kinematic import kinematic_model
        kinematic = kinematic_model(dataset, options)
    setup = dataset.setup
    fixed = parse_fixed(setup, options.fix)
    B = dataset.tool_poses
    A, A_cov = observed_board_poses(dataset, covariances=options.method != "stochastic")
    check_motion(dataset, B, A)
    advice = motion_advice(setup, B)
    start = dict(options.start)
    if setup.camera_name in start and setup.board_name in start:
        init = Initial(start[setup.camera_name], start[setup.board_name], "start", 0.0)
    else:
        try:
            init = initialise(setup, B, A, options.init, rotation_sigma=dataset.noise.robot_rotation_rad,
                              translation_sigma=dataset.noise.robot_translation_m)
        except DegenerateError as e:
            raise DegenerateError(f"{e}. {advice}" if advice else str(e)) from None
        except ValueError as e:                     # a closed form the setup cannot use (SCARA)
            raise InputError(str(e), field="init") from None
        X0 = start.get(setup.camera_name, init.X)
        Z0 = start.get(setup.board_name, init.Z)
        init = Initial(X0, Z0, init.method + ("+start" if start else ""), init.score)
    problem = Problem(dataset, options, fixed, init, A, A_cov, advice, kinematic)
    if not options.outliers or options.method == "linear":
        return check_fit(dataset, fit(problem))
    fits: dict = {}      # the plain fits the outlier test makes on the way (with_outlier_decision), reused
    return check_fit(dataset, with_outlier_decision(
        problem, lambda: fits[None] if None in fits and not lowered_bar_applies(fits[None], options)
        else fit(without_outlier_test(problem)), solve_as_given, fits))

