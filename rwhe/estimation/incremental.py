"""An incremental calibration of a whole dataset: the captures replayed through a live
session one by one (``rwhe calibrate --incremental``), with the batch solve's outlier test
first (:func:`replay`; :func:`rwhe.estimation.session.calibrate_incremental` calls it)."""

from __future__ import annotations

from dataclasses import replace

from rwhe.errors import InputError
from rwhe.estimation.observations import validate
from rwhe.estimation.options import SolveOptions
from rwhe.estimation.outliers import NOISE_MODEL_TOO_TIGHT, OUTLIER_DROPPED, SYSTEMATIC_KEPT
from rwhe.estimation.session_types import SessionOptions, worst_sigmas
from rwhe.problem import Dataset
from rwhe.result import Note, options_to_dict


def replay(session_class, dataset: Dataset, options=None, *, rrd: str | None = None, spawn: bool = False,
           stop_at=None, on_status=None):
    """Replay ``dataset`` through a session (``session_class``:
    :class:`rwhe.estimation.session.Session`) capture by capture and return ``finish()``'s
    :class:`rwhe.Result` (``rwhe calibrate --incremental``).

    ``options``: a :class:`rwhe.estimation.batch.SolveOptions` (its init, robust, fix,
    max_iterations, min_error and outliers are used; only the stochastic
    model is incremental) or a :class:`SessionOptions`.  With
    ``outliers="drop"`` the batch solve's robust test names the outlier
    captures first and the replay leaves them out (the result lists them as
    dropped, as the batch solve does).  ``on_status(status)`` is called after
    each capture.  With ``stop_at``, ``result.extra["incremental"]`` says at
    which capture the target was first met (``stop_at_met_at_capture``,
    1-based; None: not met) and the worst sigmas at the end.  Images must be
    detected already (corners or board poses), as :func:`rwhe.solve` needs.
    """
    from rwhe.estimation.batch import solve_as_given

    dropped: tuple = ()
    decided: tuple = ()
    so = None
    if options is None or isinstance(options, SolveOptions):
        so = options or SolveOptions()
        validate(dataset, so)
        if so.method != "stochastic" or so.refine_intrinsics or so.estimate_noise or so.start:
            raise InputError("--incremental solves the stochastic model with fixed intrinsics and noise: "
                             "method, refine_intrinsics, estimate_noise and start are not available",
                             file=dataset.source, field="incremental")
        if so.robot_errors == "correlated":
            raise InputError("--incremental solves the independent robot model (iSAM2 adds each capture's own "
                             "factors; the error field couples every capture): robot_errors 'correlated' is not "
                             "available; solve in one batch (without --incremental)", file=dataset.source,
                             field="robot_errors")
        asked = so
        so = replace(so, robot_errors="independent")   # auto: the session's model, in its outlier pass too
        if so.calibrate_kinematics is not None:
            raise InputError("--incremental does not calibrate the kinematics: which error parameters are free "
                             "is decided from every capture's joint readings together (the identifiability "
                             "diagnosis), before the first update of an incremental solve has them; solve in "
                             "one batch (without --incremental)", file=dataset.source, field="calibrate_kinematics")
        if so.outliers == "drop":
            batch = solve_as_given(dataset, so)        # the session's model: the tool poses as read
            dropped = tuple(o for o in batch.outliers if o.dropped)
            # what the outlier test says of the whole set (too many failing, or a systematic error kept)
            decided = tuple(w for w in batch.notes if w.code in (NOISE_MODEL_TOO_TIGHT, SYSTEMATIC_KEPT))
            names = {n for n, _ in dropped}
            if names:
                dataset = dataset.replace(captures=tuple(c for c in dataset.captures if c.name not in names))
        # drop: the batch test above has dropped them already (it repeats until it names no more)
        sopts = SessionOptions(init=so.init, robust=so.robust, robust_threshold=so.robust_threshold, fix=so.fix,
                               max_iterations=so.max_iterations, min_error=so.min_error,
                               outliers=None if so.outliers == "drop" else so.outliers)
    else:
        sopts = options
    sopts = replace(sopts, rrd=rrd or sopts.rrd, spawn=spawn or sopts.spawn,
                    stop_at=stop_at if stop_at is not None else sopts.stop_at)
    session = session_class.from_dataset_header(dataset, options=sopts)
    met_at = None
    try:
        for k, c in enumerate(dataset.captures, 1):
            st = session.add_capture(c.tool_pose, corners=c.corners,
                                     board_pose=c.board_pose if c.corners is None else None, name=c.name)
            if st.done and met_at is None:
                met_at = k
            if on_status is not None:
                on_status(st)
        result = session.finish()
    except BaseException:      # Ctrl-C or an error: no partial recording under the name
        session.abort_recording()
        raise
    inc = dict(result.extra.get("incremental", {}))
    if sopts.stop_at is not None:
        inc["stop_at"] = {"translation_m": sopts.stop_at[0], "rotation_rad": sopts.stop_at[1],
                          "met_at_capture": met_at}
        if result.covariance is not None:
            t, r = worst_sigmas(result.covariance)
            inc["stop_at"].update(worst_translation_sigma_m=t, worst_rotation_sigma_rad=r)
    if dropped:
        inc["dropped"] = [n for n, _ in dropped]
        result = replace(result, outliers=dropped + result.outliers,
                         warnings=tuple(Note(OUTLIER_DROPPED, n, f"capture {n} {why}") for n, why in dropped)
                         + result.warnings)
    if decided:
        result = replace(result, warnings=decided + result.warnings)
    if so is not None:              # the options the user gave, not the replay's (outliers off after a drop)
        result = replace(result, options=options_to_dict(asked))
    return replace(result, extra={**result.extra, "incremental": inc})
