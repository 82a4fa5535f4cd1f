"""``uavtrack demo``: fly pursuit guidance on test episodes and draw the first one."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    _episodes,
    _seed,
)
from uavtrack.config import TASKS

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack demo`` parser and its options, added to ``sub``."""
    tasks = sorted(TASKS)
    p = sub.add_parser("demo", help="fly the classical pursuit policy; write a trajectory PNG")
    p.add_argument("--out", default="demo", help="output directory (default: %(default)s)")
    p.add_argument("--task", choices=tasks, default="obstacles",
                   help="task to fly (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="first episode seed (default: %(default)s)")
    p.add_argument("--episodes", type=_episodes, default=50,
                   help="episodes to evaluate for the summary (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack demo``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.demo import run_demo

    summary = run_demo(args.out, task=args.task, seed=args.seed, episodes=args.episodes)
    print(f"wrote {summary['png']}")
    print(f"pursuit guidance on '{args.task}', {args.episodes} episodes: "
          f"return {summary['return']:.1f}, success {summary['success']:.2f}, "
          f"tracking ratio {summary['tracking_ratio']:.2f}, "
          f"collisions {summary['collided']:.2f}")
    return 0
