"""``estimate_noise`` under ``auto`` where the evidence favours a correlated robot error
(rwhe.estimation.field_check.auto_bar, leans_correlated; docs/robot-errors.md).

With the noise estimated, variance-component estimation under the independent model inflates the
robot noise to cover a correlated error, and each capture's correction absorbs what X and Z must
explain. So ``auto`` takes the field on positive evidence (log Bayes factor above
``POSITIVE_LOG_BF``) where the independent model fits only with noise above the given sigmas, and
where the evidence favours a field it does not take, no variance component is estimated. On
independent-noise data with the given sigmas right, ``auto`` keeps the independent model as without
``estimate_noise``; with them 5x too small (the independent model inflated, the bar lowered) too,
and the variance components then estimate the noise (tests/test_halcon_features.py).
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from rwhe.datasets import public
from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.batch import solve
from rwhe.estimation.field_check import POSITIVE_LOG_BF, auto_bar, strong_bar
from rwhe.estimation.folds import make_folds
from rwhe.estimation.robot_field import AUTO_LOG_BF
from support.shared_data import dataset_path, needs

LEANING = "robot errors: the noise is not re-estimated: the evidence needs no more independent noise"


def _training(ds, fold: int):
    """The training captures of random 5-fold ``fold`` (seed 0), as bench/robot_errors.py folds them."""
    held = set(make_folds(ds.tool_poses, 5, "random", 0)[fold].tolist())
    return ds.replace(captures=tuple(c for i, c in enumerate(ds.captures) if i not in held))


def _solve(ds, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return solve(ds, **kw)


def _log_bf(result) -> float:
    rec = result.extra["robot_errors"]
    return rec["log_evidence_field"] - rec["log_evidence_independent"]


def test_the_bar_is_lowered_only_with_the_noise_estimated_and_the_independent_noise_inflated():
    assert auto_bar(False, AUTO_LOG_BF, 4.5) == AUTO_LOG_BF
    assert auto_bar(True, AUTO_LOG_BF, 1.0) == AUTO_LOG_BF
    assert auto_bar(True, AUTO_LOG_BF, 1.5) == POSITIVE_LOG_BF < AUTO_LOG_BF


def _weak_field(seed: int):
    """20 captures with a weak smooth robot error (with_error_field 0.08 %, 0.02 deg) whose robot priors are
    half the generator's noise."""
    ds, truth = simulate(seed=seed, n_captures=20)
    ds = with_error_field(ds, truth, np.random.default_rng(seed), scale=0.0008, tilt_deg=0.02)
    n = ds.noise
    return ds.replace(noise=replace(n, robot_rotation_rad=n.robot_rotation_rad / 2,
                                    robot_translation_m=n.robot_translation_m / 2))


def test_the_outlier_test_chooses_by_the_strong_bar():
    with strong_bar():
        assert auto_bar(True, AUTO_LOG_BF, 4.5) == AUTO_LOG_BF
    assert auto_bar(True, AUTO_LOG_BF, 4.5) == POSITIVE_LOG_BF


def test_estimate_noise_takes_a_weak_field_where_the_independent_model_would_inflate_its_noise():
    """Seed 3: the independent model fits at 3x the given sigmas, the field's log Bayes factor is 1.2 (on all 20
    captures, none an outlier). Without the noise estimated auto keeps the given sigmas' independent model; with
    it, the field, and the record and the report say which bar it cleared."""
    from rwhe.cli.report import _robot_errors_line

    ds = _weak_field(3)
    plain = _solve(ds, outliers=None)
    rec = plain.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["independent_scale"] == 3.0 and "field_bar" not in rec
    assert POSITIVE_LOG_BF < _log_bf(plain) < AUTO_LOG_BF
    assert _solve(ds).extra["robot_errors"]["model"] == "independent"
    est = _solve(ds, estimate_noise=True)
    assert est.outliers == () and est.extra["robot_errors"]["model"] == "correlated"
    assert est.extra["robot_errors"]["field_bar"] == POSITIVE_LOG_BF
    assert "(auto takes the field above +1 here: --estimate-noise, and independent noise would have to grow)" \
        in _robot_errors_line(est.extra["robot_errors"])


