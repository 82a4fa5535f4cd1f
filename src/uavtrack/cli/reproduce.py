"""``uavtrack reproduce``: its options, checked and handed to the experiment of that name
(uavtrack.experiments.reproduce: E1-E9, E6 on the sweep engine, the others in this process or
with ``--ray`` trained on Ray first)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    ALGO_CHOICES,
    THREADS_HELP,
    _cpus,
    _existing_file,
    _note_cpus,
    _seed_count,
    _source,
    _threads,
    read_overrides,
)
from uavtrack.errors import UsageError
from uavtrack.experiments.reproduce import DEFAULT_SEEDS, EXPERIMENTS, Request, check, reproduce
from uavtrack.limits import OPTIONS
from uavtrack.options import set_threads

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers
    from uavtrack.safety import SafetyConfig


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack reproduce`` parser and its options, added to ``sub``."""
    p = sub.add_parser("reproduce", help="the paper's experiments E1-E4; E5 robustness, E6 "
                                         "where noise and transfer pay off, E7 sim-to-sim "
                                         "transfer (figures, tables)")
    p.add_argument("experiment", choices=tuple(EXPERIMENTS),
                   help="e1-e4: the paper's experiments; e5: robustness (docs/model.md §8); "
                        "e6: learners x agility and clutter, on the sweep engine "
                        "(docs/results/e6); e7: the 2D policy in the 3D simulator, zero-shot "
                        "and fine-tuned (needs the flight extra); e8: safety and "
                        "generalisation, the shipped policies and pursuit guidance without and "
                        "through the safety filter ([safety] of --config) over E5's grid and "
                        "past the training ranges (docs/results/e8); e9: teams of UAVs, "
                        "learned (transferred and from scratch) against assignment + pursuit "
                        "(docs/results/e9); all: e1-e4")
    p.add_argument("--seeds", type=_seed_count, default=None,
                   help=f"training seeds per learner (default: {DEFAULT_SEEDS}; e6: its sweep "
                        "files' 10)")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce"),
                   help="output directory (default: %(default)s)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiply every episode budget (e.g. 0.1 for a quick look; "
                        "default: %(default)s)")
    p.add_argument("--transfer-algos", default="mn-ddpg,td3",
                   help="learners that E4 trains through the whole curriculum "
                        "(default: %(default)s)")
    p.add_argument("--scratch-algos", default="",
                   help="learners that E4 also trains from scratch on the final task besides "
                        "DDPG and MN-DDPG, one run each (e.g. sac,ppo; default: none); with e5, "
                        "E5 flies them over its grid too")
    p.add_argument("--config", type=_existing_file, default=None,
                   help="e8: a TOML file whose [safety] table sets the filter's parameters "
                        "(default: its defaults)")
    p.add_argument("--ray", action="store_true",
                   help="train the experiments' runs side by side on Ray first, one trial "
                        "each (the sweep engine; needs the sweep extra); the same results "
                        "(default: one after another in this process)")
    p.add_argument("--cpus", type=_cpus, default=None,
                   help="with --ray or e6: CPUs of the local Ray (default: all of this "
                        "machine's)")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="with --ray or e6: join this Ray cluster instead (docs/sweeps.md)")
    p.add_argument("--threads", type=_threads, default=None,
                   help=THREADS_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _names(text: str) -> list[str]:
    """A comma-separated option's names, blanks dropped."""
    return [a.strip() for a in text.split(",") if a.strip()]


def _transfer_algos(text: str) -> tuple[str, ...]:
    algos = _names(text)
    if not algos or any(a not in ALGO_CHOICES for a in algos):
        raise UsageError(f"--transfer-algos must list some of {list(ALGO_CHOICES)}, "
                         f"got {text!r}")
    return tuple(algos)


def _scratch_algos(text: str) -> tuple[str, ...]:
    scratch = _names(text)
    more = [a for a in ALGO_CHOICES if a not in ("ddpg", "mn-ddpg")]
    if any(a not in more for a in scratch) or len(set(scratch)) < len(scratch):
        raise UsageError(f"--scratch-algos must list some of {more} (DDPG and MN-DDPG always "
                         f"train), each once, got {text!r}")
    return tuple(scratch)


def _safety(config: Path | None) -> SafetyConfig:
    """The [safety] table of a --config file (without one: the defaults)."""
    from uavtrack.safety import safety_config

    tables = read_overrides(config)
    return safety_config(tables.get("safety", {}), f"[safety] of {_source(config)}")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack reproduce``; the exit code (errors are raised, as ``main`` handles them)."""
    set_threads(args.threads)
    scale = OPTIONS["--scale"]
    if scale.problem(args.scale) is not None:
        raise UsageError(f"--scale must be {scale.describe()}, got {args.scale}")
    _note_cpus(args.cpus)
    request = Request(out=args.out, seeds=args.seeds, scale=args.scale,
                      progress=not args.no_progress,
                      transfer_algos=_transfer_algos(args.transfer_algos),
                      scratch_algos=_scratch_algos(args.scratch_algos), ray=args.ray,
                      cpus=args.cpus, address=args.address, config=args.config)
    check(args.experiment, request)
    # Read after the check: an experiment that takes no --config refuses one first.
    request = dataclasses.replace(request, safety=_safety(args.config))
    for path in reproduce(args.experiment, request):
        print(f"wrote {path}")
    return 0
