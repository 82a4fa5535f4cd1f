"""Errors that the command line reports as one line instead of a traceback."""


class TrainingError(RuntimeError):
    """Training stopped because something went wrong (a non-finite loss, action, parameter)."""
