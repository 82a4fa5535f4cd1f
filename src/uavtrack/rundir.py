"""What uavtrack owns in a run directory: moved to :mod:`uavtrack.storage.run_directory`; its
names, as before."""

from uavtrack.storage.run_directory import (
    LOCK,
    MANIFEST,
    MARKER,
    acquire,
    check_fresh_start,
    check_sources,
    clear_run,
    foreign_paths,
    is_owned,
    read_marker,
    record_written,
    recording,
    release,
    release_all,
    run_lock,
    visible_entries,
    write_marker,
)

__all__ = ["LOCK", "MANIFEST", "MARKER", "acquire", "check_fresh_start", "check_sources",
           "clear_run", "foreign_paths", "is_owned", "read_marker", "record_written",
           "recording", "release", "release_all", "run_lock", "visible_entries",
           "write_marker"]
