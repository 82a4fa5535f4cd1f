"""Crash-safe writes and checked reads: moved to :mod:`uavtrack.storage.files`; its names, as
before."""

from uavtrack.storage.files import (
    AtomicCsvWriter,
    append_csv_rows,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_csv_record,
    read_csv,
    read_json,
    read_toml,
    replace_bytes,
    to_jsonable,
)

__all__ = ["AtomicCsvWriter", "append_csv_rows", "atomic_write_bytes", "atomic_write_json",
           "atomic_write_text", "check_csv_record", "read_csv", "read_json", "read_toml",
           "replace_bytes", "to_jsonable"]
