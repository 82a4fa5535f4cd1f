"""The bottom of uavtrack's file handling, below :mod:`uavtrack.io` and :mod:`uavtrack.rundir`:
``atomic.py`` replaces a file atomically and durably, ``lock.py`` holds one writer per run
directory, ``manifest.py`` records the files written into a run directory. They import nothing
of uavtrack but its errors."""
