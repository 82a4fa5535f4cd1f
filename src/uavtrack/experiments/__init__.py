"""The reproduced experiments (docs/model.md §6-§12), one module each:

- :mod:`.paper`: the paper's E1-E4; their training runs: :mod:`.runs`;
- :mod:`.e5_robustness`: E5, robustness over a grid of conditions (``evaluate --grid``);
- :mod:`.e6_curricula`: E6, where mixed noise and transfer pay off (the sweep engine);
- :mod:`.e7_sim_to_sim`: E7, the 2D policies in the 3D flight simulator;
- :mod:`.e8_safety`: E8, safety and generalisation, without and through the safety filter;
- :mod:`.e9_teams`: E9, teams of UAVs;
- :mod:`.common`: what they share (per-agent rows, curves, the one summary, tables);
- :mod:`.report`: the report of a curriculum run; :mod:`.reproduce`: ``uavtrack reproduce``.

The names this package exported as one module are still importable from it; each loads its
module on first use, so that E5's grid (``evaluate --grid``) runs without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["E4_THRESHOLD", "EXPERIMENTS", "PAPER_EXPERIMENTS", "ScratchRun", "curriculum_report",
           "e1", "e2", "e3", "e4", "e4_scratch_runs", "e7", "scaled_curriculum",
           "train_scratch", "trainings"]

_HOME = {"E4_THRESHOLD": "paper", "e1": "paper", "e2": "paper", "e3": "paper", "e4": "paper",
         "EXPERIMENTS": "reproduce", "curriculum_report": "report", "e7": "e7_sim_to_sim",
         **dict.fromkeys(("PAPER_EXPERIMENTS", "ScratchRun", "e4_scratch_runs",
                          "scaled_curriculum", "train_scratch", "trainings"), "runs")}
"""Each exported name's module."""


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
