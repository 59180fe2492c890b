"""Atomic file writes: a result or dataset file is whole or not there."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, text: str | bytes) -> None:
    """Write ``text`` (UTF-8 text, or bytes as they are) to ``path``: temporary file beside it,
    fsync, rename, fsync the folder.

    A crash leaves either the old file or the new one, never a partial one.
    The new file gets the permissions of a plain ``open(path, "w")``.
    """
    path = Path(path)
    folder = path.resolve().parent
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    binary = isinstance(text, (bytes, bytearray))
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="\n")) as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename durable too, where the platform allows it
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def read_text(path: str | os.PathLike, max_bytes: int, what: str | None = None) -> str:
    """The UTF-8 text of a file (a byte-order mark dropped), at most ``max_bytes`` read.

    Every failure is one :class:`rwhe.errors.InputError` naming the file: missing,
    a folder, unreadable, too large (also if it grows while being read), not UTF-8.
    ``what`` names the kind of file in messages ("markers" gives "the markers file ...").
    """
    from .errors import InputError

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
