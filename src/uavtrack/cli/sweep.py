"""``uavtrack sweep``: a sweep on Ray Tune (the work is uavtrack.sweep.command's)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.cli.common import (
    _cpus,
    _existing_path,
    _note_cpus,
)

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack sweep`` parser and its options, added to ``sub``."""
    p = sub.add_parser("sweep", help="a sweep over world, learner, training or curriculum "
                                     "settings on Ray Tune (needs the sweep extra)")
    p.add_argument("sweep", nargs="?", default=None, metavar="SWEEP.toml",
                   help="the sweep file: [sweep] seeds, metrics, ...; [base] a run or a "
                        "curriculum; [space] the parameters (docs/sweeps.md); or a shipped "
                        "one: 'quick', 'tune-final' (ASHA on the final task), or "
                        "E6's e6-scratch, e6-curriculum, e6-fast-scratch, "
                        "e6-fast-curriculum")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep directory (default: runs/sweep-<name>)")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="join the Ray cluster whose head listens there (`ray start --head "
                        "--port PORT`) (default: start a local Ray on this machine)")
    p.add_argument("--cpus", type=_cpus, default=None,
                   help="CPUs of the local Ray (default: all of this machine's)")
    p.add_argument("--resume", type=_existing_path, default=None, metavar="DIR",
                   help="continue an interrupted sweep: finished trials are kept, interrupted "
                        "ones continue from their checkpoints")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack sweep``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.sweep.command import run_command

    _note_cpus(args.cpus)
    return run_command(args)
