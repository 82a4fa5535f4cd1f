"""E5 at toy size: three curricula trained, every policy flown on every condition, files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from uavtrack import robustness
from uavtrack.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_e5_flies_every_policy_on_every_condition(tmp_path, monkeypatch):
    real = robustness.scaled_preset

    def tiny(name, num_seeds, scale, world=None):
        c = real(name, num_seeds, scale, {**(world or {}), "max_steps": 30})
        stages = tuple(dataclasses.replace(s, learner={"batch_size": 8, "buffer_size": 100,
                                                       "learning_starts": 5}) for s in c.stages)
        return dataclasses.replace(c, stages=stages, eval_episodes=2,
                                   train={"eval_episodes": 2, "validation_episodes": 2})

    monkeypatch.setattr(robustness, "scaled_preset", tiny)
    monkeypatch.setattr(robustness, "FINAL_TEST_EPISODES", 4)
    monkeypatch.setattr(robustness, "CONDITIONS",
                        {"clean": {}, "misses 40%": {"miss_probability": 0.4, "miss_burst": 5.0},
                         "field": {}})
    written = robustness.e5(tmp_path / "e5", num_seeds=2, scale=0.004, progress=False)
    assert {p.name for p in written} == {"e5.json", "table.csv", "table.md", "heatmap.png"}
    record = json.loads((tmp_path / "e5" / "e5.json").read_text())
    policies = ["clean curriculum", "robust (estimate)", "robust (raw)", "pursuit (raw)",
                "pursuit (estimate)"]
    assert set(record["results"]) == set(policies) and record["order"]["policies"] == policies
    assert record["conditions"]["field"]["miss_probability"] == 0.2  # the shipped set
    for per in record["results"].values():
        assert set(per) == {"clean", "misses 40%", "field"}
        for r in per.values():
            for m in robustness.METRICS:
                assert r[m]["ci_low"] <= r[m]["mean"] <= r[m]["ci_high"]
                assert 0.0 <= r[m]["mean"] <= 1.0
    rows = (tmp_path / "e5" / "table.csv").read_text().splitlines()
    assert len(rows) == 1 + 5 * 3
    # the robust runs differ only in what they observe
    raw = json.loads((tmp_path / "curriculum-field-raw" / "final" / "config.json").read_text())
    est = json.loads((tmp_path / "curriculum-field" / "final" / "config.json").read_text())
    assert raw["world"]["observation"] == "paper" and est["world"]["observation"] == "estimated"
    assert raw["world"]["randomize"] == est["world"]["randomize"] != {}
    assert np.isfinite(record["wall_time"]["evaluation_s"])


def test_reproduce_e5_is_a_cli_choice(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "e9"])
    assert exit_.value.code == 2 and "'e5'" in capsys.readouterr().err
