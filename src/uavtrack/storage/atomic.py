"""Crash-safe replacement of one file: the data goes into a temporary file in the target's
directory, which is flushed, fsynced and renamed over the target with ``os.replace``; then the
directory is fsynced. A reader sees the old file or the new one, never a partial one."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path

__all__ = ["replace_bytes"]

# Read once at import: os.umask can only be queried by setting it, which is not thread-safe.
_UMASK = os.umask(0o022)
os.umask(_UMASK)

# Filesystems that cannot fsync a directory answer with one of these; the rename itself is done.
_DIR_FSYNC_UNSUPPORTED = {errno.EINVAL, errno.ENOTSUP, errno.EBADF, errno.EACCES}


def _path_error(exc: OSError, path: Path) -> OSError:
    """An OSError of the same kind (errno preserved) whose message names ``path``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno is not None:
        # OSError(errno, ...) picks the matching subclass (FileNotFoundError, PermissionError...).
        return OSError(exc.errno, f"cannot write {path} atomically: {reason}", str(path))
    return OSError(f"cannot write {path} atomically: {reason}")


def _fsync_directory(directory: Path) -> None:
    if os.name != "posix":
        return
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in _DIR_FSYNC_UNSUPPORTED:
            raise
    finally:
        os.close(fd)


def replace_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Replace ``path`` with ``data`` atomically and durably; return the path.

    The new file keeps the mode of the file it replaces (or gets the usual umask mode).
    Raises an ``OSError`` (same errno, message naming ``path``) when the write fails; the
    previous content of ``path`` is then untouched and no temporary file is left behind.
    :func:`uavtrack.storage.files.atomic_write_bytes` is this and a record in the run's
    manifest (the manifest itself is written with this alone)."""
    path = Path(path)
    directory = path.parent
    tmp_name: str | None = None
    try:
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = 0o666 & ~_UMASK
        with tempfile.NamedTemporaryFile(
            dir=directory, prefix=f".{path.name}.", suffix=".tmp", delete=False
        ) as tmp:
            tmp_name = tmp.name
            tmp.write(data)
            tmp.flush()
            if hasattr(os, "fchmod"):  # NamedTemporaryFile creates 0600; match a normal file
                os.fchmod(tmp.fileno(), mode)
            os.fsync(tmp.fileno())
        os.replace(tmp_name, path)
        tmp_name = None
        _fsync_directory(directory)
    except OSError as exc:
        raise _path_error(exc, path) from exc
    finally:
        if tmp_name is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
    return path