def test_a_field_the_check_refuses_on_positive_evidence_leaves_the_noise_estimated():
    """Seed 32: log Bayes factor 1.3 over independent noise 3x the given sigmas, but the blocked check finds the
    field predicting worse beyond the training poses (t +1.9): the independent model is kept and, unlike a field
    refused on strong evidence, its variance components are estimated; the record keeps the check apart
    (``predictive_check_positive``), so the outlier test does not read it as correlated errors found."""
    from rwhe.estimation.outliers import correlated_errors_found

    est = _solve(_weak_field(32), estimate_noise=True)
    rec = est.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["field_bar"] == POSITIVE_LOG_BF
    assert rec["predictive_check_positive"]["t"] > 1.0 and "predictive_check" not in rec
    assert est.noise_estimated["rounds"] > 0 and not correlated_errors_found(est)
    assert [w for w in est.warnings if w.startswith("robot errors: the evidence favours a correlated robot error "
                                                    "(log Bayes factor 1.3, above the 1 at which auto takes")]


def test_above_the_strong_bar_with_too_few_captures_for_the_check_the_noise_is_estimated():
    """7 captures (too few for the blocked check), a strong field (log BF 3.5) and robot priors 3x the noise:
    auto keeps the independent model (a warning says the check cannot be made) and the variance components
    estimate the noise as before: the no-estimate rule is for evidence below the strong bar only."""
    ds, truth = simulate(seed=5, n_captures=7)
    ds = with_error_field(ds, truth, np.random.default_rng(5), scale=0.004, tilt_deg=0.1)
    n = ds.noise
    ds = ds.replace(noise=replace(n, robot_rotation_rad=3 * n.robot_rotation_rad,
                                  robot_translation_m=3 * n.robot_translation_m))
    est = _solve(ds, outliers=None, estimate_noise=True)
    assert est.extra["robot_errors"]["model"] == "independent" and _log_bf(est) > AUTO_LOG_BF
    assert est.noise_estimated["rounds"] > 0
    assert not any(w.startswith(LEANING) for w in est.warnings)
    assert any("the blocked check that must confirm it cannot be made" in w for w in est.warnings)


def test_a_field_taken_on_positive_evidence_leaves_the_outlier_test_as_it_was():
    """No capture is an outlier (seed 24; the field's log Bayes factor 1.9 over independent noise 2x the
    given sigmas). Had the outlier test's own fits taken the field on that evidence, it would judge the
    captures by the given sigmas, half the noise: it dropped 4 of the 20 at 6-8 sigma. It chooses by the
    strong bar (field_check.strong_bar), names none, and the model is then chosen on all 20: the field."""
    est = _solve(_weak_field(24), estimate_noise=True)
    assert est.outliers == () and est.extra["robot_errors"]["model"] == "correlated"


def test_the_bar_recorded_is_the_one_that_decided():
    """7 captures (too few for the blocked check), log BF 1.2 over independent noise above the given sigmas: the
    field clears the lowered bar but no check can confirm it, so the strong bar decides and the record says 3
    (no ``field_bar``), as the report then does; ``robot_errors="correlated"`` records no bar either."""
    from rwhe.cli.report import _robot_errors_line

    ds, truth = simulate(seed=1, n_captures=7)
    ds = with_error_field(ds, truth, np.random.default_rng(1), scale=0.002, tilt_deg=0.05)
    n = ds.noise
    ds = ds.replace(noise=replace(n, robot_rotation_rad=n.robot_rotation_rad / 2,
                                  robot_translation_m=n.robot_translation_m / 2))
    est = _solve(ds, outliers=None, estimate_noise=True)
    rec = est.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["independent_scale"] > 1.0
    assert POSITIVE_LOG_BF < _log_bf(est) < AUTO_LOG_BF
    assert "field_bar" not in rec and "predictive_check_positive" not in rec
    assert "(auto takes the field above +3)" in _robot_errors_line(rec)
    forced = _solve(ds, outliers=None, estimate_noise=True, robot_errors="correlated")
    assert forced.extra["robot_errors"]["model"] == "correlated" and "field_bar" not in forced.extra["robot_errors"]


