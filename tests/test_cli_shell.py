"""The command line as a shell user meets it (issue 12, items 4, 9, 10, 11, 14, 19, 20, 21, 25):
output paths refused before any work, one line for every failure (Ctrl-C, a closed pipe, an
unexpected error), clean warnings, progress on stderr, atomic recordings, --spawn and view
without a display, --stop-at and --incremental --outliers drop."""

from __future__ import annotations

import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import rwhe.cli as cli
from rwhe.cli import console, main
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate

RWHE = [sys.executable, "-m", "rwhe.cli"]
SOLVE = importlib.import_module("rwhe.solve")      # rwhe.solve is the function; this is its module


@pytest.fixture
def data(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=8, seed=4)
    path = tmp_path / "data.yaml"
    write_dataset(ds, path)
    return path


@pytest.fixture
def no_work(monkeypatch):
    """Any load or solve fails the test: the refusals must come before any work."""
    import rwhe.datasets

    def boom(*a, **k):
        raise AssertionError("work started before the output paths were checked")
    monkeypatch.setattr(rwhe.datasets, "load", boom)
    monkeypatch.setattr(SOLVE, "solve", boom)


def _err(capsys):
    return capsys.readouterr().err


# -- item 4: an output that is an input --------------------------------------------------------------


@pytest.mark.parametrize("link", ["same", "hard", "symlink", "relative"])
def test_out_equal_to_the_input_is_refused(tmp_path, data, capsys, no_work, link, monkeypatch):
    before = data.read_bytes()
    out = str(data)
    if link == "hard":
        out = str(tmp_path / "hard.yaml")
        os.link(data, out)
    elif link == "symlink":
        out = str(tmp_path / "sym.yaml")
        os.symlink(data, out)
    elif link == "relative":
        monkeypatch.chdir(tmp_path)
        out = "./sub/../data.yaml"
        (tmp_path / "sub").mkdir()
    assert main(["calibrate", str(data), "--out", out]) == 2
    assert _err(capsys) == (f"rwhe: error: {out}: --out: is the input file {data}; refusing to overwrite it "
                            "(write the output elsewhere)\n")
    assert data.read_bytes() == before


@pytest.mark.parametrize("argv", [
    ["calibrate", "{data}", "--rrd", "{data}"],
    ["compare", "{data}", "--json", "{data}"],
    ["detect", "{data}", "--json", "{data}"],
    ["convert", "{data}", "{data}", "--to", "rwhe"],
    ["calibrate", "{folder}", "--out", "{folder}/dataset.yaml"],
])
def test_every_writer_refuses_to_overwrite_its_input(tmp_path, data, capsys, no_work, argv):
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "dataset.yaml").write_bytes(data.read_bytes())
    argv = [a.format(data=data, folder=folder) for a in argv]
    assert main(argv) == 2
    err = _err(capsys)
    assert err.count("\n") == 1 and "refusing to overwrite it" in err, err
    assert data.read_bytes() == (folder / "dataset.yaml").read_bytes()


# -- item 9: every output path, before any work ---------------------------------------------------------


def test_output_paths_are_checked_before_any_work(tmp_path, data, capsys, no_work):
    folder = tmp_path / "folder"
    folder.mkdir()
    cases = [
        (["calibrate", str(data), "--out", str(folder)], f"{folder}: --out: is a folder; give a file name"),
        (["calibrate", str(data), "--out", f"{data}/x.json"],
         f"{data}/x.json: --out: cannot be created: {data} is a file, not a folder"),
        (["calibrate", str(data), "--out", "/proc/rwhe-x.json"],
         "/proc/rwhe-x.json: --out: cannot write in /proc: "),
        (["calibrate", str(data), "--out", str(tmp_path / "r.json"), "--rrd", str(folder)],
         f"{folder}: --rrd: is a folder; give a file name"),
        (["calibrate", str(data), "--out", str(tmp_path / "r.json"), "--rrd", str(tmp_path / "r.json")],
         f"{tmp_path / 'r.json'}: --rrd: is also the --out output; give them different names"),
        (["board", "--type", "chessboard", "--cols", "7", "--rows", "5", "--square", "20mm", "--out", str(folder)],
         f"{folder}: --out: is a folder; give a file name"),
        (["simulate", "--out", str(tmp_path / "s.yaml"), "--truth", str(folder)],
         f"{folder}: --truth: is a folder; give a file name"),
        (["study", "--out", str(data)], f"{data}: --out: is a file; expected a folder"),
        (["intrinsics", str(data), "--json", str(folder)], f"{folder}: --json: is a folder; give a file name"),
    ]
    for argv, want in cases:
        assert main(argv) == 2, argv
        err = _err(capsys)
        assert err.startswith(f"rwhe: error: {want}") and err.count("\n") == 1, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.yaml", "folder"]      # nothing written


