"""E5 at toy size: three curricula trained, every policy flown on every condition, files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import TINY_RUN_TOML

from uavtrack.cli import main
from uavtrack.config import conditions
from uavtrack.experiments import e5_robustness as robustness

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
    assert raw["world"]["observation"] == "paper" and est["world"]["observation"] == "estimated-imu"
    assert raw["world"]["randomize"] == est["world"]["randomize"] != {}
    assert np.isfinite(record["wall_time"]["evaluation_s"])
    # With E4's PPO from scratch: one more row, trained into e4/scratch-ppo; the rest unchanged.
    robustness.e5(tmp_path / "e5", num_seeds=2, scale=0.004, progress=False,
                  scratch_algos=("ppo",))
    again = json.loads((tmp_path / "e5" / "e5.json").read_text())
    assert again["order"]["policies"] == [*policies[:3], "PPO (clean, from scratch)",
                                          *policies[3:]]
    assert {p: again["results"][p] for p in policies} == record["results"]
    config = json.loads((tmp_path / "e4" / "scratch-ppo" / "config.json").read_text())
    assert [a["algo"] for a in config["learners"]] == ["ppo", "ppo"]
    assert config["experiment"] == "e4-ppo-from-scratch" and config["train"]["keep_best"]


def test_reproduce_e5_is_a_cli_choice(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "e10"])
    assert exit_.value.code == 2 and "'e5'" in capsys.readouterr().err


def test_evaluate_grid_is_evaluate_under_each_condition(tmp_path, monkeypatch, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY_RUN_TOML)
    run = tmp_path / "run"
    assert main(["train", "--task", "cv", "--episodes", "2", "--seeds", "0,1", "--config",
                 str(toml), "--out", str(run), "--no-progress"]) == 0
    monkeypatch.setattr(robustness, "CONDITIONS", {"clean": {}, "wind 6": {"wind_speed": 6.0},
                                                   "5 obstacles": {"num_obstacles": 5},
                                                   "field": {}})
    wind = tmp_path / "wind.toml"
    wind.write_text("[world]\nwind_speed = 6.0\n")
    field = tmp_path / "field.toml"
    field.write_text("[world]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"')
                                           for k, v in conditions("field").items()))
    for subject in (str(run), "pursuit"):
        capsys.readouterr()
        assert main(["evaluate", subject, "--grid", "--episodes", "3", "--json"]) == 0
        grid = json.loads(capsys.readouterr().out)
        assert list(grid["grid"]) == ["clean", "wind 6", "5 obstacles", "field"]
        for name, extra in (("clean", []), ("wind 6", ["--config", str(wind)]),
                            ("field", ["--config", str(field)])):
            assert main(["evaluate", subject, "--episodes", "3", "--json", *extra]) == 0
            one = json.loads(capsys.readouterr().out)
            for m in robustness.METRICS:  # per agent, or pursuit's one agent per episode
                expected = (np.mean(one["per_agent"][m]) if subject != "pursuit" else
                            next(r["mean"] for r in one["summary"] if r["metric"] == m))
                assert grid["grid"][name][m]["mean"] == pytest.approx(expected), (subject, name)
    assert main(["evaluate", str(run), "--grid", "--episodes", "2"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[1].startswith("| condition | success | tracking_ratio | collided | lost |")
    assert len(table) == 1 + 2 + 4  # the title, the table's head, a row per condition
    assert main(["evaluate", str(run), "--grid", "--flight3d"]) == 2
    assert "--grid" in capsys.readouterr().err
