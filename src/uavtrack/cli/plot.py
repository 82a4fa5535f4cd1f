"""``uavtrack plot``: a run's learning curves and a test episode (PNG)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from uavtrack.cli.common import _existing_path, _positive_int

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack plot`` parser and its options, added to ``sub``."""
    p = sub.add_parser("plot", help="learning curves and a test episode of a run (PNG)")
    p.add_argument("run_dir", type=_existing_path, help="run directory")
    p.add_argument("--window", type=_positive_int, default=20,
                   help="moving-average window of the learning curve (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack plot``; the exit code (errors are raised, as ``main`` handles them)."""
    from uavtrack.report import plot_run

    for path in plot_run(args.run_dir, window=args.window):
        print(f"wrote {path}")
    return 0
