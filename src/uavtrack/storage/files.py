"""Crash-safe file writing: atomic replace for bytes, text, JSON and metrics CSV files.

Every writer puts the data in a temporary file in the target's directory, flushes and fsyncs
it, renames it over the target with ``os.replace`` and fsyncs the directory
(:func:`uavtrack.storage.atomic.replace_bytes`). A reader sees the old file or the new one,
never a partial one; on failure the temporary file is removed and the old file is left as it
was.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import ConfigError, DataError, UavtrackError
from uavtrack.storage.atomic import replace_bytes
from uavtrack.storage.manifest import record_written

__all__ = [
    "AtomicCsvWriter",
    "append_csv_rows",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_csv_record",
    "read_csv",
    "read_json",
    "read_toml",
    "replace_bytes",
    "to_jsonable",
]

def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Replace ``path`` with ``data`` atomically and durably; return the path.

    The new file keeps the mode of the file it replaces (or gets the usual umask mode).
    Raises an ``OSError`` (same errno, message naming ``path``) when the write fails; the
    previous content of ``path`` is then untouched and no temporary file is left behind.

    This is where uavtrack writes every file of a run: a file written into a run directory
    that this process writes (:func:`uavtrack.storage.manifest.record_written`) is recorded,
    with its size and sha256, in that directory's manifest of written files.
    """
    path = replace_bytes(path, data)
    record_written(path, data)
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Replace ``path`` with ``text`` atomically (no newline translation); return the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def to_jsonable(obj: Any, _where: str = "") -> Any:
    """Return ``obj`` as plain JSON types: numpy scalars/arrays become numbers/lists,
    tuples become lists, paths become strings, integer keys become strings.

    Raises ``ValueError`` naming the offending key for NaN or infinite floats (JSON has no
    such numbers) and ``TypeError`` naming it for values JSON cannot hold.
    """
    where = _where or "<root>"
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError(f"non-finite float {obj!r} at {where} cannot be written as JSON")
        return float(obj)
    if isinstance(obj, np.ndarray):
        return _array_jsonable(obj, _where)
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), _where)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, Mapping):
        return _mapping_jsonable(obj, _where)
    if isinstance(obj, list | tuple):
        return [to_jsonable(v, f"{_where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"value of type {type(obj).__name__} at {where} cannot be written as JSON")


def _array_jsonable(obj: np.ndarray, _where: str) -> Any:
    if obj.dtype.kind == "f" and not np.isfinite(obj).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(obj))[0])
        index = "".join(f"[{i}]" for i in bad)
        raise ValueError(
            f"non-finite float {obj[bad]!r} at {_where}{index} cannot be written as JSON"
        )
    if obj.dtype.kind in "biuf":
        return obj.tolist()
    return to_jsonable(obj.tolist(), _where)


def _mapping_jsonable(obj: Mapping[Any, Any], _where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in obj.items():
        if isinstance(key, np.integer | int) and not isinstance(key, bool):
            key = str(int(key))
        if not isinstance(key, str):
            raise TypeError(f"JSON object key {key!r} at {_where or '<root>'} is not a string")
        out[key] = to_jsonable(value, f"{_where}.{key}" if _where else key)
    return out


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as JSON (sorted keys, indent 2, trailing newline) atomically.

    The whole object is converted before the file is touched, so a ``ValueError`` for a
    non-finite float (or ``TypeError``) leaves an existing file unchanged.
    """
    text = json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


# --- metrics CSV -----------------------------------------------------------------------------
#
# Design: the writer keeps all rows in memory and every flush() rewrites the whole file with
# atomic_write_bytes. Appending in place (even with fsync) can leave a torn last line after a
# crash, and a reader plotting a live run can see half a row; an atomic rewrite means the file
# on disk is always a complete CSV. Runs log at most a few thousand short rows (~100 bytes
# each), so a rewrite is a few hundred kB and milliseconds, cheap next to an episode.


def _csv_cell(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return int(value)  # 0/1, so the file loads with numpy as well as csv
    return value


def _format_rows(header: Sequence[str], rows: Iterable[Sequence[str]]) -> bytes:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue().encode("utf-8")


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file is a ``ConfigError`` naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def read_json(path: str | os.PathLike[str], error: type[UavtrackError] = DataError) -> Any:
    """Parse a JSON file; a malformed one (truncated, not UTF-8) raises ``error`` naming it.

    A missing or unreadable file raises the ``OSError`` of ``open``.
    """
    path = Path(path)
    try:
        return json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise error(f"{path}: not valid JSON: {e}") from None


def read_csv(path: str | os.PathLike[str]) -> tuple[list[str], list[list[str]]]:
    """Return ``(header, rows)`` of a CSV file, cells as strings; an empty file is a DataError."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: not a readable CSV file: {e}") from None
    if not lines:
        raise DataError(f"{path} is empty: no CSV header")
    return lines[0], lines[1:]


