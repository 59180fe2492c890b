"""Every code block of README.md and docs/*.md runs as written (issue 12, item 23).

- python blocks are executed (names a block leaves to the reader, such as ``camera`` or
  ``robot_loop()``, come from ``NAMES``);
- shell blocks (``bash`` or untagged): each ``rwhe ...`` line runs through :func:`rwhe.cli.main` in a
  temporary folder, placeholders (``DATASET``, ``RESULT``, ...) mapped to real files by ``PLACEHOLDERS``,
  and must exit 0; so do the ``rwhe ...`` commands of the README's command table;
- yaml blocks that are dataset files are loaded; other yaml and file samples go through ``CHECKS``.

A block or line that cannot run here is listed in ``NOT_RUN`` with the reason; anything else, a new
block included, is run.  Long ones run with the tiny trial counts of their documented options
(``QUICK``), and as written under ``-m slow``.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = ["README.md"] + sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))


@dataclass(frozen=True)
class Block:
    file: str
    index: int
    lang: str
    text: str

    @property
    def first(self) -> str:
        return self.text.splitlines()[0].strip() if self.text.strip() else ""


def blocks(file: str) -> list[Block]:
    text = (ROOT / file).read_text()
    return [Block(file, i, m.group(1), m.group(2))
            for i, m in enumerate(re.finditer(r"^```([a-z]*)\n(.*?)^```", text, re.S | re.M))]


def shell_lines(text: str) -> list[list[str]]:
    """The words of each logical line (backslash continuations joined), comments dropped."""
    return [w for w in (shlex.split(line, comments=True) for line in text.replace("\\\n", " ").splitlines()) if w]


def table_commands(file: str) -> list[str]:
    """The ``rwhe ...`` commands in the first column of a markdown table."""
    return re.findall(r"^\| `(rwhe [^`]*)` \|", (ROOT / file).read_text(), re.M)


# What is not run, by (file, the block's first line or the command line): the reason.
NOT_RUN = {
    ("README.md", "pip install -e .[test,study]"): "installs packages; the test environment is installed",
    ("README.md", "python -m pytest -q"): "the test suite itself",
    ("README.md", "rwhe demo"): "55 s on 2 cores: test_readme_demo_runs_as_written (slow) runs it",
    ("README.md", "rwhe calibrate DATASET [--out result.json] [--rrd run.rrd] [--spawn]"):
        "the synopsis of the options, not a command",
    ("README.md", "rwhe plan --board ... --board-pose ... --hand-eye ..."):
        "its values are elided; tests/test_plan.py runs rwhe plan",
    ("README.md", "rwhe locate DATASET --markers cell.yaml --hand-eye result.json"):
        "needs images of ArUco markers at known places; tests/test_markers.py runs rwhe locate",
    ("README.md", "rwhe locate-object RESULT --tool-pose ... --image ..."):
        "its values are elided; tests/test_locate.py runs rwhe locate-object",
    ("docs/benchmarks.md", "13 methods on /work/shared/datasets/tabb_ds1 (eye_in_hand); camera pose T_tool_camera; "
                           "pose-chain errors against PnP board poses, reprojection with the robot poses as read "
                           "(own: with the stochastic solve's corrected robot poses); sigma = sqrt(trace) of the "
                           "covariance block"): "program output",
    ("docs/multi-camera.md", "format: rwhe-dataset/1"):
        "the layout with elided values; tests/test_multi_camera.py writes and reads such files",
    ("docs/multi-camera.md", '{"format": "rwhe-result/1", "formulation": "multi_camera", "method": "stochastic",'):
        "a result with elided values; tests/test_multi_camera.py checks the written file",
    ("docs/predict.md", "{"): "the rwhe-prediction/1 layout with elided values; tests/test_predict.py checks the "
                              "written file's keys exactly",
    ("docs/predict.md", '"cross_validation": {"k": 5, "seed": 0,'):
        "a result file's entry with elided values; tests/test_predict.py checks the written one",
    ("docs/capture-folder.md", "FOLDER/journal.jsonl   append-only: a header line, then one JSON line per capture"):
        "a folder listing",
    ("docs/capture.md", "rwhe capture --camera opencv:0 --robot ur-rtde:192.168.1.10 --header cell.yaml --stop-at "
                        "0.5mm,0.05deg --out cell-2026-12-20"):
        "needs a camera and a UR controller; tests/test_capture.py runs the loop on fakes and the simulated cell",
    ("docs/check.md", "rwhe check DATASET [--ratio 10]"): "the synopsis",
    ("docs/check.md", "convention check of cell3/dataset.yaml (eye_in_hand, 28 hypotheses, 0.22 s)"):
        "program output",
    ("docs/dataset-format.md", "cell3/dataset.yaml: capture 2: tool_pose: rotation part is not orthonormal: max "
                               "|R^T R - I| = 0.2 exceeds the tolerance 0.001"): "error messages shown",
    ("docs/datasets.md", "rwhe calibrate ../shared/datasets/tabb_ds1"):
        "needs ../shared and detects 88 images (11-48 s); tests/test_public_datasets.py solves tabb_ds1",
    ("docs/exchange.md", "rwhe convert INPUT OUTPUT [--to FORMAT] [--from FORMAT] [--pose T_a_b] [--setup SETUP]"):
        "the synopsis",
    ("docs/exchange.md", "rows: 6"): "the layout of a ViSP file, with placeholder entries",
    ("docs/halcon.md", "* HALCON 10 (HDevelop)"): "HALCON's HDevelop language",
    ("docs/halcon.md", "# rwhe"): "the shape of the call; the python block below runs it",
    ("docs/locate.md", "rwhe locate-object RESULT --tool-pose 16 numbers --image IMG --board {type: chessboard, "
                       "cols: 6, rows: 5, square: 0.03} --camera camera.yaml [--out located.json]"):
        "the synopsis, values as placeholders",
    ("docs/locate.md", "rwhe locate-object RESULT --tool-pose x y z rx ry rz --pose-format xyz_rotvec "
                       "--length-unit mm --object-pose ... --object-noise 0.1deg,1mm"):
        "the synopsis, values as placeholders; tests/test_locate.py runs --object-pose",
    ("docs/markers.md", "rwhe locate DATASET --markers cell_markers.yaml --hand-eye result.json [--out world.json]"):
        "the synopsis",
    ("docs/markers.md",
     "from rwhe.estimation.robot_world import HandEye, locate_world, read_locate_dataset, read_markers"):
        "needs images of the cell's markers; tests/test_markers.py runs locate_world",
    ("docs/markers.md", "rwhe markers IMAGE [--dictionary DICT_4X4_50] [--camera camera.yaml --size 50mm] [--json]"):
        "the synopsis",
    ("docs/study.md", "pip install -e .[study]"): "installs packages",
    ("docs/ros.md", "rwhe import-bag cell3.bag --base base_link --tool tool0 --image /camera/color/image_raw "
                    "--camera-info /camera/color/camera_info --board chessboard:cols=9,rows=6,square=25mm --out cell3"):
        "needs a bag; tests/test_rosbag.py writes ROS 1 and ROS 2 bags, imports them and calibrates the folders",
    ("README.md", "rwhe import-bag BAG --base FRAME --tool FRAME --image TOPIC --camera-info TOPIC --board ... "
                  "--out FOLDER"): "needs a bag; tests/test_rosbag.py runs rwhe import-bag on ROS 1 and ROS 2 bags",
    ("docs/study.md", "rwhe study --scheduler tcp://10.0.0.5:8786 --trials 1000 --out fleet/"):
        "needs a running Dask scheduler",
}

# Long blocks and lines, run with the tiny trial counts of their documented options: (old, new) replacements.
QUICK = {
    ("README.md", "rwhe study --trials 2000 --workers 2"):
        [("--trials 2000", "--trials 1"), ("--workers 2", "--workers 0")],
    ("docs/study.md", "rwhe study --captures 4,6,8,12,16 --pixel-noise 0.3,1.0 --trials 50 --out study/"):
        [("--trials 50", "--trials 1 --workers 0 --no-plots")],
    ("docs/study.md", "rwhe study --robot-noise 0.02deg,0.1mm --robot-noise 0.1deg,0.5mm --plans random --workers 2"):
        [("--workers 2", "--workers 0 --trials 1 --no-plots")],
    ("docs/study.md", "rwhe study --workers 0 --no-plots"): [("--no-plots", "--no-plots --trials 1")],
    ("docs/study.md", "from rwhe.checks.study import StudySpec, run_study, write_study"):
        [("trials=50", "trials=1"), ("workers=2", "workers=0"), ("captures=(4, 8, 16)", "captures=(4,)")],
}


# --------------------------------------------------------------------------- the files the blocks name

def _small_camera():
    from rwhe.problem import Camera
    return Camera(K=np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]), dist=np.zeros(5), image_size=(640, 480))


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """Files and objects the blocks use: a corner dataset (DATASET), an image dataset (for rwhe detect), a
    result (RESULT), board images, a marker image."""
    import cv2

    from rwhe.datasets.format import write_dataset
    from rwhe.datasets.synthetic import simulate
    from rwhe.estimation.batch import solve
    from rwhe.problem import Board
    from rwhe.setups import invert
    from rwhe.vision.render import render_board

    d = tmp_path_factory.mktemp("assets")
    board = Board.chessboard(9, 6, 0.025)
    ds, truth = simulate("eye_in_hand", n_captures=8, seed=1, camera=_small_camera(), board=board)
    write_dataset(ds, d / "d.yaml")
    result = solve(ds)
    result.write(d / "result.json")
    views = [invert(truth.X) @ invert(T) @ truth.Z for T in truth.tool_poses]          # T_camera_board
    rng = np.random.default_rng(2)
    images = []
    for i, T in enumerate(views[:6]):
        images.append(render_board(board, ds.camera, T, supersample=1, rng=rng))
        cv2.imwrite(str(d / f"view{i}.png"), images[-1])
    doc = yaml.safe_load((d / "d.yaml").read_text())
    doc["captures"] = doc["captures"][:4]                    # detection is the slow part: four images
    for i, c in enumerate(doc["captures"]):
        c.pop("corners")
        c["image"] = f"view{i}.png"
    (d / "images.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    marker = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 3, 200)
    cv2.imwrite(str(d / "marker.png"), cv2.copyMakeBorder(marker, 100, 100, 100, 100, cv2.BORDER_CONSTANT,
                                                         value=255))
    return {"dir": d, "ds": ds, "truth": truth, "result": result, "views": views, "images": images}


def _placeholders(file: str, a) -> dict[str, list[str]]:
    d = a["dir"]
    common = {"DATASET": [str(d / "d.yaml")], ("detect", "DATASET"): [str(d / "images.yaml")],
              "RESULT": [str(d / "result.json")], "IMAGES...": [str(d / f"view{i}.png") for i in range(4)],
              "IMAGE": [str(d / "marker.png")],
              "IN": [str(d / "result.json")], "OUT": ["out.yml"], "CAPTURES.yaml": [str(d / "d.yaml")]}
    return {**common, **{"docs/study.md": {"tabb_ds1": [str(d / "d.yaml")], "cell.yaml": [str(d / "d.yaml")],
                                           "measured.json": [str(d / "result.json")]}}.get(file, {})}


def _names(file: str, a, cwd: Path) -> dict:
    """What a python block leaves to the reader, per file."""
    from rwhe.setups import invert
    ds, truth = a["ds"], a["truth"]
    if file == "docs/capture-folder.md":
        def robot_loop():
            for T, img in zip(truth.tool_poses[:6], a["images"]):
                yield T, img
        return {"camera": ds.camera, "board": ds.board, "noise": ds.noise, "robot_loop": robot_loop}
    if file == "docs/multi-camera.md":
        from rwhe.datasets.multi import write_multi_dataset
        from rwhe.datasets.synthetic_multi import stereo_rig
        write_multi_dataset(stereo_rig(0, n_captures=8)[0], cwd / "rig.yaml")
    if file == "docs/kinematics.md":
        _kinematics_files(cwd)
    if file == "docs/check.md":
        _copy(a["dir"] / "d.yaml", cwd / "cell3" / "dataset.yaml")
    if file == "docs/exchange.md":
        from rwhe.io import exchange
        (cwd / "calibration" / "build").mkdir(parents=True)
        exchange.write_visp_pose(cwd / "calibration" / "build" / "eMc.yaml", a["result"].X)
        _copy(a["dir"] / "result.json", cwd / "result.json")
    if file == "docs/locate.md":
        _copy(a["dir"] / "result.json", cwd / "result.json")
        c = ds.captures[0]
        return {"T_base_tool": c.tool_pose, "corners": c.corners, "board": ds.board, "camera": ds.camera,
                "T_co": a["views"][0], "S_co": np.diag([1e-6] * 3 + [1e-8] * 3)}
    if file == "docs/opencv.md":
        B = truth.tool_poses                                      # T_base_tool (gripper2base)
        C = np.stack(a["views"])                                  # T_camera_board (target2cam)
        W = np.stack([invert(T) for T in C])                      # the board is the world: world2cam = inv
        Bi = np.stack([invert(T) for T in B])
        return {"R_g2b": list(B[:, :3, :3]), "t_g2b": list(B[:, :3, 3:]), "R_t2c": list(C[:, :3, :3]),
                "t_t2c": list(C[:, :3, 3:]), "R_world2cam": list(C[:, :3, :3]), "t_world2cam": list(C[:, :3, 3:]),
                "R_base2gripper": list(Bi[:, :3, :3]), "t_base2gripper": list(Bi[:, :3, 3:]), "_W": W}
    return {}


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes())


# --------------------------------------------------------------------------- yaml and file samples

def _base_doc(a) -> dict:
    return yaml.safe_load((a["dir"] / "d.yaml").read_text())


def _parse(doc: dict, cwd: Path, detect: bool = False):
    from rwhe.datasets.format import parse_dataset
    return parse_dataset(doc, source="block", base_dir=cwd, detect=detect, min_captures=1)


def _render_for(doc: dict, path: Path) -> None:
    """An image of the document's board as its camera sees it from 0.5 m, frontal."""
    import cv2

    from rwhe.datasets.format import parse_dataset
    from rwhe.vision.render import render_board
    caps = [{"tool_pose": doc["captures"][0]["tool_pose"], "board_pose": [0, 0, 1, 0, 0, 0]}] * 3
    head = parse_dataset({**doc, "captures": caps}, source="head", base_dir=path.parent,
                         detect=False)
    T = np.eye(4)
    T[:3, 3] = [-head.board.center[0], -head.board.center[1], 0.5]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), render_board(head.board, head.camera, T, supersample=1))


