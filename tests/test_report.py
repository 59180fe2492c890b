"""The console report (rwhe.cli.report.format_result) says what is held and what noise was estimated."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rwhe
from rwhe.cli import main
from rwhe.cli.report import format_result
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate
from rwhe.result import read_result


def _sigma_cells(text: str, name: str) -> tuple[list[str], list[str], str]:
    """The t and r cells of ``name``'s sigma line, and the line's frame note."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(name))
    line = lines[i + 1]
    assert line.startswith("  sigma"), line
    t = line.split("t = [", 1)[1].split("]", 1)[0].split()
    r = line.split("r      = [", 1)[1].split("]", 1)[0].split()
    return t, r, line.rsplit("deg  ", 1)[1]


@pytest.fixture(scope="module")
def scara_result():
    ds, _ = simulate("scara_eye_in_hand", n_captures=12, seed=3)
    return rwhe.solve(ds, "stochastic")


def test_scara_report_says_tz_is_held_and_points_at_scara_z(scara_result):
    r = scara_result
    text = format_result(r)
    t, rot, frame = _sigma_cells(text, "T_base_board")
    assert t[2] == "held"                                     # was a sigma: 0.0xx mm
    assert frame == "(t along the parent frame's axes, r own frame)"
    parent = r.sigmas("parent")["T_base_board"]
    assert [float(v) for v in t[:2]] == [float(f"{parent[3] * 1e3:.3f}"), float(f"{parent[4] * 1e3:.3f}")]
    assert [float(v) for v in rot] == [float(f"{math.degrees(v):.4f}") for v in parent[:3]]
    assert ("held: T_base_board.tz at 0 (SCARA: the data cannot determine it; rwhe scara-z recovers it from a "
            "touch measurement)") in text.splitlines()
    t, rot, frame = _sigma_cells(text, "T_tool_camera")     # nothing held there: own frame, all numbers
    assert frame == "(own frame)" and "held" not in t + rot


def test_scara_report_after_scara_z_no_longer_says_held(scara_result):
    from dataclasses import replace
    r = replace(scara_result, fixed=())
    text = format_result(r)
    assert "held" not in text and "scara-z" not in text


def test_fixed_components_print_held_not_a_sigma(tmp_path, capsys):
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=4)
    write_dataset(ds, tmp_path / "d.yaml")
    assert main(["calibrate", str(tmp_path / "d.yaml"), "--no-check", "--outliers", "off",
                 "--fix", "T_tool_camera.tz=0.08m", "--fix", "board.rx"]) == 0
    out = capsys.readouterr().out
    t, rot, frame = _sigma_cells(out, "T_tool_camera")
    assert t[2] == "held" and "held" not in t[:2] + rot       # was: a sigma for tz
    assert frame == "(t along the parent frame's axes, r own frame)"
    t, rot, frame = _sigma_cells(out, "T_base_board")
    assert rot[0] == "held" and "held" not in t + rot[1:] and frame == "(own frame)"
    assert "held: T_tool_camera.tz, T_base_board.rx (fixed: no sigma)" in out.splitlines()


