"""The layers of uavtrack: which part may import which (docs/architecture.md).

Read from the source, nothing imported: every import of a uavtrack module, at module level or
inside a function (``if TYPE_CHECKING:`` blocks left out: they never run). A module may import
modules of its own layer and of the layers below it, and no imports may form a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "uavtrack"

LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("errors", "tables", "stats", "progress", "storage", "io")),
    ("config", ("config", "config_rules", "observation_layout", "limits", "ranges")),
    ("safety filter", ("safety", "multi.separation")),
    ("world core", ("env", "estimation")),
    ("envs", ("env.tracking_env", "env.vector_env", "env.flight3d", "env.shield", "rollout",
              "evaluation", "flight_evaluation", "options", "multi", "multi.parallel_env",
              "multi.vector_env", "multi.evaluation")),
    ("learners", ("agents", "fallback", "multi.guidance")),
    ("training", ("train", "storage.run_directory", "rundir", "multi.train")),
    ("policies", ("policies", "onboard", "policy", "policy_source", "saved_policy", "pretrained")),
    ("studies", ("plots", "animate", "report", "demo", "experiments", "curriculum_report",
                 "experiment_runs", "robustness", "sweep", "integrations", "multi.animate")),
    ("cli", ("cli",)),
]
"""Lowest first; a module belongs to the layer of the longest name that is it or a package
above it (``env.vector_env`` is an env, the rest of ``env`` the world core). A package may
import its own modules whatever their layer (``env/__init__.py`` names the envs)."""


def _modules() -> dict[str, Path]:
    mods = {}
    for path in (SRC / PACKAGE).rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[str]:
    """The uavtrack modules ``module`` imports (its own packages above it left out)."""
    tree = ast.parse(path.read_text(), str(path))
    skipped = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
               and _is_type_checking(node) for part in node.body for n in ast.walk(part)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                if path.name != "__init__.py":
                    base = base[:-1]
                base = base[:len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            names = [stem] + [f"{stem}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name) if name.split(".")[0] == PACKAGE else None
            if target and target != module and not module.startswith(target + "."):
                found.add(target)
    return found


GRAPH = {module: _imports(module, path) for module, path in MODULES.items()}


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of ``module`` (KeyError: a module of no layer)."""
    name = module.removeprefix(PACKAGE + ".")
    best: tuple[int, int] | None = None
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and (
                    best is None or len(prefix) > best[0]):
                best = (len(prefix), index)
    if best is None:
        raise KeyError(f"{module} belongs to no layer: add it to LAYERS in {__file__}")
    return best[1]


def test_every_module_has_a_layer():
    for module in MODULES:
        if module != PACKAGE:  # the package itself re-exports the public names
            layer_of(module)


def test_no_module_imports_a_layer_above_its_own():
    upward = [f"{m} ({LAYERS[layer_of(m)][0]}) imports {t} ({LAYERS[layer_of(t)][0]})"
              for m, targets in sorted(GRAPH.items()) if m != PACKAGE
              for t in sorted(targets)
              if layer_of(t) > layer_of(m) and not t.startswith(m + ".")]
    assert not upward, "upward imports:\n" + "\n".join(upward)


def _cycle() -> list[str] | None:
    """One import cycle (its modules in order, the first repeated last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                return path[path.index(target):] + [target]
            if target not in state:
                found = visit(target)
                if found:
                    return found
        path.pop()
        state[module] = 2
        return None

    for module in sorted(GRAPH):
        if module not in state:
            found = visit(module)
            if found:
                return found
    return None


def test_no_import_cycles():
    cycle = _cycle()
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


SHARED_PARTS: dict[str, tuple[str, ...]] = {
    # The parts both training loops are composed of: none knows a loop.
    "train.run": ("train.off_policy", "train.on_policy", "train.trainer"),
    "train.recorder": ("train.run", "train.off_policy", "train.on_policy", "train.trainer",
                       "train.keep_best", "train.checkpointing"),
    "train.keep_best": ("train.run", "train.off_policy", "train.on_policy", "train.trainer"),
    "train.checkpointing": ("train.run", "train.off_policy", "train.on_policy",
                            "train.trainer", "train.recorder", "train.keep_best"),
    # A run's specification is plain data: it knows no run, loop or entry point ...
    "train.spec": ("train.run", "train.off_policy", "train.on_policy", "train.trainer",
                   "train.entry", "train.curriculum"),
    # ... and the entry point that trains one knows no caller of it.
    "train.entry": ("train.curriculum", "train.off_policy", "train.on_policy"),
    # PPO's loop is composed of the run's parts, not built on the off-policy loop.
    "train.on_policy": ("train.off_policy",),
    # What the trainers call on a learner is declared apart from the learners that have it.
    "agents.protocols": ("agents.actor_critic", "agents.sac", "agents.grouped",
                         "agents.learners", "agents.batched"),
    "agents.losses": ("agents.actor_critic", "agents.sac", "agents.ppo", "agents.protocols"),
}
"""Within a layer: module -> the modules it must not import."""


@pytest.mark.parametrize("module", sorted(SHARED_PARTS))
def test_the_parts_of_a_run_and_the_learner_protocols_stay_apart(module):
    name = f"{PACKAGE}.{module}"
    assert name in GRAPH, f"{name} is no module: update SHARED_PARTS"
    banned = {f"{PACKAGE}.{m}" for m in SHARED_PARTS[module]}
    assert not GRAPH[name] & banned, f"{name} imports {sorted(GRAPH[name] & banned)}"


@pytest.mark.parametrize("source, expected", [
    ("from uavtrack.train.trainer import train\n", {"uavtrack.train.trainer"}),
    ("def f():\n    from uavtrack import rundir\n", {"uavtrack.rundir"}),
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from uavtrack.policy import x\n",
     set()),
    ("from . import checkpoint\n", {"uavtrack.train.checkpoint"}),
])
def test_the_graph_reads_every_kind_of_import(tmp_path, source, expected):
    path = tmp_path / "m.py"
    path.write_text(source)
    assert _imports("uavtrack.train.m", path) == expected


def _reach(module: str) -> set[str]:
    """Every module ``module`` imports, directly or through others."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        for target in GRAPH[todo.pop()] - seen:
            seen.add(target)
            todo.append(target)
    return seen


def test_the_env_package_never_imports_the_evaluation():
    """The worlds and envs are what evaluation flies: it flies them, never the other way (the
    3D evaluation is uavtrack.flight_evaluation)."""
    env = [m for m in MODULES if m == f"{PACKAGE}.env" or m.startswith(f"{PACKAGE}.env.")]
    reaching = [m for m in sorted(env) if f"{PACKAGE}.evaluation" in _reach(m)]
    assert not reaching, f"modules of the env package that import uavtrack.evaluation: {reaching}"


def test_the_tests_mirror_the_package():
    """Each folder of tests/ holds the tests of the uavtrack package of its name, each file at
    the top the tests of a top-level module or of the whole package; no file named after
    anything else than what it tests (a ticket, a session)."""
    tests = Path(__file__).resolve().parent
    packages = {p.name for p in (SRC / PACKAGE).iterdir() if (p / "__init__.py").is_file()}
    folders = {p.name for p in tests.iterdir() if p.is_dir() and any(p.glob("test_*.py"))}
    assert folders <= packages, f"test folders without a package: {sorted(folders - packages)}"
    names = [p.stem for p in tests.rglob("test_*.py")]
    assert len(names) == len(set(names)), "two test files of one name (pytest imports by name)"
    assert not [n for n in names if any(w in n for w in ("issue", "ticket", "fixes", "session"))]
