"""Atomic file writes: a result or dataset file is whole or not there."""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, text: str | bytes, *, durable: bool = True) -> None:
    """Write ``text`` (UTF-8 text, or bytes as they are) to ``path``: temporary file beside it,
    fsync, rename, fsync the folder.  The one atomic writer of the package.

    A crash leaves either the old file or the new one, never a partial one.
    The new file gets the permissions of a plain ``open(path, "w")``.
    ``durable=False`` skips both fsyncs (a cache entry: a lost one is made again).
    """
    path = Path(path)
    binary = isinstance(text, (bytes, bytearray))
    with replacing(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="\n")) as f:
            f.write(text)
            if durable:
                f.flush()
                os.fsync(f.fileno())
    if not durable:
        return
    try:  # make the rename durable too, where the platform allows it
        dfd = os.open(path.resolve().parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def temp_beside(path: str | os.PathLike) -> str:
    """A new empty temporary file in the folder of ``path`` (``.NAME.XXXX.tmp``), for a rename onto ``path``."""
    folder = Path(path).resolve().parent
    folder.mkdir(parents=True, exist_ok=True)
    import tempfile  # here, not at import: a command that writes nothing does not pay for it

    fd, tmp = tempfile.mkstemp(prefix=f".{Path(path).name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    return tmp


def commit(tmp: str, path: str | os.PathLike) -> None:
    """Give ``tmp`` (from :func:`temp_beside`) plain-file permissions and rename it onto ``path``."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


def discard(tmp: str) -> None:
    """Remove the unfinished temporary file ``tmp`` (from :func:`temp_beside`), if it is still there."""
    try:
        os.unlink(tmp)
    except OSError:
        pass


@contextmanager
def replacing(path: str | os.PathLike):
    """``with replacing(path) as tmp:`` write ``tmp`` (e.g. a library's own file sink); on success it
    becomes ``path``, on any exception (Ctrl-C included) it is removed and ``path`` is untouched."""
    tmp = temp_beside(path)
    try:
        yield tmp
        commit(tmp, path)
    except BaseException:
        discard(tmp)
        raise


def read_text(path: str | os.PathLike, max_bytes: int, what: str | None = None) -> str:
    """The UTF-8 text of a file (a byte-order mark dropped), at most ``max_bytes`` read.

    Every failure is one :class:`rwhe.errors.InputError` naming the file: missing,
    a folder, unreadable, too large (also if it grows while being read), not UTF-8.
    ``what`` names the kind of file in messages ("markers" gives "the markers file ...").
    """
    from rwhe.errors import InputError

    p = Path(path)
    file = str(path)
    kind = f"{what} file" if what else "file"
    if p.is_dir():
        raise InputError(f"is a folder, expected a {kind}", file=file)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise InputError(f"the {kind} is {size} bytes; at most {max_bytes} are read", file=file)
        with open(p, "rb") as f:
            raw = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError("no such file", file=file) from None
    except IsADirectoryError:
        raise InputError(f"is a folder, expected a {kind}", file=file) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", file=file) from None
    if len(raw) > max_bytes:
        raise InputError(f"the {kind} is larger than {max_bytes} bytes", file=file)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"not UTF-8 text (byte {e.start})", file=file) from None


def check_output_paths(outputs, inputs=()) -> None:
    """Refuse, before any work, output paths that cannot be written or would destroy an input.

    ``outputs``: ``(path, option, kind)`` with ``kind`` "file", "folder" or
    "any" (a converter's file-or-folder); ``inputs``: paths the command reads
    (missing ones and non-paths are ignored).  Each refusal is one
    :class:`rwhe.errors.InputError` naming the path and the option: a folder
    where a file is wanted (or the reverse), a place under a file, a place
    that cannot be written (probed with a temporary file, so read-only mounts
    count even for root), a read-only file, an output that is an input (by
    :func:`os.path.samefile`: resolved paths, symbolic and hard links), two
    outputs that are one file.
    """
    from rwhe.errors import InputError

    seen: list[tuple[str, str]] = []
    for path, option, kind in outputs:
        if path is None:
            continue
        p = Path(path)
        file = os.fspath(path)
        if p.exists():
            if p.is_dir():
                if kind == "file":
                    raise InputError("is a folder; give a file name", file=file, field=option)
                probe = p
            else:
                if kind == "folder":
                    raise InputError("is a file; expected a folder", file=file, field=option)
                if not p.is_file():
                    raise InputError("is not a regular file", file=file, field=option)
                if not os.access(p, os.W_OK):
                    raise InputError("is read-only", file=file, field=option)
                for src in inputs:
                    if _same_file(p, src):
                        what = "is the input file" if Path(src).is_file() else "is an input"
                        raise InputError(f"{what} {os.fspath(src)}; refusing to overwrite it "
                                         "(write the output elsewhere)", file=file, field=option)
                probe = p.parent
        else:
            probe = p.parent
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
            if not probe.is_dir():
                raise InputError(f"cannot be created: {probe} is a file, not a folder", file=file, field=option)
        _probe_writable(probe, file, option)
        for other, other_option in seen:
            if os.path.abspath(other) == os.path.abspath(file) or _same_file(Path(file), other):
                raise InputError(f"is also the {other_option} output; give them different names",
                                 file=file, field=option)
        seen.append((file, option))


def _same_file(a: Path, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, TypeError, ValueError):
        return False


def _probe_writable(folder: Path, file: str, option: str) -> None:
    from rwhe.errors import InputError
    try:
        import tempfile

        fd, tmp = tempfile.mkstemp(prefix=".rwhe-probe-", dir=folder)
    except OSError as e:
        raise InputError(f"cannot write in {folder}: {e.strerror or e}", file=file, field=option) from None
    os.close(fd)
    os.unlink(tmp)


_mute_lock = threading.Lock()
_mute_depth = 0
_mute_saved: int | None = None


@contextmanager
def quiet_c_stderr():
    """Send what C libraries write to file descriptor 2 to /dev/null meanwhile.

    For libpng's ``libpng error: ...`` lines, which bypass OpenCV's log
    level; the caller reports the failure itself.  Re-entrant and safe across
    threads (the first one in mutes, the last one out restores).  Python's
    ``sys.stderr`` is unaffected where the command line has pointed it at its
    own copy of the descriptor (``rwhe.cli`` does).
    """
    global _mute_depth, _mute_saved
    with _mute_lock:
        if _mute_depth == 0:
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                _mute_saved = os.dup(2)
                os.dup2(devnull, 2)
                os.close(devnull)
            except OSError:
                _mute_saved = None
        _mute_depth += 1
    try:
        yield
    finally:
        with _mute_lock:
            _mute_depth -= 1
            if _mute_depth == 0 and _mute_saved is not None:
                os.dup2(_mute_saved, 2)
                os.close(_mute_saved)
                _mute_saved = None
