"""The parser, assembled from each command's ``add_arguments``, and ``main``: the dispatch to
the command's ``run`` and the exit codes (the package docstring lists them)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from uavtrack import __version__
from uavtrack.cli import (
    animate,
    curriculum,
    demo,
    evaluate,
    export,
    plot,
    reproduce,
    sweep,
    train,
)
from uavtrack.cli.common import _Parser
from uavtrack.errors import TrainingError, UavtrackError

_ORDER = (demo, train, evaluate, plot, curriculum, reproduce, sweep, export, animate)
"""The commands, in the order ``uavtrack --help`` lists them."""

COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "demo": demo.run, "train": train.run, "evaluate": evaluate.run, "plot": plot.run,
    "curriculum": curriculum.run, "reproduce": reproduce.run, "export": export.run,
    "animate": animate.run, "sweep": sweep.run}
"""What runs each command (``uavtrack COMMAND``)."""


def build_parser() -> argparse.ArgumentParser:
    """``uavtrack`` and its commands, each added by its module's ``add_arguments``."""
    parser = _Parser(
        prog="uavtrack",
        description="UAV maneuvering-target tracking with DDPG, MN-DDPG, TD3 and transfer "
                    "learning by task decomposition.",
    )
    parser.add_argument("--version", action="version", version=f"uavtrack {__version__}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    for command in _ORDER:
        command.add_arguments(sub)
    return parser


def _run(args: argparse.Namespace) -> int:
    """The command's ``run``; the run directories it locked are released however it ends."""
    from uavtrack.storage.run_directory import release_all

    try:
        return COMMANDS[args.command](args)
    finally:
        release_all()  # the run directories this command locked


def main(argv: Sequence[str] | None = None) -> int:
    """``uavtrack ARGV...``: parse, run the command, and map its errors to the exit codes
    of the package docstring (a one-line message on stderr)."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return _run(args)
    except TrainingError as e:
        print(f"uavtrack {args.command}: training stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"uavtrack {args.command}: interrupted; the last checkpoint is kept "
              "(continue with --resume)", file=sys.stderr)
        return 130
    except ImportError as e:  # ModuleNotFoundError where torch is not installed
        if (e.name or "").partition(".")[0] != "torch" or os.environ.get("UAVTRACK_DEBUG"):
            raise  # another missing module is a bug (optional ones have their own messages)
        print(f"uavtrack {args.command}: error: this command needs PyTorch, which is not "
              "installed: pip install torch (without it, demo, evaluate and animate run)",
              file=sys.stderr)
        return 2
    except (UavtrackError, OSError) as e:
        # Bad input: config, usage, checkpoint and data errors; paths that cannot be read or
        # written. Any other exception is a bug and keeps its traceback.
        if os.environ.get("UAVTRACK_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"uavtrack {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except MemoryError as e:  # a size the up-front checks (uavtrack.limits) did not foresee
        if os.environ.get("UAVTRACK_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else "an allocation failed"
        print(f"uavtrack {args.command}: error: out of memory ({msg}); ask for less: "
              "buffer_size, hidden, batch_size, episodes, max_steps", file=sys.stderr)
        return 2

