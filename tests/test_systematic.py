"""The systematic-error warning (rwhe.estimation.degeneracy.systematic_robot_errors).

The independent robot model takes each robot reading's error as independent. Real
robots err systematically (kinematics): neighbouring poses then get similar
corrections, and the reported covariance understates the uncertainty. The
warning must stay silent on independent errors and speak on a smooth error
field; Tabb's dataset is the real case (docs/benchmarks.md).  The default
(``robot_errors="auto"``) models such a field where the evidence finds it: the
independent model is then not used and there is nothing to warn of.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.batch import solve
from rwhe.estimation.degeneracy import neighbour_correlation, systematic_robot_errors
from support.shared_data import SHARED_DATASETS, SKIP_REASON

SYSTEMATIC = "the errors look systematic"


def _corrections(ds, r):
    return ds.tool_poses, np.stack([c.T_base_tool_corrected for c in r.captures])


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_independent_robot_errors_do_not_warn(setup, seed):
    ds, _ = simulate(setup, n_captures=40, seed=seed)
    r = solve(ds)
    rho = neighbour_correlation(*_corrections(ds, r), ds.noise.robot_sigmas())
    assert abs(rho[6]) < 0.3, rho
    assert not any(SYSTEMATIC in w for w in r.warnings), r.warnings


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_smooth_robot_error_field_warns(seed):
    """Positions stretched by 0.5 % and tilts up to 0.1 deg across the workspace (eye-in-hand:
    detected in 10 of 10 seeds; eye-to-hand 8 of 10, bench/systematic.py)."""
    ds, truth = simulate("eye_in_hand", n_captures=40, seed=seed)
    bad = with_error_field(ds, truth, np.random.default_rng(seed))
    r = solve(bad, robot_errors="independent")
    rho = neighbour_correlation(*_corrections(bad, r), bad.noise.robot_sigmas())
    assert rho[6] > 0.4, rho
    w = [w for w in r.warnings if SYSTEMATIC in w]
    assert len(w) == 1
    assert "understates the uncertainty" in w[0]
    shown = float(re.search(r"correlate \((-?[0-9.]+); wx wy wz", w[0]).group(1))
    assert shown > 0.4          # over the captures not flagged as outliers, so it may differ from rho[6]
    assert SYSTEMATIC in "\n".join(r.to_dict()["warnings"])
    default = solve(bad)                                  # auto: the field modelled, no warning
    assert default.extra["robot_errors"]["model"] == "correlated"
    assert not any(SYSTEMATIC in w for w in default.warnings)


def test_too_few_captures_say_nothing():
    ds, truth = simulate("eye_in_hand", n_captures=11, seed=5)
    bad = with_error_field(ds, truth, np.random.default_rng(5))
    r = solve(bad)
    assert systematic_robot_errors(*_corrections(bad, r), bad.noise.robot_sigmas()) == ""


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
def test_tabb_is_flagged():
    from rwhe.datasets import public
    folder = SHARED_DATASETS / "tabb_ds1"
    ds = public.load_tabb(folder, source="poses")
    r = solve(ds, robot_errors="independent")
    w = [w for w in r.warnings if SYSTEMATIC in w]
    assert len(w) == 1, r.warnings


def test_the_advice_under_auto_points_past_it():
    """Where auto kept the independent model, its warning does not advise auto again: the record says why, and
    joint readings with the kinematics are what would model the arm's own error."""
    ds, truth = simulate("eye_in_hand", n_captures=40, seed=0)
    bad = with_error_field(ds, truth, np.random.default_rng(0))
    r = solve(bad, robot_errors="independent")
    args = (*_corrections(bad, r), bad.noise.robot_sigmas())
    plain, under_auto = systematic_robot_errors(*args), systematic_robot_errors(*args, auto=True)
    assert plain.endswith("; --split-check measures it (docs/design.md); --robot-errors auto models it "
                          "(docs/robot-errors.md)")
    assert under_auto == plain.replace(
        "--robot-errors auto models it (docs/robot-errors.md)",
        "auto kept the independent model (the robot errors line says why, docs/robot-errors.md); joint readings "
        "with the robot's kinematics let it calibrate the arm itself (docs/kinematic-calibration.md)")