class AtomicCsvWriter:
    """Collects metric rows in memory; ``flush()`` atomically rewrites the whole CSV file.

    Rows are sequences in header order or mappings with exactly the header's keys. Bools are
    written as 0/1. With ``resume=True`` an existing file's rows are kept (its header must
    match); otherwise an existing file is replaced at the first flush. Use as a context manager
    to flush on exit.
    """

    def __init__(
        self, path: str | os.PathLike[str], header: Sequence[str], *, resume: bool = False
    ) -> None:
        self.path = Path(path)
        self.header = [str(h) for h in header]
        if not self.header or len(set(self.header)) != len(self.header):
            raise ValueError(f"CSV header for {self.path} must be non-empty and unique: {header}")
        self._rows: list[list[Any]] = []
        self._dirty = True
        self._record: dict[str, Any] | None = None  # of the bytes the last flush wrote
        if resume and self.path.exists():
            old_header, old_rows = read_csv(self.path)
            if old_header != self.header:
                raise DataError(
                    f"{self.path} has header {old_header}, expected {self.header}; "
                    "refusing to mix columns"
                )
            self._rows = list(old_rows)
            self._dirty = False

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def rows(self) -> list[list[Any]]:
        """A copy of the rows collected so far (including resumed ones)."""
        return [list(r) for r in self._rows]

    def append(self, row: Sequence[Any] | Mapping[str, Any]) -> None:
        """Add one row (not written until ``flush``)."""
        if isinstance(row, Mapping):
            if set(row) != set(self.header):
                missing = sorted(set(self.header) - set(row))
                extra = sorted(set(row) - set(self.header))
                raise ValueError(
                    f"row for {self.path} does not match header: missing {missing}, extra {extra}"
                )
            cells = [row[h] for h in self.header]
        else:
            cells = list(row)
            if len(cells) != len(self.header):
                raise ValueError(
                    f"row for {self.path} has {len(cells)} values, header has {len(self.header)}"
                )
        self._rows.append([_csv_cell(c) for c in cells])
        self._dirty = True

    def truncate(self, count: int) -> None:
        """Keep only the first ``count`` rows (e.g. those a resumed run had checkpointed)."""
        if count < len(self._rows):
            del self._rows[count:]
            self._dirty = True

    def record(self) -> dict[str, Any]:
        """Flush, and return what a checkpoint keeps of this file: its rows, and the size and
        sha256 of the bytes written for them (:func:`check_csv_record` checks a file against
        it)."""
        self.flush()
        if self._record is None:  # a resumed file this writer has not rewritten
            self._record = _describe(len(self._rows), _format_rows(self.header, self._rows))
        return self._record

    def tail(self, count: int) -> list[list[Any]]:
        """The last ``count`` rows (copies)."""
        return [list(r) for r in self._rows[-count:]] if count > 0 else []

    def extend(self, rows: Iterable[Sequence[Any] | Mapping[str, Any]]) -> None:
        """Add several rows (not written until ``flush``)."""
        for row in rows:
            self.append(row)

    def flush(self) -> Path:
        """Atomically rewrite the file with the header and all rows."""
        if self._dirty or not self.path.exists():
            data = _format_rows(self.header, self._rows)
            atomic_write_bytes(self.path, data)
            self._record = _describe(len(self._rows), data)
            self._dirty = False
        return self.path

    def __enter__(self) -> AtomicCsvWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self.flush()


def _describe(rows: int, data: bytes) -> dict[str, Any]:
    return {"rows": rows, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def check_csv_record(path: str | os.PathLike[str], record: Mapping[str, Any]) -> None:
    """A DataError naming ``path`` unless the file still starts with the bytes that
    :meth:`AtomicCsvWriter.record` described (rows written later may follow them)."""
    path = Path(path)
    size, digest = int(record["bytes"]), str(record["sha256"])
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{path} is missing, but the checkpoint covers {record['rows']} of its "
                        "rows; restore the file or start the run again") from None
    if len(data) < size or hashlib.sha256(data[:size]).hexdigest() != digest:
        what = "truncated" if len(data) < size else "changed"
        raise DataError(f"{path} was {what} since the checkpoint (its first {record['rows']} "
                        f"rows, {size} bytes, do not match the checkpoint's sha256); restore "
                        "the file or start the run again")


def append_csv_rows(
    path: str | os.PathLike[str],
    header: Sequence[str],
    rows: Iterable[Sequence[Any] | Mapping[str, Any]],
) -> Path:
    """Append ``rows`` to the CSV at ``path`` (created with ``header`` if absent) by an atomic
    rewrite; an existing file must have the same header."""
    writer = AtomicCsvWriter(path, header, resume=True)
    writer.extend(rows)
    return writer.flush()
