"""uavtrack's files on disk, from the bottom up: ``atomic.py`` replaces a file atomically and
durably, ``lock.py`` holds one writer per run directory, ``manifest.py`` records the files
written into a run directory, ``files.py`` is every write of uavtrack (each recorded in its
run's manifest) and the checked reads of TOML, JSON and CSV; these import nothing of uavtrack
but its errors and each other. ``run_directory.py`` knows which files of a run directory are
uavtrack's: it reads a run's identity and file names (``uavtrack.train``), so it sits in the
training layer (docs/architecture.md). The checkpoint format is ``uavtrack.train.checkpoint``
(torch), its torch-free reader ``uavtrack.onboard.checkpoint``."""
