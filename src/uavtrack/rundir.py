"""What uavtrack owns in a run directory, and one writer per run directory.

Ownership: every run or curriculum directory that uavtrack creates holds a marker file,
``.uavtrack-run`` (JSON: which kind of directory it is). A directory counts as uavtrack's if it
has the marker, or (made before the marker existed) a ``config.json`` or ``curriculum.json``
that parses as uavtrack's. In such a directory only the files a run writes are uavtrack's
(:func:`foreign_paths`); ``--force`` removes those and refuses, naming the first other path,
when anything else is there (:func:`clear_run`).

Lock: :func:`run_lock` / :func:`acquire` take an advisory ``fcntl.flock`` on ``<dir>/.lock``
for as long as a command writes there; a second writer is refused at once with a
:class:`~uavtrack.errors.UsageError` naming the holder's pid. The kernel drops the lock with
the process (also on SIGKILL), so a lock file left behind never blocks a resume. Locks are
re-entrant within one process (a command that locks a run and then trains in it).
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path

from uavtrack.errors import UsageError

__all__ = ["LOCK", "MARKER", "acquire", "check_fresh_start", "clear_run", "foreign_paths",
           "is_owned", "release", "release_all", "run_lock", "visible_entries", "write_marker"]

MARKER = ".uavtrack-run"
LOCK = ".lock"
BOOKKEEPING = (MARKER, LOCK)
"""Files that do not make a directory "hold another run"."""

RUN_FILES = ("config.json", "metrics.csv", "eval.csv", "validation.csv", "final_eval.json",
             "policy.json", "policy.safetensors", "report.md", "curriculum.json", "*.png",
             "episode_*.gif", "episode_*.mp4", MARKER, LOCK)
"""Files uavtrack writes at the top of a run or curriculum directory (patterns)."""
_TMP = ".*.tmp"  # atomic_write_bytes' temporary files, left behind only by a hard kill
CHECKPOINT_FILES = ("ckpt-*", _TMP)


# ------------------------------------------------------------------------------ ownership
def write_marker(directory: str | Path, kind: str) -> None:
    """Mark ``directory`` as uavtrack's (``kind``: "run" or "curriculum"); kept if present."""
    from uavtrack.io import atomic_write_json

    path = Path(directory) / MARKER
    if not path.is_file():
        atomic_write_json(path, {"kind": kind, "written_by": "uavtrack"})


def _parses(path: Path, keys: Sequence[str]) -> bool:
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and all(k in data for k in keys)


def is_owned(directory: str | Path) -> bool:
    """True if uavtrack made ``directory``: the marker, or a run's / curriculum's record."""
    d = Path(directory)
    return ((d / MARKER).is_file() or _parses(d / "config.json", ("world", "train"))
            or _parses(d / "curriculum.json", ("source",)))


def _matches(name: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


def _all_files(path: Path) -> list[Path]:
    """``path`` itself if it is not a directory, else every non-directory below it."""
    if path.is_symlink() or not path.is_dir():
        return [path]
    return [p for p in sorted(path.rglob("*")) if p.is_symlink() or not p.is_dir()]


def foreign_paths(directory: str | Path) -> list[Path]:
    """Every path under ``directory`` that uavtrack did not write, sorted.

    In a directory of uavtrack's: its own top-level files (:data:`RUN_FILES`), ``checkpoints/``
    ``ckpt-*`` files, anything under ``tensorboard/`` (event files, one folder per agent) and
    sub-directories that are uavtrack's themselves (curriculum stages), checked the same way.
    Everything in a directory that is not uavtrack's is foreign (empty folders are ignored).
    """
    d = Path(directory)
    if not d.is_dir():
        return []
    if not is_owned(d):  # all foreign but the lock file a command here has just taken
        return [p for p in _all_files(d) if p != d / LOCK]
    foreign: list[Path] = []
    for entry in sorted(d.iterdir()):
        name = entry.name
        if entry.is_symlink():
            foreign.append(entry)
        elif entry.is_dir() and name == "checkpoints":
            foreign += [p for p in _all_files(entry)
                        if p.parent != entry or not _matches(p.name, CHECKPOINT_FILES)]
        elif entry.is_dir() and name == "tensorboard":
            foreign += [p for p in _all_files(entry)
                        if not p.name.startswith("events.out.tfevents.")]
        elif entry.is_dir():
            foreign += foreign_paths(entry)
        elif not _matches(name, (*RUN_FILES, _TMP)):
            foreign.append(entry)
    return sorted(foreign)


def visible_entries(directory: str | Path) -> list[Path]:
    """The entries of ``directory`` other than the marker and the lock file, sorted."""
    d = Path(directory)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.name not in BOOKKEEPING)


def clear_run(directory: str | Path) -> None:
    """``--force``: remove what uavtrack wrote in ``directory`` (not its lock, not its marker).

    Refuses with a UsageError naming the first foreign path (:func:`foreign_paths`) before
    removing anything.
    """
    d = Path(directory)
    foreign = foreign_paths(d)
    if foreign:
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        raise UsageError(f"--force refused: {foreign[0]}{more} was not written by uavtrack; "
                         f"move it out of {d} or choose another --out")
    for entry in visible_entries(d):
        if entry.is_dir() and not entry.is_symlink():
            if entry.name in ("checkpoints", "tensorboard") or is_owned(entry):
                shutil.rmtree(entry)  # all uavtrack's: foreign_paths found nothing in it
        else:
            entry.unlink()


# ----------------------------------------------------------------------------------- lock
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



_FRESH_WRITES = ("config.json", "metrics.csv", "eval.csv", "validation.csv", "final_eval.json",
                 "policy.json", "policy.safetensors")


def check_fresh_start(directory: str | Path) -> None:
    """Before a fresh run writes into ``directory``: a UsageError naming the first file it would
    overwrite or remove that uavtrack did not write (a directory that is not uavtrack's and
    holds a file named like a run's; anything foreign under ``checkpoints/`` or
    ``tensorboard/``)."""
    d = Path(directory)
    if is_owned(d):
        at_risk = [p for p in foreign_paths(d) if p.relative_to(d).parts[0] in
                   ("checkpoints", "tensorboard")]
    else:
        at_risk = [d / n for n in _FRESH_WRITES if (d / n).exists()]
        at_risk += [p for sub in ("checkpoints", "tensorboard") if (d / sub).exists()
                    for p in _all_files(d / sub)]
    if at_risk:
        raise UsageError(f"{sorted(at_risk)[0]} was not written by uavtrack and a new run in "
                         f"{d} would overwrite or remove it; move it or choose another directory")
