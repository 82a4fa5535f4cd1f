"""The project's own errors. The command line reports each as one line instead of a traceback.

Every error that uavtrack raises on purpose for bad input or a failed run is a
:class:`UavtrackError`; ``uavtrack`` prints it as ``uavtrack COMMAND: error: MESSAGE`` and exits
with code 2 (1 for :class:`TrainingError`). Anything else is a bug and keeps its traceback.

The subclasses keep the builtin base they had before (``ValueError``, ``RuntimeError``) so that
callers catching those still work.
"""

from __future__ import annotations

__all__ = [
    "CheckpointError",
    "ConfigError",
    "CurriculumError",
    "DataError",
    "ObstaclePlacementError",
    "TrainingError",
    "UavtrackError",
    "UsageError",
]


class UavtrackError(Exception):
    """Base of every error that uavtrack raises on purpose (bad input, a failed run)."""


class ConfigError(UavtrackError, ValueError):
    """An invalid configuration value or config file; the message names the file or field."""


class UsageError(UavtrackError, ValueError):
    """Bad command-line use (conflicting options, a directory that is no run, ...)."""


class CheckpointError(UavtrackError, ValueError):
    """A checkpoint is missing, damaged, foreign, too new, or incompatible."""


class CurriculumError(ConfigError):
    """A curriculum file that cannot be run; the message names the file, stage and key."""


class ObstaclePlacementError(ConfigError, RuntimeError):
    """A world whose obstacles cannot be placed as configured (a ConfigError; a RuntimeError
    too, as placement raised before)."""


class DataError(UavtrackError, ValueError):
    """A data file of a run (metrics CSV, results JSON) is empty, damaged or lacks a column."""


class TrainingError(UavtrackError, RuntimeError):
    """Training stopped because something went wrong (a non-finite loss, action, parameter)."""
