"""The documentation: every model reference names a section, every link resolves, and the user
documentation (the README and docs/guide/) stays a short guide that speaks of the software."""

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


# The user documentation: the README and the guide's pages.
README = ROOT / "README.md"
GUIDE = ROOT / "docs" / "guide"
README_MAX_LINES = 250


def _user_docs() -> list[Path]:
    return [README, *sorted(GUIDE.glob("*.md"))]


def _anchors(path: Path) -> set[str]:
    """The heading anchors GitHub gives a markdown file (lowercase, punctuation dropped, spaces
    to hyphens, a repeated heading numbered)."""
    seen: dict[str, int] = {}
    anchors = set()
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.M | re.S)
    for heading in re.findall(r"^#{1,6} +(.+?) *#*$", text, flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def _links(path: Path) -> list[tuple[int, str]]:
    """The relative targets of markdown links and images outside code, with their line."""
    found = []
    in_fence = False
    for line_no, line in enumerate(path.read_text().splitlines(), 1):
        if line.lstrip().startswith("```"):
            in_fence = not in_fence
            continue
        if in_fence:
            continue
        line = re.sub(r"`[^`]*`", "", line)  # inline code is not a link
        for target in re.findall(r"\]\(([^)\s]+)", line):
            if not re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                found.append((line_no, target))
    return found


def test_the_docs_link_only_to_files_and_headings_that_exist():
    pages = [README, *sorted((ROOT / "docs").rglob("*.md"))]
    checked = 0
    for path in pages:
        for line_no, target in _links(path):
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            where = f"{path.relative_to(ROOT)}:{line_no}: {target}"
            assert dest.exists(), f"{where}: no such file"
            assert ROOT in dest.parents or dest == ROOT, f"{where}: outside the repository"
            if anchor and dest.suffix == ".md":
                assert anchor in _anchors(dest), f"{where}: no such heading"
            checked += 1
    assert checked > 50


def test_the_readme_is_short_and_links_every_guide_page():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"
    assert lines[0] == "# uavtrack"
    pages = sorted(GUIDE.glob("*.md"))
    assert len(pages) >= 8
    readme, index = README.read_text(), (GUIDE / "README.md").read_text()
    for page in pages:
        if page.name != "README.md":
            assert f"docs/guide/{page.name}" in readme, page.name
            assert f"]({page.name}" in index, page.name


def test_the_readme_starts_with_the_two_commands():
    text = README.read_text()
    block = re.search(r"^```bash\n(.*?)^```", text, flags=re.M | re.S)
    assert block is not None
    commands = [line.split("#")[0].strip() for line in block.group(1).splitlines()]
    assert commands == ["make curriculum", "make test"]
    assert "make test" in (ROOT / ".ci" / "run").read_text()


ISSUE_REFERENCE = re.compile(
    r"\b(?:issues?|tickets?|PRs?|pull requests?)\s*#?\s*\d+|(?<![\w&/])#\d+\b|\bthe issue\b",
    flags=re.I)


def test_the_user_docs_speak_of_the_software_not_of_issues():
    for path in _user_docs():
        for line_no, line in enumerate(path.read_text().splitlines(), 1):
            hit = ISSUE_REFERENCE.search(line)
            assert hit is None, f"{path.relative_to(ROOT)}:{line_no}: {hit.group(0)!r}"


def test_the_issue_pattern_catches_references_and_spares_anchors():
    for text in ("issue 12's target", "see #33", "(issue #4)", "PR 7", "The issue's targets"):
        assert ISSUE_REFERENCE.search(text), text
    for text in ("[§8](../model.md#8-disturbances)", "a known issue with pip", "E5 #",
                 "e4/table.md", "`#` comment"):
        assert not ISSUE_REFERENCE.search(text), text
