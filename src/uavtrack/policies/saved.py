"""Where a saved policy lies and the world it flies in: a run directory, its ``policy.json``, a
curriculum directory (its final stage) or ``pretrained:NAME`` (:func:`resolve_policy_path`),
and the task and world of the run that trained it (:func:`policy_world`). Below the loaders
(:mod:`uavtrack.policies.load` with torch, :mod:`uavtrack.onboard` without, and
:mod:`uavtrack.policies.source`, which picks one), which all use these."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from uavtrack.errors import CheckpointError, UsageError

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

__all__ = ["TRAINING_ONLY_WORLD_FIELDS", "SavedPolicy", "curriculum_final_stage", "policy_task",
           "policy_world", "resolve_policy_path", "tested_world_fields"]


class SavedPolicy(Protocol):
    """What the world helpers read of a policy: its ``meta`` (``obs_dim``, ``config``) and
    ``path``."""

    meta: dict[str, Any]
    path: Path


def resolve_policy_path(path: str | Path) -> Path:
    """A run directory means its ``policy`` checkpoint, a curriculum directory its final
    stage's (:func:`curriculum_final_stage`), ``pretrained:NAME`` a shipped policy
    (:mod:`uavtrack.policies.pretrained`); anything else is a checkpoint path."""
    from uavtrack.policies import pretrained

    if pretrained.is_pretrained(str(path)):
        return pretrained.policy_stem(str(path))
    path = Path(path)
    if path.is_dir() and (path / "policy.json").exists():
        return path / "policy"
    stage = curriculum_final_stage(path)
    if stage is not None:
        if not (stage / "policy.json").exists():
            raise CheckpointError(f"{path} is a curriculum whose final stage "
                                       f"'{stage.name}' is not finished (no policy.json)")
        return stage / "policy"
    if path.is_dir():
        raise CheckpointError(f"{path} is a directory without policy.json: not a finished run")
    return path


def curriculum_final_stage(path: str | Path) -> Path | None:
    """The last stage's directory of a curriculum run (a directory with ``curriculum.json``
    and no ``policy.json``, in the stage order of its ``resolved`` curriculum), else None."""
    from uavtrack.storage.files import read_json

    path = Path(path)
    record = path / "curriculum.json"
    if not path.is_dir() or (path / "policy.json").exists() or not record.is_file():
        return None
    data = read_json(record, CheckpointError)
    resolved = data.get("resolved") if isinstance(data, dict) else None
    stages = resolved.get("stages") if isinstance(resolved, dict) else None
    last = stages[-1] if isinstance(stages, list) and stages else None
    if not isinstance(last, dict) or not isinstance(last.get("name"), str):
        raise CheckpointError(f"{record}: no 'resolved' stages; not a curriculum run's record")
    return path / last["name"]


TRAINING_ONLY_WORLD_FIELDS = ("target_motion", "num_obstacles", "randomize", "collision_margin")
"""World fields a policy's tests do not take from its training world: the task's own target and
obstacles, no training randomisation, and a collision on contact (a margin is a training aid)."""


def tested_world_fields(policy: SavedPolicy) -> dict[str, Any]:
    """The ``[world]`` fields of the run that trained ``policy`` which its tests fly with."""
    config = policy.meta.get("config")
    world = config.get("world") if isinstance(config, dict) else None
    return {k: v for k, v in (world if isinstance(world, dict) else {}).items()
            if k not in TRAINING_ONLY_WORLD_FIELDS}


def policy_task(policy: SavedPolicy, task: str | None = None) -> str:
    """``task``, else the task of the run (or curriculum stage) that trained ``policy``."""
    config = policy.meta.get("config")
    run_cfg = config if isinstance(config, dict) else {}
    stage = run_cfg.get("stage")
    task = task or run_cfg.get("task") or (stage.get("task") if isinstance(stage, dict) else None)
    if task is None:
        raise UsageError(f"{policy.path}: cannot tell its task; pass --task")
    return str(task)


def policy_world(policy: SavedPolicy, task: str | None = None,
                 overrides: dict[str, Any] | None = None, where: str | None = None
                 ) -> WorldConfig:
    """The world ``uavtrack evaluate`` flies ``policy`` in: its training world as its tests fly
    it (:func:`tested_world_fields`) in ``task`` (default: its own), ``overrides`` on top;
    ``where`` names them in a ConfigError. UsageError when its observation does not fit."""
    from uavtrack.options import checked_world

    fields = tested_world_fields(policy)
    if task is not None:  # a task asked for sets its team's size (a single policy in a team)
        fields = {k: v for k, v in fields.items() if k not in ("num_uavs", "num_targets")}
    task = policy_task(policy, task)
    cfg = checked_world(task, {**fields, **(overrides or {})},
                        where or f"world of {policy.path}")
    obs_dim = policy.meta.get("obs_dim")
    own = cfg.observation_layout.own_size  # a single-UAV policy in a team
    if obs_dim is not None and obs_dim not in (cfg.obs_dim, own):
        raise UsageError(f"{policy.path} has obs_dim {policy.meta['obs_dim']} but task "
                         f"'{task}' with this config has {cfg.obs_dim}")
    return cfg
