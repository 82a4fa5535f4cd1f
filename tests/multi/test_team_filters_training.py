"""Team training through the team filters (``train --task multi --separation [--shield]``):
the buffers store the command the UAVs received, validations fly through the same filters,
the run records their parameters for evaluate, and the flags are refused where they make no
sense."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavtrack.config import world_config
from uavtrack.multi.separation import SeparationConfig, TeamFilter, TeamFilterSpec
from uavtrack.multi.train import TeamTrainer, TeamTrainSettings
from uavtrack.safety import SafetyConfig

TINY = TeamTrainSettings(episodes=1, seeds=(0, 1), eval_every=1, eval_episodes=2,
                         learner={"algo": "td3", "learning_starts": 50})


def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    from uavtrack.cli import main

    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


class _Recorded:
    """A team filter that remembers each call's proposal and the command it sent."""

    def __init__(self, inner: TeamFilter) -> None:
        self.inner, self.calls = inner, []

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.inner.reset(rows)

    def __call__(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        sent = self.inner(obs, action)
        self.calls.append((np.array(action), np.array(sent, dtype=np.float32)))
        return sent


def test_the_buffer_stores_the_command_the_uavs_received_not_the_proposal(monkeypatch):
    cfg = world_config("multi")
    # A margin no two UAVs 20 m apart can keep: the filter changes their commands while they
    # see each other.
    spec = TeamFilterSpec(separation=SeparationConfig(margin=100.0))
    trainer = TeamTrainer(cfg, TINY, TINY.learner_config(), None, None, spec)
    recorded = _Recorded(trainer.command_filter)
    trainer.command_filter = recorded
    monkeypatch.setattr(trainer, "_validate", lambda due: None)
    flown, stored = [], []
    env_step, observe = trainer.env.step, trainer.learner.observe

    def step(action):
        flown.append(action.reshape(trainer.k, trainer.rows, 2).copy())
        return env_step(action)

    def remember(obs, action, *rest):
        stored.append((len(flown) - 1, action.copy()))
        return observe(obs, action, *rest)

    monkeypatch.setattr(trainer.env, "step", step)
    monkeypatch.setattr(trainer.learner, "observe", remember)
    trainer.run()
    assert stored and len(recorded.calls) == len(flown)
    changed = 0
    for (proposal, sent), received in zip(recorded.calls, flown, strict=True):
        np.testing.assert_array_equal(sent.reshape(received.shape), received)
        changed += int((np.abs(proposal.reshape(received.shape) - received) > 1e-6).any())
    assert changed > 0  # steps where the stored commands are not the proposals
    for step_index, action in stored:  # each stored action is one UAV's executed command
        columns = flown[step_index]
        assert any(np.array_equal(action, columns[:, j]) for j in range(trainer.rows))


def test_validations_fly_through_a_fresh_copy_of_the_same_filters(monkeypatch):
    import uavtrack.multi.train as team_train

    cfg = world_config("multi")
    spec = TeamFilterSpec(SeparationConfig(horizon=2.0), SafetyConfig())
    seen = []
    real = team_train.evaluate_team

    def evaluate(policy, cfg, k, seeds, command_filter=None):
        seen.append(command_filter)
        return real(policy, cfg, k, seeds[:1], command_filter=command_filter)

    monkeypatch.setattr(team_train, "evaluate_team", evaluate)
    trainer = TeamTrainer(cfg, TINY, TINY.learner_config(), None, None, spec)
    trainer._validate(np.ones(2, dtype=bool))
    (used,) = seen
    assert isinstance(used, TeamFilter) and used is not trainer.command_filter
    assert used.separation is not None and used.separation.config.horizon == 2.0
    assert used.shield is not None


def test_a_run_through_both_filters_records_them_and_evaluate_flies_it_through_them(
        tmp_path, capsys):
    from uavtrack.policy import load_policy

    config = tmp_path / "team.toml"
    config.write_text("[train]\nepisodes = 1\nseeds = [0]\n[team]\neval_every = 1\n"
                      "eval_episodes = 2\n[safety]\nmargin = 5.0\n")
    run = tmp_path / "run"
    code, out, _ = _main(["train", "--task", "multi", "--separation", "--shield", "--config",
                          str(config), "--out", str(run), "--no-progress"], capsys)
    assert code == 0 and "through separation and safety" in out
    recorded = json.loads((run / "config.json").read_text())
    assert recorded["separation"] == {"margin": 5.0, "horizon": 1.0, "turns": 9}
    assert recorded["safety"]["enabled"] is True and recorded["safety"]["margin"] == 5.0
    meta = load_policy(run).meta["config"]
    assert meta["separation"] == recorded["separation"] and meta["safety"] == recorded["safety"]
    code, _, err = _main(["evaluate", str(run), "--task", "multi", "--episodes", "1"], capsys)
    assert code == 0 and "trained through the separation filter" in err
    assert "trained through the safety filter" in err
    code, out, _ = _main(["evaluate", str(run), "--task", "multi", "--episodes", "1",
                          "--separation", "--shield", "--json"], capsys)
    assert code == 0 and "shield_interventions" in json.loads(out)["per_agent"]
    # what `train --resume` advises for a team run: train it again with --force
    code, _, err = _main(["train", "--resume", str(run)], capsys)
    assert code == 2 and "train it again with --force" in err
    code, _, err = _main(["train", "--task", "multi", "--config", str(config), "--out",
                          str(run), "--no-progress", "--force"], capsys)
    assert code == 0, err
    assert "separation" not in json.loads((run / "config.json").read_text())


def test_the_team_table_switches_separation_on(tmp_path, capsys):
    config = tmp_path / "team.toml"
    config.write_text("[train]\nepisodes = 1\nseeds = [0]\n[team]\neval_every = 1\n"
                      "eval_episodes = 1\nseparation = true\n")
    code, out, _ = _main(["train", "--task", "multi", "--config", str(config), "--out",
                          str(tmp_path / "run"), "--no-progress"], capsys)
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert code == 0 and "through separation ->" in out
    assert "separation" in recorded and "safety" not in recorded


@pytest.mark.parametrize("argv, toml, message", [
    (["train", "--task", "cv", "--separation"], None,
     "--separation keeps the UAVs of a team apart"),
    (["train", "--task", "multi", "--separation"], "[team]\nseparation = false\n",
     "--separation on the command line and [team] separation = false"),
    (["train", "--task", "multi", "--shield"], "[safety]\nenabled = false\n",
     "--shield on the command line and [safety] enabled = false"),
    (["train", "--task", "multi"], "[team]\nseparation = 1\n",
     "[team] separation must be true or false"),
    (["train", "--task", "multi", "--separation"], "[world]\nteam_neighbours = 0\n",
     "the separation filter needs teammates"),
])
def test_training_through_a_filter_where_it_makes_no_sense_is_a_one_line_error(
        argv, toml, message, capsys, tmp_path):
    if toml is not None:
        (tmp_path / "c.toml").write_text(toml)
        argv = [*argv, "--config", str(tmp_path / "c.toml")]
    code, _, err = _main([*argv, "--out", str(tmp_path / "X")], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "X").exists()
