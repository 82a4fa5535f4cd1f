"""A run's identity: the settings that change its numbers, as a versioned digest.

A run's identity (version :data:`VERSION`) is the set of fields of its resolved config (what
``config.json`` holds) that change what it computes:

- ``world.*``: every :class:`~uavtrack.config.WorldConfig` field (the task's world, its
  observation, obstacles, disturbances, randomisation);
- ``learners[i].*``: every field of each agent's config as config.json lists it
  (:meth:`~uavtrack.agents.config.LearnerConfig.to_dict`: the algorithm, network sizes,
  learning rates, ..., the other learner families' fields at their fixed value or None);
- ``train.*``: the :class:`~uavtrack.train.settings.TrainSettings` fields but those that change
  no number of the run: ``progress``, ``tensorboard``, ``device``, ``checkpoint_interval``
  and ``keep_checkpoints`` (the episode count and the seeds are part of it: a resumed run keeps
  the budget it started with);
- the run's ``task``, ``init``, ``transfer``, ``keep``, ``flight3d``, ``safety`` and, for a
  curriculum stage, ``stage``, where present and not empty.

Canonical form: each field as ``name: value`` with the value as JSON (tuples as lists), kept
only where it differs from the field's default (the dataclass default; for the top-level keys:
absent, None or empty); the digest is the sha256 of ``json.dumps(fields, sort_keys=True,
separators=(",", ":"))``. A field added later with a default therefore leaves the digest of
every earlier run unchanged. The record ``{"version", "digest", "fields"}`` is stored in each
checkpoint's and policy file's meta and in the run's marker; :func:`check_same` compares two
records field by field and names the first that differs. A record of another version is not
compared (nothing to refuse by), nor is a run without one (written before the digest
existed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from functools import cache
from typing import Any

from uavtrack.errors import ConfigError

__all__ = ["VERSION", "check_same", "differs", "identity", "same_run"]

VERSION = 1
TRAIN_IGNORED = frozenset({"progress", "tensorboard", "device", "checkpoint_interval",
                           "keep_checkpoints"})
"""TrainSettings fields that change no number of a run (how it reports, where it computes,
how often it saves to resume exactly)."""
TOP_KEYS = ("task", "init", "transfer", "keep", "flight3d", "safety", "stage")


DEFAULT = "<default>"
"""What :func:`differs` gives for a side that keeps a field at its default."""


def _json(value: Any) -> Any:
    return json.loads(json.dumps(value, default=list))


@cache
def _defaults() -> dict[str, dict[str, Any]]:
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import WorldConfig
    from uavtrack.train.settings import TrainSettings

    return {"world": _json(dataclasses.asdict(WorldConfig())),
            "learner": _json(LearnerConfig().to_dict()),  # every family's fields
            "train": _json(dataclasses.asdict(TrainSettings()))}


def _table(config: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = config.get(key)
    if not isinstance(value, Mapping):
        raise ConfigError(f"the run's '{key}' must be a table, got {value!r}")
    return value


def _fields(config: Mapping[str, Any]) -> dict[str, Any]:
    defaults = _defaults()
    fields: dict[str, Any] = {}

    def add(prefix: str, table: Mapping[str, Any], default: Mapping[str, Any],
            ignored: frozenset[str] = frozenset()) -> None:
        for name, value in table.items():
            value = _json(value)
            if name not in ignored and (name not in default or value != default[name]):
                fields[f"{prefix}.{name}"] = value

    add("world", _table(config, "world"), defaults["world"])
    learners = config.get("learners")
    if not isinstance(learners, list) or not all(isinstance(c, Mapping) for c in learners):
        raise ConfigError(f"the run's 'learners' must be a list of tables, got {learners!r}")
    for i, learner in enumerate(learners):
        add(f"learners[{i}]", learner, defaults["learner"])
    add("train", _table(config, "train"), defaults["train"], TRAIN_IGNORED)
    for key in TOP_KEYS:
        value = _json(config.get(key))
        if value not in (None, [], {}, ""):
            fields[key] = value
    return fields


def identity(config: Mapping[str, Any]) -> dict[str, Any]:
    """The identity record of a resolved run config: ``{"version", "digest", "fields"}``."""
    fields = _fields(config)
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return {"version": VERSION, "digest": hashlib.sha256(text.encode()).hexdigest(),
            "fields": fields}


def differs(stored: Any, current: Mapping[str, Any]) -> tuple[str, Any, Any] | None:
    """The first field (sorted) whose value differs between a stored identity record and the
    ``current`` one, as (field, stored value, current value; DEFAULT where one side keeps
    the default), or None: the same run, a record of another version, or no record."""
    if not isinstance(stored, Mapping) or stored.get("version") != VERSION:
        return None
    if stored.get("digest") == current["digest"]:
        return None
    theirs = stored.get("fields")
    if not isinstance(theirs, Mapping):
        return ("identity", "damaged", "a record")
    ours = current["fields"]
    for name in sorted(set(theirs) | set(ours)):
        a, b = theirs.get(name, DEFAULT), ours.get(name, DEFAULT)
        if a != b:
            return name, a, b
    return ("identity digest", stored.get("digest"), current["digest"])


def _short(value: Any) -> str:
    if value is DEFAULT:
        return "the default"
    text = repr(value) if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_same(stored: Any, current: Mapping[str, Any], stored_where: str,
               current_where: str, fix: str) -> None:
    """A one-line ConfigError naming the first differing field unless the identity record
    ``stored`` (of ``stored_where``) is that of the run ``current`` describes (of
    ``current_where``); ``fix`` says what to do."""
    found = differs(stored, current)
    if found is not None:
        name, a, b = found
        raise ConfigError(f"{name} is {_short(b)} in {current_where} but {_short(a)} in "
                          f"{stored_where}: not the same run; {fix}")


def same_run(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two resolved configs describe the same run (the same identity)."""
    try:
        return identity(a)["digest"] == identity(b)["digest"]
    except (ConfigError, TypeError, ValueError):
        return False
