"""The hand-made bad-input corpus of issue 12 (items 5, 6, 8, 12, 13, 15, 16, 25): each case
through the command line with its exact message and exit status.  None may end in a
traceback, a hang or a confident wrong result."""

from __future__ import annotations

import copy
import functools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from rwhe.cli import main
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate


@functools.lru_cache(maxsize=None)
def _doc(pose_format: str = "matrix", n: int = 10) -> str:
    import tempfile
    ds, _ = simulate("eye_in_hand", n_captures=n, seed=1)
    ds = ds.replace(pose_format=pose_format, euler_order="ZYX" if pose_format == "xyz_euler" else None)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "base.yaml"
        write_dataset(ds, p)
        return p.read_text()


def base(pose_format: str = "matrix", n: int = 10) -> dict:
    return yaml.safe_load(_doc(pose_format, n))


def run(tmp_path: Path, capsys, doc: dict | None, *args: str, cmd: str = "calibrate",
        name: str = "bad.yaml") -> tuple[int, str, list[str]]:
    """Exit status, stdout and the stderr lines (warnings aside) of ``rwhe CMD FILE ARGS``;
    the result file given with --out is checked untouched on failure."""
    path = tmp_path / name
    if doc is not None:
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "result.json"
    out.write_text("GOOD")
    argv = [cmd, str(path), *args] + (["--out", str(out)] if cmd == "calibrate" else [])
    code = main(argv)
    cap = capsys.readouterr()
    if code != 0 and cmd == "calibrate":
        assert out.read_text() == "GOOD"
    return code, cap.out, [ln for ln in cap.err.splitlines() if ln.strip()]


def error(tmp_path, capsys, doc, *args, **kw) -> tuple[int, str]:
    code, _, err = run(tmp_path, capsys, doc, *args, **kw)
    errors = [ln for ln in err if not ln.startswith("rwhe: warning: ")]
    assert len(errors) == 1, err
    assert "Traceback" not in "\n".join(err)
    return code, errors[0]


# ------------------------------------------------------------------ item 12: bounds on numbers


def test_huge_translation_is_refused_naming_the_field(tmp_path, capsys):
    doc = base()
    doc["captures"][1]["tool_pose"][0][3] = 1e300
    assert error(tmp_path, capsys, doc) == (2, f"rwhe: error: {tmp_path / 'bad.yaml'}: capture 1: tool_pose: "
                                               "a translation of 1e+300 m is beyond 10000 m (10 km)")


@pytest.mark.parametrize("field,value,message", [
    ("pixel", 1e-300, "noise.pixel: a sigma of 1e-300 px is outside 0.0001 .. 1000 px"),
    ("robot.translation", 1e-320, "noise.robot.translation: a sigma of 9.99989e-321 m is outside 1e-07 .. 10 m"),
    ("robot.rotation", 1e-12, "noise.robot.rotation: a sigma of 1e-12 deg is outside 5.72958e-06 .. 180 deg"),
    ("board_pose.translation", 1e3, "noise.board_pose.translation: a sigma of 1000 m is outside 1e-07 .. 10 m"),
])
def test_sigmas_out_of_bounds(tmp_path, capsys, field, value, message):
    doc = base()
    node = doc["noise"]
    *head, last = field.split(".")
    for k in head:
        node = node[k]
    node[last] = value
    assert error(tmp_path, capsys, doc) == (2, f"rwhe: error: {tmp_path / 'bad.yaml'}: {message}")


def test_lengths_in_mm_files_are_bounded_in_mm(tmp_path, capsys):
    doc = base()
    doc["units"]["length"] = "mm"
    doc["board"]["square"] = 2e7
    assert error(tmp_path, capsys, doc) == (2, f"rwhe: error: {tmp_path / 'bad.yaml'}: board.square: a length "
                                               "of 2e+07 mm is beyond 1e+07 mm (10 km)")


def test_unknown_init_is_an_input_error(tmp_path, capsys):
    assert error(tmp_path, capsys, base(), "--init", "foo") == (
        2, "rwhe: error: init: unknown initialisation method 'foo'; expected one of auto, tsai, park, horaud, "
           "andreff, daniilidis, shah, li, scara")


def test_last_row_of_K_is_checked(tmp_path, capsys):
    doc = base()
    doc["camera"]["K"][2] = [1, 0, 1]
    assert error(tmp_path, capsys, doc) == (
        2, f"rwhe: error: {tmp_path / 'bad.yaml'}: camera.K: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "
           "got rows 2-3 [0.0, 1000.0, 480.0], [1.0, 0.0, 1.0]")


def test_opencv_matrix_with_wrong_element_count(tmp_path, capsys):
    fs = tmp_path / "camera.yml"
    fs.write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                  "   data: [ 800., 0., 320., 0., 800., 240., 0., 0. ]\n")
    code = main(["convert", str(fs), str(tmp_path / "out.json")])
    err = capsys.readouterr().err.strip()
    assert (code, err) == (2, f"rwhe: error: {fs}: camera_matrix: malformed matrix: rows 3 x cols 3 needs 9 "
                              "values in data, got 8")


def test_fix_message_has_no_placeholder(tmp_path, capsys):
    assert error(tmp_path, capsys, base(), "--fix", "foo.tz=1") == (
        2, "rwhe: error: fix: cannot fix 'foo.tz': expected POSE.COMPONENT (e.g. T_tool_camera.tz) with POSE one "
           "of T_tool_camera, T_base_board, camera, board and COMPONENT one of rx, ry, rz, tx, ty, tz")
