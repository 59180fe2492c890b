"""rwhe-dataset/1 reader and writer: round trips, units, the DESIGN.md example, bad input."""

from __future__ import annotations

import copy
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rwhe import Board, Camera, Capture, Corners, Dataset, InputError, Noise, Setup
from rwhe.datasets import format as fmt
from rwhe.datasets.format import parse_dataset, read_dataset, write_dataset
from rwhe.io.documents import Loader
from support.mutation import DELETE, apply_edits, paths

POSE_FORMATS = ("matrix", "xyz_quat_wxyz", "xyz_quat_xyzw", "xyz_rotvec", "xyz_euler", "halcon")
ROUND_TRIP_TOL = 1e-9  # absolute, metres / radians / pixels


def random_pose(rng: np.random.Generator, scale_m: float = 1.0) -> np.ndarray:
    """A random rigid transform: uniform rotation (QR of a Gaussian), translation ~ scale."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.normal(scale=scale_m, size=3)
    return T


def make_dataset(tmp_path: Path, rng: np.random.Generator, board: Board | None = None) -> Dataset:
    img = tmp_path / "images" / "0002.png"
    img.parent.mkdir(exist_ok=True)
    img.write_bytes(b"\x89PNG not really")
    if board is None:
        ids = np.array([0, 3, 7, 12])
        board = Board("points", ids, rng.uniform(-0.1, 0.1, size=(4, 3)))
    cam = Camera(K=np.array([[812.3456789, 0, 640.1], [0, 811.9, 479.7], [0, 0, 1]]),
                 dist=np.array([-0.123456789, 0.0456, 1e-4, -2e-4, 0.011]), image_size=(1280, 960))
    caps = [
        Capture(random_pose(rng), corners=Corners(board.ids[:3], rng.uniform(10, 900, (3, 2))),
                name="first"),
        Capture(random_pose(rng), board_pose=random_pose(rng, 0.3)),
        Capture(random_pose(rng), image=str(img)),
        Capture(random_pose(rng), corners=Corners(board.ids[1:4], rng.uniform(10, 900, (3, 2)))),
    ]
    noise = Noise(robot_rotation_rad=1.234e-3, robot_translation_m=3.21e-4, pixel_px=0.37,
                  board_rotation_rad=2.2e-3, board_translation_m=7.5e-4)
    return Dataset(Setup.EYE_TO_HAND, tuple(caps), camera=cam, board=board, noise=noise,
                   euler_order="ZYX")


def assert_same(a: Dataset, b: Dataset, tol: float = ROUND_TRIP_TOL) -> None:
    assert a.setup == b.setup and len(a) == len(b)
    np.testing.assert_allclose(a.camera.K, b.camera.K, rtol=1e-12)
    np.testing.assert_allclose(a.camera.dist, b.camera.dist, rtol=1e-12)
    assert a.camera.image_size == b.camera.image_size
    assert a.board.type == b.board.type
    np.testing.assert_array_equal(a.board.ids, b.board.ids)
    np.testing.assert_allclose(a.board.points, b.board.points, atol=tol)
    for name in ("robot_rotation_rad", "robot_translation_m", "pixel_px",
                 "board_rotation_rad", "board_translation_m"):
        assert getattr(a.noise, name) == pytest.approx(getattr(b.noise, name), rel=1e-12)
    for i, (ca, cb) in enumerate(zip(a.captures, b.captures)):
        assert (ca.name or str(i)) == cb.name
        np.testing.assert_allclose(ca.tool_pose, cb.tool_pose, atol=tol)
        assert (ca.board_pose is None) == (cb.board_pose is None)
        if ca.board_pose is not None:
            np.testing.assert_allclose(ca.board_pose, cb.board_pose, atol=tol)
        assert (ca.corners is None) == (cb.corners is None)
        if ca.corners is not None:
            np.testing.assert_array_equal(ca.corners.ids, cb.corners.ids)
            np.testing.assert_allclose(ca.corners.uv, cb.corners.uv, rtol=1e-12)
        if ca.image is not None:
            assert Path(cb.image).resolve() == Path(ca.image).resolve()


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("pose_format", POSE_FORMATS)
@pytest.mark.parametrize("units", [("m", "deg"), ("mm", "rad")])
def test_round_trip_every_pose_format_and_units(tmp_path, pose_format, units):
    ds = make_dataset(tmp_path, np.random.default_rng(7))
    out = tmp_path / "out.yaml"
    write_dataset(ds, out, pose_format=pose_format, units=units)
    back = read_dataset(out, detect=False)
    assert_same(ds, back)
    assert back.pose_format == pose_format and back.units == units
    assert back.euler_order == ("ZYX" if pose_format == "xyz_euler" else None)
    assert back.source == str(out)
    text = out.read_text()
    assert "image: images/0002.png" in text  # relative to the file
    assert not list(tmp_path.glob(".out.yaml.*"))  # no temp file left behind
    write_dataset(back, tmp_path / "again.yaml")  # a second generation changes nothing
    assert_same(ds, read_dataset(tmp_path / "again.yaml", detect=False))


def test_round_trip_chessboard_and_default_noise(tmp_path):
    ds = make_dataset(tmp_path, np.random.default_rng(3), board=Board.chessboard(9, 6, 0.0251))
    ds = ds.replace(noise=Noise(), setup=Setup.SCARA_EYE_IN_HAND)
    out = tmp_path / "sub" / "chess.yaml"
    out.parent.mkdir()
    write_dataset(ds, out, units={"length": "mm", "angle": "deg"})
    doc = yaml.safe_load(out.read_text())
    assert doc["board"] == {"type": "chessboard", "cols": 9, "rows": 6, "square": pytest.approx(25.1)}
    assert doc["captures"][2]["image"] == "../images/0002.png"
    back = read_dataset(out, detect=False)
    assert_same(ds, back)
    assert back.board.cols == 9 and back.board.square == pytest.approx(0.0251, rel=1e-12)


def test_overwrite_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "d.yaml"
    ds = make_dataset(tmp_path, np.random.default_rng(1))
    write_dataset(ds, out)
    good = out.read_text()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(fmt.os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        write_dataset(ds, out, units=("mm", "rad"))
    assert out.read_text() == good
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ------------------------------------------------------------------ the DESIGN.md example

DESIGN_M = """\
format: rwhe-dataset/1
setup: eye_in_hand                 # one of the four setups
units: {length: m, angle: deg}     # the units of every length and angle below
camera:                            # required where captures carry corners or images
  image_size: [1280, 960]
  K: [[800, 0, 640], [0, 800, 480], [0, 0, 1]]
  dist: [0, 0, 0, 0, 0]            # OpenCV order k1 k2 p1 p2 [k3 ...]