@pytest.mark.slow
@needs("koide3_st_handeye_graph_pr8")
def test_estimate_noise_takes_the_field_where_the_independent_model_would_inflate_its_noise():
    """Koide's calib_a, random fold 1's 17 training captures: the independent model fits only at 4.5x the
    given sigmas and the field's log Bayes factor is 2.1, positive but below auto's 3. Without the noise
    estimated auto keeps the given sigmas' independent model; with it, the field (before: the robot noise
    inflated 4.3x by the variance components, the held-out captures predicted 9.59 px against 9.46; with the
    field 7.29 px). Slow: the 22 images are detected (14 s)."""
    ds = _training(public.load_koide(dataset_path("koide3_st_handeye_graph_pr8"), session="calib_a"), 1)
    plain = _solve(ds)
    rec = plain.extra["robot_errors"]
    assert rec["model"] == "independent" and rec["independent_scale"] > 1.0
    assert POSITIVE_LOG_BF < _log_bf(plain) < AUTO_LOG_BF
    est = _solve(ds, estimate_noise=True)
    assert est.extra["robot_errors"]["model"] == "correlated"
    assert not any(w.startswith(LEANING) for w in est.warnings)


@needs("ethz_robot_arm_real")
def test_estimate_noise_estimates_nothing_where_the_evidence_favours_a_field_it_does_not_take():
    """ethz, random fold 4's 48 training captures: the given sigmas fit the independent model (its best
    scale 1) and the field's log Bayes factor is 2.1: auto keeps the independent model. The variance
    components had taken the robot's rotation sigma from 0.1 to 0.0125 deg (still falling when the rounds
    ran out) and the held-out captures were predicted worse (3.45 mm against 3.42); now nothing is
    re-estimated, the result is the one without estimate_noise, and a warning says why."""
    ds = _training(public.load_ethz(dataset_path("ethz_robot_arm_real")), 4)
    plain = _solve(ds)
    assert plain.extra["robot_errors"]["model"] == "independent"
    assert plain.extra["robot_errors"]["independent_scale"] == 1.0
    assert POSITIVE_LOG_BF < _log_bf(plain) < AUTO_LOG_BF
    est = _solve(ds, estimate_noise=True)
    assert est.extra["robot_errors"]["model"] == "independent"
    assert [w for w in est.warnings if w.startswith(LEANING)]
    assert est.noise_estimated["rounds"] == 0
    assert est.noise_estimated["robot_rotation_deg"] == pytest.approx(0.1)
    np.testing.assert_allclose(est.X, plain.X, atol=1e-9)
    np.testing.assert_allclose(est.Z, plain.Z, atol=1e-9)


@pytest.mark.parametrize("seed", [105, 118])
def test_independent_noise_with_the_field_favoured_by_chance_keeps_the_independent_model(seed):
    """simulate(seed): independent robot noise at the given sigmas, the field's log Bayes factor 1.2-2.5 by
    chance (6 of 40 such trials above 1, docs/benchmarks.md): auto keeps the independent model with the noise
    estimated too (the given sigmas fit it, so the bar stays auto's), and re-estimates nothing."""
    ds = simulate(seed=seed)[0]
    plain = _solve(ds)
    assert plain.extra["robot_errors"]["independent_scale"] == 1.0
    assert POSITIVE_LOG_BF < _log_bf(plain) < AUTO_LOG_BF
    est = _solve(ds, estimate_noise=True)
    assert est.extra["robot_errors"]["model"] == "independent"
    assert est.noise_estimated["rounds"] == 0
    np.testing.assert_allclose(est.X, plain.X, atol=1e-9)
