"""Shipped policies: made from a run with provenance, loaded as pretrained:NAME everywhere."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from uavtrack.agents.config import LearnerConfig
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.errors import UsageError
from uavtrack.policies import pretrained, shipping
from uavtrack.policies.load import load_policy
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.settings import TrainSettings
from uavtrack.train.trainer import train

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    settings = TrainSettings(episodes=2, seeds=(1, 2), eval_interval=1000, eval_episodes=2,
                             final_eval_episodes=3, progress=False)
    return train(tmp_path_factory.mktemp("pre") / "run", world_config("cv", max_steps=20),
                 LearnerConfig(batch_size=16, buffer_size=200, learning_starts=10), settings)


def test_ship_writes_the_actors_and_their_provenance(run, tmp_path):
    folder = shipping.ship("field", run.run_dir, into=tmp_path)
    state = ckpt.load_checkpoint(folder / "policy")
    assert set(state.tensors) == {n for n in run.learner.state_dict() if n.startswith("actor.")}
    for name, t in state.tensors.items():
        assert torch.equal(t, run.learner.state_dict()[name]), name
    assert state.meta["parts"] == ["actor"] and state.meta["num_agents"] == 2
    record = json.loads((folder / "provenance.json").read_text())
    assert record["name"] == "field" and record["command"].startswith("uavtrack curriculum")
    assert record["curriculum_file"] is None  # a run of `train`, not of a curriculum
    final = json.loads((run.run_dir / "final_eval.json").read_text())
    assert record["test"]["agents"] == final["agents"]
    obs = np.random.default_rng(0).uniform(-1, 1, (2, 7, 12)).astype(np.float32)
    np.testing.assert_array_equal(load_policy(folder / "policy")(obs),
                                  load_policy(run.run_dir)(obs))


def test_unknown_pretrained_name_is_a_one_line_error(capsys):
    with pytest.raises(UsageError, match="unknown pretrained policy 'nope'"):
        pretrained.folder("nope")
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "pretrained:nope"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2
    assert len(err) == 1 and "pretrained:final" in err[0]


@pytest.mark.parametrize("name", pretrained.NAMES)
def test_shipped_policies_load_and_fly(name, capsys):
    policy = load_policy(f"pretrained:{name}")
    assert policy.num_agents == 5 and policy.meta["parts"] == ["actor"]
    record = pretrained.provenance(name)
    assert record["commit"] and record["test"]["agents"] and record["date"]
    assert main(["evaluate", f"pretrained:{name}", "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["task_config"]["num_obstacles"] == 3
    assert result["task_config"]["randomize"] == {}  # training randomisation is not evaluated
