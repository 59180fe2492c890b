"""Detection speed (issue 16): the chessboard's region accuracy, the detection cache, one YAML parse."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest
import yaml
from test_vision import SIZE, K, look_at, project, render_chessboard

from rwhe.problem import Board, Camera, Capture, Dataset
from rwhe.setups import Setup
from rwhe.vision import cache as DC
from rwhe.vision import detection as V

BOARD = Board.chessboard(7, 5, 0.03)


def _views(folder, n=3, seed=4):
    """n rendered chessboard images in ``folder`` and their true poses."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        T = look_at(BOARD.center + [0.1 * (i - 1), -0.05 * i, -0.45], BOARD.center, roll_deg=5 * i)
        cv2.imwrite(str(folder / f"v{i}.png"), render_chessboard(BOARD, T, rng, ss=2))
        poses.append(T)
    return poses


def _dataset(folder, n=3, board=BOARD):
    caps = [Capture(np.eye(4), image=f"v{i}.png") for i in range(n)]
    return Dataset(Setup.EYE_IN_HAND, caps, camera=Camera(K, np.zeros(5), SIZE), board=board,
                   source=str(folder / "dataset.yaml"))


def _run(ds, **kw):
    lines = []
    out, reports = V.detect_captures(ds, resolve=False, log=lines.append, **kw)
    return out, reports, lines


# --------------------------------------------------------------------------- region accuracy


def test_region_mode_runs_the_accurate_detector_on_the_board_region_only(monkeypatch):
    rng = np.random.default_rng(1)
    T = look_at(BOARD.center + [0.12, -0.08, -0.8], BOARD.center, roll_deg=8)
    img = render_chessboard(BOARD, T, rng, ss=3)
    calls = []
    real = cv2.findChessboardCornersSB

    def spy(image, size, flags=0):
        calls.append((image.shape, flags))
        return real(image, size, flags=flags)

    monkeypatch.setattr(cv2, "findChessboardCornersSB", spy)
    region = V.detect(img, BOARD)                      # the default
    accurate = [shape for shape, flags in calls if flags & cv2.CALIB_CB_ACCURACY]
    assert len(accurate) == 1 and accurate[0][0] * accurate[0][1] < 0.5 * img.size, calls
    calls.clear()
    full = V.detect(img, BOARD, accuracy="full")
    assert [shape for shape, flags in calls if flags & cv2.CALIB_CB_ACCURACY] == [img.shape]
    truth = project(T, BOARD.points)
    for rep in (region, full):
        assert rep.found and rep.corners.ids.tolist() == list(range(35))
        assert np.sqrt(np.mean(np.sum((rep.corners.uv - truth) ** 2, axis=1))) < 0.1
    assert np.abs(region.corners.uv - full.corners.uv).max() < 0.08
    with pytest.raises(ValueError, match="^accuracy must be one of region, full, got 'best'$"):
        V.detect(img, BOARD, accuracy="best")


# --------------------------------------------------------------------------- cache


def test_second_run_comes_from_the_cache(tmp_path, monkeypatch):
    _views(tmp_path)
    ds = _dataset(tmp_path)
    first, rep1, lines = _run(ds)
    assert len(lines) == 1 and lines[0].startswith("detections: 3 detected in ")
    assert lines[0].endswith(f"; cached in {tmp_path / '.rwhe-cache' / 'detections'}")
    assert len(list((tmp_path / ".rwhe-cache" / "detections").glob("*.json"))) == 3

    def no_detection(*a, **k):
        raise AssertionError("detected again")

    monkeypatch.setattr(V, "detect", no_detection)
    second, rep2, lines = _run(ds)
    assert lines == ["detections: 3 from cache"]
    for a, b, r in zip(first.captures, second.captures, rep2):
        assert np.array_equal(a.corners.ids, b.corners.ids)
        assert np.array_equal(a.corners.uv, b.corners.uv)      # bit-identical through JSON
        assert r.found and r.refined and r.image == str(tmp_path / r.image.split("/")[-1])