def check_dataset_file(block: Block, a, cwd: Path) -> None:
    """A complete dataset file: written where its python neighbours read it, its images made, loaded, validated."""
    from rwhe.datasets.format import read_dataset
    from rwhe.estimation.batch import SolveOptions, validate
    path = cwd / "cell3" / "dataset.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(block.text)
    doc = yaml.safe_load(block.text)
    for c in doc["captures"]:
        if "image" in c and not (path.parent / c["image"]).exists():
            _render_for(doc, path.parent / c["image"])
    ds = read_dataset(path)
    assert len(ds.captures) == len(doc["captures"])
    validate(ds, SolveOptions())


def check_board_lines(block: Block, a, cwd: Path) -> None:
    base = _base_doc(a)
    base["units"] = {"length": "m", "angle": "deg"}
    for c in base["captures"]:
        c.pop("corners")
        c["board_pose"] = np.eye(4).tolist()
    for line in block.text.splitlines():
        board = yaml.safe_load(line)["board"]
        assert _parse({**base, "board": board}, cwd).board.type == board["type"]


def check_kinematics(block: Block, a, cwd: Path) -> None:
    frag = yaml.safe_load(block.text)
    base = _base_doc(a)
    base["robot"] = {"pose_format": "matrix"}
    n = 6 if "model" in frag["kinematics"] else len(frag["kinematics"]["dh"])
    caps = frag.get("captures") or [{"joints": [0.0] * n, "corners": base["captures"][0]["corners"]}]
    for c in caps:
        if "image" in c:                                      # read only when detected: any image will do
            _copy(a["dir"] / "view0.png", cwd / c["image"])
    ds = _parse({**base, "kinematics": frag["kinematics"], "captures": caps}, cwd)
    assert ds.captures[0].tool_pose.shape == (4, 4)


