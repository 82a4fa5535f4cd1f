"""The package: --version, the build requirements against the license field, the extras."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import uavtrack

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("cli_torch_state")


# ------------------------------------------------------------------------------ --version
def test_version_prints_the_package_version():
    proc = subprocess.run([sys.executable, "-m", "uavtrack.cli", "--version"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"uavtrack {uavtrack.__version__}"


# ------------------------------------------------------------------------------ packaging
def test_build_requirements_match_the_license_field():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert isinstance(project["project"]["license"], str)  # an SPDX string: PEP 639
    requires = project["build-system"]["requires"]
    assert "setuptools>=77" in requires, requires  # the first setuptools that reads it
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["uavtrack"]
    assert (ROOT / "src" / "uavtrack" / "py.typed").is_file()
    assert "MIT License" in (ROOT / "LICENSE").read_text()


def test_the_all_extra_is_every_extra_that_installs_beside_the_others():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    features = {name: set(reqs) for name, reqs in extras.items()
                if name not in ("all", "dev", "flight")}
    assert set(features) == {"anim", "onnx", "sb3", "tensorboard", "sweep", "multi", "tune",
                             "fast"}
    assert sorted(extras["all"]) == sorted(set().union(*features.values()))
    # flight pins numpy < 2 (PyFlyt 0.29): left out, as it cannot share the main venv
    assert not set(extras["flight"]) & set(extras["all"])
    assert not any(c.startswith("License ::") for c in project["classifiers"])  # PEP 639
    python = [c.rsplit(" ", 1)[-1] for c in project["classifiers"]
              if c.startswith("Programming Language :: Python :: 3.")]
    assert python and all(tuple(map(int, v.split("."))) >= (3, 11) for v in python)
    assert project["requires-python"] == ">=3.11" and project["keywords"]
