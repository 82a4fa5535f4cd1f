"""What uavtrack owns in a run directory.

Ownership: every run or curriculum directory that uavtrack creates holds a marker file,
``.uavtrack-run`` (JSON: which kind of directory it is and, for a run, its identity: see
``uavtrack.train.identity``). A directory counts as uavtrack's if it has the marker, or (made
before the marker existed) a ``config.json`` or ``curriculum.json`` that parses as uavtrack's.

Written files: in a directory of uavtrack's, a file is uavtrack's only if its manifest of
written files (:mod:`uavtrack.storage.manifest`) records it with the content it has now, or,
where the directory was written before the manifest existed (no manifest, or one started in a
directory that already held files), if it is one the user guide names
(docs/guide/run-directories.md) and it can be matched to the run (:class:`_Legacy`).
``--force`` removes those and refuses, naming the first other path, when anything else is there
(:func:`clear_run`).

One writer per run directory: the lock of :mod:`uavtrack.storage.lock` (:func:`run_lock`,
:func:`acquire`, re-exported here with the manifest's :func:`record_written` and
:func:`recording`).
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError
from uavtrack.storage.files import atomic_write_json
from uavtrack.storage.lock import LOCK, acquire, release, release_all, run_lock
from uavtrack.storage.manifest import (
    BOOKKEEPING,
    MANIFEST,
    MARKER,
    proven_files,
    read_manifest,
    record_written,
    recording,
    sha256_file,
)

__all__ = ["LOCK", "MANIFEST", "MARKER", "acquire", "check_fresh_start", "check_sources",
           "clear_run", "foreign_paths", "is_owned", "read_marker", "record_written",
           "recording", "release", "release_all", "run_lock", "visible_entries",
           "write_marker"]

_TMP = re.compile(r"\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.tmp")
"""atomic_write_bytes' temporary files (``.NAME.XXXXXXXX.tmp``), left only by a hard kill."""
_CKPT = re.compile(r"checkpoints/ckpt-\d+(\.json|\.safetensors|\.state\.safetensors)")
"""The names of a run's resumable checkpoints (train/checkpointing.py)."""
_SUBDIRS = ("checkpoints", "tensorboard")
"""The folders of a run that hold its files (not runs of their own)."""


# ------------------------------------------------------------------------------ ownership
def read_marker(directory: str | Path) -> dict[str, Any] | None:
    """The marker's content, or None (no marker, or one that is not a JSON object)."""
    try:
        data = json.loads((Path(directory) / MARKER).read_bytes())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_marker(directory: str | Path, kind: str,
                 identity: Mapping[str, Any] | None = None) -> None:
    """Mark ``directory`` as uavtrack's (``kind``: "run" or "curriculum"), with the run's
    ``identity`` when given; an existing marker is kept unless the identity changes."""
    path = Path(directory) / MARKER
    record: dict[str, Any] = {"kind": kind, "written_by": "uavtrack"}
    if identity is not None:
        record["identity"] = dict(identity)
    if path.is_file() and (identity is None or read_marker(directory) == record):
        return
    atomic_write_json(path, record)


def _parses(path: Path, keys: tuple[str, ...]) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and all(k in data for k in keys) else None


def is_owned(directory: str | Path) -> bool:
    """True if uavtrack made ``directory``: the marker, or a run's / curriculum's record."""
    d = Path(directory)
    return ((d / MARKER).is_file() or _parses(d / "config.json", ("world", "train")) is not None
            or _parses(d / "curriculum.json", ("source",)) is not None)


def _all_files(path: Path) -> list[Path]:
    """``path`` itself if it is not a directory, else every non-directory below it."""
    if path.is_symlink() or not path.is_dir():
        return [path]
    return [p for p in sorted(path.rglob("*")) if p.is_symlink() or not p.is_dir()]


