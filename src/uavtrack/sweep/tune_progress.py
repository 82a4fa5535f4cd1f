"""The progress log of a sweep: a line whenever the count of trials done, running, pending
or failed changes, and one for each retried trial.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

Log = Callable[[str], None]


def progress_callback(total: int, log: Log) -> Any:
    from ray.tune import Callback

    class Progress(Callback):
        """One line per change: trials done / running / pending (and failed)."""

        def __init__(self) -> None:
            self.last: tuple[int, ...] | None = None

        def _show(self, trials: list[Any], starting: Any = None) -> None:
            # Tune calls on_trial_start before it marks the trial RUNNING.
            status = ["RUNNING" if t is starting else t.status for t in trials]
            failed = sum(s == "ERROR" or (s == "TERMINATED" and (t.last_result or {}).get(
                "status") == "failed") for s, t in zip(status, trials, strict=True))
            done = status.count("TERMINATED") + status.count("ERROR")
            running = status.count("RUNNING")
            counts = (done, running, total - done - running, failed)
            if counts != self.last:
                self.last = counts
                log(f"sweep: {done}/{total} trials done, {running} running, "
                    f"{counts[2]} pending" + (f", {failed} failed" if failed else ""))

        def on_trial_start(self, iteration: int, trials: list[Any], trial: Any,
                           **info: Any) -> None:
            self._show(trials, starting=trial)

        def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any,
                              **info: Any) -> None:
            self._show(trials)

        def on_trial_error(self, iteration: int, trials: list[Any], trial: Any,
                           **info: Any) -> None:
            self._show(trials)

        def on_experiment_end(self, trials: list[Any], **info: Any) -> None:
            self._show(trials)

        def on_trial_recover(self, iteration: int, trials: list[Any], trial: Any,
                             **info: Any) -> None:
            log(f"sweep: trial {_shown_name(trial)} failed ({_error_line(trial)}); retried "
                f"({trial.num_failures} of at most {trial.max_failures} retries)")
            self._show(trials)

    return Progress()


def _shown_name(trial: Any) -> str:
    """The name a trial was given (a grid's group, or a searcher's c000, ...)."""
    return str(getattr(trial, "custom_trial_name", None) or trial)


def _error_line(trial: Any) -> str:
    """The last line of a trial's error (the exception), or what Tune says when it has none."""
    try:
        error = trial.get_error()
    except Exception:  # noqa: BLE001  # a report line must not stop the sweep
        error = None
    lines = str(error).strip().splitlines() if error is not None else []
    return lines[-1] if lines else "no error recorded"