board:                             # chessboard | charuco | aruco_grid | circles | points
  type: points
  points: {0: [0, 0, 0], 1: [0.02, 0, 0]}   # id -> 3D point in the board frame
robot:
  pose_format: matrix              # matrix | xyz_quat_wxyz | xyz_quat_xyzw | xyz_rotvec | xyz_euler
  euler_order: ZYX                 # with xyz_euler; capitals intrinsic, lower case extrinsic
noise:                             # optional priors; defaults are documented
  robot: {rotation: 0.05, translation: 0.0005}
  pixel: 0.5
captures:
  - tool_pose: [[1, 0, 0, 0.4], [0, 1, 0, 0], [0, 0, 1, 0.3], [0, 0, 0, 1]]   # T_base_tool
    corners: {ids: [0, 1], uv: [[640.2, 480.9], [660.1, 481.0]]}
  - tool_pose: [[0, -1, 0, 0.5], [1, 0, 0, 0.1], [0, 0, 1, 0.3], [0, 0, 0, 1]]
    image: images/0001.png         # detected with the board above
  - tool_pose: [[1, 0, 0, 0.4], [0, 0, -1, 0.2], [0, 1, 0, 0.25], [0, 0, 0, 1]]
    board_pose: [[1, 0, 0, 0.01], [0, 1, 0, -0.02], [0, 0, 1, 0.6], [0, 0, 0, 1]]  # T_camera_board