def check_dataset_head(block: Block, a, cwd: Path) -> None:
    from rwhe.estimation.batch import solve
    ds = _parse({**_base_doc(a), **yaml.safe_load(block.text)}, cwd)
    assert ds.formulation == "motion_pairs"
    assert solve(ds).X.shape == (4, 4)


def check_markers_file(block: Block, a, cwd: Path) -> None:
    from rwhe.estimation.robot_world import read_markers
    (cwd / "cell_markers.yaml").write_text(block.text)
    assert len(read_markers(cwd / "cell_markers.yaml").ids) == 3


def check_halcon_pose_file(block: Block, a, cwd: Path) -> None:
    from rwhe.io.exchange import read_halcon_pose
    (cwd / "tool_in_cam_pose.dat").write_text(block.text)
    assert read_halcon_pose(cwd / "tool_in_cam_pose.dat")[:3, 3].tolist() == [0.280164, 0.150644, 1.7554]


def _kinematics_files(cwd: Path) -> None:
    """The files docs/kinematics.md and dataset-format.md name: a UR5e as UR YAML, calibration.conf and
    URDF, a Panda URDF, a result holding a calibrated chain, kinematics files, a dataset file."""
    from test_kinematics_forms import UR5E_YAML, _panda_urdf, _ur_urdf

    from rwhe.robot.chain import from_dh
    from rwhe.robot.kinematics import robot
    from rwhe.robot.ur import DELTA_KEYS

    p = np.zeros(42)
    p[20:27] = [1e-4, 0, 0, 2e-4, 0, 1e-4, 1e-3]
    chain = from_dh(robot("UR5e")).perturbed(p).to_dict()
    files = {"my_robot_calibration.yaml": yaml.safe_dump(UR5E_YAML), "robot.urdf": _ur_urdf(UR5E_YAML),
             "calibration.conf": "[mounting]\n" + "".join(f"{k} = [0, 0, 0, 0, 0, 0]\n" for k in DELTA_KEYS),
             "panda.urdf": _panda_urdf(),
             "result.json": json.dumps({"format": "rwhe-result/1", "kinematics": chain}),
             "calibrated.json": json.dumps({"format": "rwhe-result/1", "kinematics": chain}),
             "kinematics.yaml": yaml.safe_dump({"units": {"length": "m"}, "kinematics": {"chain": chain}}),
             "fr3_calibrated.yaml": yaml.safe_dump({"kinematics": {"model": "FR3"}}),
             "dataset.yaml": yaml.safe_dump({"kinematics": {"model": "UR5e"}})}
    for name, text in files.items():
        if not (cwd / name).exists():
            (cwd / name).write_text(text)


