"""The robot-error field's grid never below the given sigmas (rwhe.estimation.robot_field.GRID_SCALE,
GRID_BOARD): on a workspace whose one half scatters far less than the given sigmas and the other as much,
plus a smooth error field (what the public sets showed: kuka_1's halves chose 0.3x and 1x), each half's
field predicts the other half (the spatial split check along the axis the noise changes over) far more
honestly than with the grid that could go down to 0.03x, which let the quiet half declare the whole
workspace quiet."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from rwhe.checks.consistency import split_check
from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.batch import SolveOptions
from rwhe.geometry import inverse, se3_exp, se3_log


def _half_quiet(seed: int):
    """40 captures; those with tool x below the median get 0.1x the generated robot noise; then a field."""
    ds, tr = simulate("eye_in_hand", n_captures=40, seed=seed)
    x = tr.tool_poses[:, 0, 3]
    caps = []
    for c, T, quiet in zip(ds.captures, tr.tool_poses, x < np.median(x)):
        d = se3_log(inverse(T) @ c.tool_pose)
        caps.append(replace(c, tool_pose=T @ se3_exp((0.1 if quiet else 1.0) * d)))
    return with_error_field(ds.replace(captures=tuple(caps)), tr, np.random.default_rng(seed), scale=0.005,
                            tilt_deg=0.3)


def _x_split_nees(ds) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rep = split_check(ds, SolveOptions(robot_errors="auto"))
    t = next(t for t in rep.spatial if t.name == "base x")
    return t.chi2 / t.dof


def test_the_floor_makes_the_halves_predict_each_other_honestly(monkeypatch):
    import rwhe.estimation.robot_field as rf

    sets = [_half_quiet(seed) for seed in range(4)]
    floor = [_x_split_nees(ds) for ds in sets]
    monkeypatch.setattr(rf, "GRID_SCALE", (0.03, 0.1, 0.3, 1.0, 3.0, 10.0))
    monkeypatch.setattr(rf, "GRID_BOARD", (0.3, 1.0, 3.0))
    below = [_x_split_nees(ds) for ds in sets]
    # measured: floor 1.39, 1.29, 1.77, 0.92 (NEES/dof of the x split) against 3.45, 8.30, 3.58, 2.24
    assert np.mean(floor) < 0.6 * np.mean(below)
    assert max(floor) < 2.0 < min(below)
    assert np.mean(floor) == pytest.approx(1.34, abs=0.3)
