"""The plan a sweep directory started with: ``sweep.json``, read by resumes and by the trials
of a searcher (which build their sampled configurations from it)."""

from __future__ import annotations

from pathlib import Path

from uavtrack.errors import ConfigError
from uavtrack.sweep.spec import SweepPlan, parse_sweep

PLAN = "sweep.json"


def saved_plan(out: Path) -> SweepPlan:
    """The plan a sweep directory started with (its ``sweep.json``)."""
    from uavtrack.storage.files import read_json

    record = read_json(out / PLAN, ConfigError)
    if not isinstance(record, dict) or "source" not in record:
        raise ConfigError(f"{out / PLAN}: not a sweep plan (no 'source')")
    return parse_sweep(record["source"], str(record.get("where", out / PLAN)))
