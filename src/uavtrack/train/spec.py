"""What a training run is (:class:`RunSpec`): its world, one learner config per agent, its
settings, the 3D simulator and the safety filter it trains with, and where it comes from
(:class:`RunOrigin`). Plain data: :meth:`RunSpec.config` is what the run's ``config.json``
holds (:func:`resolved_config`), :meth:`RunSpec.from_config` reads it back, and
:meth:`RunSpec.identity` is the run's identity (train/identity.py), the digest every
checkpoint, policy file and marker of the run carries.

A ``config.json`` holds, beside ``world``, ``learners`` and ``train``, these keys, in this
order, each where the run has it: ``task``, ``init``, ``command``, ``sweep``, ``experiment``,
``transfer``, ``keep``, ``stage``, ``curriculum``, ``flight3d``, ``safety``; then any other
key an older version wrote (kept as it is: :attr:`RunOrigin.notes`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.env.flight_config import FlightConfig
from uavtrack.errors import ConfigError
from uavtrack.options import make_config
from uavtrack.safety import SafetyConfig, safety_config
from uavtrack.train import identity as run_identity
from uavtrack.train.settings import TrainSettings

__all__ = ["RUN_KEYS", "RunOrigin", "RunSpec", "read_config", "resolved_config"]

RUN_KEYS = ("world", "learners", "train")
"""The tables of a run's config.json that hold its world, its learners and its settings."""
_SIMULATOR, _SAFETY = "flight3d", "safety"


def resolved_config(world: WorldConfig, learners: Sequence[LearnerConfig],
                    settings: TrainSettings, extra: Mapping[str, Any] | None = None
                    ) -> dict[str, Any]:
    """Everything that determines a run, as written to ``config.json`` (``extra``: the keys
    beside world, learners and train; :meth:`RunSpec.config` gives them)."""
    return {
        "world": world.to_dict(),
        "learners": [c.to_dict() for c in learners],
        "train": dataclasses.asdict(settings),
        **(extra or {}),
    }


@dataclass(frozen=True)
class RunOrigin:
    """Where a run comes from, as its config.json records it. ``task``, ``init``,
    ``transfer``, ``keep`` and ``stage`` are part of the run's identity; the rest is a record
    (who started it, for what)."""

    task: str | None = None
    """The task preset the world was built from (``train --task``)."""
    init: str | None = None
    """The policy the run started from (a run, a policy file, ``pretrained:NAME``)."""
    records_init: bool = False
    """Whether config.json names ``init`` also when the run starts from scratch (``train``,
    a sweep trial and E7's runs do); always so when ``init`` is set."""
    command: tuple[str, ...] = ()
    """The command line that started the run (``uavtrack train ...``)."""
    sweep_group: str | None = None
    """The sweep group the run trains (its run directory's name)."""
    experiment: str | None = None
    """The experiment the run belongs to (the experiments' runs from scratch)."""
    transfer: tuple[str, ...] = ()
    """The networks taken from ``init`` (``train --transfer``; empty: all of them)."""
    keep: tuple[str, ...] = ()
    """What else was carried over from ``init``'s training checkpoint (``train --keep``)."""
    stage: Mapping[str, Any] | None = None
    """A curriculum stage: the stage, as its curriculum declares it."""
    curriculum: Mapping[str, Any] | None = None
    """A curriculum stage: the whole curriculum."""
    notes: tuple[tuple[str, Any], ...] = ()
    """Other keys of the config.json it was read from (an older version's), as they were."""

    def __post_init__(self) -> None:
        if self.init is not None:  # one way to say it, so that equal origins compare equal
            object.__setattr__(self, "records_init", True)

    def records(self) -> dict[str, Any]:
        """The keys config.json holds for this origin, in their order (empty ones left out)."""
        values: dict[str, Any] = {
            "task": self.task, "init": self.init, "command": list(self.command),
            "sweep": None if self.sweep_group is None else {"group": self.sweep_group},
            "experiment": self.experiment, "transfer": list(self.transfer),
            "keep": list(self.keep), "stage": self.stage, "curriculum": self.curriculum}
        kept = {k: v for k, v in values.items() if v not in (None, [])}
        if self.records_init:
            kept = {k: values[k] for k in values if k in kept or k == "init"}
        return kept

    @classmethod
    def from_records(cls, records: Mapping[str, Any], where: str) -> RunOrigin:
        """The origin config.json records (its keys beside the run's tables, the simulator and
        the safety filter); a one-line ConfigError naming ``where`` for a damaged one."""
        sweep = records.get("sweep")
        if sweep is not None and not (isinstance(sweep, Mapping)
                                      and isinstance(sweep.get("group"), str)):
            raise ConfigError(f"{where}: 'sweep' must be a table with the group's name, got "
                              f"{sweep!r}")
        return cls(
            task=_text(records, "task", where), init=_text(records, "init", where),
            records_init="init" in records, command=_names(records, "command", where),
            sweep_group=None if sweep is None else sweep["group"],
            experiment=_text(records, "experiment", where),
            transfer=_names(records, "transfer", where), keep=_names(records, "keep", where),
            stage=_mapping(records, "stage", where),
            curriculum=_mapping(records, "curriculum", where),
            notes=tuple((k, v) for k, v in records.items() if k not in _RECORDED))


