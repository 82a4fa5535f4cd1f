"""The ``uavtrack`` command line. Wrong input gets a one-line error and exit code 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from uavtrack.config import TASKS


class UsageError(Exception):
    """Bad user input: printed as one line, exit code 2."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavtrack",
        description="UAV maneuvering-target tracking with MN-DDPG, TD3 and transfer learning.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = sub.add_parser("demo", help="fly the classical pursuit policy; write a trajectory PNG")
    demo.add_argument("--out", default="demo", help="output directory (default: %(default)s)")
    demo.add_argument("--task", choices=sorted(TASKS), default="obstacles",
                      help="task to fly (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="first episode seed (default: 0)")
    demo.add_argument("--episodes", type=_positive_int, default=50,
                      help="episodes to evaluate for the summary (default: %(default)s)")
    return parser


def _run(args: argparse.Namespace) -> int:
    if args.command == "demo":
        from uavtrack.demo import run_demo

        summary = run_demo(args.out, task=args.task, seed=args.seed, episodes=args.episodes)
        print(f"wrote {summary['png']}")
        print(f"pursuit guidance on '{args.task}', {args.episodes} episodes: "
              f"return {summary['return']:.1f}, success {summary['success']:.2f}, "
              f"tracking ratio {summary['tracking_ratio']:.2f}, "
              f"collisions {summary['collided']:.2f}")
        return 0
    raise UsageError(f"unknown command {args.command!r}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except (UsageError, ValueError) as e:
        print(f"uavtrack {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
