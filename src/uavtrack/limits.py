"""What a setting may ask for, refused before any work with the setting that names them: the
range of every numeric setting (:data:`WORLD`, :data:`LEARNER`, :data:`TRAIN`, :data:`SAFETY`,
:data:`FALLBACK`, :data:`OPTIONS`; defined in uavtrack.ranges, re-exported here), sizes that
cannot fit in memory, CPU requests past this machine's, and output directories that cannot be
written.

A run's big allocations are few and cheap to foresee: the replay buffer (agents x capacity x one
transition row), the networks (parameters, targets, Adam moments, gradients), a sampled batch,
and an evaluation's K x E worlds with a row per step. Each estimate is compared with the
machine's physical memory: a request above it could only end in a ``MemoryError`` (or the OOM
killer) after minutes of work, so it is a :class:`~uavtrack.errors.ConfigError` naming the
setting and the number instead. Estimates are rough (within a small factor) and only refuse what
cannot fit; they change no result.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from uavtrack.errors import ConfigError
from uavtrack.ranges import (
    ACCEL_MAX,
    DISTANCE_MAX,
    FALLBACK,
    HIDDEN_LAYERS,
    HIDDEN_WIDTH,
    LEARNER,
    LR_MAX,
    MAX_COUNT,
    MAX_EPISODES,
    MAX_SEED,
    MAX_TEAM,
    MAX_THREADS,
    NOISE_MAX,
    NUM_ENVS,
    OPTIONS,
    REWARD_MAX,
    SAFETY,
    SEED,
    SPEED_MAX,
    TIME_MAX,
    TRAIN,
    TURN_MAX,
    WORLD,
    Range,
    check_range,
    check_ranges,
    check_value,
)

if TYPE_CHECKING:
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import WorldConfig
    from uavtrack.safety import SafetyConfig
    from uavtrack.train.settings import TrainSettings

__all__ = ["ACCEL_MAX", "DISTANCE_MAX", "FALLBACK", "HIDDEN_LAYERS", "HIDDEN_WIDTH", "LEARNER",
           "LR_MAX", "MAX_COUNT", "MAX_EPISODES", "MAX_SEED", "MAX_TEAM", "MAX_THREADS",
           "NOISE_MAX", "NUM_ENVS", "OPTIONS", "REWARD_MAX", "SAFETY", "SEED", "SPEED_MAX",
           "TIME_MAX", "TRAIN", "TURN_MAX", "WORLD", "Range", "check_bytes", "check_evaluation",
           "check_output_dir", "check_range", "check_ranges", "check_run", "check_safety",
           "check_threads", "check_value", "cpu_count", "cpu_note", "eval_bytes", "memory_limit",
           "never_updates", "world_bytes"]


@functools.cache
def cpu_count() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_threads(threads: int | None, option: str = "--threads") -> str | None:
    """A warning when ``threads`` asks for more CPU threads than this machine has (a request
    above ``MAX_THREADS`` is an error): the run still works, its threads only take turns."""
    if threads is None:
        return None
    check_value(option, threads, OPTIONS["--threads"])
    return cpu_note(threads, option, "threads")


def cpu_note(count: int | None, option: str, what: str) -> str | None:
    """The note when ``count`` (threads, or Ray's trials) asks for more CPUs than this process
    may use, else None: a warning, not an error (the results are the same, only slower, and a
    container may show fewer CPUs than it gets)."""
    cpus = cpu_count()
    if count is None or count <= cpus:
        return None
    return (f"{option} {count} is more than the {cpus} CPU(s) this process may use; the {what} "
            "will take turns (results are the same, only slower)")

_FALLBACK_MEMORY = 1 << 40
_WORLD_BYTES = 4096
"""Bytes of one evaluation world besides its per-step rows (state, sensors, statistics)."""
_STEP_BYTES = 256
"""Bytes per world and step of an evaluation (noise rows, a recorded trajectory)."""
_OBSTACLE_BYTES = 128
"""Bytes per world and obstacle (centre, radius, and the beam tests against it)."""


@functools.cache
def memory_limit() -> int:
    """Physical memory of this machine in bytes (1 TiB if the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return _FALLBACK_MEMORY


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.3g} GiB"


def check_bytes(nbytes: float, what: str, where: str) -> None:
    """ConfigError ``WHERE: WHAT needs N GiB, more than this machine's M GiB`` if too big."""
    limit = memory_limit()
    if nbytes > limit:
        raise ConfigError(f"{where}: {what} needs about {_gib(nbytes)} of memory, more than "
                          f"this machine's {_gib(limit)}")


def eval_bytes(world: WorldConfig, worlds: int) -> float:
    """Estimated bytes of an evaluation of ``worlds`` episodes side by side."""
    return float(worlds) * (_WORLD_BYTES + sum(world_bytes(world).values()))


def world_bytes(world: WorldConfig) -> dict[str, float]:
    """Estimated bytes of one world that grow with ``max_steps`` and with ``num_obstacles``."""
    return {"max_steps": _STEP_BYTES * (float(world.max_steps) + 1.0),
            "num_obstacles": _OBSTACLE_BYTES * float(world.num_obstacles)}


def check_evaluation(world: WorldConfig, agents: int, episodes: int, where: str,
                     what: str = "evaluation") -> None:
    """Refuse an evaluation of ``agents`` x ``episodes`` worlds that cannot fit in memory."""
    check_bytes(eval_bytes(world, agents * episodes),
                f"{what} of {agents} agent(s) x {episodes} episodes of max_steps "
                f"{world.max_steps}", where)


def _mlp_params(sizes: Sequence[int]) -> int:
    return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:], strict=False))


