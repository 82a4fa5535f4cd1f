"""The paper's experiments at a tiny scale: E4's extra learners from scratch."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from uavtrack.cli import main
from uavtrack.experiments.paper import e4


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with path.open() as f:
        return {r["learner"]: r for r in csv.DictReader(f)}


def test_e4_adds_sac_and_ppo_rows_and_leaves_the_others_unchanged(tmp_path: Path) -> None:
    out = tmp_path / "e4"
    e4(out, 2, 0.01, False, transfer_algos=("mn-ddpg",))
    before = _rows(out / "table.csv")
    assert list(before) == ["ddpg", "mn-ddpg", "mn-ddpg + transfer"]
    e4(out, 2, 0.01, False, transfer_algos=("mn-ddpg",), scratch_algos=("sac", "ppo"))
    after = _rows(out / "table.csv")
    assert list(after) == ["ddpg", "mn-ddpg", "sac", "ppo", "mn-ddpg + transfer"]
    for label, row in before.items():  # the finished runs are only read again
        assert after[label] == row
    for algo in ("sac", "ppo"):
        run = out / f"scratch-{algo}"
        config = json.loads((run / "config.json").read_text())
        assert [a["algo"] for a in config["learners"]] == [algo, algo]
        assert config["task"] == "obstacles" and config["train"]["keep_best"]
        agents = json.loads((run / "final_eval.json").read_text())["agents"]
        assert len(agents) == 2 and {a["label"] for a in agents} == {algo}
        tracking = np.mean([a["tracking_ratio"] for a in agents])
        assert float(after[algo]["tracking_ratio_mean"]) == float(f"{tracking:.6g}")


def test_scratch_algos_are_checked_before_anything_runs(capsys) -> None:
    for bad in ("ddpg", "sac,sac", "banana"):
        assert main(["reproduce", "e4", "--scratch-algos", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--scratch-algos" in err[0] and repr(bad) in err[0]
    assert main(["reproduce", "e2", "--scratch-algos", "sac"]) == 2
    assert "--scratch-algos goes with e4, e5 or all" in capsys.readouterr().err
