"""``uavtrack curriculum``: the main job, sub-task 1 -> N1 -> sub-task 2 -> N2 -> final task,
from a curriculum file or a shipped preset; or ``--resume`` one."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavtrack.cli.common import (
    THREADS_HELP,
    _check_out,
    _existing_file,
    _existing_path,
    _refuse_with_resume,
    _same_value,
    _seed_list,
    _table,
    _threads,
)
from uavtrack.errors import CurriculumError, UsageError
from uavtrack.options import set_threads

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack curriculum`` parser and its options, added to ``sub``."""
    p = sub.add_parser("curriculum",
                       help="the main job: sub-task 1 -> N1 -> sub-task 2 -> N2 -> final task")
    p.add_argument("--config", type=_existing_file, default=None,
                   help="curriculum TOML (default: the shipped presets/curriculum.toml)")
    # the names of train.curriculum.PRESETS (not imported: it needs torch, the parser must not)
    p.add_argument("--preset", choices=("curriculum", "quick", "field", "field-fast", "flight"),
                   default=None,
                   help="shipped curriculum to run when --config is not given; 'quick' is a "
                        "few-minute first run, 'field' trains a policy robust to the field "
                        "conditions, 'field-fast' the same in a fifth of the time, 'flight' one "
                        "for the 3D fixed-wing's limits (default: curriculum)")
    p.add_argument("--seeds", type=_seed_list, default=None,
                   help="override the curriculum's seeds: '0,1,2' or '0-4'")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default: runs/curriculum-<preset>)")
    p.add_argument("--resume", type=_existing_path, default=None, metavar="RUN_DIR",
                   help="continue an interrupted curriculum (finished stages are skipped)")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it holds another run")
    p.add_argument("--tensorboard", action="store_true",
                   help="also log live metrics for TensorBoard, one run per stage and agent "
                        "under OUT/<stage>/tensorboard (needs the tensorboard package; "
                        "[train] tensorboard): tensorboard --logdir OUT")
    p.add_argument("--shield", action="store_true",
                   help="train every stage through the safety filter (docs/model.md §10), as "
                        "a top-level [safety] enabled = true; a stage's own [stage.safety] "
                        "enabled = false leaves it out (default: as the file says)")
    p.add_argument("--threads", type=_threads, default=None,
                   help=THREADS_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack curriculum``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.storage import run_directory as rundir
    from uavtrack.storage.files import atomic_write_json, read_toml
    from uavtrack.train.curriculum import (
        check_curriculum,
        parse_curriculum,
        preset_path,
        run_curriculum,
    )

    set_threads(args.threads)
    if args.resume is not None:
        out = args.resume
        saved = out / "curriculum.json"
        if not saved.is_file():
            raise UsageError(f"{out} is not a curriculum run (no curriculum.json)")
        _refuse_with_resume(args, ("config", "preset", "seeds", "out", "force", "shield"))
        rundir.acquire(out)
        curriculum = parse_curriculum(_saved_curriculum_source(saved), str(saved))
        if args.tensorboard:  # switched on for the stages still to run
            curriculum = dataclasses.replace(
                curriculum, train={**curriculum.train, "tensorboard": True})
    else:
        source = args.config or preset_path(args.preset or "curriculum")
        try:
            data = read_toml(source)
        except ValueError as e:
            raise CurriculumError(str(e)) from None
        _check_curriculum_conflicts(args, data, str(source))
        # Options that change the run are written into its source, so --resume keeps them.
        if args.seeds is not None:
            data["seeds"] = args.seeds
        if args.tensorboard:  # as a [train] key: every stage logs
            data["train"] = {**_table(data, "train"), "tensorboard": True}
        if args.shield:  # as a top-level [safety] key: every stage trains through the filter
            data["safety"] = {**_table(data, "safety"), "enabled": True}
        curriculum = parse_curriculum(data, str(source))
        check_curriculum(curriculum, str(source))  # sizes that cannot fit in memory
        if curriculum.train.get("tensorboard") is True:
            from uavtrack.train.tensorboard import require_tensorboard

            require_tensorboard()  # before the run directory is made
        name = "custom" if args.config else args.preset or "curriculum"
        out = args.out or Path("runs") / f"curriculum-{name}"
        # --force: finished stages would be skipped, not redone
        _check_out(out, args.force, {"--config": args.config})
        rundir.write_marker(out, "curriculum")
        try:
            atomic_write_json(out / "curriculum.json", {"file": str(source), "source": data,
                                                        "resolved": curriculum.to_dict()})
        except (TypeError, ValueError) as e:  # e.g. a TOML date, or nan: JSON holds neither
            raise CurriculumError(f"{source}: {e}") from None
    run_curriculum(curriculum, out, progress=not args.no_progress)
    from uavtrack.experiments.report import curriculum_report

    report = curriculum_report(curriculum, out)
    print(f"wrote {report}")
    return 0


def _check_curriculum_conflicts(args: argparse.Namespace, data: dict[str, Any],
                                source: str) -> None:
    """--seeds replaces the file's seeds (documented; said when they differ); --shield and
    --tensorboard against the file's top-level ``enabled = false`` / ``tensorboard = false``
    are errors naming both places."""
    for flag, table, key, given in (("--shield", "safety", "enabled", args.shield),
                                    ("--tensorboard", "train", "tensorboard",
                                     args.tensorboard)):
        if given and _table(data, table).get(key) is False:
            raise UsageError(f"{flag} on the command line and [{table}] {key} = false in "
                             f"{source} disagree; give the setting in one place")
    theirs = data.get("seeds")
    if args.seeds is not None and theirs is not None and not _same_value(args.seeds, theirs):
        print(f"note: --seeds {','.join(map(str, args.seeds))} replaces the seeds {theirs} of "
              f"{source}", file=sys.stderr)


def _saved_curriculum_source(saved: Path) -> dict[str, Any]:
    """The curriculum file's content as a run's curriculum.json recorded it."""
    from uavtrack.storage.files import read_json

    record = read_json(saved, CurriculumError)
    source = record.get("source") if isinstance(record, dict) else None
    if not isinstance(source, dict):
        raise CurriculumError(f"{saved}: no 'source' table; not a curriculum run's record")
    return source