def test_cache_key_follows_image_content_and_settings(tmp_path):
    _views(tmp_path)
    ds = _dataset(tmp_path)
    _run(ds)
    # another image under the same name: that one is detected again
    rng = np.random.default_rng(9)
    T = look_at(BOARD.center + [0.0, 0.05, -0.5], BOARD.center, roll_deg=-4)
    cv2.imwrite(str(tmp_path / "v1.png"), render_chessboard(BOARD, T, rng, ss=2))
    out, _, lines = _run(ds)
    assert lines[0].startswith("detections: 1 detected in ") and ", 2 from cache;" in lines[0]
    assert np.sqrt(np.mean(np.sum((out.captures[1].corners.uv - project(T, BOARD.points)) ** 2, axis=1))) < 0.1
    # other settings: the board, the accuracy mode, min_corners
    for kw, board in (({}, Board.chessboard(7, 5, 0.025)), ({"accuracy": "full"}, BOARD),
                      ({"min_corners": 10}, BOARD)):
        _, _, lines = _run(_dataset(tmp_path, board=board), **kw)
        assert lines[0].startswith("detections: 3 detected in "), (kw, lines)
    _, _, lines = _run(ds)
    assert lines == ["detections: 3 from cache"]
    # the code version is part of the key
    old = DC.settings_digest(BOARD, ds.camera, 6, "region", cv2.__version__)
    monkey = DC.DETECTOR_VERSION
    try:
        DC.DETECTOR_VERSION = monkey + 1
        assert DC.settings_digest(BOARD, ds.camera, 6, "region", cv2.__version__) != old
    finally:
        DC.DETECTOR_VERSION = monkey
    assert DC.settings_digest(BOARD, ds.camera, 6, "region", "0.0.0") != old


def test_corrupt_entries_are_ignored_and_rewritten(tmp_path):
    _views(tmp_path)
    ds = _dataset(tmp_path)
    first, _, _ = _run(ds)
    files = sorted((tmp_path / ".rwhe-cache" / "detections").glob("*.json"))
    assert len(files) == 3
    files[0].write_text(files[0].read_text()[:40])                         # truncated
    e = json.loads(files[1].read_text())
    e["uv"] = e["uv"][:-1]                                                  # ids and uv disagree
    files[1].write_text(json.dumps(e))
    e = json.loads(files[2].read_text())
    e["key"] = "0" * 64                                                     # another entry's content
    files[2].write_text(json.dumps(e))
    again, _, lines = _run(ds)
    assert lines[0].startswith("detections: 3 detected in ")
    for a, b in zip(first.captures, again.captures):
        assert np.array_equal(a.corners.uv, b.corners.uv)
    assert all(DC.load(f.parent, f.stem) is not None for f in files)      # rewritten whole
    _, _, lines = _run(ds)
    assert lines == ["detections: 3 from cache"]


def test_failed_detections_are_cached_too(tmp_path):
    _views(tmp_path, n=3)
    cv2.imwrite(str(tmp_path / "v0.png"), np.full((480, 640), 128, np.uint8))
    ds = _dataset(tmp_path)
    with pytest.warns(V.DetectionWarning, match="v0.png: capture 0: dropped: board not found$"):
        out, reports, _ = _run(ds)
    with pytest.warns(V.DetectionWarning, match="v0.png: capture 0: dropped: board not found$"):
        out2, reports2, lines = _run(ds)
    assert lines == ["detections: 3 from cache"] and len(out2) == 2
    assert [(r.found, r.reason) for r in reports2] == [(False, "board not found"), (True, ""), (True, "")]