class _Legacy:
    """Which files of a directory written before the manifest existed are uavtrack's: those
    the user guide names, matched to the run: its config.json; CSVs with the run's header; a
    final_eval.json of the run's; policy and checkpoints whose recorded config is the run's,
    with the weights their manifests' sha256 names; the event files of the run's agents;
    ``plot``'s figures (PNG files); a curriculum's curriculum.json, report.md and the figures
    and animations it shows (PNG, GIF)."""

    PLOTS = ("learning_curve.png", "eval_curve.png", "episode.png")

    def __init__(self, directory: Path) -> None:
        self.d = directory
        self.config = _parses(directory / "config.json", ("world", "train", "learners"))
        self.curriculum = _parses(directory / "curriculum.json", ("source",))
        self.figures: set[str] = set()
        self.report = False
        if self.curriculum is not None:
            try:
                text = (directory / "report.md").read_text()
            except (OSError, UnicodeDecodeError):
                text = ""
            self.report = text.startswith("# Curriculum report")
            if self.report:
                self.figures = set(re.findall(r"!\[[^\]]*\]\(([^)/]+\.(?:png|gif))\)", text))
        self._weights: set[str] = set()  # safetensors files named by a matched manifest
        self._checked: dict[str, bool] = {}

    def ok(self, rel: str) -> bool:
        if rel not in self._checked:
            self._checked[rel] = self._ok(rel)
        return self._checked[rel]

    def _ok(self, rel: str) -> bool:
        path = self.d / rel
        parts = rel.split("/")
        if self.curriculum is not None and len(parts) == 1:
            known = self._curriculum_file(rel, path)
            if known is not None:
                return known
        return self.config is not None and self._run_file(rel, parts, path)

    def _run_file(self, rel: str, parts: list[str], path: Path) -> bool:
        """Whether a file of a run directory (``rel``, split into ``parts``) is the run's."""
        if rel == "config.json":
            return True
        if rel in ("metrics.csv", "eval.csv", "validation.csv"):
            return _first_line(path) == ",".join(_csv_header(rel))
        if rel == "final_eval.json":
            return _parses(path, ("agents", "test_seeds")) is not None
        if rel in self.PLOTS:
            return _is_png(path)
        if rel == "policy.json" or (parts[0] == "checkpoints" and len(parts) == 2
                                    and parts[1].startswith("ckpt-")
                                    and rel.endswith(".json")):
            return self._checkpoint(path)
        if rel.endswith(".safetensors"):
            return self._weights_file(rel)
        if parts[0] == "tensorboard" and len(parts) == 3:
            return (parts[1] in self._agent_runs()
                    and parts[2].startswith("events.out.tfevents."))
        return False

    def _curriculum_file(self, rel: str, path: Path) -> bool | None:
        """Whether a file at the top of a curriculum directory is the curriculum's; None for
        one it does not write (a run's, if any)."""
        if rel == "curriculum.json":
            return True
        if rel == "report.md":
            return self.report
        if rel in self.figures:
            return _is_png(path) if rel.endswith(".png") else _is_gif(path)
        return None

    def _weights_file(self, rel: str) -> bool:
        """A safetensors file a checkpoint manifest of the run names (or a damaged one's)."""
        stem = rel.removesuffix(".safetensors").removesuffix(".state")
        if self.ok(stem + ".json"):  # its manifest names it, or nothing does
            return rel in self._weights or self._damaged(self.d / f"{stem}.json")
        return self._damaged(self.d / f"{stem}.json") and _CKPT.fullmatch(rel) is not None

    def _damaged(self, manifest: Path) -> bool:
        """A checkpoint of the run's own name whose manifest is missing or not JSON: what an
        interrupted save (or a kill before writes were atomic) leaves, a run's to replace."""
        rel = manifest.relative_to(self.d).as_posix()
        if _CKPT.fullmatch(rel) is None:
            return False
        try:
            json.loads(manifest.read_bytes())
        except FileNotFoundError:
            return True
        except (OSError, ValueError):
            return not manifest.is_symlink()
        return False

    def _checkpoint(self, path: Path) -> bool:
        """A checkpoint manifest (or policy.json) written for this run; its weights count."""
        from uavtrack.train.identity import same_run

        if self._damaged(path):
            return True
        data = _parses(path, ("format", "meta", "weights"))
        if data is None or data.get("format") != "uavtrack-checkpoint":
            return False
        meta = data["meta"]
        if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
            return False
        if self.config is None or not same_run(meta["config"], self.config):
            return False
        for record in (data.get("weights"), data.get("state")):
            if not isinstance(record, dict) or not isinstance(record.get("file"), str):
                continue
            weights = path.with_name(Path(record["file"]).name)
            if (weights.is_file() and not weights.is_symlink()
                    and weights.stat().st_size == record.get("size")
                    and sha256_file(weights) == record.get("sha256")):
                self._weights.add(weights.relative_to(self.d).as_posix())
        return True

    def _agent_runs(self) -> set[str]:
        from uavtrack.train.run_layout import run_names

        config: dict[str, Any] = self.config or {}
        train, learners = config.get("train") or {}, config.get("learners") or []
        try:
            seeds = list(train["seeds"])
            labels = list(train.get("labels") or [c["algo"] for c in learners])
            return set(run_names(labels, seeds))
        except (KeyError, TypeError, ValueError):
            return set()


