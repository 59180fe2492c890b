"""What a live session is told and tells: :class:`SessionOptions`, the :class:`Status` after
each capture, a ranked :class:`Suggestion` of the next best pose, and the worst-direction
sigmas that ``stop_at`` compares (:mod:`rwhe.estimation.session` re-exports them)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from rwhe.errors import InputError
from rwhe.estimation.options import SolveOptions
from rwhe.setups import Setup


def parse_stop_at(text: "str | tuple[float, float] | None") -> tuple[float, float] | None:
    """``"0.2mm,0.05deg"`` -> (translation m, rotation rad); either order; the units of
    :mod:`rwhe.units` (m, mm, um; deg, rad, mrad).  A tuple passes through as (m, rad)."""
    if text is None:
        return None
    if not isinstance(text, str):
        t, r = (float(v) for v in text)
        return t, r
    from rwhe.units import UnitError
    from rwhe.units import parse_stop_at as parse
    try:
        return parse(text)
    except UnitError as e:
        raise InputError(str(e), field="stop_at") from None


@dataclass(frozen=True)
class SessionOptions:
    """How a session solves.

    ``init``, ``robust``, ``robust_threshold``, ``fix``, ``max_iterations``,
    ``min_error`` and ``outliers`` (applied by :meth:`Session.finish`) mean
    what they mean in :class:`rwhe.estimation.batch.SolveOptions`
    (``max_iterations`` / ``min_error`` for the start-up and final
    Levenberg-Marquardt runs).  ``stop_at``: "0.2mm,0.05deg" or (m, rad):
    the calibration is good enough (``Status.done``) when the largest
    translation sigma and the largest rotation sigma of both unknowns (along
    their worst direction) are at most these.  ``relinearize_threshold``
    (rad / m) and ``relinearize_skip`` are ISAM2's.  ``min_corners``: fewer
    detected (or, for :meth:`Session.suggest`, predicted visible) corners
    than this and a capture is not used.  ``rrd`` writes a Rerun recording of
    the session to that path (it is written to a temporary file beside it and
    appears under its name at :meth:`Session.finish`, so an interrupted session
    never leaves a truncated recording); ``spawn`` opens a viewer and streams to it.
    """

    init: str = "auto"
    robust: str | None = None
    robust_threshold: float = 3.0
    fix: tuple = ()
    max_iterations: int = 100
    min_error: float = 1e-10
    stop_at: tuple[float, float] | None = None
    relinearize_threshold: float = 1e-3
    relinearize_skip: int = 1
    min_corners: int = 6
    rrd: str | None = None
    spawn: bool = False
    outliers: str | None = "drop"

    def __post_init__(self):
        # one validation of the shared fields: SolveOptions' own
        so = SolveOptions(init=self.init, robust=self.robust, robust_threshold=self.robust_threshold, fix=self.fix,
                          max_iterations=self.max_iterations, min_error=self.min_error, outliers=self.outliers)
        object.__setattr__(self, "fix", so.fix)
        object.__setattr__(self, "stop_at", parse_stop_at(self.stop_at))
        if self.min_corners < 4:
            raise InputError("min_corners must be at least 4", field="min_corners")
        if self.rrd is not None:
            object.__setattr__(self, "rrd", os.fspath(self.rrd))

    def solve_options(self):
        return SolveOptions(method="stochastic", robot_errors="independent", init=self.init, robust=self.robust,
                            robust_threshold=self.robust_threshold, fix=self.fix,
                            max_iterations=self.max_iterations, min_error=self.min_error, outliers=self.outliers)


@dataclass(frozen=True, eq=False)
class Status:
    """The session after one :meth:`Session.add_capture`.

    ``accepted``: whether that capture was added (False: its image gave no
    detection or PnP failed; ``message`` says why, and nothing was added).
    ``X``, ``Z``: current estimate of the camera's and the board's pose (4x4,
    metres; None until ``determined``); ``covariance``: their joint 12x12
    marginal ([rx ry rz (rad) tx ty tz (m)] per pose, X first); ``determined``:
    the captures determine all 12 components; ``missing``: what motion is
    missing, in words ("" when nothing is); ``undetermined``: the component
    names the data leaves undetermined.  ``reprojection_rms_px`` is over all
    used corners, ``capture_rms_px`` that of this capture.  ``done``: the
    ``stop_at`` target is met.
    """

    n_captures: int
    accepted: bool
    determined: bool
    missing: str
    setup: Setup
    X: np.ndarray | None = None
    Z: np.ndarray | None = None
    covariance: np.ndarray | None = None
    reprojection_rms_px: float | None = None
    capture_rms_px: float | None = None
    undetermined: tuple[str, ...] = ()
    done: bool = False
    message: str = ""
    name: str = ""

    @property
    def sigmas(self) -> dict[str, np.ndarray]:
        """Standard deviation per unknown, [rx, ry, rz (rad), tx, ty, tz (m)] (own frame)."""
        if self.covariance is None:
            return {}
        s = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        return {self.setup.camera_name: s[:6], self.setup.board_name: s[6:]}

    @property
    def worst_sigmas(self) -> tuple[float, float] | None:
        """(translation m, rotation rad): the largest sigma of both unknowns along
        any direction (square root of the largest eigenvalue of each 3x3 block)."""
        return None if self.covariance is None else worst_sigmas(self.covariance)


@dataclass(frozen=True, eq=False)
class Suggestion:
    """One ranked candidate of :meth:`Session.suggest`.

    ``index`` into the candidates; ``T_base_tool`` (4x4, metres);
    ``logdet``: log-determinant of the predicted 12x12 covariance after this
    capture; ``gain``: its decrease from now (nats); ``worst_sigmas``:
    predicted (translation m, rotation rad) as :attr:`Status.worst_sigmas`;
    ``n_visible``: corners predicted in the image.
    """

    index: int
    T_base_tool: np.ndarray
    logdet: float
    gain: float
    worst_sigmas: tuple[float, float]
    n_visible: int


def worst_sigmas(cov: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation rad) worst-direction sigmas of a 12x12 (X, Z) covariance."""
    t = r = 0.0
    for o in (0, 6):
        r = max(r, float(np.linalg.eigvalsh(cov[o:o + 3, o:o + 3])[-1]))
        t = max(t, float(np.linalg.eigvalsh(cov[o + 3:o + 6, o + 3:o + 6])[-1]))
    return math.sqrt(max(t, 0.0)), math.sqrt(max(r, 0.0))
