"""The package's long description (pyproject's readme, docs/pypi.md): no link that breaks on a
package index, and only commands that the README (its `uavtrack` commands) or the guide
(docs/guide/) documents."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _long_description() -> tuple[Path, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    readme = project["readme"]
    assert readme["content-type"] == "text/markdown"
    path = ROOT / readme["file"]
    return path, path.read_text()


def test_the_long_description_has_no_relative_links_or_images():
    path, text = _long_description()
    assert path != ROOT / "README.md"  # the README's relative links break on an index
    targets = re.findall(r"\]\(([^)\s]*)", text)  # markdown links and images
    targets += re.findall(r"^\s*\[[^\]]+\]:\s*(\S+)", text, flags=re.M)  # reference links
    targets += re.findall(r"""(?:src|href)=["']([^"']+)""", text)  # HTML
    relative = [t for t in targets if not re.match(r"https?://", t)]
    assert relative == [], f"{path.name}: relative links {relative}"
    assert "![" not in text and "<img" not in text


def _code_lines(text: str) -> list[str]:
    """The lines of the fenced code blocks, their trailing comments cut."""
    lines = []
    for block in re.findall(r"^```[a-z]*\n(.*?)^```", text, flags=re.M | re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line:
                lines.append(line)
    return lines


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_every_command_of_the_long_description_is_documented():
    _, text = _long_description()
    readme = _flat((ROOT / "README.md").read_text())
    guide = sorted((ROOT / "docs" / "guide").glob("*.md"))
    docs = " ".join([readme, *(_flat(page.read_text()) for page in guide)])
    lines = _code_lines(text)
    assert sum(line.startswith("uavtrack ") for line in lines) >= 5
    missing = [line for line in lines if _flat(line) not in docs]
    assert missing == [], f"not in the README or docs/guide: {missing}"
    # Its first commands are the README's own tour.
    missing = [line for line in lines if line.startswith("uavtrack ") and _flat(line) not in readme]
    assert missing == [], f"not in the README: {missing}"


def test_the_long_description_names_the_shipped_policies_and_commands_that_exist():
    from uavtrack.cli import build_parser
    from uavtrack.policies.pretrained import NAMES

    _, text = _long_description()
    for name in NAMES:
        assert f"pretrained:{name}" in text
    commands = set(build_parser()._subparsers._group_actions[0].choices)
    used = {line.split()[1] for line in _code_lines(text) if line.startswith("uavtrack ")}
    assert used <= commands, used - commands
