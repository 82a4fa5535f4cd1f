"""Every reference to the model document points to one of its sections."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"


def _sections() -> set[str]:
    return set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", MODEL.read_text(), flags=re.M))


def test_every_model_reference_names_an_existing_section():
    sections = _sections()
    assert {"1.1", "3.3", "4.1", "5"} <= sections
    texts = [p for d in ("src", "tests", "benchmarks", "docs") for p in (ROOT / d).rglob("*")
             if p.suffix in (".py", ".md", ".toml") and "egg-info" not in str(p)]
    refs = 0
    for path in [*texts, ROOT / "README.md"]:
        for line_no, line in enumerate(path.read_text().splitlines(), 1):
            for ref in re.findall(r"§(\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)?)", line):
                refs += 1
                for end in ref.split("-"):
                    assert end in sections, f"{path.relative_to(ROOT)}:{line_no}: §{ref}"
    assert refs > 30


def test_no_reference_to_the_missing_spec():
    for d in ("src", "tests", "benchmarks"):
        for path in (ROOT / d).rglob("*.py"):
            if path != Path(__file__).resolve():
                assert "SPEC" not in path.read_text(), path