def check_kinematics_doc(block: Block, a, cwd: Path) -> None:
    """A kinematics sample: a UR YAML or calibration.conf file read as such, else each kinematics
    section (one per line where every line is one) read into a chain, the files it names present."""
    from rwhe.robot.chain import Chain
    from rwhe.robot.kinematics import robot
    from rwhe.robot.ur import read_calibration_conf, read_ur_yaml

    _kinematics_files(cwd)
    if block.first.startswith("# my_robot_calibration.yaml"):
        (cwd / "sample.yaml").write_text(block.text)
        q = np.random.default_rng(0).uniform(-3, 3, (20, 6))
        assert np.abs(read_ur_yaml(cwd / "sample.yaml").forward(q) - robot("UR5e").forward(q)).max() < 1e-9
        return
    if block.first == "[mounting]":
        (cwd / "sample.conf").write_text(block.text)
        assert read_calibration_conf(cwd / "sample.conf", "UR5").joints[1].d > 100
        return
    lines = [ln for ln in block.text.splitlines() if ln.strip()]
    docs = [yaml.safe_load(ln) for ln in lines] if all(ln.startswith("kinematics:") for ln in lines) \
        else [yaml.safe_load(block.text)]
    for frag in docs:
        base = _base_doc(a)
        base.update({k: v for k, v in frag.items() if k in ("units", "robot")})
        base["units"] = {**base.get("units", {}), **frag.get("units", {})}
        ds = _parse({**base, "kinematics": frag["kinematics"]}, cwd)
        assert isinstance(ds.kinematics, Chain) and np.all(np.isfinite(ds.kinematics.forward(
            np.zeros(ds.kinematics.dof))))


