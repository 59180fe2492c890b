"""A recording written by a second process, started before the solve (issue 16).

Importing Rerun takes about a third of a second, writing a batch recording as long again, and both
ran after the solve, one process on one core.  :func:`start_recording` starts a worker process at
the beginning of a command; it imports Rerun and the recording code on the other core while the
command loads its data and solves, then waits.  :meth:`RecordingWorker.write` sends it the result
and the dataset (pickled, through its standard input) and waits until the file is in place: the
same :func:`rwhe.viz.recording.record_result`, the same file, written beside its name and renamed
when complete, so an interrupted or failed worker leaves an earlier recording as it was.

The worker imports the same code as the command: the parent's ``rwhe`` packages (``rwhe``,
``rwhe.viz``, ...) are found at the folders the parent imported them from, whatever put them on
its path (an installed or editable copy, a source tree).  Where no worker can be started, or this
process may run on one core only (the two would take turns), the recording is written in the
command's own process, as before.  The worker costs CPU time of its own (a second interpreter
imports numpy, GTSAM and rwhe to read the result): on a machine whose every core is busy it does
not pay.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys

#: seconds :meth:`RecordingWorker.cancel` waits for the worker to exit before it is killed
CANCEL_TIMEOUT_S = 10.0

# Run by the worker: import the parent's packages from the folders it names on the command line
# (name=folder pairs), then serve one recording.
_BOOT = """
import sys
from importlib.util import spec_from_file_location
from pathlib import Path
mapping = dict(arg.split("=", 1) for arg in sys.argv[1:])
class _Parent:
    @staticmethod
    def find_spec(name, path=None, target=None):
        d = mapping.get(name)
        return None if d is None else spec_from_file_location(name, Path(d) / "__init__.py",
                                                               submodule_search_locations=[d])
sys.meta_path.insert(0, _Parent)
from rwhe.viz.background import serve
sys.exit(serve())
"""


def _package_folders() -> list[str]:
    """``name=folder`` of each imported package of rwhe whose folder is not its parent's subfolder
    (the package-dir mapping of pyproject.toml, as this process found it).  ``rwhe.datasets``, which
    the worker reads the dataset's classes from, is imported first (the commands import it next)."""
    import rwhe.datasets  # noqa: F401

    out = []
    for name, mod in sorted(sys.modules.items()):
        if not (name == "rwhe" or name.startswith("rwhe.")) or not getattr(mod, "__path__", None):
            continue
        folder = list(mod.__path__)[0]
        parent = sys.modules.get(name.rpartition(".")[0])
        if parent is not None and os.path.dirname(folder) == list(getattr(parent, "__path__", [""]))[0]:
            continue
        out.append(f"{name}={folder}")
    return out


class RecordingWorker:
    """The worker process of one recording (see the module docstring)."""

    def __init__(self, proc: subprocess.Popen):
        self._proc = proc
        self._done = False

    def write(self, result, dataset, path) -> bool:
        """Send ``result`` and ``dataset`` and wait until the worker has written ``path``: True.  False
        where they cannot be pickled (the worker is stopped; the caller records in its own process).
        Raises RuntimeError with the worker's message where it failed (no file is then written), and
        stops the worker on any interruption (KeyboardInterrupt included) before re-raising."""
        if self._done:
            raise RuntimeError("this recording worker has already been used")
        try:
            data = pickle.dumps((result, dataset, os.fspath(path)), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:                   # something in the result that does not pickle
            self.cancel()
            return False
        proc = self._proc
        try:
            try:
                proc.stdin.write(data)
                proc.stdin.close()
            except OSError:
                pass                        # the worker is gone: its exit status and message say why
            err = proc.stderr.read()
            code = proc.wait()
        except BaseException:
            self.cancel(interrupt=True)
            raise
        self._done = True
        proc.stderr.close()
        text = err.decode(errors="replace").strip()
        if code != 0:
            last = text.splitlines()[-1] if text else f"exit status {code}"
            raise RuntimeError(f"the recording worker failed: {last}")
        if text:                            # Rerun's own warnings, as they would have been shown
            print(text, file=sys.stderr)
        return True

    def cancel(self, *, interrupt: bool = False) -> None:
        """Stop the worker without a recording: end of input before a result makes it exit; with
        ``interrupt`` (a result already sent) it is stopped (SIGTERM), and removes its unfinished
        file.  Does nothing once the worker is done."""
        if self._done:
            return
        self._done = True
        proc = self._proc
        try:
            proc.stdin.close()
        except OSError:
            pass
        if interrupt and proc.poll() is None:
            proc.terminate()                # POSIX: SIGTERM, which the worker takes as its Ctrl-C
        try:
            proc.wait(timeout=CANCEL_TIMEOUT_S)
        except subprocess.TimeoutExpired:   # pragma: no cover - a worker stuck in Rerun
            proc.kill()
            proc.wait()
        finally:
            proc.stderr.close()


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):       # pragma: no cover - no affinity on this platform
        return os.cpu_count() or 1


def start_recording() -> RecordingWorker | None:
    """A worker that will write one batch recording (:meth:`RecordingWorker.write`), or None where
    none can be started (the caller then records in its own process)."""
    if not sys.executable or _cores() < 2:      # one core: the two processes would take turns
        return None
    try:
        proc = subprocess.Popen([sys.executable, "-c", _BOOT, *_package_folders()], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    except OSError:
        return None
    return RecordingWorker(proc)


def serve() -> int:
    """The worker's side: import Rerun, read ``(result, dataset, path)`` from standard input and write
    the recording; end of input before that: exit without one.  0 on success."""
    # Ctrl-C at a terminal reaches this process too: the command decides (it stops the worker, which
    # then removes its unfinished file, once: a second interruption cannot cut that short).
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def stop(*_):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt
    if os.name == "posix":
        signal.signal(signal.SIGTERM, stop)
    import rerun  # noqa: F401  (the import this process exists to make early)

    from rwhe.viz.recording import record_result

    try:
        result, dataset, path = pickle.load(sys.stdin.buffer)
    except EOFError:                        # cancelled
        return 0
    record_result(result, dataset, path)
    return 0
