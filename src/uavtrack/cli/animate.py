"""``uavtrack animate``: fly one test episode and write it as a GIF (or MP4), the world beside
the distance to the target. Runs without torch for a NumPy policy."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    FALLBACK_HELP,
    SEPARATION_HELP,
    SHIPPED_CONDITIONS,
    _config_file,
    _evaluation_subject,
    _fallback,
    _fps,
    _policy_source,
    _positive_int,
    _seed,
    _shield,
    refuse_separation,
)
from uavtrack.config import TASKS
from uavtrack.errors import UsageError
from uavtrack.evaluation import TEST_SEED_OFFSET

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack animate`` parser and its options, added to ``sub``."""
    tasks = sorted(TASKS)
    p = sub.add_parser("animate", help="fly one test episode and write it as a GIF (or MP4): "
                                       "the world beside the distance to the target")
    p.add_argument("checkpoint", metavar="POLICY", type=_policy_source,
                   help="what 'uavtrack evaluate' takes: a run directory, its policy.json, a "
                        "curriculum directory (its final stage), pretrained:NAME, an exported "
                        "actor card, an ONNX file, a Stable-Baselines3 .zip, or 'pursuit'")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task (default: the task the policy was trained on; obstacles for "
                        "pursuit; needed for a model that records none)")
    p.add_argument("--seed", type=_seed, default=TEST_SEED_OFFSET,
                   help="seed of the episode (default: %(default)s, the first test episode)")
    p.add_argument("--out", type=Path, default=Path("episode.gif"),
                   help="output file, .gif (needs imageio) or .mp4 (also imageio-ffmpeg) "
                        "(default: %(default)s)")
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file whose [world] table changes the world, or a shipped "
                        f"condition set: {SHIPPED_CONDITIONS} (as for evaluate)")
    p.add_argument("--agent", type=int, default=0,
                   help="which agent of a multi-seed run flies (default: 0)")
    p.add_argument("--shield", action="store_true",
                   help="fly through the safety filter (parameters: the [safety] table of "
                        "--config) and mark where it changed the command")
    p.add_argument("--fallback", action="store_true", help=FALLBACK_HELP)
    p.add_argument("--separation", action="store_true", help=SEPARATION_HELP)
    p.add_argument("--every", type=_positive_int, default=2,
                   help="a frame every EVERY steps, and the last step (default: %(default)s)")
    p.add_argument("--fps", type=_fps, default=15,
                   help="frames per second (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack animate``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.animate import animate_episode, check_output

    check_output(args.out)  # extension, imageio and encoder, before any work
    policy, cfg, k, source, algos = _evaluation_subject(args)  # the policy evaluate flies
    if not 0 <= args.agent < k:
        raise UsageError(f"--agent must be in 0..{k - 1} ({source} holds {k} agents), "
                         f"got {args.agent}")
    if cfg.is_team:
        from uavtrack.cli import team

        return team.animate(args, policy, cfg, k, source, algos)
    refuse_separation(args)
    shield = _shield(args, cfg, policy)
    path = animate_episode(_fallback(args, cfg, policy), cfg, args.seed, args.out,
                           agent=args.agent, every=args.every, fps=args.fps, num_agents=k,
                           label=algos[args.agent], shield=shield)
    print(f"wrote {path}: agent {args.agent} of {source}, episode seed {args.seed}, a frame "
          f"every {args.every} steps at {args.fps} fps")
    return 0

