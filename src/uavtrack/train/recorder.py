"""What a run writes as it trains (:class:`RunRecorder`): metrics.csv (one row per finished
episode), eval.csv and validation.csv (one row per agent and evaluation), the TensorBoard log
with ``tensorboard``, the progress bar, and each agent's training returns. Both loops
(train/off_policy.py, train/on_policy.py) record through it; the column names are
train/run_layout.py's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.losses import OffPolicyLosses, OnPolicyLosses
from uavtrack.rollout import METRICS
from uavtrack.storage.files import AtomicCsvWriter, check_csv_record
from uavtrack.train.run_layout import EPISODE_COLUMNS, EVAL_COLUMNS, VALIDATION_COLUMNS
from uavtrack.train.state import Progress
from uavtrack.train.tensorboard import LOSS_INTERVAL, TensorBoardLog


class RunRecorder:
    """The metric files, TensorBoard log and progress of one run of K agents."""

    def __init__(self, run_dir: Path, labels: Sequence[str], seeds: Sequence[int],
                 episodes: int, keep_best: bool) -> None:
        self.run_dir = run_dir
        self.labels, self.seeds, self.keep_best = list(labels), list(seeds), keep_best
        self.metrics = AtomicCsvWriter(run_dir / "metrics.csv", EPISODE_COLUMNS)
        self.evals = AtomicCsvWriter(run_dir / "eval.csv", EVAL_COLUMNS)
        self.validations = AtomicCsvWriter(run_dir / "validation.csv", VALIDATION_COLUMNS)
        self.returns = np.full((len(self.seeds), episodes), np.nan)
        """(K, episodes) training return of every episode."""
        self.tb: TensorBoardLog | None = None  # ``tensorboard``: opened by the run's start
        self._flushed_at = 0.0

    def open_tensorboard(self, config: Mapping[str, Any]) -> None:
        """A fresh run's TensorBoard log, its config as text."""
        self.tb = TensorBoardLog(self.run_dir, self.labels, self.seeds)
        self.tb.config_text(dict(config))

    # --------------------------------------------------------------- episodes
    def episode(self, agent: int, world: int, episode: int, step: int, wall: float,
                metrics: Mapping[str, np.ndarray]) -> None:
        """The metrics.csv row of the episode that ``world`` of ``agent`` just finished."""
        m = {name: v[world] for name, v in metrics.items()}
        self.returns[agent, episode] = m["return"]
        self.metrics.append([
            agent, self.seeds[agent], self.labels[agent], episode, step, m["return"],
            int(m["length"]), int(m["success"]), m["tracking_ratio"], m["mean_distance"],
            int(m["collided"]), int(m["lost"]), m["mean_abs_accel"], round(wall, 3),
        ])

    def progress(self, bar: Any, episodes: int, step: int, wall: float) -> None:
        """After ``episodes`` finished episodes: live metrics and the progress bar."""
        if wall - self._flushed_at > 10.0:  # live metrics for watchers, cheaply
            self.metrics.flush()
            self._flushed_at = wall
        bar.update(episodes)
        k = len(self.seeds)
        recent = self.metrics.tail(20 * k)
        ret, succ = (np.mean([float(r[EPISODE_COLUMNS.index(c)]) for r in recent])
                     for c in ("return", "success"))
        bar.set_postfix_str(f"return {ret:.1f} success {succ:.2f} "
                            f"{step * k / max(wall, 1e-9):.0f} agent-steps/s", refresh=False)

    # ------------------------------------------------------------ TensorBoard
    def step_losses(self, step: int, losses: OffPolicyLosses) -> None:
        if self.tb is not None:
            self.tb.losses(step, losses)

    def update_losses(self, step: int, losses: OnPolicyLosses, learned: np.ndarray) -> None:
        if self.tb is not None:  # the iteration's mean, per agent that learned
            self.tb.update_losses(step, losses, learned)

    def episodes_ended(self, step: int, agents: Sequence[int] | np.ndarray,
                       metrics: Mapping[str, np.ndarray], exploration: np.ndarray) -> None:
        if self.tb is not None:
            self.tb.episode(step, agents, metrics, exploration)

    def fps(self, before: int, step: int, fps: float) -> None:
        """The run's speed, every LOSS_INTERVAL env steps."""
        if self.tb is not None and step // LOSS_INTERVAL > before // LOSS_INTERVAL:
            self.tb.fps(step, fps)

    def loop_ended(self, step: int, fps: float) -> None:
        if self.tb is not None:
            self.tb.flush_losses(step)  # the last, shorter loss window
            self.tb.fps(step, fps)

    # ------------------------------------------------------------ evaluations
    def evaluation(self, step: int, episodes: np.ndarray, means: Mapping[str, np.ndarray]
                   ) -> None:
        """eval.csv rows (flushed) and TensorBoard's ``eval/*``."""
        for i in range(len(self.seeds)):
            self.evals.append([i, self.seeds[i], self.labels[i], step, int(episodes[i])]
                              + [float(means[m][i]) for m in METRICS])
        self.evals.flush()
        if self.tb is not None:
            self.tb.evaluation("eval", step, means)

    def validation(self, step: int, episodes: np.ndarray, means: Mapping[str, np.ndarray],
                   score: np.ndarray, better: np.ndarray) -> None:
        """validation.csv rows (flushed) and TensorBoard's ``validation/*``."""
        for i in range(len(self.seeds)):
            self.validations.append(
                [i, self.seeds[i], self.labels[i], step, int(episodes[i])]
                + [float(means[m][i]) for m in METRICS] + [int(better[i])])
        self.validations.flush()
        if self.tb is not None:
            self.tb.evaluation("validation", step, {**means, "score": score})

    def final(self, step: int, config: Mapping[str, Any], means: Mapping[str, np.ndarray]
              ) -> None:
        """TensorBoard's ``final_eval/*`` and hyperparameters; the log closes."""
        if self.tb is not None:
            self.tb.evaluation("final_eval", step, means)
            self.tb.hparams(step, dict(config), dict(means))
            self.tb.close()

    # ------------------------------------------------------------ checkpoints
    def flush(self) -> None:
        self.metrics.flush()
        self.evals.flush()

    def flush_tensorboard(self) -> None:
        if self.tb is not None:
            self.tb.flush()

    def rows(self) -> dict[str, int]:
        """The rows of each CSV so far (a checkpoint's Progress)."""
        return {"metrics_rows": len(self.metrics), "eval_rows": len(self.evals),
                "validation_rows": len(self.validations)}

    def csv_records(self) -> dict[str, dict[str, Any]]:
        """Size and sha256 of the rows of each CSV a checkpoint covers (checked on resume)."""
        writers = [self.metrics, self.evals] + ([self.validations] if self.keep_best else [])
        return {w.path.name: w.record() for w in writers}

    def restore(self, p: Progress, tensorboard: bool) -> int:
        """Continue the files as a checkpoint's :class:`Progress` left them (rows written
        after it are dropped: they will be produced again); returns the env step of the last
        evaluation."""
        for name, record in (p.csv_files or {}).items():  # a damaged CSV: an error, not a gap
            check_csv_record(self.run_dir / name, record)
        self.metrics = AtomicCsvWriter(self.run_dir / "metrics.csv", EPISODE_COLUMNS, resume=True)
        self.evals = AtomicCsvWriter(self.run_dir / "eval.csv", EVAL_COLUMNS, resume=True)
        self.metrics.truncate(p.metrics_rows)
        self.evals.truncate(p.eval_rows)
        col_step = EVAL_COLUMNS.index("env_step")
        evaluated_at = max((int(r[col_step]) for r in self.evals.rows), default=-1)
        if self.keep_best:
            self.validations = AtomicCsvWriter(self.run_dir / "validation.csv",
                                               VALIDATION_COLUMNS, resume=True)
            self.validations.truncate(p.validation_rows)
        col = {name: EPISODE_COLUMNS.index(name) for name in ("agent", "episode", "return")}
        for row in self.metrics.rows:
            agent, episode = int(row[col["agent"]]), int(row[col["episode"]])
            self.returns[agent, episode] = float(row[col["return"]])
        if tensorboard:  # what was logged after the checkpoint is hidden
            self.tb = TensorBoardLog(self.run_dir, self.labels, self.seeds,
                                     purge_step=p.step + 1)
            length = EPISODE_COLUMNS.index("length")
            for row in self.metrics.rows:  # the SB3 windows as they were at the checkpoint
                self.tb.remember(int(row[col["agent"]]), float(row[col["return"]]),
                                 float(row[length]))
        return evaluated_at
