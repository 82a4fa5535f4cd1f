"""A config file's table as a frozen dataclass: unknown keys and bad values are one-line errors
that name the table and the key."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from uavtrack.errors import ConfigError

T = TypeVar("T")


def from_table(cls: type[T], table: Mapping[str, Any], where: str) -> T:
    """``cls(**table)`` for a dataclass ``cls`` whose ``__post_init__`` raises ConfigError."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {table!r}")
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known: {sorted(known)}")
    try:
        return cls(**table)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
