"""Optional live metrics for TensorBoard (``TrainSettings.tensorboard``, ``--tensorboard``).

Each agent of a run is one TensorBoard run, ``<run_dir>/tensorboard/<label>-seed<seed>/``, so
the seeds of a run (and, pointed at a curriculum directory, its stages) overlay in one chart per
tag. Every step is an environment step of the run (a loop iteration, as ``env_step`` of the CSV
files). Tags:

``train/return``, ``train/success``, ``train/tracking_ratio``, ``train/collided``,
``train/length`` (and the other metrics of ``metrics.csv``: ``lost``, ``mean_distance``,
``mean_abs_accel``)
    every finished training episode (its row of ``metrics.csv``);
``train/noise_scale``
    the exploration noise of that episode: the standard deviation of the Gaussian part where
    the agent's noise has one, else the OU sigma (0 without noise);
``loss/critic``, ``loss/actor``
    the mean over the gradient steps of the last :data:`LOSS_INTERVAL` environment steps (steps
    that computed no such loss are left out), and once more at the end of the run;
``eval/<metric>``, ``validation/<metric>``, ``validation/score``, ``final_eval/<metric>``
    the rows of ``eval.csv`` and ``validation.csv`` (with keep_best's score) and the final test;
``rollout/ep_rew_mean``, ``rollout/ep_len_mean``
    Stable-Baselines3's names: the mean return and length of the agent's last
    :data:`SB3_WINDOW` training episodes (as SB3's ``stats_window_size``), at every finished
    episode;
``time/fps``
    environment steps of each agent per second of the run's wall time so far (its training
    worlds' transitions, as SB3 counts them), every :data:`LOSS_INTERVAL` steps and at the end.

Also the run's resolved config (``config.json``) as the text ``config`` at step 0, and at the end
each agent's hyperparameters (its learner's fields, the ``train`` settings, its seed and label,
the run's task) for TensorBoard's HPARAMS tab, with the ``final_eval/<metric>`` values as its
metrics.

Writing is the only effect: no random stream is touched, so a run logs the same numbers with or
without it. The files are written by ``torch.utils.tensorboard`` and need the ``tensorboard``
package (``pip install tensorboard``, or the ``tensorboard`` extra of uavtrack).
"""

from __future__ import annotations

import json
import shutil
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.losses import OffPolicyLosses, OnPolicyLosses
from uavtrack.agents.noise import noise_scale as noise_scale  # its old import path
from uavtrack.errors import ConfigError
from uavtrack.rollout import METRICS
from uavtrack.storage.manifest import record_written
from uavtrack.train.run_layout import run_names

LOSS_INTERVAL = 1000
"""Environment steps between two points of the loss curves (and of ``time/fps``)."""
SB3_WINDOW = 100
"""Episodes in ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean`` (SB3's default)."""
DIRECTORY = "tensorboard"


def require_tensorboard() -> None:
    """Raise a one-line ConfigError naming what to install when TensorBoard's writer is absent."""
    try:
        # imported only to learn whether it can be: it needs the tensorboard package
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        raise ConfigError("TensorBoard logging (--tensorboard, [train] tensorboard = true) needs "
                          "the tensorboard package: pip install tensorboard "
                          "(or pip install 'uavtrack[tensorboard]')") from None


def remove_events(run_dir: str | Path) -> None:
    """A fresh run: remove the event files an earlier run left in ``run_dir``."""
    directory = Path(run_dir) / DIRECTORY
    if directory.is_dir():
        shutil.rmtree(directory)


def _after_earlier_files(directory: Path) -> None:
    """Wait, if needed, until a new event file will sort after the existing ones.

    TensorBoard reads a run's event files in name order, and the name starts with the second
    it was created in; a run resumed within the same second as its earlier writer's file (a
    crash and an immediate resume) would otherwise be read first, and its purge would hide the
    wrong steps."""
    import time

    stamps = [int(p.name.split(".")[3]) for p in directory.glob("*/events.out.tfevents.*")
              if p.name.split(".")[3].isdigit()]
    now = time.time()
    if stamps and max(stamps) >= int(now):
        time.sleep(max(stamps) + 1 - now)


def agent_hparams(config: Mapping[str, Any], agent: int) -> dict[str, Any]:
    """Agent ``agent``'s hyperparameters from a resolved config: ``learner/<field>``,
    ``train/<field>`` (its own ``seed`` and ``label`` instead of the lists), the run's top-level
    values (``task``); lists and None as text, as TensorBoard takes numbers, text and bools."""
    def value(v: Any) -> Any:
        return v if isinstance(v, bool | int | float | str) else json.dumps(v)

    learners = config.get("learners") or [{}]
    learner = learners[agent] if agent < len(learners) else learners[0]
    train = dict(config.get("train") or {})
    seeds, labels = train.pop("seeds", None), train.pop("labels", None)
    out: dict[str, Any] = {k: value(v) for k, v in config.items()
                           if isinstance(v, bool | int | float | str)}
    out.update({f"learner/{k}": value(v) for k, v in learner.items()})
    out.update({f"train/{k}": value(v) for k, v in train.items()})
    if isinstance(seeds, list | tuple) and agent < len(seeds):
        out["seed"] = value(seeds[agent])
    if isinstance(labels, list | tuple) and agent < len(labels):
        out["label"] = value(labels[agent])
    return out