def _is_png(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89PNG\r\n\x1a\n"
    except OSError:
        return False


def _is_gif(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(6) in (b"GIF87a", b"GIF89a")
    except OSError:
        return False


def _first_line(path: Path) -> str:
    try:
        with open(path, encoding="utf-8") as f:
            return f.readline().rstrip("\n")
    except (OSError, UnicodeDecodeError):
        return ""


def _csv_header(name: str) -> list[str]:
    from uavtrack.train.run_layout import EPISODE_COLUMNS, EVAL_COLUMNS, VALIDATION_COLUMNS

    return {"metrics.csv": EPISODE_COLUMNS, "eval.csv": EVAL_COLUMNS,
            "validation.csv": VALIDATION_COLUMNS}[name]


def foreign_paths(directory: str | Path) -> list[Path]:
    """Every path under ``directory`` that uavtrack cannot show it wrote, sorted.

    In a directory of uavtrack's: the files its manifest records with their current content
    and, where the manifest does not cover the whole directory (written before it existed),
    the files :class:`_Legacy` matches to the run, are uavtrack's; sub-directories that are
    uavtrack's themselves (curriculum stages) are checked the same way. Everything in a
    directory that is not uavtrack's is foreign (empty folders are ignored).
    """
    d = Path(directory)
    if not d.is_dir():
        return []
    if not is_owned(d):  # all foreign but the lock file a command here has just taken
        return [p for p in _all_files(d) if p != d / LOCK]
    manifest = read_manifest(d)
    proven = proven_files(d, manifest)
    complete = manifest is not None and manifest.get("complete") is True
    legacy = None if complete else _Legacy(d)

    def ours(rel: str) -> bool:
        if rel in proven or (legacy is not None and legacy.ok(rel)):
            return True
        head, _, name = rel.rpartition("/")
        tmp = _TMP.fullmatch(name)
        return tmp is not None and ours(f"{head}/{tmp['name']}" if head else tmp["name"])

    foreign: list[Path] = []
    for entry in sorted(d.iterdir()):
        if entry.is_symlink():
            foreign.append(entry)
        elif entry.name in BOOKKEEPING and entry.is_file():
            continue
        elif entry.is_dir() and entry.name not in _SUBDIRS and is_owned(entry):
            foreign += foreign_paths(entry)
        else:
            foreign += [p for p in _all_files(entry)
                        if p.is_symlink() or not ours(p.relative_to(d).as_posix())]
    return sorted(foreign)


def visible_entries(directory: str | Path) -> list[Path]:
    """The entries of ``directory`` other than the marker, the manifest and the lock file,
    sorted."""
    d = Path(directory)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.name not in BOOKKEEPING)


def check_sources(out: str | Path, sources: Mapping[str, str | Path | None]) -> None:
    """``--force``: a UsageError naming the first source (option -> path: an ``--init``, a
    ``--config``) that lies in ``out``, which --force would empty, before anything is
    removed."""
    target = Path(out).resolve()
    for option, source in sources.items():
        if source is None:
            continue
        path = Path(source).resolve()
        if path == target or target in path.parents:
            raise UsageError(f"--force refused: {option} {source} lies in --out {out}, which "
                             "--force would empty; choose another --out")


def clear_run(directory: str | Path) -> None:
    """``--force``: remove what uavtrack wrote in ``directory`` (not its lock, not its marker).

    Refuses with a UsageError naming the first foreign path (:func:`foreign_paths`) before
    removing anything.
    """
    d = Path(directory)
    foreign = foreign_paths(d)
    if foreign:
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        raise UsageError(f"--force refused: {foreign[0]}{more} was not written by uavtrack; "
                         f"move it out of {d} or choose another --out")
    for entry in visible_entries(d):
        if entry.is_dir() and not entry.is_symlink():
            if entry.name in _SUBDIRS or is_owned(entry):
                shutil.rmtree(entry)  # all uavtrack's: foreign_paths found nothing in it
            else:  # uavtrack's files in a folder of no run's: they go, the folders stay
                for path in _all_files(entry):
                    path.unlink()
        else:
            entry.unlink()
    (d / MANIFEST).unlink(missing_ok=True)  # last: it proves the files above until they go


_FRESH_WRITES = ("config.json", "metrics.csv", "eval.csv", "validation.csv", "final_eval.json",
                 "policy.json", "policy.safetensors")


def check_fresh_start(directory: str | Path) -> None:
    """Before a fresh run writes into ``directory``: a UsageError naming the first file it would
    overwrite or remove that uavtrack did not write (a directory that is not uavtrack's and
    holds a file named like a run's; anything foreign under ``checkpoints/`` or
    ``tensorboard/``)."""
    d = Path(directory)
    if is_owned(d):
        at_risk = [p for p in foreign_paths(d) if p.relative_to(d).parts[0] in _SUBDIRS]
    else:
        at_risk = [d / n for n in _FRESH_WRITES if (d / n).exists()]
        at_risk += [p for sub in _SUBDIRS if (d / sub).exists()
                    for p in _all_files(d / sub)]
    if at_risk:
        raise UsageError(f"{sorted(at_risk)[0]} was not written by uavtrack and a new run in "
                         f"{d} would overwrite or remove it; move it or choose another directory")
