"""Make a shipped policy from a finished run: ``python -m uavtrack.pretrained NAME RUN_DIR``."""

from __future__ import annotations

import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

from uavtrack.errors import CheckpointError
from uavtrack.policies.pretrained import SOURCES, folder

__all__ = ["main", "ship"]


def ship(name: str, run_dir: str | Path, into: Path | None = None) -> Path:
    """Write the actors of run (or curriculum) ``run_dir``'s policy as shipped policy ``name``,
    with its provenance; returns the folder."""
    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.storage.files import atomic_write_json, read_json
    from uavtrack.train import checkpoint as ckpt

    target = into if into is not None else folder(name)
    stem = resolve_policy_path(run_dir)
    state = ckpt.load_checkpoint(stem)
    actor = {n: t for n, t in state.tensors.items() if n.startswith("actor.")}
    meta = {**state.meta, "parts": ["actor"]}
    ckpt.save_checkpoint(target / "policy", actor, meta)
    final_eval = read_json(stem.parent / "final_eval.json", CheckpointError)
    curriculum = Path(run_dir) / "curriculum.json"  # the file the run was trained from
    record = {
        "name": name,
        "command": SOURCES.get(name),
        "run": str(Path(run_dir)),
        "curriculum_file": (read_json(curriculum, CheckpointError).get("file")
                            if curriculum.is_file() else None),
        "stage_dir": str(stem.parent),
        "commit": _commit(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": "2-core x86-64 development machine, CPU, one torch thread",
        "test": {"seeds": final_eval.get("test_seeds"), "policy": final_eval.get("policy"),
                 "agents": final_eval.get("agents")},
        "kept": final_eval.get("kept"),
    }
    atomic_write_json(target / "provenance.json", record)
    return target


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             check=True, cwd=Path(__file__).parent)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m uavtrack.pretrained NAME RUN_DIR", file=sys.stderr)
        return 2
    print(f"wrote {ship(args[0], args[1])}")
    return 0
