"""The several-camera outlier test has the single-camera one's two refinements (issue 18): robot
readings that fail as their neighbours' do are a systematic error, kept and named; with the noise
estimated, the captures are judged by the noise of the data without their suspects.  A one-camera
rig must give the single-camera answer for both (the same model)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rwhe import Noise, solve
from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation.multi import solve_multi
from rwhe.estimation.options import SolveOptions
from rwhe.geometry import inverse, se3_exp, se3_log
from rwhe.rig import MultiCapture, MultiDataset, Observation, RigBoard, RigCamera


def rig_of(ds) -> MultiDataset:
    """A single-camera eye-in-hand dataset as a one-camera rig (camera cam on the tool, board b on the base)."""
    caps = tuple(MultiCapture(c.tool_pose, (Observation("cam", "b", corners=c.corners),), c.name) for c in ds.captures)
    return MultiDataset(cameras=(RigCamera("cam", "tool", ds.camera),), boards=(RigBoard("b", "base", ds.board),),
                        captures=caps, noise=ds.noise, source=ds.source)


def same(single, multi, tol=1e-6):
    for a, b in ((single.X, multi.poses["T_tool_cam"]), (single.Z, multi.poses["T_base_b"])):
        assert np.abs(se3_log(inverse(a) @ b)).max() < tol


def kept_warning(res):
    return [w for w in res.warnings if "disagree with the noise model as their neighbours' do" in w]


def _field_with_a_gross_reading():
    ds, truth = simulate("eye_in_hand", n_captures=40, seed=1)
    field = with_error_field(ds, truth, np.random.default_rng(1))
    caps = list(field.captures)
    caps[5] = replace(caps[5], tool_pose=caps[5].tool_pose @ se3_exp(np.r_[np.radians([4, -3, 2]), 0.02, -0.03, 0.01]))
    return field.replace(captures=tuple(caps))


@pytest.mark.parametrize("mode", ["drop", "flag"])
def test_a_systematic_error_is_kept_on_a_one_camera_rig_as_for_one_camera(mode):
    ds = _field_with_a_gross_reading()
    single = solve(ds, outliers=mode, robot_errors="independent")      # the model several cameras have
    multi = solve_multi(rig_of(ds), options=SolveOptions(outliers=mode))
    assert [n for n, _ in multi.outliers] == [n for n, _ in single.outliers] == [ds.captures[5].name]
    assert kept_warning(multi) == kept_warning(single) and kept_warning(multi)[0].startswith("8 robot reading(s)")
    assert len(multi.captures) == len(single.captures) == (39 if mode == "drop" else 40)
    same(single, multi)


def test_without_the_exemption_the_systematic_readings_would_be_dropped(monkeypatch):
    """The control: the same data with the exemption switched off names the field's readings too."""
    import rwhe.estimation.multi_outliers as mo
    ds = _field_with_a_gross_reading()
    monkeypatch.setattr(mo, "shared_readings", lambda *a: set())
    res = solve_multi(rig_of(ds), options=SolveOptions())
    assert len(res.outliers) > 1 and not kept_warning(res)


def test_independent_errors_spare_nothing_on_a_stereo_rig():
    from rwhe.datasets.synthetic_multi import stereo_rig
    from rwhe.geometry import make_transform, so3_exp
    ds, _ = stereo_rig(60, n_captures=20)
    caps = list(ds.captures)
    caps[7] = replace(caps[7], tool_pose=caps[7].tool_pose @ make_transform(so3_exp([0, 0, np.radians(2.0)]),
                                                                              [0.006, 0, 0]))
    res = solve_multi(ds.replace(captures=tuple(caps)), options=SolveOptions())
    assert [n for n, _ in res.outliers] == [caps[7].name] and not kept_warning(res)


def test_a_one_camera_rig_judges_by_the_noise_without_its_suspects():
    """Priors 3x too loose, gross readings of 0.3-3 deg and 1-10 mm: the single camera estimates the
    noise on all captures, names suspects under it, estimates again without them and judges every
    round by that.  The rig must name the same captures (before, it judged each round by the noise
    of the captures left, tighter each round, and named 021 too: the smallest injected error, which
    the single camera's test passes)."""
    true = Noise(robot_rotation_rad=np.radians(0.05), robot_translation_m=0.0002, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", n_captures=24, seed=1, noise=true, outlier_fraction=0.15,
                         outlier_rotation_deg=(0.3, 3.0), outlier_translation_m=(0.001, 0.01))
    ds = ds.replace(noise=Noise(robot_rotation_rad=np.radians(0.15), robot_translation_m=0.0006, pixel_px=0.9))
    single = solve(ds, estimate_noise=True)
    multi = solve_multi(rig_of(ds), options=SolveOptions(estimate_noise=True))
    assert [n for n, _ in single.outliers] == [n for n, _ in multi.outliers] == ["000", "004", "015"]
    same(single, multi)
    for k in ("robot_rotation_deg", "robot_translation_m", "pixel_px"):
        assert multi.noise_estimated[k] == pytest.approx(single.noise_estimated[k], rel=1e-4), k


def test_a_view_with_its_corners_in_reverse_order_is_blamed_on_its_corners_as_for_one_camera():
    """The robust fit starts from the plain fit's poses but the robot readings (without estimate_noise):
    a capture whose corners are listed in reverse turns the plain fit's robot pose by 180 deg, and
    started there the robust fit blamed the reading, not the corners."""
    from rwhe.problem import Corners

    ds, _ = simulate("eye_in_hand", n_captures=14, seed=5)
    caps = list(ds.captures)
    c = caps[6].corners
    caps[6] = replace(caps[6], corners=Corners(c.ids, c.uv[::-1].copy()))
    ds = ds.replace(captures=tuple(caps))
    single = solve(ds)
    multi = solve_multi(rig_of(ds), options=SolveOptions())
    assert [(o[0], o.codes) for o in multi.outliers] == [(o[0], o.codes) for o in single.outliers]
    assert [(o[0], o.codes) for o in single.outliers] == [(caps[6].name, ("board_detection",))]
    same(single, multi)
