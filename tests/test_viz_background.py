"""The recording worker (rwhe.viz.background): the same recording as in this process, and no file
where it is cancelled, interrupted or fails."""

from __future__ import annotations

import os
import signal
import sys
from dataclasses import replace

import pytest

import rwhe
from rwhe.datasets.synthetic import simulate
from rwhe.viz import record_result, start_recording
from rwhe.viz.background import _package_folders

pytest.importorskip("rerun")
from test_viz import read_steps  # noqa: E402  (rerun's reader, as tests/test_viz.py reads recordings)


@pytest.fixture(scope="module")
def solved():
    ds, _ = simulate("eye_to_hand", n_captures=5, seed=2)
    return ds, rwhe.solve(ds)


def _content(path) -> dict:
    """:func:`read_steps` without what differs between any two runs (row ids, the start time)."""
    skip = {"rerun.controls.RowId", "RecordingInfo:start_time"}
    return {ent: {step: [{c: v for c, v in row.items() if c not in skip} for row in rows]
                  for step, rows in steps.items()} for ent, steps in read_steps(path).items()}


def test_the_worker_writes_the_recording_this_process_would(tmp_path, solved):
    ds, res = solved
    record_result(res, ds, tmp_path / "here.rrd")
    worker = start_recording()
    assert worker.write(res, ds, tmp_path / "there.rrd") is True
    assert worker._proc.returncode == 0
    here, there = _content(tmp_path / "here.rrd"), _content(tmp_path / "there.rrd")
    assert set(here) == set(there) and len(here) > 20
    for ent in here:
        assert here[ent] == there[ent], ent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here.rrd", "there.rrd"]


def test_a_cancelled_worker_is_gone():
    worker = start_recording()
    worker.cancel()                         # before it has finished its imports: stopped, not waited for
    assert worker._proc.returncode is not None
    worker.cancel()                         # once done, a no-op
    with pytest.raises(RuntimeError, match="already been used"):
        worker.write(None, None, "x.rrd")


def test_a_failing_worker_leaves_nothing_and_this_process_records(tmp_path, solved, monkeypatch):
    import rwhe.viz.background as bg
    ds, res = solved
    worker = start_recording()
    assert worker.write(None, ds, tmp_path / "x.rrd") is False     # the worker's record_result failed
    assert worker._proc.returncode == 1 and list(tmp_path.iterdir()) == []
    monkeypatch.setattr(bg, "_BOOT", "import sys; sys.exit(3)")   # a worker that cannot even start its work
    worker = start_recording()
    record_result(res, ds, tmp_path / "x.rrd", worker=worker)      # written by this process instead
    assert worker._proc.returncode == 3
    assert (tmp_path / "x.rrd").read_bytes()[:3] == b"RRF"
    assert [p.name for p in tmp_path.iterdir()] == ["x.rrd"]


def test_a_module_in_the_current_folder_shadows_nothing_in_the_worker(tmp_path, solved, monkeypatch):
    """``python -c`` puts the current folder first on the path; the worker takes this process's path."""
    ds, res = solved
    (tmp_path / "rerun.py").write_text("raise ImportError('the wrong rerun')\n")
    monkeypatch.chdir(tmp_path)
    worker = start_recording()
    assert worker.write(res, ds, tmp_path / "x.rrd") is True
    assert (tmp_path / "x.rrd").read_bytes()[:3] == b"RRF"


def test_a_result_that_does_not_pickle_is_recorded_here(tmp_path, solved):
    ds, res = solved
    odd = replace(res, extra={**res.extra, "callback": lambda: None})
    worker = start_recording()
    assert worker.write(odd, ds, tmp_path / "x.rrd") is False      # the worker stopped, nothing written
    assert worker._proc.returncode is not None and list(tmp_path.iterdir()) == []
    worker = start_recording()
    record_result(odd, ds, tmp_path / "x.rrd", worker=worker)      # falls back to this process
    assert (tmp_path / "x.rrd").read_bytes()[:3] == b"RRF"


@pytest.mark.skipif(os.name != "posix", reason="a FIFO and SIGALRM")
def test_an_interrupted_worker_leaves_the_old_recording(tmp_path, solved):
    """Interrupted while the worker writes (it blocks reading a capture's image, a FIFO nobody writes):
    the worker is stopped, removes its unfinished file, and the earlier recording stays."""
    ds, res = solved
    fifo = tmp_path / "image.png"
    os.mkfifo(fifo)
    ds = ds.replace(captures=tuple(replace(c, image=str(fifo)) for c in ds.captures))
    rrd = tmp_path / "run.rrd"
    rrd.write_text("OLD")

    def interrupt(*_):
        raise KeyboardInterrupt
    old = signal.signal(signal.SIGALRM, interrupt)
    worker = start_recording()
    try:
        signal.setitimer(signal.ITIMER_REAL, 1.0)
        with pytest.raises(KeyboardInterrupt):
            worker.write(res, ds, rrd)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert worker._proc.returncode not in (None, 0)
    assert rrd.read_text() == "OLD"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["image.png", "run.rrd"]


def test_the_worker_imports_this_process_packages():
    """Each of rwhe's packages that lives outside its parent package's folder (pyproject's package-dir)
    is named with the folder this process imported it from."""
    import rwhe.viz.recording  # noqa: F401

    folders = dict(a.split("=", 1) for a in _package_folders())
    assert folders["rwhe"] == list(sys.modules["rwhe"].__path__)[0]
    for name in ("rwhe.viz", "rwhe.factors", "rwhe.datasets"):
        assert folders[name] == list(sys.modules[name].__path__)[0], name
    assert "rwhe.estimation" not in folders             # a plain subfolder of rwhe: found from there


def test_no_worker_on_one_core(monkeypatch):
    import rwhe.viz.background as bg
    monkeypatch.setattr(bg, "_cores", lambda: 1)
    assert start_recording() is None
