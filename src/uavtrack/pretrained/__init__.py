"""The policies that ship with uavtrack (``pretrained:NAME``): their files are this package's
folders ``final/``, ``field/`` and ``flight/``; the registry moved to
:mod:`uavtrack.policies.pretrained` (its names, as before), the shipping of one to
:mod:`uavtrack.policies.shipping` (``python -m uavtrack.pretrained NAME RUN_DIR``)."""

from uavtrack.policies.pretrained import (
    NAMES,
    PREFIX,
    SOURCES,
    folder,
    is_pretrained,
    policy_stem,
    provenance,
)

__all__ = ["NAMES", "PREFIX", "SOURCES", "folder", "is_pretrained", "policy_stem", "provenance"]