@runtime_checkable
class _Replay(Protocol):
    """A replay learner's config (agents.config.ReplayConfig, which this layer cannot
    import): what its memory and its first update depend on."""

    batch_size: int
    buffer_size: int
    learning_starts: int
    start_when_full: bool


@runtime_checkable
class _Rollout(Protocol):
    """PPO's config (agents.config.PPOConfig): the size of its rollout."""

    n_worlds: int
    n_steps: int


def _learner_bytes(world: WorldConfig, learner: LearnerConfig, agents: int) -> dict[str, float]:
    obs, act = world.obs_dim, 2
    hidden = list(learner.hidden)
    critics = 2 if learner.twin_critics else 1
    params = _mlp_params([obs, *hidden, act]) + critics * _mlp_params([obs + act, *hidden, 1])
    # weights, targets, two Adam moments, gradients; float32
    sizes = {f"hidden = {hidden}": 4.0 * 5 * agents * params}
    if isinstance(learner, _Rollout):  # a rollout of n_worlds x n_steps rows, and its worlds
        worlds, steps = learner.n_worlds, learner.n_steps
        sizes[f"n_worlds x n_steps = {worlds} x {steps}"] = (4.0 * agents * worlds * steps
                                                             * (obs + act + 6))
        sizes[f"n_worlds = {worlds}"] = (float(agents) * worlds
                                         * (_WORLD_BYTES + sum(world_bytes(world).values())))
    if isinstance(learner, _Replay):
        row = 2 * obs + act + 3  # obs, next obs, action, reward, done, discount
        widest = max([obs + act, *hidden])
        sizes[f"buffer_size = {learner.buffer_size}"] = (4.0 * agents * learner.buffer_size
                                                         * row)
        # a sampled batch and its activations through every layer, forward and backward
        sizes[f"batch_size = {learner.batch_size}"] = (
            4.0 * 4 * agents * learner.batch_size
            * (row + (critics + 1) * widest * (len(hidden) + 1)))
    return sizes


def check_run(world: WorldConfig, learners: Iterable[LearnerConfig], settings: TrainSettings,
              where: str) -> None:
    """Refuse a training run whose buffers, networks or evaluations cannot fit in memory.

    ``learners``: one config for all agents, or one per agent (as ``train`` takes them).
    """
    configs = list(learners)
    k = len(settings.seeds)
    per_config = k if len(configs) == 1 else 1
    totals: dict[str, float] = {}
    for learner in configs:
        for name, nbytes in _learner_bytes(world, learner, per_config).items():
            totals[name] = totals.get(name, 0.0) + nbytes
    for name, nbytes in totals.items():
        check_bytes(nbytes, f"{name} for {k} agent(s)", where)
    check_bytes(sum(totals.values()), f"the learners of {k} agent(s) together", where)
    # the run keeps one return per agent and episode (float64)
    check_bytes(8.0 * k * settings.episodes, f"episodes = {settings.episodes} for {k} agent(s)",
                where)
    evaluations = {"final_eval_episodes": settings.final_eval_episodes,
                   "eval_episodes": settings.eval_episodes}
    if settings.keep_best:
        evaluations["validation_episodes"] = settings.validation_episodes
    for name, episodes in evaluations.items():
        check_evaluation(world, k, episodes, where, f"{name} = {episodes}: an evaluation")


def never_updates(world: WorldConfig, learner: LearnerConfig, settings: TrainSettings
                  ) -> str | None:
    """A note when an off-policy learner can never update in this run: it updates once it has
    seen more than ``learning_starts`` transitions (or, ``start_when_full``, a full buffer),
    and an agent sees at most episodes x max_steps of them. A note, not an error: a run may be
    meant to only fill a buffer for a later ``--keep replay``."""
    if not isinstance(learner, _Replay):
        return None
    most = settings.episodes * world.max_steps
    if learner.start_when_full and learner.buffer_size > most:
        return (f"buffer_size = {learner.buffer_size} with start_when_full is more than the "
                f"{most} transitions an agent sees (episodes x max_steps): it never updates")
    if learner.learning_starts >= most:
        return (f"learning_starts = {learner.learning_starts} is not below the {most} "
                "transitions an agent sees (episodes x max_steps): it never updates")
    return None


def check_safety(world: WorldConfig, safety: SafetyConfig, where: str) -> None:
    """Refuse a safety filter whose backup table (uavtrack.safety.backup_table) cannot fit in
    memory: one table per backup turn, speed (1 m/s apart from v_min to v_max) and, with an
    actuator lag, 9 yaw-rate states, each of cells ``resolution`` wide over the reach of a
    backup (v_max x horizon, plus the disc and margin), two float32 values a cell."""
    speeds = math.floor(world.v_max - world.v_min + 0.5) + 1
    lag = world.actuator_lag if safety.actuator_lag is None else safety.actuator_lag
    tables = len(safety.backup_turns) * speeds * (9 if lag > 0 else 1)
    reach = (world.v_max * safety.horizon + safety.assumed_radius + safety.margin
             + 2 * safety.resolution)
    cells = (reach / safety.resolution + 1) * (2 * reach / safety.resolution + 1)
    check_bytes(8.0 * tables * cells, f"the safety filter's backup table (horizon = "
                f"{safety.horizon}, resolution = {safety.resolution}, v_max = {world.v_max})",
                where)


def check_output_dir(out: str | os.PathLike[str], option: str = "--out") -> None:
    """Refuse an output directory that cannot be one, before any work: an existing file, a
    path under a file, or one whose nearest existing folder is not writable."""
    from uavtrack.errors import UsageError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out} is a file, not a directory")
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise UsageError(f"{option} {out} lies under {existing}, which is a file")
    if existing.is_dir() and not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {out}: {existing} is not writable")


