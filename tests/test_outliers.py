"""Outlier captures: gross robot errors in 10 % of the captures are named, dropped, and the rest solved.
Quick version of bench/outliers.py (50 trials there)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rwhe import Noise, solve
from rwhe.datasets.synthetic import simulate
from rwhe.poses import se3_log
from rwhe.setups import invert

NOISE = Noise(robot_rotation_rad=math.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drop_finds_exactly_the_injected_outliers(setup, seed):
    ds, truth = simulate(setup, n_captures=20, seed=seed, noise=NOISE, outlier_fraction=0.1)
    injected = {ds.captures[i].name for i in truth.outliers}
    flagged = solve(ds)                                   # default: flag, the estimate keeps them
    assert {n for n, _ in flagged.outliers} == injected
    assert all("robot pose inconsistent" in why for _, why in flagged.outliers)
    assert all(c.outlier == (c.name in injected) for c in flagged.captures)
    dropped = solve(ds, outliers="drop")
    assert {n for n, _ in dropped.outliers} == injected
    assert all(why.startswith("dropped: ") for _, why in dropped.outliers)
    assert len(dropped.captures) == len(ds) - len(injected)
    e = se3_log(invert(truth.X) @ dropped.X)
    assert np.degrees(np.linalg.norm(e[:3])) < 0.1 and np.linalg.norm(e[3:]) < 1e-3


def test_clean_data_flags_nothing():
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=5, noise=NOISE)
    assert solve(ds).outliers == ()


@pytest.mark.parametrize("mode", ["flag", "drop"])
def test_a_noise_model_five_times_too_tight_is_not_an_outlier_problem(mode):
    """Robot errors 0.25 deg / 1 mm under a 0.05 deg / 0.2 mm prior: most captures exceed 6 sigma.
    Flagging (or dropping) most of the data would be wrong: one warning names the noise model
    instead, no capture is marked, and with the noise estimated the warning goes away."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3, noise=true)
    ds = ds.replace(noise=NOISE)
    r = solve(ds, outliers=mode)
    assert r.outliers == () and not any(c.outlier for c in r.captures) and len(r.captures) == 20
    w = [w for w in r.warnings if "disagree with the noise model" in w]
    assert len(w) == 1 and w[0].split(" of ")[1].startswith("20 captures disagree with the noise model by more "
                                                               "than 6 sigma: too many to be outliers")
    assert int(w[0].split(" of ")[0]) > 6
    assert "--estimate-noise" in w[0]
    assert not any(w.startswith("capture ") for w in r.warnings)
    est = solve(ds, outliers=mode, estimate_noise=True)
    assert not any("disagree with the noise model" in w for w in est.warnings)
    assert est.outliers == ()


def test_outliers_found_with_the_noise_estimated_from_a_prior_too_tight():
    """The injected outliers are named (flag) and dropped (drop) when the prior is 5x too tight
    and the noise is estimated: the robust fit judges by the estimated noise, not the prior."""
    true = Noise(robot_rotation_rad=math.radians(0.25), robot_translation_m=0.001, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", n_captures=20, seed=1, noise=true, outlier_fraction=0.1)
    ds = ds.replace(noise=NOISE)
    injected = {ds.captures[i].name for i in truth.outliers}
    flagged = solve(ds, estimate_noise=True)
    assert {n for n, _ in flagged.outliers} == injected
    dropped = solve(ds, outliers="drop", estimate_noise=True)
    assert {n for n, _ in dropped.outliers} == injected
    assert len(dropped.captures) == 18