class TensorBoardLog:
    """The event files of one run: one ``SummaryWriter`` per agent.

    ``purge_step`` (a resumed run: its checkpoint's step + 1): TensorBoard hides what an earlier
    writer logged at this step or later, so the steps the run does again are not shown twice.
    """

    def __init__(self, run_dir: str | Path, labels: Sequence[str], seeds: Sequence[int],
                 purge_step: int | None = None) -> None:
        require_tensorboard()
        from torch.utils.tensorboard import SummaryWriter

        self.directory = Path(run_dir) / DIRECTORY
        if purge_step is not None:
            _after_earlier_files(self.directory)
        self.writers: list[Any] = [
            SummaryWriter(str(self.directory / name), purge_step=purge_step, flush_secs=10)
            for name in run_names(labels, seeds)]
        for writer in self.writers:  # in the run's manifest of written files (they grow)
            name = getattr(getattr(writer.file_writer, "event_writer", None), "_file_name", None)
            if isinstance(name, str):
                record_written(name, None)
        k = len(self.writers)
        self._recent: list[deque[tuple[float, float]]] = [deque(maxlen=SB3_WINDOW)
                                                          for _ in range(k)]
        self._loss_sum = {"critic": np.zeros(k), "actor": np.zeros(k)}
        self._loss_count = {"critic": np.zeros(k, dtype=np.int64),
                            "actor": np.zeros(k, dtype=np.int64)}

    def episode(self, step: int, agents: Sequence[int] | np.ndarray,
                metrics: Mapping[str, np.ndarray], noise: np.ndarray) -> None:
        """The finished training episodes of ``agents`` (indices) at env step ``step``."""
        for i in agents:
            w = self.writers[int(i)]
            for name in METRICS:
                w.add_scalar(f"train/{name}", float(metrics[name][i]), step)
            w.add_scalar("train/noise_scale", float(noise[i]), step)
            recent = self.remember(int(i), float(metrics["return"][i]),
                                   float(metrics["length"][i]))
            w.add_scalar("rollout/ep_rew_mean", float(np.mean([r for r, _ in recent])), step)
            w.add_scalar("rollout/ep_len_mean", float(np.mean([n for _, n in recent])), step)

    def remember(self, agent: int, episode_return: float, length: float
                 ) -> deque[tuple[float, float]]:
        """Count one finished episode of ``agent`` in its SB3 window (a resumed run refills
        the window from ``metrics.csv``); returns the window."""
        self._recent[agent].append((episode_return, length))
        return self._recent[agent]

    def fps(self, step: int, fps: float) -> None:
        """``time/fps`` of every agent at env step ``step``."""
        for w in self.writers:
            w.add_scalar("time/fps", fps, step)

    def config_text(self, config: Mapping[str, Any]) -> None:
        """The run's resolved config as the text ``config`` (a JSON block) at step 0."""
        # four spaces: TensorBoard renders the text as Markdown, this keeps it a code block
        text = "\n".join("    " + line for line in json.dumps(config, indent=2).splitlines())
        for w in self.writers:
            w.add_text("config", text, 0)

    def hparams(self, step: int, config: Mapping[str, Any],
                final: Mapping[str, np.ndarray]) -> None:
        """Each agent's hyperparameters (:func:`agent_hparams`) with its final test means
        ``final`` (K,) as the metrics ``final_eval/<name>`` (the scalars of that name)."""
        from torch.utils.tensorboard.summary import hparams

        for i, w in enumerate(self.writers):
            metrics = {f"final_eval/{name}": float(v[i]) for name, v in final.items()}
            # into the agent's own run (SummaryWriter.add_hparams would open another one),
            # beside the final_eval scalars that hold the metrics' values
            writer = w._get_file_writer()
            for summary in hparams(agent_hparams(config, i), metrics):
                writer.add_summary(summary, step)

    def losses(self, step: int, losses: OffPolicyLosses) -> None:
        """Add one gradient step's losses (NaN where none was computed); every
        :data:`LOSS_INTERVAL` env steps, log their means."""
        for name, values in (("critic", losses.critic_loss), ("actor", losses.actor_loss)):
            ok = np.isfinite(values)
            self._loss_sum[name] += np.where(ok, values, 0.0)
            self._loss_count[name] += ok
        if step % LOSS_INTERVAL == 0:
            self.flush_losses(step)

    def update_losses(self, step: int, losses: OnPolicyLosses, learned: np.ndarray) -> None:
        """Log one PPO update's losses (each term's mean over its minibatch steps) of the
        agents that ``learned`` (K,)."""
        for name, values in losses._asdict().items():
            for i in np.flatnonzero(learned):
                self.writers[i].add_scalar(f"loss/{name}", float(values[i]), step)

    def flush_losses(self, step: int) -> None:
        """Log the mean losses since the last point (agents that took no step: nothing)."""
        for name in ("critic", "actor"):
            count, total = self._loss_count[name], self._loss_sum[name]
            for i in np.flatnonzero(count):
                self.writers[i].add_scalar(f"loss/{name}", float(total[i] / count[i]), step)
            count[:] = 0
            total[:] = 0.0

    def evaluation(self, prefix: str, step: int, means: Mapping[str, np.ndarray]) -> None:
        """Per-agent means (K,) as ``<prefix>/<name>`` (eval, validation, final_eval)."""
        for name, values in means.items():
            for i, w in enumerate(self.writers):
                w.add_scalar(f"{prefix}/{name}", float(values[i]), step)

    def flush(self) -> None:
        for w in self.writers:
            w.flush()

    def close(self) -> None:
        """Write everything out and close the files (again: nothing)."""
        for w in self.writers:
            w.close()
        self.writers = []