CHECKS = {
    ("docs/dataset-format.md", "format: rwhe-dataset/1"): check_dataset_file,
    ("docs/dataset-format.md", "board: {type: chessboard, cols: 9, rows: 6, square: 0.025}"): check_board_lines,
    ("docs/dataset-format.md", "kinematics:"): check_kinematics,
    ("docs/locate.md", "format: rwhe-dataset/1"): check_dataset_head,
    ("docs/markers.md", "dictionary: DICT_4X4_50            # OpenCV predefined dictionary the markers were "
                        "printed from"): check_markers_file,
    ("docs/exchange.md", "# Used representation type:"): check_halcon_pose_file,
    ("docs/dataset-format.md", "kinematics: {ur_calibration: my_robot_calibration.yaml}       # "
                               "ur_calibration's kinematics YAML"): check_kinematics_doc,
}
CHECKS.update({("docs/kinematics.md", b.first): check_kinematics_doc for b in blocks("docs/kinematics.md")
               if b.lang in ("yaml", "ini")})
# files whose blocks read what a later block of theirs writes: that block first
FIRST = {"docs/dataset-format.md": "format: rwhe-dataset/1"}


# --------------------------------------------------------------------------- running

def _run_cli(words: list[str], places: dict) -> int:
    from rwhe.cli import main
    argv = []
    for w in words[1:]:
        argv += places.get((words[1], w)) or places.get(w, [w])
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def _quick(file: str, key: str, text: str) -> str:
    for old, new in QUICK.get((file, key), []):
        assert old in text, (file, key, old)
        text = text.replace(old, new)
    return text