def test_a_read_only_file_is_not_replaced(tmp_path, data, capsys, no_work):
    if os.geteuid() == 0:
        pytest.skip("root may write read-only files")
    out = tmp_path / "r.json"
    out.write_text("GOOD")
    out.chmod(0o444)
    assert main(["calibrate", str(data), "--out", str(out)]) == 2
    assert _err(capsys) == f"rwhe: error: {out}: --out: is read-only\n"


def test_a_new_folder_for_the_output_is_still_created(tmp_path, data, capsys):
    out = tmp_path / "new" / "deeper" / "r.json"
    assert main(["calibrate", str(data), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["format"] == "rwhe-result/1"
    assert not [p for p in tmp_path.rglob(".rwhe-probe-*")]


# -- item 10: no display ------------------------------------------------------------------------------


def test_spawn_and_view_without_a_display(tmp_path, data, capsys, monkeypatch, no_work):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["calibrate", str(data), "--spawn"]) == 2
    assert _err(capsys) == ("rwhe: error: --spawn: no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY "
                            "are unset); write a recording with --rrd FILE and serve it with: rwhe view FILE --web\n")
    rrd = tmp_path / "a.rrd"
    rrd.write_bytes(b"x")
    assert main(["view", str(rrd)]) == 2
    assert _err(capsys) == (f"rwhe: error: {rrd}: view: no display to open the native viewer on (DISPLAY and "
                            f"WAYLAND_DISPLAY are unset); serve the web viewer instead: rwhe view {rrd} --web\n")


# -- item 11: Ctrl-C -----------------------------------------------------------------------------------


@pytest.mark.skipif(os.name != "posix", reason="a FIFO and SIGALRM")
def test_interrupted_recording_worker_leaves_the_old_one(tmp_path, data, capsys, monkeypatch):
    """The batch recording's worker process (rwhe.viz.background), interrupted while it writes: it
    blocks reading a capture's image, a FIFO nobody writes, when Ctrl-C (here SIGALRM) comes."""
    from dataclasses import replace

    from rwhe.viz.background import RecordingWorker
    fifo = tmp_path / "image.png"
    os.mkfifo(fifo)
    real = RecordingWorker.write

    def write(self, result, dataset, path):
        dataset = dataset.replace(captures=tuple(replace(c, image=str(fifo)) for c in dataset.captures))
        signal.setitimer(signal.ITIMER_REAL, 1.0)
        return real(self, result, dataset, path)

    def interrupt(*_):
        raise KeyboardInterrupt
    monkeypatch.setattr(RecordingWorker, "write", write)
    old = signal.signal(signal.SIGALRM, interrupt)
    rrd = tmp_path / "run.rrd"
    rrd.write_text("OLD")
    try:
        assert main(["calibrate", str(data), "--rrd", str(rrd)]) == 130
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert _err(capsys) == f"rwhe: interrupted while recording {rrd}\n"
    assert rrd.read_text() == "OLD"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.yaml", "image.png", "run.rrd"]


@pytest.mark.parametrize("incremental", [False, True])
def test_interrupted_recording_leaves_the_old_one(tmp_path, data, capsys, monkeypatch, incremental):
    """In this process: the session's recording, and the batch's where no worker can be started."""
    import rwhe.viz.background
    from rwhe.viz.recording import Recorder
    monkeypatch.setattr(rwhe.viz.background, "start_recording", lambda: None)
    calls = []
    real = Recorder.log_capture_frame          # called once a capture, by the batch and the session

    def log_capture_frame(self, *a, **k):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(self, *a, **k)
    monkeypatch.setattr(Recorder, "log_capture_frame", log_capture_frame)
    rrd = tmp_path / "run.rrd"
    rrd.write_text("OLD")
    argv = ["calibrate", str(data), "--rrd", str(rrd)] + (["--incremental"] if incremental else [])
    assert main(argv) == 130
    assert _err(capsys) == ("rwhe: interrupted while solving\n" if incremental else
                            f"rwhe: interrupted while recording {rrd}\n")
    assert rrd.read_text() == "OLD"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.yaml", "run.rrd"]


def test_a_finished_recording_is_a_rerun_file(tmp_path, data, capsys):
    rrd = tmp_path / "run.rrd"
    assert main(["calibrate", str(data), "--rrd", str(rrd)]) == 0
    assert rrd.read_bytes()[:3] == b"RRF" and rrd.stat().st_size > 1000
    assert oct(rrd.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.yaml", "run.rrd"]


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def _sigint_default():
    """In the child before exec: SIGINT as a terminal gives it. A shell without job control starts background
    commands with SIGINT ignored, and a process inherits that (CPython then installs no KeyboardInterrupt
    handler): under such a harness the study below ran its 400 trials to the end."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_is_one_line_and_exit_130(tmp_path):
    p = subprocess.Popen(RWHE + ["study", "--workers", "0", "--trials", "400", "--captures", "8", "--plans",
                                 "random", "--no-plots", "--out", str(tmp_path / "study")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=_sigint_default)
    try:
        first = p.stdout.readline()          # the study's header: the trials are about to run
        assert first.startswith("rwhe study: "), first
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        err = p.stderr.read()
        code = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    lines = [ln for ln in err.splitlines() if not ln.startswith("rwhe: study trials: ")]
    assert code == 130 and lines == ["rwhe: interrupted while study trials"], (code, err)
    assert not (tmp_path / "study").exists()


def test_the_entry_point_ends_an_interrupted_run_with_130_after_the_exit_functions(monkeypatch):
    """rwhe.cli.run: after a Ctrl-C, os._exit(130) once the atexit functions have run (CPython's flag of an
    unhandled KeyboardInterrupt, set although main handled it, had made the process re-raise SIGINT: -2 in 3
    of 30 interrupted studies under strace); any other status through sys.exit."""
    import atexit
    ran, exits = [], []
    monkeypatch.setattr(cli, "main", lambda: cli.EXIT_INTERRUPTED)
    monkeypatch.setattr(atexit, "_run_exitfuncs", lambda: ran.append("atexit"))
    monkeypatch.setattr(os, "_exit", lambda code: exits.append(code))
    cli.run()
    assert ran == ["atexit"] and exits == [130]
    monkeypatch.setattr(cli, "main", lambda: 2)
    with pytest.raises(SystemExit) as e:
        cli.run()
    assert e.value.code == 2 and exits == [130]


# -- item 14: one line for anything unexpected ------------------------------------------------------------


def test_unexpected_error_is_one_line_and_debug_gives_the_traceback(data, capsys, monkeypatch):

    def broken(*a, **k):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(SOLVE, "solve", broken)
    assert main(["calibrate", str(data), "--no-check"]) == 1
    assert _err(capsys) == ("rwhe: internal error while solving: ZeroDivisionError: float division by zero "
                            "(run again with --debug for the traceback)\n")
    assert main(["calibrate", str(data), "--no-check", "--debug"]) == 1
    err = _err(capsys)
    assert err.startswith("Traceback (most recent call last):") and "in broken" in err
    assert err.endswith("rwhe: internal error while solving: ZeroDivisionError: float division by zero\n")
    assert main(["--debug", "calibrate", str(data), "--no-check"]) == 1
    assert _err(capsys).startswith("Traceback")


def test_a_closed_pipe_is_quiet(data):
    p = subprocess.Popen(RWHE + ["calibrate", str(data)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()                          # like `rwhe calibrate ... | head -0`
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141 and err == "", err


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    from rwhe import __version__
    assert capsys.readouterr().out == f"rwhe {__version__}\n"


# -- item 19: --stop-at and --incremental -----------------------------------------------------------------


def test_stop_at_alone_is_refused(data, capsys, no_work):
    assert main(["calibrate", str(data), "--stop-at", "0.2mm,0.05deg"]) == 2
    assert _err(capsys) == ("rwhe: error: --stop-at: only means something with --incremental (it reports the "
                            "capture at which the worst sigmas fall below the target)\n")


def test_incremental_drops_outliers_and_reports_stop_at(tmp_path, capsys):
    ds, truth = simulate("eye_in_hand", n_captures=25, seed=3, outlier_fraction=0.12)
    path = tmp_path / "o.yaml"
    write_dataset(ds, path)
    names = sorted(ds.captures[i].name for i in truth.outliers)
    assert len(names) == 3
    inc, batch = tmp_path / "inc.json", tmp_path / "batch.json"
    assert main(["calibrate", str(path), "--outliers", "drop", "--out", str(batch)]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(path), "--incremental", "--outliers", "drop", "--stop-at", "0.5mm,0.1deg",
                 "--out", str(inc)]) == 0
    out = capsys.readouterr().out
    a, b = json.loads(inc.read_text()), json.loads(batch.read_text())
    assert a["incremental"]["dropped"] == names
    assert sorted(o["name"] for o in a["outliers"]) == names
    assert all(o["reason"].startswith("dropped: robot pose inconsistent") for o in a["outliers"])
    for k in a["poses"]:
        np.testing.assert_allclose(a["poses"][k], b["poses"][k], atol=1e-9)
    met = a["incremental"]["stop_at"]["met_at_capture"]
    assert isinstance(met, int) and 3 <= met <= 22
    assert f"stop-at 0.5 mm, 0.1 deg: met after capture {met} of 22\n" in out
    assert main(["calibrate", str(path), "--incremental", "--outliers", "drop", "--stop-at", "1um,0.001deg"]) == 0
    assert "stop-at 0.001 mm, 0.001 deg: not met with all 22 captures (worst sigmas at the end: " \
        in capsys.readouterr().out


# -- item 20: warnings, one clean line each --------------------------------------------------------------


def _image_dataset(tmp_path, n_bad=1, corrupt_png=False):
    """8 synthetic captures with corners, plus image captures that give no detection."""
    ds, _ = simulate("eye_in_hand", n_captures=8, seed=4)
    path = tmp_path / "img.yaml"
    write_dataset(ds, path)
    doc = yaml.safe_load(path.read_text())
    for k in range(n_bad):
        img = tmp_path / f"grey{k}.png"
        cv2.imwrite(str(img), np.full((24, 32), 128, np.uint8))      # small: fails at once on its size
        if corrupt_png:
            b = bytearray(img.read_bytes())
            b[len(b) // 2] ^= 0xFF
            img.write_bytes(bytes(b))
        doc["captures"].append({"tool_pose": doc["captures"][0]["tool_pose"], "image": img.name})
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_warnings_are_one_clean_line(tmp_path):
    path = _image_dataset(tmp_path)
    script = f"""
import importlib, sys
import numpy as np
S = importlib.import_module("rwhe.solve")
real = S.solve
def noisy(*a, **k):
    np.log(np.zeros(1))
    np.log(np.zeros(1))
    return real(*a, **k)
S.solve = noisy
from rwhe.cli import main
sys.exit(main(["calibrate", {str(path)!r}, "--no-check"]))
"""
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == [
        f"rwhe: warning: {tmp_path / 'grey0.png'}: capture 8: dropped: image is 32x24 but the camera's "
        "image_size is 1280x960",
        "rwhe: warning: numerical problem: divide by zero encountered in log"], p.stderr


def test_no_libpng_lines(tmp_path):
    path = _image_dataset(tmp_path, corrupt_png=True)
    p = subprocess.run(RWHE + ["detect", str(path)], capture_output=True, text=True, timeout=120)
    assert "libpng error" not in p.stderr, p.stderr
    assert p.stderr.splitlines() == [f"rwhe: warning: {tmp_path / 'grey0.png'}: capture 8: skipped: image could "
                                     "not be decoded"], p.stderr


# -- item 21: progress ------------------------------------------------------------------------------------


def test_progress_lines_on_stderr_and_quiet(tmp_path, capsys, monkeypatch):
    path = _image_dataset(tmp_path, n_bad=3)
    monkeypatch.setattr(console, "PROGRESS_DELAY_S", 0.0)
    assert main(["detect", str(path)]) == 1          # 1: no image detected
    err = [ln for ln in _err(capsys).splitlines() if not ln.startswith("rwhe: warning: ")]
    assert err[0] == "rwhe: detecting the board: 0/3"
    assert err[-1].startswith("rwhe: detecting the board: 3/3 done in ") and err[-1].endswith(" s")
    assert main(["detect", str(path), "--quiet"]) == 1
    assert not [ln for ln in _err(capsys).splitlines() if not ln.startswith("rwhe: warning: ")]
    # the library itself prints nothing
    import warnings

    from rwhe.datasets import load
    from rwhe.vision.detection import detect_captures
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        detect_captures(load(path, detect=False))
    assert capsys.readouterr() == ("", "")


def test_progress_bar_on_a_terminal_and_the_hook(monkeypatch):
    import io

    from rwhe import progress

    class Tty(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setattr(console, "PROGRESS_DELAY_S", 0.0)
    s = Tty()
    pr = console.ProgressPrinter(s)
    clock = iter([0.0, 1.0, 2.0, 2.5])
    pr.clock = lambda: next(clock)
    for d in range(3):
        pr("split check (halves)", d, 2)
    assert s.getvalue() == ("\rrwhe: split check (halves): [....................] 0/2\x1b[K"
                            "\rrwhe: split check (halves): [##########..........] 1/2\x1b[K"
                            "\rrwhe: split check (halves): [####################] 2/2 done in 2.0 s\x1b[K\n")
    seen = []
    old = progress.set_hook(lambda *a: seen.append(a))
    try:
        assert list(progress.track("ab", 2, "t")) == ["a", "b"]
    finally:
        progress.set_hook(old)
    assert seen == [("t", 0, 2), ("t", 1, 2), ("t", 2, 2)] and progress.current() == "t"


def test_quick_runs_print_no_progress(data, capsys):
    assert main(["calibrate", str(data), "--split-check", "--estimate-noise"]) == 0
    assert _err(capsys) == ""


# -- item 25: YAML where the name says so, the demo's viewer hint ---------------------------------------------


def test_yaml_named_outputs_are_yaml(tmp_path, capsys):
    truth = tmp_path / "t.yaml"
    assert main(["simulate", "--captures", "8", "--setup", "eye_to_hand", "--out", str(tmp_path / "s.yaml"),
                 "--truth", str(truth)]) == 0
    assert not truth.read_text().startswith("{")
    assert yaml.safe_load(truth.read_text())["format"] == "rwhe-truth/1"
    res = tmp_path / "r.yaml"
    assert main(["calibrate", str(tmp_path / "s.yaml"), "--out", str(res)]) == 0
    out = tmp_path / "o.yaml"
    assert main(["locate-object", str(res), "--object-pose", "0 0 500 0 0 0", "--pose-format", "xyz_rotvec",
                 "--length-unit", "mm", "--out", str(out)]) == 0
    assert not out.read_text().startswith("{")
    assert yaml.safe_load(out.read_text())["format"] == "rwhe-locate/1"


def test_demo_points_at_rwhe_view(tmp_path, capsys, monkeypatch):
    import rwhe.datasets
    import rwhe.viz
    ds, _ = simulate("eye_in_hand", n_captures=8, seed=4)
    real = SOLVE.solve
    monkeypatch.setattr(rwhe.datasets, "load", lambda path, **kw: ds)   # the demo passes log=print
    monkeypatch.setattr(SOLVE, "solve", lambda d, *a, **k: real(d))
    monkeypatch.setattr(rwhe.viz, "record_result", lambda r, d, p, worker=None: Path(p).write_text("rrd"))
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    assert "wrote demo.rrd (open it with: rwhe view demo.rrd, or rwhe view demo.rrd --web)\n" \
        in capsys.readouterr().out


def test_every_output_option_is_checked():
    """Each subcommand's file-writing options are declared outputs (rwhe.cli.args.add_output), which
    check_before_work checks."""
    import argparse
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, p in sub.choices.items():
        for a in p._actions:
            if a.dest in ("out", "rrd", "svg", "json", "truth", "output") and not isinstance(
                    a, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
                if a.dest not in [dest for dest, *_ in p.get_default("outputs") or ()]:
                    missing.append(f"{name} {a.dest}")
    assert missing == []


@pytest.mark.slow
def test_ctrl_c_at_the_terminal_with_dask_workers(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group: the workers must not print tracebacks."""
    pytest.importorskip("distributed")
    # trials enough that the study still runs 8 s in on a fast machine (400 had finished by then: exit 0)
    p = subprocess.Popen(RWHE + ["study", "--workers", "1", "--trials", "100000", "--captures", "8", "--plans",
                                 "random", "--no-plots", "--out", str(tmp_path / "study")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                         start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                         preexec_fn=_sigint_default)
    try:
        assert p.stdout.readline().startswith("rwhe study: ")
        time.sleep(8)                         # the cluster is up and running trials
        os.killpg(p.pid, signal.SIGINT)
        err = p.stderr.read()
        code = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert code == 130 and "Traceback" not in err, err
    assert err.splitlines()[-1] == "rwhe: interrupted while study trials", err