def test_estimate_noise_prints_the_estimated_sigmas(tmp_path, capsys):
    ds, _ = simulate("eye_in_hand", n_captures=15, seed=5)
    write_dataset(ds, tmp_path / "d.yaml")
    assert main(["calibrate", str(tmp_path / "d.yaml"), "--no-check", "--estimate-noise",
                 "--out", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    est = read_result(tmp_path / "r.json")["noise_estimated"]
    line = next(x for x in out.splitlines() if x.startswith("noise estimated"))
    assert line == (f"noise estimated from the residuals (sigma per axis, {est['rounds']} rounds): "
                    f"robot {est['robot_rotation_deg']:.4g} deg, {est['robot_translation_m'] * 1e3:.4g} mm; "
                    f"pixel {est['pixel_px']:.4g} px")
    # truth 0.05 deg, 0.2 mm, 0.3 px: the printed numbers are the estimates, not the prior
    assert 0.02 < est["robot_rotation_deg"] < 0.1 and 0.1e-3 < est["robot_translation_m"] < 0.4e-3
    assert 0.25 < est["pixel_px"] < 0.35


def test_board_pose_noise_is_printed_too():
    ds, _ = simulate("eye_in_hand", n_captures=15, seed=6, observe="board_pose")
    r = rwhe.solve(ds, "stochastic", estimate_noise=True)
    est = r.noise_estimated
    line = next(x for x in format_result(r).splitlines() if x.startswith("noise estimated"))
    assert line.endswith(f"; board pose {est['board_rotation_deg']:.4g} deg, "
                         f"{est['board_translation_m'] * 1e3:.4g} mm")
    assert "pixel" not in line


def test_no_noise_line_without_estimate_noise(scara_result):
    assert "noise estimated" not in format_result(scara_result)
    assert np.all(np.isfinite(scara_result.covariance))


def test_the_robot_error_model_is_named_with_its_evidence():
    from dataclasses import replace

    from rwhe.cli.report import format_result
    r = rwhe.solve(simulate("eye_in_hand", seed=3, n_captures=10)[0], options=rwhe.SolveOptions(robot_errors="auto"))
    line = [ln for ln in format_result(r).splitlines() if ln.startswith("robot errors:")]
    rec = r.extra["robot_errors"]
    diff = rec["log_evidence_field"] - rec["log_evidence_independent"]
    assert line == [f"robot errors: {rec['model']}; log evidence field - independent {diff:+.1f} (auto takes the "
                    f"field above +3); pixel sigma from the captures' own PnP {rec['pixel_px_pnp']:.3f} px"]
    plain = replace(r, extra={})
    assert not [ln for ln in format_result(plain).splitlines() if ln.startswith("robot errors:")]


def test_the_robot_error_line_says_what_the_field_is_over_and_its_noise():
    from rwhe.cli.report import _robot_errors_line

    rec = {"model": "correlated", "amplitude": 10.0, "length_radius": 1.0, "scale": 3.0, "lever": 0.0,
           "log_evidence_independent": -10.0, "log_evidence_field": 5.0}
    assert _robot_errors_line(rec).startswith(
        "robot errors: correlated (a field over tool position, amplitude x10, length 1 workspace radii, plus "
        "independent noise x3; of the given robot sigmas); log evidence field - independent +15.0")
    assert "a field over tool position and orientation, amplitude" in _robot_errors_line({**rec, "lever": 1.0})


def test_the_noise_line_gives_the_fields_sigma_beside_the_independent_part():
    """With the field taken the robot noise the solve used is its independent part; the field's prior sigma
    is said beside it, so that the line does not read as the robot's whole error."""
    from rwhe.cli.report import _noise_line

    est = {"robot_rotation_deg": 0.1, "robot_translation_m": 0.001, "pixel_px": 0.066}
    assert _noise_line(est) == ("noise estimated from the residuals (sigma per axis): robot 0.1 deg, 1 mm; "
                                "pixel 0.066 px")
    fs = [math.radians(1.0)] * 3 + [0.01] * 3
    assert _noise_line(est, fs) == ("noise estimated from the residuals (sigma per axis): robot 0.1 deg, 1 mm "
                                    "independent, plus a field of prior sigma 1 deg, 10 mm; pixel 0.066 px")


def test_held_kinematic_parameters_one_line_per_reason():
    from rwhe.cli.report import held_by_reason

    held = [("joint 1 origin rotation x", "absorbed by T_base_board"), ("joint 1 origin rotation y", "absorbed by "
            "T_base_board"), ("joint 1 offset", "absorbed by T_base_board"), ("joint 3 origin rotation z",
            "indistinguishable from joint 3 offset"), ("joint 2 origin translation y", "absorbed by T_base_board"),
            ("joint 6 offset", "absorbed by T_tool_camera")]
    assert held_by_reason(held) == [
        "absorbed by T_base_board: joint 1 origin rotation x, y, offset; joint 2 origin translation y",
        "indistinguishable from joint 3 offset: joint 3 origin rotation z",
        "absorbed by T_tool_camera: joint 6 offset"]