def run_block(block: Block, a, cwd: Path, places: dict, names: dict, ran: set) -> None:
    key = (block.file, block.first)
    if key in NOT_RUN:
        ran.add(key)
        return
    if key in CHECKS:
        ran.add(key)
        CHECKS[key](block, a, cwd)
        return
    if block.lang == "python":
        if key in QUICK:
            ran.add(key)
        code = _quick(block.file, block.first, block.text)
        exec(compile(code, f"{block.file} block {block.index}", "exec"), {"__name__": "__main__", **names})
        return
    if block.lang == "yaml":
        raise AssertionError(f"{block.file} block {block.index}: a yaml block with no check: add one to CHECKS "
                             "or list it in NOT_RUN with the reason")
    lines = shell_lines(block.text)
    assert lines, f"{block.file} block {block.index}: nothing to run; list it in NOT_RUN with the reason"
    for words in lines:
        run_line(block.file, words, places, ran)


def run_line(file: str, words: list[str], places: dict, ran: set) -> None:
    line = " ".join(words)                  # the key: the words, quotes dropped
    key = (file, line)
    if key in NOT_RUN:
        ran.add(key)
        return
    assert line.startswith("rwhe "), f"{file}: {line!r} is not an rwhe command; list it in NOT_RUN with the reason"
    if key in QUICK:
        ran.add(key)
        words = shlex.split(_quick(file, line, shlex.join(words)))
    code = _run_cli(words, places)
    assert code == 0, f"{file}: {line!r} exited {code}"


@pytest.mark.parametrize("file", DOC_FILES)
def test_every_code_block_runs(file, assets, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ran: set = set()
    names = _names(file, assets, tmp_path)
    places = _placeholders(file, assets)
    todo = blocks(file)
    first = [b for b in todo if b.first == FIRST.get(file)]
    for b in first + [b for b in todo if b not in first]:
        run_block(b, assets, tmp_path, places, names, ran)
    if file == "README.md":
        for line in table_commands(file):
            run_line(file, shlex.split(line), places, ran)
        assert (tmp_path / "result.json").exists() and (tmp_path / "b.png").exists()
    stale = {k for k in list(NOT_RUN) + list(QUICK) if k[0] == file} - ran
    assert not stale, f"NOT_RUN or QUICK entries that match no block or line of {file}: {sorted(stale)}"


def test_every_doc_file_is_covered():
    assert {k[0] for k in NOT_RUN} | {k[0] for k in CHECKS} <= set(DOC_FILES)
    assert "docs/study.md" in DOC_FILES and len(DOC_FILES) == 1 + len(list((ROOT / "docs").glob("*.md")))


@pytest.mark.slow
def test_readme_demo_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run_cli(["rwhe", "demo"], {}) == 0
    assert (tmp_path / "demo_result.json").exists() and (tmp_path / "demo.rrd").exists()


@pytest.mark.slow
def test_study_python_block_runs_as_a_script_with_dask_workers(tmp_path):
    """As written (two Dask worker processes, which import the script again: the __main__ guard), one trial."""
    block = next(b for b in blocks("docs/study.md") if b.lang == "python")
    (tmp_path / "s.py").write_text(block.text.replace("trials=50", "trials=1"))
    subprocess.run([sys.executable, "s.py"], cwd=tmp_path, check=True, timeout=300)
    assert (tmp_path / "study" / "summary.csv").exists()