"""

DESIGN_MM = (DESIGN_M.replace("{length: m,", "{length: mm,")
             .replace("0.02, 0, 0]}", "20, 0, 0]}")
             .replace("translation: 0.0005", "translation: 0.5")
             .replace(", 0.4]", ", 400]").replace(", 0.3]", ", 300]").replace(", 0.5]", ", 500]")
             .replace(", 0.1]", ", 100]").replace(", 0.2]", ", 200]").replace(", 0.25]", ", 250]")
             .replace(", 0.01]", ", 10]").replace(", -0.02]", ", -20]").replace(", 0.6]", ", 600]"))


def write_design(tmp_path: Path, text: str, name: str = "dataset.yaml") -> Path:
    (tmp_path / "images").mkdir(exist_ok=True)
    (tmp_path / "images" / "0001.png").write_bytes(b"png")
    p = tmp_path / name
    p.write_text(text)
    return p


def test_design_example_parses_to_si(tmp_path):
    assert DESIGN_MM.count("00") >= 10  # the mm file really is rescaled
    ds_m = read_dataset(write_design(tmp_path, DESIGN_M, "m.yaml"), detect=False)
    ds_mm = read_dataset(write_design(tmp_path, DESIGN_MM, "mm.yaml"), detect=False)
    for ds in (ds_m, ds_mm):
        assert ds.setup is Setup.EYE_IN_HAND and len(ds) == 3
        assert ds.camera.image_size == (1280, 960) and ds.camera.fx == 800
        np.testing.assert_array_equal(ds.board.ids, [0, 1])
        np.testing.assert_allclose(ds.board.points, [[0, 0, 0], [0.02, 0, 0]], atol=1e-15)
        c0, c1, c2 = ds.captures
        np.testing.assert_allclose(c0.tool_pose[:3, 3], [0.4, 0, 0.3], atol=1e-15)
        np.testing.assert_array_equal(c0.corners.ids, [0, 1])
        np.testing.assert_allclose(c0.corners.uv, [[640.2, 480.9], [660.1, 481.0]])
        assert c1.corners is None and Path(c1.image) == (tmp_path / "images" / "0001.png")
        np.testing.assert_allclose(c2.board_pose[:3, 3], [0.01, -0.02, 0.6], atol=1e-15)
        assert [c.name for c in ds.captures] == ["0", "1", "2"]
        assert ds.noise.robot_rotation_rad == pytest.approx(math.radians(0.05), rel=1e-12)
        assert ds.noise.robot_translation_m == pytest.approx(0.0005, rel=1e-12)
        assert ds.noise.pixel_px == 0.5
        assert ds.noise.board_rotation_rad == Noise().board_rotation_rad  # default kept
        assert ds.pose_format == "matrix" and ds.euler_order is None
    assert ds_mm.units == ("mm", "deg")
    assert_same(ds_m, ds_mm, tol=1e-15)


def test_folder_and_detection(tmp_path, monkeypatch):
    write_design(tmp_path, DESIGN_M)
    seen = []

    def detect_captures(ds, resolve=True, **kw):
        seen.append((ds, resolve))
        caps = list(ds.captures)
        caps[1] = Capture(caps[1].tool_pose, corners=Corners([1], [[5.0, 6.0]]), image=caps[1].image)
        return ds.replace(captures=caps), ()

    monkeypatch.setitem(sys.modules, "rwhe.vision.detection",
                        types.SimpleNamespace(detect_captures=detect_captures))
    ds = read_dataset(tmp_path)  # a folder with dataset.yaml, detect=True
    assert len(seen) == 1 and seen[0][0].captures[1].corners is None and seen[0][1] is True
    np.testing.assert_array_equal(ds.captures[1].corners.ids, [1])
    assert read_dataset(tmp_path, detect=False).captures[1].corners is None


def test_other_folders_go_to_public_loader(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setitem(sys.modules, "rwhe.datasets.public",
                        types.SimpleNamespace(load_public=lambda p, detect=True: calls.append((p, detect)) or "ok"))
    assert read_dataset(tmp_path) == "ok" and calls == [(tmp_path, True)]
    assert read_dataset(tmp_path, detect=False) == "ok" and calls[-1] == (tmp_path, False)


def test_vision_boards_call_make_board(monkeypatch):
    got = {}

    def make_board(btype, **geo):
        got.update(geo, type=btype)
        return Board.chessboard(3, 3, 0.01)

    monkeypatch.setitem(sys.modules, "rwhe.vision.detection", types.SimpleNamespace(make_board=make_board))
    doc = yaml.safe_load(DESIGN_MM)
    doc["board"] = {"type": "charuco", "cols": 12, "rows": 9, "square": 60, "marker": 45,
                    "dictionary": "DICT_5X5_100"}
    doc["captures"] = [copy.deepcopy(c) for c in doc["captures"] if "image" not in c] * 2
    doc["captures"] = [copy.deepcopy(c) for c in doc["captures"]]
    for i, c in enumerate(doc["captures"]):
        c["name"] = f"c{i}"
    parse_dataset(doc, source="mem.yaml", base_dir=Path("."))
    assert got == {"type": "charuco", "cols": 12, "rows": 9, "square": pytest.approx(0.06),
                   "marker": pytest.approx(0.045), "dictionary": "DICT_5X5_100"}


def test_yaml12_floats_and_string_ids():
    doc = yaml.load(DESIGN_M.replace("translation: 0.0005", "translation: 5e-4")
                    .replace("{0: [0, 0, 0]", "{'0': [0, 0, 0]"), Loader=Loader)
    assert doc["noise"]["robot"]["translation"] == 5e-4
    ds = parse_dataset(_no_image(doc), source="x", base_dir=Path("."))
    np.testing.assert_array_equal(ds.board.ids, [0, 1])


def _no_image(doc: dict) -> dict:
    doc = copy.deepcopy(doc)
    doc["captures"][1].pop("image")
    doc["captures"][1]["board_pose"] = doc["captures"][2]["board_pose"]
    return doc


# ------------------------------------------------------------------ bad input

def base_doc() -> dict:
    return _no_image(yaml.safe_load(DESIGN_M))


def expect(tmp_path: Path, doc_or_text, match: str, *, capture=None, field=None) -> InputError:
    """Write the document, read it, and check the error names file, capture and field."""
    p = tmp_path / "bad.yaml"
    p.write_text(doc_or_text if isinstance(doc_or_text, str) else yaml.safe_dump(doc_or_text))
    with pytest.raises(InputError, match=match) as info:
        read_dataset(p, detect=False)
    err = info.value
    assert err.file == str(p) and str(err).startswith(str(p) + ": ")
    assert err.capture == capture and err.field == field
    if capture is not None:
        assert f"capture {capture}: " in str(err)
    if field is not None:
        assert f": {field}: " in str(err)
    return err


def mutated(**edits) -> dict:
    doc = base_doc()
    for path, value in edits.items():
        *parents, last = path.split("__")
        node = doc
        for k in parents:
            node = node[int(k)] if isinstance(node, list) else node[k]
        key = int(last) if isinstance(node, list) else last
        if value is DELETE:
            del node[key]
        else:
            node[key] = value
    return doc


I4 = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def test_missing_keys(tmp_path):
    expect(tmp_path, mutated(setup=DELETE), r"missing key 'setup'", field="setup")
    expect(tmp_path, mutated(captures__1__tool_pose=DELETE), r"missing key 'tool_pose'",
           capture=1, field="tool_pose")
    expect(tmp_path, mutated(camera__K=DELETE), r"missing key 'K'", field="camera.K")
    expect(tmp_path, mutated(captures__0__corners__uv=DELETE), r"missing key 'uv'",
           capture=0, field="corners.uv")
    expect(tmp_path, mutated(camera=DELETE), r"missing key 'camera': give the intrinsics, or at least "
           r"camera.image_size to have them calibrated from these captures", field="camera")
    expect(tmp_path, mutated(captures__2__board_pose=DELETE),
           r"needs exactly one of corners, image, board_pose; got none", capture=2,
           field="corners | image | board_pose")
    expect(tmp_path, mutated(captures__2__image="x.png"),
           r"needs exactly one of corners, image, board_pose; got image and board_pose",
           capture=2, field="board_pose")


def test_wrong_format_and_setup(tmp_path):
    expect(tmp_path, mutated(format="rwhe-dataset/2"),
           r"expected 'rwhe-dataset/1', got 'rwhe-dataset/2'", field="format")
    expect(tmp_path, mutated(setup="eye_on_hand"),
           r"unknown setup 'eye_on_hand'; expected one of eye_in_hand, eye_to_hand, "
           r"scara_eye_in_hand, scara_eye_to_hand", field="setup")


def test_wrong_shapes(tmp_path):
    expect(tmp_path, mutated(captures__1__tool_pose=I4[:2]), r"expected a 4x4 or 3x4 matrix, or "
           r"16 or 12 numbers row-major, got shape \(2, 4\)", capture=1, field="tool_pose")
    expect(tmp_path, mutated(camera__K=[[800, 0, 640], [0, 800, 480]]),
           r"expected shape 3x3, got 2x3", field="camera.K")
    expect(tmp_path, mutated(captures__0__corners__uv=[[1, 2, 3], [4, 5, 6]]),
           r"expected shape nx2, got 2x3", capture=0, field="corners.uv")
    expect(tmp_path, mutated(captures__0__corners__uv=[[1, 2]]), r"2 ids but 1 uv rows",
           capture=0, field="corners.uv")
    expect(tmp_path, mutated(captures__2__board_pose=[[1, 0], [0, 1, 0]]),
           r"expected a list of numbers, got a ragged list", capture=2, field="board_pose")
    doc = mutated(robot__pose_format="xyz_quat_wxyz")
    for c in doc["captures"]:
        c["tool_pose"] = [0, 0, 0, 1, 0, 0, 0]
    doc["captures"][1]["board_pose"] = [0, 0, 0, 1, 0, 0, 0]
    doc["captures"][2]["board_pose"] = [0, 0, 0, 1, 0, 0]
    expect(tmp_path, doc, r"expected 7 numbers for pose format 'xyz_quat_wxyz' "
           r"\(x y z qw qx qy qz\), got 6", capture=2, field="board_pose")


def test_non_orthonormal_rotation(tmp_path):
    bad = copy.deepcopy(I4)
    bad[0][1] = 0.2
    expect(tmp_path, mutated(captures__1__tool_pose=bad), r"rotation part is not orthonormal: "
           r"max \|R\^T R - I\| = 0.2 exceeds the tolerance 0.001", capture=1, field="tool_pose")
    bad = copy.deepcopy(I4)
    bad[2][2] = -1
    expect(tmp_path, mutated(captures__2__board_pose=bad), r"determinant -1 < 0 \(a reflection",
           capture=2, field="board_pose")


def test_nan_and_inf(tmp_path):
    bad = copy.deepcopy(I4)
    bad[0][3] = float("nan")
    expect(tmp_path, mutated(captures__2__tool_pose=bad), r"must be finite \(found NaN or inf\)",
           capture=2, field="tool_pose")
    expect(tmp_path, mutated(captures__0__corners__uv=[[1, 2], [float("inf"), 3]]),
           r"must be finite \(found NaN or inf\)", capture=0, field="corners.uv")
    expect(tmp_path, mutated(noise__pixel=float("nan")), r"must be finite, got nan",
           field="noise.pixel")


def test_unknown_pose_format_and_euler_order(tmp_path):
    expect(tmp_path, mutated(robot__pose_format="xyz_quat"),
           r"unknown pose format 'xyz_quat'; expected one of matrix, xyz_quat_wxyz, "
           r"xyz_quat_xyzw, xyz_rotvec, xyz_euler, halcon", field="robot.pose_format")
    doc = mutated(robot__pose_format="xyz_euler", robot__euler_order="ZYZZ")
    expect(tmp_path, doc, r"unknown Euler order 'ZYZZ'; expected one of ", field="robot.euler_order")
    doc = mutated(robot__pose_format="xyz_euler", robot__euler_order=DELETE)
    expect(tmp_path, doc, r"missing key 'euler_order'", field="robot.euler_order")


def test_fewer_than_three_captures(tmp_path):
    doc = base_doc()
    doc["captures"] = doc["captures"][:2]
    expect(tmp_path, doc, r"at least 3 captures are needed, got 2", field="captures")
    expect(tmp_path, mutated(captures="all"), r"must be a list, got a string \('all'\)",
           field="captures")


def test_wrong_types(tmp_path):
    bad = copy.deepcopy(I4)
    bad[1][1] = "one"
    expect(tmp_path, mutated(captures__1__tool_pose=bad), r"expected numbers, got a string \('one'\)",
           capture=1, field="tool_pose")
    expect(tmp_path, mutated(board={"type": "chessboard", "cols": 9, "rows": 6, "square": "2cm"}),
           r"expected a number, got a string \('2cm'\)", field="board.square")
    expect(tmp_path, mutated(board={"type": "chessboard", "cols": 9.5, "rows": 6, "square": 1}),
           r"expected an integer, got a number \(9.5\)", field="board.cols")
    expect(tmp_path, mutated(captures__0__corners__ids=[0, True]),
           r"expected an integer, got a boolean \(True\)", capture=0, field="corners.ids")
    expect(tmp_path, mutated(captures__0__corners="0 1"), r"must be a mapping, got a string",
           capture=0, field="corners")
    expect(tmp_path, mutated(camera__image_size=[1280]), r"expected \[width, height\], got a list "
           r"of length 1", field="camera.image_size")
    expect(tmp_path, mutated(units__length="inch"), r"unknown length unit 'inch'; expected one "
           r"of m, mm", field="units.length")
    expect(tmp_path, mutated(units__angle="grad"), r"unknown angle unit 'grad'", field="units.angle")
    expect(tmp_path, mutated(captures__1__name=["x"]), r"expected a non-empty string, got a list",
           capture=1, field="name")


def test_non_positive_sigmas(tmp_path):
    expect(tmp_path, mutated(noise__pixel=0), r"must be positive, got 0", field="noise.pixel")
    expect(tmp_path, mutated(noise__robot__rotation=-0.1), r"must be positive, got -0.1",
           field="noise.robot.rotation")
    expect(tmp_path, mutated(noise__board_pose={"translation": 0.0}), r"must be positive, got 0.0",
           field="noise.board_pose.translation")


def test_yaml_syntax_error_reports_line(tmp_path):
    text = DESIGN_M.replace("  image_size: [1280, 960]", "  image_size: [1280, 960")
    expect(tmp_path, text, r"YAML syntax error at line \d+", field=None)
    err = expect(tmp_path, "format: rwhe-dataset/1\nsetup: [eye_in_hand\ncaptures: 3\n",
                 r"YAML syntax error at line [34],")
    assert err.capture is None


def test_top_level_not_a_mapping(tmp_path):
    expect(tmp_path, "- format: rwhe-dataset/1\n", r"the top level must be a mapping, got a list", field="document")
    expect(tmp_path, "", r"the top level must be a mapping, got nothing \(null\)", field="document")


def test_board_errors(tmp_path):
    expect(tmp_path, mutated(board={"type": "chessboard", "cols": 9, "square": 0.02}),
           r"missing key 'rows' \(a chessboard board needs cols, rows, square\)", field="board.rows")
    expect(tmp_path, mutated(board={"type": "charuco", "cols": 9, "rows": 6, "square": 0.02,
                                    "marker": 0.015}),
           r"missing key 'dictionary' \(a charuco board needs cols, rows, square, marker, "
           r"dictionary\)", field="board.dictionary")
    expect(tmp_path, mutated(board={"type": "aruco_grid", "cols": 9, "rows": 6, "marker": 0.02,
                                    "dictionary": "DICT_4X4_50"}),
           r"missing key 'separation'", field="board.separation")
    expect(tmp_path, mutated(board={"type": "circles", "cols": 4, "rows": 11}),
           r"missing key 'spacing'", field="board.spacing")
    expect(tmp_path, mutated(board__type="hexagons"), r"unknown board type 'hexagons'; expected "
           r"one of chessboard, points, charuco, aruco_grid, circles", field="board.type")
    expect(tmp_path, mutated(board__square=0.02), r"unknown key 'square'; expected one of type, "
           r"points", field="board.square")
    expect(tmp_path, mutated(board__points={0: [0, 0]}), r"expected shape list of 3, got list of 2",
           field="board.points.0")
    expect(tmp_path, mutated(board={"type": "chessboard", "cols": 1, "rows": 6, "square": 0.02}),
           r"at least 2x2 inner corners", field="board")


def test_corner_errors(tmp_path):
    expect(tmp_path, mutated(captures__0__corners__ids=[0, 5]), r"corner id 5 is not on the board",
           capture=0, field="corners.ids")
    expect(tmp_path, mutated(captures__0__corners__ids=[1, 1]), r"duplicate corner ids",
           capture=0, field="corners.ids")
    expect(tmp_path, mutated(captures__0__corners__uv=[[640, 480], [1280.7, 10]]),
           r"corner id 1 at \(1280.7, 10\) is outside the 1280x960 image", capture=0,
           field="corners.uv")
    expect(tmp_path, mutated(captures__0__corners__uv=[[640, -1.2], [12, 10]]),
           r"corner id 0 at \(640, -1.2\) is outside", capture=0, field="corners.uv")
    # within the image area [-0.5, w - 0.5] plus the 0.5 px margin: accepted
    p = tmp_path / "ok.yaml"
    p.write_text(yaml.safe_dump(mutated(captures__0__corners__uv=[[-0.99, 959.99], [1279.9, 0]])))
    assert read_dataset(p).captures[0].corners.uv[0, 0] == -0.99


def test_image_errors(tmp_path):
    write_design(tmp_path, DESIGN_M)
    text = DESIGN_M.replace("images/0001.png", "images/missing.png")
    expect(tmp_path, text, r"no such image file '.*missing.png'", capture=1, field="image")
    expect(tmp_path, DESIGN_M.replace("images/0001.png", "images"),
           r"cannot read image file '.*images'", capture=1, field="image")
    expect(tmp_path, DESIGN_M.replace("image: images/0001.png", "image: 17"),
           r"expected an image path, got a number \(17\)", capture=1, field="image")


def test_duplicate_names_and_unknown_keys(tmp_path):
    expect(tmp_path, mutated(captures__0__name="a", captures__2__name="a"),
           r"duplicate capture name 'a'", capture=2, field="name")
    expect(tmp_path, mutated(captures__1__name="0"), r"duplicate capture name '0'", capture=1,
           field="name")
    expect(tmp_path, mutated(captures__1__toolpose=I4),
           r"unknown key 'toolpose'; expected one of name, tool_pose", capture=1, field="toolpose")
    expect(tmp_path, mutated(captrues=[]), r"unknown key 'captrues'", field="captrues")


def test_reader_limits(tmp_path, monkeypatch):
    deep = "format: rwhe-dataset/1\nx: " + "[" * 40 + "]" * 40 + "\n"
    expect(tmp_path, deep, r"nesting deeper than 32 levels at line 2")
    dup = DESIGN_M + "setup: eye_to_hand\n"
    expect(tmp_path, dup, r"duplicate key 'setup' at line 24")
    laughs = "a: &a [1, 2, 3, 4, 5, 6, 7, 8, 9]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 9)}]\n" for k in range(8))
    expect(tmp_path, laughs, r"aliases expand to far more data than the file holds")
    monkeypatch.setattr(fmt, "MAX_BYTES", 100)
    expect(tmp_path, DESIGN_M, r"the file is \d+ bytes; at most 100 are read")
    with pytest.raises(InputError, match="no such file"):
        read_dataset(tmp_path / "nope.yaml")


def test_writer_refuses_empty_capture(tmp_path):
    ds = make_dataset(tmp_path, np.random.default_rng(0))
    caps = list(ds.captures) + [Capture(np.eye(4))]
    with pytest.raises(InputError, match=r"capture 4: captures: the capture has no corners"):
        write_dataset(ds.replace(captures=caps), tmp_path / "w.yaml")
    assert not (tmp_path / "w.yaml").exists()


# ------------------------------------------------------------------ fuzzing

_BAD_VALUES = ["x", "", None, True, -1, 0, 1e308, float("nan"), float("inf"), [], {}, [1, 2],
               [[1, 2], [3]], {"a": 1}, [None], [[float("nan")] * 4] * 4, 2**70]


_ALL_PATHS = [p for p in paths(base_doc()) if p]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_ALL_PATHS),
                          st.one_of(st.just(DELETE), st.sampled_from(_BAD_VALUES))),
                min_size=1, max_size=3))
def test_mutated_documents_raise_only_input_error(edits):
    doc = apply_edits(base_doc(), edits)
    try:
        ds = parse_dataset(doc, source="fuzz.yaml", base_dir=Path("."), detect=False)
    except InputError as e:
        assert e.file == "fuzz.yaml"
    else:
        assert len(ds) >= 3


def test_docs_example_parses(tmp_path):
    text = (Path(__file__).parents[1] / "docs" / "dataset-format.md").read_text()
    example = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    ds = read_dataset(write_design(tmp_path, example), detect=False)
    assert ds.units == ("mm", "deg") and ds.board.square == pytest.approx(0.025)
    np.testing.assert_allclose(ds.captures[0].tool_pose[:3, 3], [0.4, 0, 0.3], atol=1e-15)
    np.testing.assert_allclose(ds.captures[0].tool_pose[:3, :3], np.diag([1, -1, -1]), atol=1e-15)  # Rx(180 deg)
    assert ds.captures[0].name == "home" and ds.captures[1].name == "1"
    assert ds.noise.robot_translation_m == pytest.approx(5e-4)


def test_read_text_one_error_per_failure(tmp_path):
    """rwhe.io.atomic.read_text, shared by the dataset, check and markers readers."""
    from rwhe.io.atomic import read_text
    ok = tmp_path / "ok.yaml"
    ok.write_bytes(b"\xef\xbb\xbfa: 1\n")
    assert read_text(ok, 100) == "a: 1\n"
    cases = [(tmp_path / "missing.yaml", 100, None, r"no such file"),
             (tmp_path, 100, "markers", r"is a folder, expected a markers file"),
             (ok, 3, "markers", r"the markers file is 8 bytes; at most 3 are read")]
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"a: \xff\n")
    cases.append((bad, 100, None, r"not UTF-8 text \(byte 3\)"))
    for path, limit, what, message in cases:
        with pytest.raises(InputError, match=message) as e:
            read_text(path, limit, what)
        assert str(path) in str(e.value)


def test_arrays_of_numbers_read_at_once_as_element_by_element(monkeypatch):
    """Fields.array converts a list of plain numbers in one numpy call (issue 16); anything else takes
    the element walk. Both give the same array or the same error, bools and numpy scalars included."""
    from pathlib import Path

    import rwhe.datasets.fields as F
    from rwhe.errors import InputError

    fields = F.Fields("f.yaml", Path("."))
    cases = [[1, 2, 3], [1.5, 2], [[1, 2], [3, 4]], [[1, 2], [3]], [1, True], [[1.0, False]], [1, "a"], [1, None],
             [float("nan")], [float("inf"), 1], [], [[], []], [2 ** 70], [2 ** 63], [2 ** 62 + 1, 0.5],
             [np.float64(1.5), 2], [np.int32(3)], [np.True_, 1.0], [[[1, 2], [3, True]]], [{"a": 1}], "x", 3]

    def read(v, shape):
        try:
            a = fields.array(v, shape, "uv", 2)
            return a.dtype, a.shape, a.tolist()
        except InputError as e:
            return str(e)
    for shape in (None, (-1,), (-1, 2), (2, 2), (1, 2, 2)):
        fast = [read(v, shape) for v in cases]
        with monkeypatch.context() as m:
            m.setattr(F, "numeric_array", lambda v: None)
            walked = [read(v, shape) for v in cases]
        assert fast == walked
    assert F.numeric_array([[1, 2], [3, 4.5]]).tolist() == [[1.0, 2.0], [3.0, 4.5]]
    assert F.numeric_array([1, True]) is None and F.numeric_array([np.float64(1)]) is None


def test_board_lookup_of_a_grid_takes_rows_by_id_and_refuses_the_same():
    """A board whose ids are 0..N-1 in order looks points up by row (issue 16): the same points as the
    search of any other board, and the same error for an id that is not on it."""
    from rwhe.errors import InputError
    from rwhe.problem import Board

    grid = Board.chessboard(5, 4, 0.03)
    order = np.random.default_rng(1).permutation(20)
    shuffled = Board("points", grid.ids[order], grid.points[order])
    assert grid._dense and not shuffled._dense
    ids = np.array([3, 0, 19, 7, 7])
    assert np.array_equal(grid.lookup(ids), shuffled.lookup(ids))
    for bad in ([3, 20], [-1], [2, 25, 1]):
        msgs = []
        for b in (grid, shuffled):
            with pytest.raises(InputError) as e:
                b.lookup(np.array(bad))
            msgs.append(str(e.value))
        assert msgs[0] == msgs[1] and f"corner id {[i for i in bad if not 0 <= i < 20][0]} is not" in msgs[0]