_RECORDED = ("task", "init", "command", "sweep", "experiment", "transfer", "keep", "stage",
             "curriculum", _SIMULATOR, _SAFETY)
"""The keys beside the run's tables that a spec reads (the rest are its origin's notes)."""


def _text(records: Mapping[str, Any], key: str, where: str) -> str | None:
    value = records.get(key)
    if value is not None and not isinstance(value, str):
        raise ConfigError(f"{where}: '{key}' must be a string, got {value!r}")
    return value


def _names(records: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
    value = records.get(key) or []
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where}: '{key}' must be a list of names, got {value!r}")
    return tuple(value)


def _mapping(records: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any] | None:
    value = records.get(key)
    if value is not None and not isinstance(value, Mapping):
        raise ConfigError(f"{where}: '{key}' must be a table, got {value!r}")
    return value


@dataclass(frozen=True)
class RunSpec:
    """One training run, everything that decides its numbers and what its config.json
    records: built by :meth:`of` (or from a config.json, :meth:`from_config`), trained by
    :func:`uavtrack.train.entry.run_or_resume`."""

    world: WorldConfig
    learners: tuple[LearnerConfig, ...]
    """One per agent (``settings.seeds``)."""
    settings: TrainSettings
    simulator: FlightConfig | None = None
    """The 3D flight simulator the run trains and is evaluated in; None: the 2D world."""
    safety: SafetyConfig | None = None
    """The safety filter the run trains (and is evaluated) through; None: none."""
    origin: RunOrigin = RunOrigin()
    omitted: tuple[str, ...] = ()
    """Fields of ``flight3d`` and ``safety`` the config.json it was read from leaves out (as
    ``safety.max_speed``): added to FlightConfig or SafetyConfig after the run started, at
    their defaults. :meth:`config` leaves them out too, so that such a run keeps the identity
    its checkpoints carry (identity.py compares those two tables whole)."""

    @classmethod
    def of(cls, world: WorldConfig, learners: LearnerConfig | Sequence[LearnerConfig],
           settings: TrainSettings, *, simulator: FlightConfig | None = None,
           safety: SafetyConfig | None = None, origin: RunOrigin | None = None) -> RunSpec:
        """A spec whose ``learners`` may be one config for every agent."""
        configs = ((learners,) * len(settings.seeds) if isinstance(learners, LearnerConfig)
                   else tuple(learners))
        return cls(world, configs, settings, simulator, safety, origin or RunOrigin())

    @classmethod
    def from_extra(cls, world: WorldConfig, learners: LearnerConfig | Sequence[LearnerConfig],
                   settings: TrainSettings, extra: Mapping[str, Any] | None,
                   where: str = "the run's config") -> RunSpec:
        """A spec from its parts and the keys its config.json holds beside them (the
        ``extra_config`` of :func:`uavtrack.train.trainer.train`)."""
        extra = extra or {}
        spec = cls.of(world, learners, settings, simulator=_simulator(extra.get(_SIMULATOR)),
                      safety=_safety(extra.get(_SAFETY)),
                      origin=RunOrigin.from_records(extra, where))
        written = spec.config()
        omitted = [name for key in (_SIMULATOR, _SAFETY) if key in written
                   for name in _missing(extra[key], written[key], key)]
        return dataclasses.replace(spec, omitted=tuple(omitted))

    @classmethod
    def from_config(cls, config: Mapping[str, Any], where: str = "the run's config"
                    ) -> RunSpec:
        """The spec a config.json describes (:meth:`config`'s inverse); a one-line
        ConfigError naming ``where`` for a damaged one."""
        missing = [k for k in RUN_KEYS if k not in config]
        if missing:
            raise ConfigError(f"{where}: not a run config: it lacks {missing}")
        world = make_config(WorldConfig, config["world"], where)
        if not isinstance(config["learners"], list):
            raise ConfigError(f"{where}: 'learners' must be a list of tables")
        learners = [make_config(LearnerConfig, c, where) for c in config["learners"]]
        if not isinstance(config["train"], dict):
            raise ConfigError(f"{where}: 'train' must be a table")
        settings = make_config(TrainSettings, config["train"], where)
        rest = {k: v for k, v in config.items() if k not in RUN_KEYS}
        return cls.from_extra(world, learners, settings, rest, where)

    @classmethod
    def from_run_dir(cls, run_dir: str | Path) -> RunSpec:
        """The spec of the run in ``run_dir`` (its config.json)."""
        path = Path(run_dir) / "config.json"
        return cls.from_config(read_config(path), str(path))

    def config(self) -> dict[str, Any]:
        """The run's resolved config: what its config.json holds."""
        records = self.origin.records()
        for key, table in ((_SIMULATOR, self.simulator), (_SAFETY, self.safety)):
            if table is not None:
                records[key] = _without(dataclasses.asdict(table), self.omitted, key)
        records.update(self.origin.notes)
        return resolved_config(self.world, self.learners, self.settings, records)

    def identity(self) -> dict[str, Any]:
        """The run's identity record (train/identity.py)."""
        return run_identity.identity(self.config())


