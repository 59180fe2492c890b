"""A recording written by a second process, started before the solve (issue 16).

Importing Rerun takes about a third of a second, writing a batch recording as long again, and both
ran after the solve, one process on one core.  :func:`start_recording` starts a worker process at
the beginning of a command; it imports Rerun and the recording code on the other core while the
command loads its data and solves, then waits.  :meth:`RecordingWorker.write` sends it the result
and the dataset (pickled, through its standard input) and the name of a temporary file beside the
target; the worker writes the same recording there (:func:`rwhe.viz.recording.record_result`) and
exits, and the command renames the file onto the target.  The rename is the command's last step,
so a Ctrl-C, which the command takes (the worker ignores SIGINT and is stopped by the command),
leaves an earlier recording as it was and no temporary file; a worker that fails leaves nothing,
and the command records in its own process, with that path's messages.

The worker imports the same code as the command: it gets the command's import path, and the
command's ``rwhe`` packages (``rwhe``, ``rwhe.viz``, ...) are found at the folders the command
imported them from, whatever put them there (an installed or editable copy, a source tree).
Where no worker can be started, or this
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

# Run by the worker (``python -c``): this process's import path and the folders of rwhe's packages
# come on the command line (``PATH... --packages name=folder...``); the path is set before anything
# is imported, so that a module in the current folder (which ``-c`` puts first) shadows nothing.
_BOOT = """
import sys
args = sys.argv[1:]
cut = args.index("--packages")
sys.path[:] = args[:cut]
mapping = dict(arg.split("=", 1) for arg in args[cut + 1:])
from importlib.util import spec_from_file_location
from pathlib import Path
class _Parent:
    @staticmethod
    def find_spec(name, path=None, target=None):
        d = mapping.get(name)
        return None if d is None else spec_from_file_location(name, Path(d) / "__init__.py",
                                                               submodule_search_locations=[d])
sys.meta_path.insert(0, _Parent)
from rwhe.viz.background import serve
serve()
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
        self._sent = False
        self._done = False

    def write(self, result, dataset, path) -> bool:
        """Have the worker write the recording of ``result`` and ``dataset`` to ``path``: True once it is
        in place.  False where the worker did not write it (the result does not pickle, the worker
        failed: its process could not import what this one did, or ran out of memory); nothing is then
        written, and the caller records in its own process, with that path's messages.  On any
        interruption (KeyboardInterrupt included) the worker is stopped and its file removed before
        the exception goes on: an earlier recording at ``path`` stays as it was.

        The worker writes a temporary file beside ``path`` that this process renames onto ``path``
        after the worker has exited, so the rename is the last thing done, by the process a Ctrl-C
        interrupts."""
        from rwhe.io.atomic import commit, discard, temp_beside

        if self._done:
            raise RuntimeError("this recording worker has already been used")
        tmp = temp_beside(path)
        try:
            data = pickle.dumps((result, dataset, tmp), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:                   # something in the result that does not pickle
            discard(tmp)
            self.cancel()
            return False
        proc = self._proc
        self._sent = True
        try:
            try:
                proc.stdin.write(data)
                proc.stdin.close()
            except OSError:
                pass                        # the worker is gone: its exit status says so
            err = proc.stderr.read()
            code = proc.wait()
            self._done = True
            proc.stderr.close()
            if code != 0:
                discard(tmp)
                return False
            commit(tmp, path)
        except BaseException:
            self.cancel()
            discard(tmp)
            raise
        text = err.decode(errors="replace").strip()
        if text:                            # Rerun's own warnings, as they would have been shown
            print(text, file=sys.stderr)
        return True

    def cancel(self) -> None:
        """Stop the worker without a recording (SIGTERM, which the worker takes as its Ctrl-C; on
        Windows it ends the process).  Does nothing once the worker is done."""
        if self._done:
            return
        self._done = True
        proc = self._proc
        try:
            proc.stdin.close()
        except OSError:
            pass
        if proc.poll() is None:
            proc.terminate()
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
        proc = subprocess.Popen([sys.executable, "-c", _BOOT, *sys.path, "--packages", *_package_folders()],
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    except OSError:
        return None
    return RecordingWorker(proc)


def serve() -> None:
    """The worker's side: import Rerun, read ``(result, dataset, file)`` from standard input and write
    the recording to ``file`` (a temporary file the command renames); end of input before that: no
    recording.  Exits at once when done (``os._exit``: the interpreter's teardown, a third of a
    second with Rerun and GTSAM loaded, would only delay the command): status 0 when written."""
    # Ctrl-C at a terminal reaches this process too: the command decides (it stops the worker once,
    # by SIGTERM, after which this process writes nothing more).
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def stop(*_):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt
    if os.name == "posix":
        signal.signal(signal.SIGTERM, stop)
    import rerun  # noqa: F401  (the import this process exists to make early)

    from rwhe.viz.recording import record_result

    try:
        result, dataset, file = pickle.load(sys.stdin.buffer)
    except EOFError:                        # cancelled
        os._exit(0)
    record_result(result, dataset, file, atomic=False)
    sys.stderr.flush()
    os._exit(0)
