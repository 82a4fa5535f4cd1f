"""Policies that ship with uavtrack, addressable as ``pretrained:NAME`` wherever a run is.

- ``final``: the shipped curriculum's final policy (``uavtrack curriculum``), clean world;
- ``field``: the robust policy (``uavtrack curriculum --preset field``), trained on the target
  estimate under randomised disturbances (docs/model.md §8);
- ``flight``: the policy for the 3D fixed-wing (``uavtrack curriculum --preset flight``): the
  robust preset in a 2D world that brakes, responds and touches like the airframe
  (docs/model.md §9).

Each is the actors of all five seeds of its run (``policy.json`` + ``policy.safetensors``, a
uavtrack policy checkpoint holding the ``actor`` part) with ``provenance.json``: the command,
commit, date and test metrics (the run's own final evaluation: in its training world, its
randomised disturbances and collision margin included; ``uavtrack evaluate`` tests on contact
under the conditions it is given). ``uavtrack evaluate pretrained:field --config field`` flies one;
``load_policy("pretrained:field")`` loads it in Python. They hold no critic: ``train --init``
takes their actor alone (``--transfer actor``) under a fresh critic.

Their files lie in the package folder ``uavtrack/pretrained/NAME/`` (package data: the paths
a policy's outputs name stay as they were). A policy is (re)made from a finished run with
``python -m uavtrack.pretrained NAME RUN_DIR`` (writes into that folder;
:func:`uavtrack.policies.shipping.ship`).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from uavtrack.errors import CheckpointError, UsageError

__all__ = ["NAMES", "PREFIX", "SOURCES", "folder", "is_pretrained", "policy_stem", "provenance"]

NAMES = ("final", "field", "flight")
PREFIX = "pretrained:"
SOURCES = {"final": "uavtrack curriculum --out runs/curriculum --threads 1",
           "field": "uavtrack curriculum --preset field --out runs/curriculum-field --threads 1",
           "flight": "uavtrack curriculum --preset flight --out runs/curriculum-flight --threads 1"}
"""The commands that trained the shipped policies (then ``python -m uavtrack.pretrained``)."""


def is_pretrained(text: str) -> bool:
    return text.startswith(PREFIX)


def folder(name: str) -> Path:
    """The package folder of shipped policy ``name`` (``uavtrack/pretrained/NAME``)."""
    if name not in NAMES:
        raise UsageError(f"unknown pretrained policy {name!r}; shipped: "
                         f"{', '.join(PREFIX + n for n in NAMES)}")
    return Path(str(resources.files("uavtrack") / "pretrained" / name))


def policy_stem(text: str) -> Path:
    """``pretrained:NAME`` -> the stem of its policy checkpoint (CheckpointError if the package
    was built without it)."""
    stem = folder(text.removeprefix(PREFIX)) / "policy"
    if not stem.with_suffix(".json").is_file():
        raise CheckpointError(f"{text}: the shipped policy files are missing from {stem.parent}")
    return stem


def provenance(name: str) -> dict[str, Any]:
    """How shipped policy ``name`` was made, and its test metrics."""
    path = folder(name) / "provenance.json"
    if not path.is_file():
        raise CheckpointError(f"pretrained:{name}: {path} is missing")
    return dict(json.loads(path.read_text()))