def read_config(path: Path) -> dict[str, Any]:
    """A run's config.json as a dict; a one-line ConfigError naming it if it is damaged."""
    from uavtrack.storage.files import read_json

    config = read_json(path, ConfigError)
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: not a run config (a JSON object)")
    return config


def _missing(table: Mapping[str, Any], full: Mapping[str, Any], prefix: str) -> list[str]:
    """The fields of ``full`` (a table as :meth:`RunSpec.config` writes it) that ``table``
    (as a config.json recorded it) leaves out, as dotted names."""
    missing = []
    for name, value in full.items():
        if name not in table:
            missing.append(f"{prefix}.{name}")
        elif isinstance(value, dict) and isinstance(table[name], Mapping):
            missing += _missing(table[name], value, f"{prefix}.{name}")
    return missing


def _without(table: dict[str, Any], omitted: tuple[str, ...], prefix: str) -> dict[str, Any]:
    """``table`` less the ``omitted`` fields (dotted names under ``prefix``)."""
    return {name: _without(value, omitted, f"{prefix}.{name}") if isinstance(value, dict)
            else value for name, value in table.items() if f"{prefix}.{name}" not in omitted}


def _simulator(data: Any) -> FlightConfig | None:
    """The 3D flight settings config.json records (``flight3d``: a FlightConfig as a dict),
    or None: the 2D world."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ConfigError(f"flight3d must be a table of FlightConfig fields, got {data!r}")
    return FlightConfig.from_dict(data)


def _safety(data: Any) -> SafetyConfig | None:
    """The safety filter config.json records (``safety``: SafetyConfig fields), or None."""
    if data is None:
        return None
    return safety_config(data, "the run's safety table")