@pytest.mark.parametrize("how", ["read_only_mode", "cache_path_is_a_file", "environment"])
def test_no_cache_where_the_folder_cannot_hold_one(tmp_path, monkeypatch, how):
    data = tmp_path / "data"
    data.mkdir()
    _views(data)
    ds = _dataset(data)
    if how == "read_only_mode":           # as ../shared: no write bit (honoured even when run as root)
        os.chmod(data, 0o555)
    elif how == "cache_path_is_a_file":
        (data / ".rwhe-cache").write_text("not a folder")
    else:
        monkeypatch.setenv("RWHE_CACHE", "0")
    try:
        out, reports, lines = _run(ds)
        out2, _, lines2 = _run(ds)
    finally:
        os.chmod(data, 0o755)
    assert all(r.found for r in reports) and len(out2) == 3
    for ln in (lines, lines2):
        assert ln[0].startswith("detections: 3 detected in ") and ln[0].endswith("; no cache (folder not writable)")
    assert not (data / ".rwhe-cache").is_dir()


def test_dataset_file_detections_are_cached_beside_it(tmp_path):
    from rwhe.datasets.format import read_dataset, write_dataset

    _views(tmp_path, n=3)
    ds = _dataset(tmp_path)
    ds = ds.replace(captures=tuple(Capture(np.eye(4), image=str(tmp_path / f"v{i}.png")) for i in range(3)))
    write_dataset(ds, tmp_path / "dataset.yaml")
    lines = []
    a = read_dataset(tmp_path / "dataset.yaml", log=lines.append)
    b = read_dataset(tmp_path / "dataset.yaml", log=lines.append)
    assert lines[0].startswith("detections: 3 detected in ") and lines[1] == "detections: 3 from cache"
    assert all(np.array_equal(x.corners.uv, y.corners.uv) for x, y in zip(a.captures, b.captures))


# --------------------------------------------------------------------------- one parse


def test_calibrate_parses_the_dataset_once_with_the_c_loader(tmp_path, monkeypatch, capsys):
    from rwhe import cli
    from rwhe.io import documents as D  # the one document loader (issue 13)

    assert not yaml.__with_libyaml__ or issubclass(D.Loader, yaml.CSafeLoader)
    assert cli.main(["simulate", "--captures", "8", "--seed", "2", "--out", str(tmp_path / "sim.yaml")]) == 0
    # one parse by the C loader (composed once: issue 16, fourth part), its hardening checks once, on the tree
    parses, scans, trees = [], [], []
    real_node, real_scan, real_tree = D.Loader.get_single_node, D._scan, D._scan_tree
    monkeypatch.setattr(D.Loader, "get_single_node", lambda self: (parses.append(type(self)), real_node(self))[1])
    monkeypatch.setattr(D, "_scan", lambda text, file: (scans.append(file), real_scan(text, file))[1])
    monkeypatch.setattr(D, "_scan_tree", lambda root, file: (trees.append(file), real_tree(root, file))[1])
    assert cli.main(["calibrate", str(tmp_path / "sim.yaml")]) == 0
    assert parses == [D.Loader] and scans == [] and trees == [str(tmp_path / "sim.yaml")]
    assert "T_tool_camera" in capsys.readouterr().out


def test_check_given_the_document_does_not_read_the_file(tmp_path, monkeypatch):
    from rwhe import cli
    from rwhe.checks.conventions import check_conventions
    from rwhe.datasets import format as F

    assert cli.main(["simulate", "--captures", "8", "--seed", "2", "--out", str(tmp_path / "sim.yaml")]) == 0
    ds, doc = F.read_dataset_document(tmp_path / "sim.yaml")
    from_file = check_conventions(tmp_path / "sim.yaml")
    from rwhe.io import documents as D
    monkeypatch.setattr(D, "read_text", lambda *a, **k: pytest.fail("read the file again"))
    from_doc = check_conventions(doc, dataset=ds)
    assert [h.residual for h in from_doc.hypotheses] == [h.residual for h in from_file.hypotheses]
    assert from_doc.warnings == from_file.warnings
