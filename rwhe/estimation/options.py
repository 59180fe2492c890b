"""How to solve: :class:`SolveOptions` (a plain dataclass; the CLI's solve options are its fields)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rwhe.errors import InputError
from rwhe.estimation.closed_form import METHODS as INIT_CLOSED_FORMS

METHODS = ("linear", "nonlinear", "stochastic")
INIT_METHODS = ("auto",) + INIT_CLOSED_FORMS + ("scara",)


ROBOT_ERRORS = ("independent", "correlated", "auto")      # rwhe.estimation.robot_field
KINEMATICS = (None, "offsets", "geometric")               # rwhe.estimation.kinematic


@dataclass(frozen=True)
class SolveOptions:
    """How to solve.

    ``max_iterations`` and ``min_error`` are HALCON's MaxIterations and
    MinError: Levenberg-Marquardt stops after that many iterations, or when
    the relative decrease of the error falls below ``min_error``.
    ``robust`` (None, "huber", "cauchy") puts a robust loss on each corner
    with threshold ``robust_threshold`` in sigmas.  ``estimate_noise``
    re-estimates the robot's rotation and translation sigmas, the pixel sigma
    and the board-pose sigmas from the residuals by variance-component
    estimation (HALCON's tool_rotation_deviation / tool_translation_deviation),
    up to ``noise_rounds`` re-solves, and reports them in
    ``Result.noise_estimated``; the covariance then uses the estimates.

    ``fix`` holds pose components (HALCON's ToEstimate): a mapping or pairs
    ``{"T_tool_camera.tz": 0.12, "board.rx": None}``; names are
    ``<unknown>.<component>`` with the unknown's frame name or ``camera`` /
    ``board``, components ``tx ty tz`` (the translation vector, parent frame,
    metres) and ``rx ry rz`` (rotation about the pose's own axes from its start
    rotation, radians).  None holds the start value.  ``start`` gives start
    poses by name (4x4, metres) in place of the closed form.

    ``outliers``: whole captures whose robot reading or board observation
    disagrees with the rest, named by one test for both modes
    (:func:`rwhe.estimation.outliers.name_outliers`: a fit with a robust loss on every robot prior, board
    pose and capture's corners, then every capture's standardised residuals
    against ``outlier_threshold`` sigmas).  ``"drop"`` (default) removes the
    named captures and solves again on the rest; ``"flag"`` only names them:
    the estimate and its covariance then still include them (the result's
    first warning says so); None skips the test.  More than 30 % of the
    captures named is not an outlier problem: none is dropped or flagged, and
    a warning says the noise model does not fit.  Where the robot's errors are
    systematic (the corrections of the passing readings correlate with their
    neighbours'), a reading that fails by its robot pose alone and lies within
    ``2 * outlier_threshold`` sigmas of the median correction of its four
    nearest passing readings is part of that error, not an outlier: it is
    kept and named in one warning (a gross error of a few sigma more than its
    neighbours' can then stay in; :func:`rwhe.estimation.outliers.shared_with_neighbours`).

    ``robot_errors``: "auto" (default) takes the field below only where the evidence
    favours it and a blocked check on the training captures does not find it predicting
    worse beyond them, and with joint readings and the nominal chain first calibrates the
    kinematics, kept where the data favour them over the nominal chain
    (:mod:`rwhe.estimation.auto_kinematics`; its result then predicts from joints, not tool
    poses); otherwise, and wherever only the independent model is available (methods other
    than stochastic, SCARA setups, several cameras, ``calibrate_kinematics`` given, the
    incremental session), it is "independent": each reading its own robot noise.
    "correlated" adds a smooth error field over the workspace and estimates its
    hyperparameters and the noise (:mod:`rwhe.estimation.robot_field`; refused by name
    where it is not available).  With the
    field, the field model's estimate is the noise estimate; where ``auto`` refuses a field
    the evidence strongly favours, ``estimate_noise`` leaves the noise as given (with a warning): the
    variance components would inflate the independent noise to cover the correlated error.  With
    ``estimate_noise``, ``auto`` takes the field on positive evidence where the independent model
    needs more noise than given, and estimates no noise where it needs none and a field is favoured
    besides below the strong bar (:func:`rwhe.estimation.field_check.auto_bar`, ``leans_correlated``).

    ``calibrate_kinematics``: None (default: every capture's tool pose is its reading);
    "offsets" or "geometric" calibrate the robot's kinematics from the captures' joint
    readings in the same graph (:mod:`rwhe.estimation.kinematic`): the joint offsets only,
    or all seven local-POE error parameters of every joint; the parameters the data cannot
    separate from X, Z or each other are held at nominal and named.  ``kinematic_tolerance``: the
    free parameters' prior sigmas about nominal, ``(origin rotation rad, origin translation m, joint
    offset rad)`` or the text ``"1mm,0.1deg"`` / ``"1mm,0.1deg,1deg"`` (the offsets' third; without it
    the rotation's); None: :data:`rwhe.estimation.kinematic.TOLERANCE`.
    """

    method: str = "stochastic"
    init: str = "auto"
    max_iterations: int = 100
    min_error: float = 1e-10
    refine_intrinsics: bool = False
    robust: str | None = None
    robust_threshold: float = 3.0
    covariance: bool = True
    estimate_noise: bool = False
    noise_rounds: int = 6
    fix: tuple = ()
    start: tuple = ()
    outliers: str | None = "drop"
    outlier_threshold: float = 6.0
    robot_errors: str = "auto"
    calibrate_kinematics: str | None = None
    kinematic_tolerance: tuple | str | None = None

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}",
                             field="method")
        if self.max_iterations < 1:
            raise InputError("max_iterations must be at least 1", field="max_iterations")
        if not self.min_error >= 0:
            raise InputError("min_error must be >= 0", field="min_error")
        if self.robust not in (None, "huber", "cauchy"):
            raise InputError(f"unknown robust loss {self.robust!r}; expected huber or cauchy", field="robust")
        if self.init not in INIT_METHODS:
            raise InputError(f"unknown initialisation method {self.init!r}; expected one of "
                             f"{', '.join(INIT_METHODS)}", field="init")
        if self.robot_errors not in ROBOT_ERRORS:
            raise InputError(f"unknown robot error model {self.robot_errors!r}; expected one of "
                             f"{', '.join(ROBOT_ERRORS)}", field="robot_errors")
        if self.calibrate_kinematics not in KINEMATICS:
            raise InputError(f"unknown kinematic calibration {self.calibrate_kinematics!r}; expected offsets or "
                             "geometric", field="calibrate_kinematics")
        if self.kinematic_tolerance is not None:
            if self.calibrate_kinematics is None:
                raise InputError("kinematic_tolerance is the prior of calibrate_kinematics: give that too",
                                 field="kinematic_tolerance")
            object.__setattr__(self, "kinematic_tolerance", _kinematic_tolerance(self.kinematic_tolerance))
        if self.outliers not in (None, "flag", "drop"):
            raise InputError(f"unknown outlier mode {self.outliers!r}; expected flag or drop", field="outliers")
        fix = self.fix.items() if isinstance(self.fix, dict) else self.fix
        pairs = []
        for item in fix:
            name, value = (item, None) if isinstance(item, str) else item
            pairs.append((str(name), None if value is None else float(value)))
        object.__setattr__(self, "fix", tuple(pairs))
        start = self.start.items() if isinstance(self.start, dict) else self.start
        object.__setattr__(self, "start", tuple((str(k), np.asarray(v, float)) for k, v in start))


def _kinematic_tolerance(value) -> tuple[float, float, float]:
    """``SolveOptions.kinematic_tolerance`` as (rotation rad, translation m, offset rad), all > 0."""
    from rwhe.estimation.kinematic import parse_tolerance
    from rwhe.units import UnitError

    try:
        t = parse_tolerance(value) if isinstance(value, str) else tuple(float(v) for v in value)
    except (UnitError, TypeError, ValueError) as e:
        raise InputError(str(e), field="kinematic_tolerance") from None
    if len(t) == 2:
        t = (t[0], t[1], t[0])
    if len(t) != 3 or not all(v > 0 and np.isfinite(v) for v in t):
        raise InputError(f"kinematic_tolerance must be (rotation rad, translation m[, offset rad]), each > 0, got "
                         f"{value!r}", field="kinematic_tolerance")
    return t
