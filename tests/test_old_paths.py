"""The old module paths of moved code re-export its names, the same objects, for code written
against them (docs/architecture.md: policies and storage)."""

from __future__ import annotations

import importlib

import pytest

OLD_PATHS = {
    "uavtrack.io": ("uavtrack.storage.files",),
    "uavtrack.rundir": ("uavtrack.storage.run_directory",),
    "uavtrack.saved_policy": ("uavtrack.policies.saved",),
    "uavtrack.policy_source": ("uavtrack.policies.source", "uavtrack.policies.saved"),
    "uavtrack.policy": ("uavtrack.policies.load", "uavtrack.policies.export",
                        "uavtrack.policies.saved", "uavtrack.onboard"),
    "uavtrack.pretrained": ("uavtrack.policies.pretrained",),
    "uavtrack.pretrained.shipping": ("uavtrack.policies.shipping",),
}
"""old module -> the modules its names now live in."""


@pytest.mark.parametrize("old", sorted(OLD_PATHS))
def test_an_old_path_re_exports_its_names_from_their_new_modules(old):
    alias = importlib.import_module(old)
    homes = [importlib.import_module(m) for m in OLD_PATHS[old]]
    for name in alias.__all__:
        found = [m.__name__ for m in homes if getattr(m, name, None) is getattr(alias, name)]
        assert found, f"{old}.{name} is not the object of any of {OLD_PATHS[old]}"
