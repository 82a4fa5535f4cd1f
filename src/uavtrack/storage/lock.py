"""One writer per run directory: :func:`run_lock` / :func:`acquire` take an advisory
``fcntl.flock`` on ``<dir>/.lock`` for as long as a command writes there; a second writer is
refused at once with a :class:`~uavtrack.errors.UsageError` naming the holder's pid. The kernel
drops the lock with the process (also on SIGKILL), so a lock file left behind never blocks a
resume. Locks are re-entrant within one process (a command that locks a run and then trains in
it)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from uavtrack.errors import UsageError

__all__ = ["LOCK", "acquire", "held_directories", "release", "release_all", "run_lock"]

LOCK = ".lock"

_held: dict[str, tuple[int, int]] = {}  # resolved lock path -> (fd, depth)


def _lock_path(directory: str | Path) -> Path:
    return Path(directory).resolve() / LOCK


def acquire(directory: str | Path) -> None:
    """Lock ``directory`` (created if missing) for this process; re-entrant.

    UsageError naming the holder's pid when another process holds it.
    """
    import fcntl

    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        path = _lock_path(d)
        key = str(path)
        if key in _held:
            fd, depth = _held[key]
            _held[key] = (fd, depth + 1)
            return
        # No O_TRUNC (a refused command leaves the file as it was), no following a symlink
        # (a .lock link would have the pid written into its target).
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        raise UsageError(f"cannot lock run directory {d}: {e.strerror or e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _read_pid(fd)
        os.close(fd)
        raise UsageError(f"{d} is locked by pid {holder} (another uavtrack command writes "
                         "there); wait for it to finish or choose another directory") from None
    except OSError as e:
        os.close(fd)
        raise UsageError(f"cannot lock run directory {d}: {e.strerror or e}") from None
    stamp = f"{os.getpid()}\n".encode()
    os.pwrite(fd, stamp, 0)  # write before truncating: the file is never empty while held
    os.ftruncate(fd, len(stamp))
    _held[key] = (fd, 1)


def _read_pid(fd: int, wait_s: float = 2.0) -> str:
    """The holder's pid, waiting for it: a holder that has just taken the lock writes it a
    moment later, over an empty file or a killed holder's pid."""
    import time

    deadline = time.monotonic() + wait_s
    while True:
        try:
            text = os.pread(fd, 64, 0).decode(errors="replace").strip()
        except OSError:
            text = ""
        if text.isdigit() and _alive(int(text)):
            return text
        if time.monotonic() >= deadline:
            return text or "?"
        time.sleep(0.01)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, another user's
    return True


def release(directory: str | Path) -> None:
    """Undo one :func:`acquire` of ``directory``; the lock goes with the last."""
    key = str(_lock_path(directory))
    if key not in _held:
        return
    fd, depth = _held[key]
    if depth > 1:
        _held[key] = (fd, depth - 1)
        return
    del _held[key]
    os.ftruncate(fd, 0)  # no stale pid for the next one refused
    os.close(fd)  # closing the only descriptor drops the flock


def release_all() -> None:
    """Drop every lock this process holds (the end of a command)."""
    for key in list(_held):
        fd, _ = _held.pop(key)
        with contextlib.suppress(OSError):
            os.close(fd)


@contextlib.contextmanager
def run_lock(directory: str | Path) -> Iterator[None]:
    """Hold the lock of ``directory`` for the ``with`` block (see :func:`acquire`)."""
    acquire(directory)
    try:
        yield
    finally:
        release(directory)


def held_directories() -> list[Path]:
    """The directories whose lock this process holds."""
    return [Path(k).parent for k in _held]
