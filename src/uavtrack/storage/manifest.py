"""The manifest of the files written into a run directory, ``.uavtrack-files.json``.

Every file uavtrack writes goes through :func:`uavtrack.storage.files.atomic_write_bytes`,
which calls :func:`record_written`; a file written into a run directory that this process
writes (one it holds the lock of, or one inside :func:`recording`) is recorded in that
directory's manifest with its size and sha256 (TensorBoard's event files, which grow, by
name). The manifest is rewritten atomically, under a ``flock`` of the directory, after each
file it records; a file it records with the content it has now is one uavtrack wrote
(:func:`proven_files`)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uavtrack.storage.atomic import replace_bytes
from uavtrack.storage.lock import LOCK, held_directories

__all__ = ["BOOKKEEPING", "MANIFEST", "MARKER", "proven_files", "read_manifest", "record_written",
           "recording", "sha256_file"]

MARKER = ".uavtrack-run"
"""The file that marks a directory as uavtrack's
(:mod:`uavtrack.storage.run_directory`)."""
MANIFEST = ".uavtrack-files.json"
BOOKKEEPING = (MARKER, LOCK, MANIFEST)
"""Files that do not make a directory "hold another run"."""
MANIFEST_FORMAT = "uavtrack-files"
MANIFEST_VERSION = 1


_recording: dict[str, int] = {}  # resolved directory -> depth


@contextlib.contextmanager
def recording(directory: str | Path) -> Iterator[None]:
    """Record the files written under ``directory`` in the block, as a command that holds its
    lock does (``uavtrack plot``: figures of a run that may still be training)."""
    key = str(Path(directory).resolve())
    _recording[key] = _recording.get(key, 0) + 1
    try:
        yield
    finally:
        _recording[key] -= 1
        if not _recording[key]:
            del _recording[key]


def sha256_file(path: Path) -> str:
    """The sha256 of the file at ``path``, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def record_written(path: str | Path, data: bytes | None) -> None:
    """Record ``path`` (just written with ``data``; None: a file that grows, a TensorBoard
    event file) in the manifest of its run directory: the nearest folder above it with a
    marker, inside a directory this process writes (locked, or :func:`recording`). Anything
    else is not recorded."""
    held = held_directories()
    if not held and not _recording:
        return
    p = Path(path)
    if p.name in BOOKKEEPING:
        return
    p = p.parent.resolve() / p.name
    roots = held + [Path(k) for k in _recording]
    inside = [r for r in roots if p.parent == r or r in p.parent.parents]
    if not inside:
        return
    top = min(inside, key=lambda r: len(r.parts))
    d = p.parent
    while not (d / MARKER).is_file():
        if d == top or d.parent == d:
            return
        d = d.parent
    entry: dict[str, Any] = ({"append": True} if data is None else
                             {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()})
    _update_manifest(d, p.relative_to(d).as_posix(), entry)


def read_manifest(directory: Path) -> dict[str, Any] | None:
    """The manifest of ``directory``; None if it has none; ``{"damaged": True}`` if it is not
    one (nothing in it is trusted)."""
    path = directory / MANIFEST
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_file():
        return {"damaged": True}
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return {"damaged": True}
    if (not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT
            or not isinstance(data.get("files"), dict) or data.get("version") != MANIFEST_VERSION):
        return {"damaged": True}
    return data


def _update_manifest(directory: Path, rel: str, entry: dict[str, Any]) -> None:
    import fcntl

    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # against another writer of the manifest (plot)
        manifest = read_manifest(directory)
        if manifest is None or manifest.get("damaged"):
            top = rel.split("/", 1)[0]
            others = [e for e in directory.iterdir() if e.name not in (*BOOKKEEPING, top)]
            # complete: started with the directory, so every file of uavtrack's is in it
            manifest = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION,
                        "complete": not others and manifest is None, "files": {}}
        files = manifest["files"]
        if files.get(rel) == entry:
            return
        kept = {k: v for k, v in files.items() if k != rel and (directory / k).is_file()}
        manifest["files"] = {**kept, rel: entry}
        text = json.dumps(manifest, sort_keys=True, indent=1) + "\n"
        replace_bytes(directory / MANIFEST, text.encode())
    finally:
        os.close(fd)  # drops the flock


def proven_files(directory: Path, manifest: dict[str, Any] | None) -> set[str]:
    """The files the manifest records that still hold what uavtrack wrote (relative paths)."""
    if manifest is None or manifest.get("damaged"):
        return set()
    proven = set()
    for rel, entry in manifest["files"].items():
        if not isinstance(entry, dict) or ".." in rel.split("/") or rel.startswith("/"):
            continue
        path = directory / rel
        if path.is_symlink() or not path.is_file():
            continue
        grows = entry.get("append") is True  # an event file: recorded by name
        if grows or (entry.get("size") == path.stat().st_size
                     and entry.get("sha256") == sha256_file(path)):
            proven.add(rel)
    return proven
