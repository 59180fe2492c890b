"""Rerun recordings of calibrations (imports rerun only when called).

:func:`record_result` writes a batch result; :class:`rwhe.Session` records
itself (``SessionOptions.rrd`` / ``spawn``); ``rwhe view FILE`` opens a
recording (:mod:`rwhe.cli.view`).  The layout is described
in :mod:`rwhe.viz.recording`; :func:`start_recording` (or :func:`recording_worker`)
starts the process that writes a command's recording while it solves (:mod:`rwhe.viz.background`).
"""

from __future__ import annotations

from contextlib import contextmanager


def record_result(result, dataset, path=None, *, spawn: bool = False, worker=None):
    """Write a Rerun recording of a batch result to ``path`` (.rrd) and/or open a viewer (``spawn``).
    ``worker``: a :class:`rwhe.viz.background.RecordingWorker` from :func:`start_recording`, which
    writes the file (not a viewer) in its process; where it does not (it failed, or the result does
    not pickle), this process does."""
    if worker is not None:
        if path is not None and not spawn and worker.write(result, dataset, path):
            return None
        worker.cancel()
    from rwhe.viz.recording import record_result as _record
    return _record(result, dataset, path, spawn=spawn)


def start_recording():
    """A worker process that imports Rerun now and writes one batch recording later
    (:func:`rwhe.viz.background.start_recording`), or None where none can be started."""
    from rwhe.viz.background import start_recording as _start
    return _start()


@contextmanager
def recording_worker(wanted: bool):
    """``with recording_worker(wanted) as worker:`` a command's :func:`start_recording` (None where not
    ``wanted`` or none can be started), stopped on the way out where it did not write (an error, a refusal,
    an interruption: no file), for :func:`record_result`'s ``worker``."""
    worker = start_recording() if wanted else None
    try:
        yield worker
    finally:
        if worker is not None:
            worker.cancel()
