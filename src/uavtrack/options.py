"""Checked values of the command line and of config files, shared by the CLI and the sweep
engine: seed lists, config dataclasses and worlds whose errors name where they were given, the
torch thread count."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from uavtrack.errors import ConfigError, UsageError
from uavtrack.limits import MAX_SEED, SEED, check_threads

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

MAX_SEEDS = 100_000
"""Most seeds (agents side by side) a --seeds list may name; their sizes are checked later."""


def parse_seeds(text: str) -> list[int]:
    """'0,1,2' or '0-4' (inclusive range) or a mix: '0-2,7'. Seeds are non-negative."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            first, last = int(lo), int(hi or lo)
            if first < 0 or last < first:
                raise ValueError
            if len(seeds) + last - first >= MAX_SEEDS:  # one agent each: refuse before a list
                raise OverflowError
            if SEED.problem(last) is not None:
                raise ValueError(f"seeds must be at most {MAX_SEED} (64-bit), got {text!r}")
            seeds.extend(range(first, last + 1))
    except OverflowError:
        raise ValueError(f"at most {MAX_SEEDS} seeds (one agent each), got {text!r}") from None
    except ValueError as e:
        if str(e).startswith("seeds must be"):
            raise
        raise ValueError(
            f"expected non-negative seeds like '0,1,2' or '0-4', got {text!r}") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {text!r}")
    return seeds


def config_keys(cls: type) -> frozenset[str]:
    """The keys ``cls(**data)`` takes: a config dataclass's fields, or the ``KEYS`` of a config
    class that builds one of several (LearnerConfig: the fields of every learner family)."""
    keys = getattr(cls, "KEYS", None)
    return frozenset(keys if keys is not None else (f.name for f in dataclasses.fields(cls)))


def make_config(cls: type, data: dict[str, Any], where: str) -> Any:
    """``cls(**data)`` for a config dataclass; every error is a ConfigError naming ``where``.

    Unknown keys are named; a ValueError or TypeError of the class's own validation becomes a
    ConfigError that starts with ``where``.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: the {cls.__name__} settings must be a table, got {data!r}")
    unknown = set(data) - config_keys(cls)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)} for {cls.__name__}")
    try:
        return cls(**data)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def check_value_and_randomisation(world: Any, where: str) -> None:
    """A ``[world]`` table may not give a field both a value and a ``[world.randomize]``
    entry: the randomisation draws that field every episode, so the value would never be flown
    (a conflict named in one line, not resolved silently)."""
    if not isinstance(world, dict) or not isinstance(world.get("randomize"), dict):
        return
    both = sorted(set(world) & set(world["randomize"]))
    if both:
        name = both[0]
        raise ConfigError(f"{where}: [world] {name} = {world[name]!r} and [world.randomize] "
                          f"{name} = {world['randomize'][name]!r} both set {name}: the "
                          "randomisation draws it every episode; give one of them")


def checked_world(task: str | None, overrides: dict[str, Any], where: str) -> WorldConfig:
    """``world_config(task, **overrides)``; its ConfigError names ``where`` too."""
    from uavtrack.config import world_config
    from uavtrack.env.placement_check import check_placement

    try:
        cfg = world_config(task, **overrides)
        check_placement(cfg)  # now, not at the first reset
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return cfg


DEFAULT_THREADS = 1
"""Torch threads of a training command unless --threads says otherwise. The networks are tiny:
a second thread gains little even alone (measured: benchmarks/concurrency.py,
benchmarks/train_throughput.py), and several runs side by side with one thread per core each
spin against each other, 9-17x slower (issue 14)."""


def set_threads(threads: int | None) -> None:
    """Torch settings for training: the thread count and a speed-up that keeps results exact.

    More threads than this process's CPUs is a note on stderr, not an error: the run is the
    same, only slower, and a container may show fewer CPUs than it gets."""
    import sys

    import torch

    try:
        note = check_threads(threads)
    except ConfigError as e:
        raise UsageError(str(e)) from None
    if note is not None:
        print(f"note: {note}", file=sys.stderr)
    torch.set_num_threads(threads if threads is not None else DEFAULT_THREADS)
    # oneDNN is slower than the default kernels for these tiny layers (about 9% per update).
    # torch annotates this module attribute as its descriptor (ContextProp); it takes a bool.
    torch.backends.mkldnn.enabled = False  # type: ignore[assignment]
