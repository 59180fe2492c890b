"""The convention check (rwhe.checks.conventions): each injected mistake is found and named, no false alarms.

Synthetic datasets are written with write_dataset in one convention and the
mistake is injected by editing the file's document (the numbers stay, the
declaration changes, or the numbers are inverted / rescaled), exactly what a
user's file looks like.  The public datasets, written back as rwhe-dataset/1,
must raise no alarm.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
import yaml

from rwhe.checks.conventions import (
    ALARM_RATIO,
    CONSISTENT,
    CheckReport,
    calibrate_warnings,
    check_conventions,
)
from rwhe.cli.check import register
from rwhe.datasets.format import read_dataset, write_dataset
from rwhe.datasets.synthetic import simulate
from rwhe.errors import InputError
from rwhe.problem import Board, Capture
from rwhe.setups import invert
from support.shared_data import SHARED_DATASETS, SKIP_REASON

pytest.importorskip("cv2")

# Named tolerances.
CLEAN_RESIDUAL = (0.5, 1.6)     # declared residual of correct synthetic data (1 = the noise model)
FAST_S = 2.0                    # one check of 30 captures, file read included (measured ~0.2-0.6 s)


BOARD = Board.chessboard(6, 5, 0.03)   # 30 corners a view: small files, quick YAML
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _data(setup: str = "eye_in_hand", observe: str = "corners", seed: int = 2, n: int = 30):
    return simulate(setup, n_captures=n, seed=seed, observe=observe, board=BOARD)[0]


def _write(tmp_path, ds, name: str, fmt: str = "matrix", units=("m", "deg"), order=None, edit=None):
    p = tmp_path / f"{name}.yaml"
    write_dataset(ds, p, pose_format=fmt, units=units, euler_order=order)
    if edit is not None:
        doc = yaml.load(p.read_text(), Loader=_LOADER)
        edit(doc)
        p.write_text(yaml.dump(doc, Dumper=_DUMPER, sort_keys=False))
    return p


def _set(*path_and_value):
    *path, value = path_and_value

    def edit(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return edit


def _map_poses(key: str, f):
    def edit(doc):
        for c in doc["captures"]:
            c[key] = f(np.array(c[key], float)).tolist()
    return edit


def _tool_mm(T):
    T = T.copy()
    T[:3, 3] *= 1000.0
    return T


def _run(path) -> tuple[CheckReport, int]:
    rep = check_conventions(path)
    return rep, rep.exit_code


# --------------------------------------------------------------------------- each mistake found


MISTAKES = {
    # name: (observe, write kwargs, edit, finding, text of the fix)
    "inverted tool poses": ("corners", dict(), _map_poses("tool_pose", invert), "tool_inverted",
                            "invert every tool_pose"),
    "mm declared as m": ("corners", dict(units=("mm", "deg")), _set("units", "length", "m"), "length_mm",
                         "set units.length: mm"),
    "tool translations in mm": ("corners", dict(), _map_poses("tool_pose", _tool_mm), "tool_length_x0.001",
                                "divide the tool translations by 1000"),
    "rad declared as deg": ("corners", dict(fmt="xyz_euler", order="ZYX", units=("m", "rad")),
                            _set("units", "angle", "deg"), "angle_rad", "set units.angle: rad"),
    "deg declared as rad": ("corners", dict(fmt="xyz_rotvec"), _set("units", "angle", "rad"), "angle_deg",
                            "set units.angle: deg"),
    "wrong Euler order": ("corners", dict(fmt="xyz_euler", order="XYZ"), _set("robot", "euler_order", "ZYX"),
                          "euler_XYZ", "set robot.euler_order: XYZ"),
    "extrinsic read as intrinsic": ("corners", dict(fmt="xyz_euler", order="zyx"),
                                    _set("robot", "euler_order", "ZYX"), "euler_zyx",
                                    "set robot.euler_order: zyx"),
    "quaternions xyzw declared wxyz": ("board_pose", dict(fmt="xyz_quat_xyzw"),
                                       _set("robot", "pose_format", "xyz_quat_wxyz"), "quat_xyzw",
                                       "set robot.pose_format: xyz_quat_xyzw"),
    "quaternions wxyz declared xyzw": ("corners", dict(fmt="xyz_quat_wxyz"),
                                       _set("robot", "pose_format", "xyz_quat_xyzw"), "quat_wxyz",
                                       "set robot.pose_format: xyz_quat_wxyz"),
}


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_injected_mistake_is_found_and_the_fix_named(tmp_path, setup, mistake):
    observe, kw, edit, finding, fix = MISTAKES[mistake]
    path = _write(tmp_path, _data(setup, observe), "bad", edit=edit, **kw)
    rep, code = _run(path)
    assert code == 1 and rep.alarm
    assert rep.findings[0] == finding, rep.format()
    assert fix in rep.warnings[0], rep.warnings
    if finding != "length_mm":                         # a uniform scale fits the chain alike
        assert rep.ratio > ALARM_RATIO
        # measured with the declared noise model, which a unit mistake also distorts
        assert {h.key: h for h in rep.hypotheses}[finding].residual < CONSISTENT


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_inverted_board_poses_name_both_readings_the_likelier_first(tmp_path, setup):
    # T_board_camera in place of T_camera_board fits exactly as well as T_tool_base in place of
    # T_base_tool (X and Z trade places): both are named, the board reading first because it
    # puts the camera (eye-in-hand) or the board (eye-to-hand) near the flange.
    path = _write(tmp_path, _data(setup, "board_pose", seed=3), "bad", edit=_map_poses("board_pose", invert))
    rep, code = _run(path)
    assert code == 1
    assert rep.findings == ("board_inverted", "tool_inverted")
    w = rep.warnings[0]
    assert "invert every board_pose" in w and "invert every tool_pose" in w
    assert w.index("T_board_camera") < w.index("T_tool_base"), w


def test_inverted_tool_poses_with_board_poses_put_the_tool_reading_first(tmp_path):
    path = _write(tmp_path, _data("eye_in_hand", "board_pose", seed=3), "bad",
                  edit=_map_poses("tool_pose", invert))
    rep, code = _run(path)
    assert code == 1
    w = rep.warnings[0]
    assert rep.findings == ("tool_inverted", "board_inverted")
    assert w.index("T_tool_base") < w.index("T_board_camera"), w


@pytest.mark.parametrize("setup", ["scara_eye_in_hand", "scara_eye_to_hand"])
def test_scara_inverted_tool_poses(tmp_path, setup):
    path = _write(tmp_path, _data(setup, n=20), "bad", edit=_map_poses("tool_pose", invert))
    rep, code = _run(path)
    assert code == 1 and rep.findings == ("tool_inverted",)


# --------------------------------------------------------------------------- no false alarms


@pytest.mark.parametrize("setup,observe,fmt,units,order", [
    ("eye_in_hand", "corners", "xyz_euler", ("m", "deg"), "ZYX"),
    ("eye_in_hand", "board_pose", "xyz_quat_wxyz", ("mm", "deg"), None),
    ("eye_to_hand", "corners", "xyz_rotvec", ("mm", "rad"), None),
    ("eye_to_hand", "board_pose", "matrix", ("m", "deg"), None),
    ("scara_eye_in_hand", "corners", "xyz_euler", ("mm", "deg"), "zyx"),
])
def test_correct_dataset_gives_no_alarm(tmp_path, setup, observe, fmt, units, order):
    path = _write(tmp_path, _data(setup, observe, n=20 if "scara" in setup else 30), "good", fmt=fmt,
                  units=units, order=order)
    rep, code = _run(path)
    assert code == 0 and not rep.alarm, rep.format()
    assert CLEAN_RESIDUAL[0] < rep.declared.residual < CLEAN_RESIDUAL[1]
    assert rep.seconds < FAST_S
    # the true unknowns come back from the declared reading's short fit
    assert rep.declared.X is not None and rep.declared.Z is not None


def test_hypotheses_applicable_to_each_format(tmp_path):
    ds = _data()
    counts = {}
    for fmt, order in (("matrix", None), ("xyz_rotvec", None), ("xyz_quat_xyzw", None), ("xyz_euler", "ZYX")):
        rep = check_conventions(_write(tmp_path, ds, fmt, fmt=fmt, order=order))
        counts[fmt] = len(rep.hypotheses)
        assert rep.hypotheses[0].key == "declared"
        assert len(rep.table().splitlines()) == len(rep.hypotheses) + 1
    # declared, tool inverted, tool lengths x0.001 and x1000; + the angle unit; + 23 Euler orders; + quaternions
    assert counts == {"matrix": 4, "xyz_rotvec": 5, "xyz_quat_xyzw": 5, "xyz_euler": 28}
    rep = check_conventions(_write(tmp_path, _data(observe="board_pose"), "bp"))
    assert [h.key for h in rep.hypotheses] == ["declared", "tool_inverted", "board_inverted",
                                               "tool_length_x0.001", "tool_length_x1000"]


def test_document_dataset_and_file_agree(tmp_path):
    path = _write(tmp_path, _data(), "euler", fmt="xyz_euler", order="XYZ",
                  edit=_set("robot", "euler_order", "ZYX"))
    doc = yaml.load(path.read_text(), Loader=_LOADER)
    ds = read_dataset(path)
    a = check_conventions(path)
    b = check_conventions(doc, base_dir=tmp_path)
    c = check_conventions(path, dataset=ds)
    for r in (b, c):
        assert r.findings == a.findings == ("euler_XYZ",)
        assert [h.residual for h in r.hypotheses] == pytest.approx([h.residual for h in a.hypotheses])
    # a Dataset alone: its poses, written back in its pose format, stand for the file's numbers
    d = check_conventions(ds)
    assert d.findings == ("euler_XYZ",) and any("written back" in n for n in d.notes)


def test_calibrate_warnings_reuse_the_dataset_and_never_raise(tmp_path):
    path = _write(tmp_path, _data(), "quat", fmt="xyz_quat_wxyz", edit=_set("robot", "pose_format", "xyz_quat_xyzw"))
    w = calibrate_warnings(path, read_dataset(path))
    assert len(w) == 1 and w[0].startswith("convention check: the quaternions look like wxyz")
    assert calibrate_warnings(_write(tmp_path, _data(), "good")) == ()
    (tmp_path / "junk.yaml").write_text("format: [")
    assert calibrate_warnings(tmp_path / "junk.yaml")[0].startswith("convention check: not run (InputError")


def test_degenerate_motion_reports_and_never_raises():
    ds = _data(n=12)
    T0 = ds.captures[0].tool_pose
    rng = np.random.default_rng(5)
    caps = []
    for c in ds.captures:                              # pure translations: nothing can be fitted
        T = T0.copy()
        T[:3, 3] += rng.normal(size=3) * 0.05
        caps.append(Capture(tool_pose=T, corners=c.corners, name=c.name))
    rep = check_conventions(ds.replace(captures=tuple(caps)))
    assert not rep.alarm and rep.exit_code == 0
    few = check_conventions(ds.replace(captures=ds.captures[:2]))
    assert not few.alarm and not few.hypotheses and any("at least 3" in n for n in few.notes)


def test_cli_exit_codes_and_output(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    good = _write(tmp_path, _data(), "good")
    args = parser.parse_args(["check", str(good)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "hypothesis" in out and "declared (matrix, m, deg)" in out
    assert "the declared conventions explain the data best" in out
    bad = _write(tmp_path, _data(), "bad", edit=_map_poses("tool_pose", invert))
    args = parser.parse_args(["check", str(bad)])
    assert args.func(args) == 1
    assert "WARNING: the tool poses look inverted" in capsys.readouterr().out
    broken = tmp_path / "broken.yaml"
    broken.write_text("format: rwhe-dataset/1\nsetup: eye_in_hand\ncaptures: [")
    args = parser.parse_args(["check", str(broken)])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rwhe: error: {broken}: YAML") and "Traceback" not in err
    with pytest.raises(InputError, match="no such file"):
        check_conventions(tmp_path / "missing.yaml")


# --------------------------------------------------------------------------- public datasets


def _public(key: str):
    from rwhe.datasets import public
    R = SHARED_DATASETS
    return {
        "tabb_poses": lambda: public.load_tabb(R / "tabb_ds1", source="poses"),
        "tabb_corners": lambda: public.load_tabb(R / "tabb_ds1", source="corners"),
        "kuka1_corners": lambda: public.load_kuka(R / "rwhe_calib_kuka_1", source="corners"),
        "kuka3_corners": lambda: public.load_kuka(R / "rwhe_calib_kuka_3", source="corners"),
        "ur5e_poses": lambda: public.load_ur5e_visp(R / "ur5e_visp_jih189", source="poses"),
        "ethz": lambda: public.load_ethz(R / "ethz_robot_arm_real"),
        "camodocal": lambda: public.load_camodocal(R / "camodocal_example_poses"),
        "koide_a": lambda: public.load_koide(R / "koide3_st_handeye_graph_pr8", session="calib_a"),
        "koide_b": lambda: public.load_koide(R / "koide3_st_handeye_graph_pr8", session="calib_b"),
        "koide_1006": lambda: public.load_koide(R / "koide3_st_handeye_graph_pr8", session="20231006"),
        "koide_0920": lambda: public.load_koide(R / "koide3_st_handeye_graph_pr8", session="20230920"),
        "open3dv_eih": lambda: public.load_open3dv(R / "open3dv_xema"),
        "open3dv_eth": lambda: public.load_open3dv(R / "open3dv_xema", setup="eye_to_hand"),
        "ur5e_images": lambda: public.load_ur5e_visp(R / "ur5e_visp_jih189"),
    }[key]()


FAST_PUBLIC = ["tabb_poses", "tabb_corners", "kuka3_corners", "ur5e_poses", "ethz", "camodocal",
               "koide_1006", "koide_0920", "open3dv_eth"]      # open3dv eye-in-hand: the folder test
SLOW_PUBLIC = ["kuka1_corners", "koide_a", "koide_b", "ur5e_images"]     # detection or big files: 20-70 s each


def _no_false_alarm(tmp_path, key: str, formats) -> None:
    ds = _public(key)
    for fmt, units, order in formats:
        path = _write(tmp_path, ds, f"{key}_{fmt}", fmt=fmt, units=units, order=order)
        rep = check_conventions(path)
        assert not rep.alarm, (key, fmt, rep.format())
        assert rep.declared.residual < 3.0, (key, fmt, rep.declared.residual)
    rep = check_conventions(ds)                       # the loaded dataset itself
    assert not rep.alarm, (key, rep.format())


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
@pytest.mark.parametrize("key", FAST_PUBLIC)
def test_public_dataset_gives_no_false_alarm(tmp_path, key):
    formats = [("matrix", ("m", "deg"), None)]
    if key in ("tabb_poses", "camodocal", "ethz"):
        formats += [("xyz_euler", ("mm", "deg"), "ZYX"), ("xyz_rotvec", ("m", "rad"), None)]
    _no_false_alarm(tmp_path, key, formats)


@pytest.mark.slow
@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
@pytest.mark.parametrize("key", SLOW_PUBLIC)
def test_public_dataset_with_detection_gives_no_false_alarm(tmp_path, key):
    _no_false_alarm(tmp_path, key, [("matrix", ("m", "deg"), None), ("xyz_euler", ("m", "deg"), "ZYX")])


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
@pytest.mark.parametrize("folder", ["open3dv_xema", "camodocal_example_poses", "ethz_robot_arm_real",
                                    "koide3_st_handeye_graph_pr8/calibration_data/20231006"])
def test_public_folder_checked_directly(folder):
    rep = check_conventions(SHARED_DATASETS / folder)
    assert not rep.alarm and rep.hypotheses, rep.format()


@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
@pytest.mark.parametrize("key,edit,kw,finding", [
    ("tabb_poses", _map_poses("tool_pose", invert), {}, "tool_inverted"),
    ("camodocal", _set("robot", "euler_order", "ZYX"), dict(fmt="xyz_euler", order="xyz"), "euler_xyz"),
    ("kuka3_corners", _set("units", "angle", "deg"), dict(fmt="xyz_rotvec", units=("m", "rad")), "angle_rad"),
    ("tabb_poses", _set("units", "angle", "deg"), dict(fmt="xyz_euler", order="ZYX", units=("m", "rad")),
     "angle_rad"),          # board poses too: the noise rotations are read in the file's angle unit
    ("ur5e_poses", _set("robot", "euler_order", "ZYX"), dict(fmt="xyz_euler", order="XYZ"), "euler_XYZ"),
])
def test_public_dataset_with_injected_mistake(tmp_path, key, edit, kw, finding):
    rep = check_conventions(_write(tmp_path, _public(key), key, edit=edit, **kw))
    assert rep.alarm and rep.findings[0] == finding, rep.format()
    assert math.isfinite(rep.ratio) and rep.ratio > ALARM_RATIO


@pytest.mark.parametrize("mistake", [None, "wrong Euler order", "quaternions xyzw declared wxyz", "mm declared as m"])
def test_warnings_only_fits_the_alternatives_only_where_they_can_be_reported(tmp_path, mistake):
    """rwhe calibrate's check (warnings_only) fits only the declared reading when it fits the data,
    since no alternative is reported then; it gives the full check's warnings and findings either way."""
    from rwhe.checks.conventions import check_conventions

    if mistake is None:
        path = _write(tmp_path, _data(), "good")
    else:
        observe, kw, edit, _, _ = MISTAKES[mistake]
        path = _write(tmp_path, _data("eye_in_hand", observe), "bad", edit=edit, **kw)
    full, quick = check_conventions(path), check_conventions(path, warnings_only=True)
    assert (quick.warnings, quick.findings) == (full.warnings, full.findings)
    declared = full.hypotheses[0]
    assert quick.hypotheses[0] == declared
    fits_alone = math.isfinite(declared.residual) and declared.residual <= CONSISTENT
    assert len(quick.hypotheses) == (1 if fits_alone else len(full.hypotheses)) and len(full.hypotheses) > 1
    # a uniform unit mistake fits the chain as well as the truth: the plausibility test finds it, not a fit
    assert fits_alone == (mistake in (None, "mm declared as m"))


def test_a_file_of_joints_is_noted_as_such(tmp_path):
    """A file whose captures give joints: the check tests their forward kinematics, and says so (it had said the
    capture names were not the document's)."""
    from rwhe.datasets.synthetic_kinematics import simulate_kinematic

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=8, seed=13)
    path = tmp_path / "joints.yaml"
    write_dataset(ds, path)
    doc = yaml.safe_load(path.read_text())
    doc["kinematics"] = {"model": "UR5e", "joint_unit": "rad"}
    for c, cap in zip(doc["captures"], ds.captures):
        del c["tool_pose"]
        c["joints"] = cap.joints.tolist()
    path.write_text(yaml.safe_dump(doc))
    rep = check_conventions(path)
    assert "the captures give joints: their tool poses (the kinematics' forward kinematics) are tested as written " \
           "in the dataset's pose format" in rep.notes
    assert not any("capture names are not the document's" in n for n in rep.notes)
