"""``uavtrack reproduce``: the experiments E1-E8 (figures, tables), E6 on the sweep engine, the
others in this process or (``--ray``) trained on Ray first."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    ALGO_CHOICES,
    THREADS_HELP,
    _cpus,
    _existing_file,
    _note_cpus,
    _read_overrides,
    _seed_count,
    _source,
    _threads,
)
from uavtrack.errors import UsageError
from uavtrack.limits import OPTIONS
from uavtrack.options import set_threads

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers

_SEEDS = 5
"""Training seeds per learner without --seeds (E6: its sweep files')."""


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack reproduce`` parser and its options, added to ``sub``."""
    p = sub.add_parser("reproduce", help="the paper's experiments E1-E4; E5 robustness, E6 "
                                         "where noise and transfer pay off, E7 sim-to-sim "
                                         "transfer (figures, tables)")
    p.add_argument("experiment", choices=("e1", "e2", "e3", "e4", "e5", "e6", "e7", "e8",
                                          "e9", "all"),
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
                   help=f"training seeds per learner (default: {_SEEDS}; e6: its sweep files' 10)")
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


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack reproduce``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.experiments import run_experiments

    set_threads(args.threads)
    scale = OPTIONS["--scale"]
    if scale.problem(args.scale) is not None:
        raise UsageError(f"--scale must be {scale.describe()}, got {args.scale}")
    _note_cpus(args.cpus)
    algos = _names(args.transfer_algos)
    bad = [a for a in algos if a not in ALGO_CHOICES]
    if bad or not algos:
        raise UsageError(f"--transfer-algos must list some of {list(ALGO_CHOICES)}, "
                         f"got {args.transfer_algos!r}")
    scratch = _names(args.scratch_algos)
    more = [a for a in ALGO_CHOICES if a not in ("ddpg", "mn-ddpg")]
    if any(a not in more for a in scratch) or len(set(scratch)) < len(scratch):
        raise UsageError(f"--scratch-algos must list some of {more} (DDPG and MN-DDPG always "
                         f"train), each once, got {args.scratch_algos!r}")
    if scratch and args.experiment not in ("e4", "e5", "all"):
        raise UsageError(f"--scratch-algos goes with e4, e5 or all (E4's learners), not "
                         f"{args.experiment}")
    if args.cpus is not None and args.address is not None:
        raise UsageError("--cpus sizes a local Ray; a cluster (--address) has its own")
    if args.experiment in ("e8", "e9"):  # the shipped policies' evaluations; the team runs
        return {"e8": _reproduce_e8, "e9": _reproduce_e9}[args.experiment](args)
    if args.config is not None:
        raise UsageError("--config goes with e8 (its [safety] table)")
    if args.experiment == "e6":  # always on the sweep engine
        from uavtrack.sweep.driver import import_ray, probe_address
        from uavtrack.sweep.e6 import e6

        if args.address is not None:
            probe_address(args.address)
        import_ray()
        for path in e6(args.out / "e6", args.seeds, args.scale, not args.no_progress,
                       cpus=args.cpus, address=args.address):
            print(f"wrote {path}")
        return 0
    if (args.cpus is not None or args.address is not None) and not args.ray:
        raise UsageError("--cpus and --address go with --ray (or e6)")
    num_seeds = _SEEDS if args.seeds is None else args.seeds
    if args.ray:
        from uavtrack.sweep.reproduce import train_all

        train_all(args.experiment, args.out, num_seeds, args.scale, algos,
                  address=args.address, cpus=args.cpus, scratch_algos=scratch)
    for path in run_experiments(args.experiment, args.out, num_seeds=num_seeds,
                                scale=args.scale, progress=not args.no_progress,
                                transfer_algos=algos, scratch_algos=scratch):
        print(f"wrote {path}")
    return 0


def _reproduce_e8(args: argparse.Namespace) -> int:
    from uavtrack.safety import safety_config
    from uavtrack.safety_study import EPISODES, e8

    for option in ("seeds", "cpus", "address"):
        if getattr(args, option) is not None:
            raise UsageError(f"--{option} does not go with e8: it trains nothing (it flies the "
                             "shipped policies)")
    if args.ray or args.scratch_algos:
        raise UsageError("--ray and --scratch-algos do not go with e8: it trains nothing")
    tables = _read_overrides(args.config)
    shield = safety_config(tables.get("safety", {}), f"[safety] of {_source(args.config)}")
    episodes = max(1, round(EPISODES * args.scale))
    for path in e8(args.out / "e8", episodes, shield, progress=not args.no_progress):
        print(f"wrote {path}")
    return 0


def _reproduce_e9(args: argparse.Namespace) -> int:
    from uavtrack.multi.e9 import e9

    for option in ("config", "cpus", "address"):
        if getattr(args, option) is not None:
            raise UsageError(f"--{option} does not go with e9")
    if args.ray or args.scratch_algos:
        raise UsageError("--ray and --scratch-algos do not go with e9: its team runs train "
                         "in this process")
    for path in e9(args.out / "e9", _SEEDS if args.seeds is None else args.seeds, args.scale,
                   progress=not args.no_progress):
        print(f"wrote {path}")
    return 0
