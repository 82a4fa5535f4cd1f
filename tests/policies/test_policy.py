"""Saved policies: loading a run, exporting one actor, NumPy-only onboard inference."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import safetensors.numpy
import torch
from torch import nn

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import world_config
from uavtrack.onboard import NumpyActor
from uavtrack.policies.export import export_actor
from uavtrack.policies.load import load_policy
from uavtrack.policies.saved import resolve_policy_path
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.settings import TrainSettings
from uavtrack.train.trainer import train

WORLD = world_config("maneuver", max_steps=20, sensor_range=60.0)
LEARNER = LearnerConfig(hidden=(32, 16), batch_size=16, buffer_size=200, learning_starts=10)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    settings = TrainSettings(episodes=2, seeds=(4, 8), eval_interval=1000, eval_episodes=2,
                             final_eval_episodes=2, progress=False)
    return train(tmp_path_factory.mktemp("policy") / "run", WORLD, LEARNER, settings)


@pytest.fixture(scope="module")
def obs():
    return np.random.default_rng(0).uniform(-1, 1, (2, 50, WORLD.obs_dim)).astype(np.float32)


def test_load_policy_is_the_learners_final_policy(run, obs):
    policy = load_policy(run.run_dir)
    assert policy.num_agents == 2 and policy.path == run.run_dir / "policy.json"
    np.testing.assert_allclose(policy(obs), run.learner.policy_numpy(obs), rtol=0, atol=1e-6)
    # the manifest path names the same policy; a mismatching expectation is refused
    np.testing.assert_array_equal(load_policy(run.run_dir / "policy.json")(obs), policy(obs))
    with pytest.raises(ckpt.CheckpointError, match="observation 'paper' but the environment"):
        load_policy(run.run_dir, expect={"observation": "relative"})
    with pytest.raises(ckpt.CheckpointError, match="without policy.json"):
        resolve_policy_path(run.run_dir / "checkpoints")


@pytest.mark.parametrize("agent", [0, 1])
def test_export_and_numpy_actor_reproduce_the_torch_actor(run, obs, agent, tmp_path):
    card_path = export_actor(load_policy(run.run_dir), agent, tmp_path / "actor")
    assert card_path == tmp_path / "actor.json" and (tmp_path / "actor.safetensors").is_file()
    actor = NumpyActor.load(card_path)
    expected = run.learner.policy_numpy(obs)[agent]
    np.testing.assert_allclose(actor(obs[agent]), expected, rtol=0, atol=1e-6)
    np.testing.assert_allclose(NumpyActor.load(tmp_path / "actor")(obs[agent][0]), expected[0],
                               rtol=0, atol=1e-6)

    # The weights are the state dict of a plain nn.Sequential: torch.nn loads them as they are.
    weights = safetensors.numpy.load_file(tmp_path / "actor.safetensors")
    assert sorted(weights) == ["0.bias", "0.weight", "2.bias", "2.weight", "4.bias", "4.weight"]
    net = nn.Sequential(nn.Linear(12, 32), nn.ReLU(), nn.Linear(32, 16), nn.ReLU(),
                        nn.Linear(16, 2), nn.Tanh())
    net.load_state_dict({name: torch.from_numpy(w) for name, w in weights.items()})
    with torch.no_grad():
        np.testing.assert_allclose(net(torch.from_numpy(obs[agent])).numpy(), expected,
                                   rtol=0, atol=1e-6)


def test_exported_card_holds_sizes_and_scaling(run, tmp_path):
    card = json.loads(export_actor(load_policy(run.run_dir), 1, tmp_path / "a").read_text())
    assert card["format"] == "uavtrack-actor"
    assert card["sizes"] == [12, 32, 16, 2] and card["layers"] == 3
    assert (card["activation"], card["output"]) == ("relu", "tanh")
    assert card["observation"] == "paper"
    scaling = card["observation_scaling"]
    assert scaling["sensor_range"] == 60.0  # the run's world, not the defaults
    assert scaling["position_scale"] == WORLD.position_scale
    assert (scaling["v_min"], scaling["v_max"]) == (WORLD.v_min, WORLD.v_max)
    assert scaling["detection_range"] == WORLD.detection_range
    assert scaling["sensor_angles_deg"] == list(WORLD.sensor_angles_deg)
    assert card["action_scaling"] == {"a_max": WORLD.a_max, "omega_max": WORLD.omega_max}
    assert card["source"]["agent"] == 1 and card["source"]["seed"] == 8
    assert card["weights"] == "a.safetensors"


def test_a_policy_that_observes_its_commands_says_so_and_flies_with_them(run, tmp_path, capsys):
    from uavtrack.cli import main

    world = dataclasses.replace(WORLD, observed_commands=2)
    settings = TrainSettings(episodes=1, seeds=(3,), eval_interval=1000, eval_episodes=1,
                             final_eval_episodes=1, progress=False)
    trained = train(tmp_path / "cmd", world, LEARNER, settings)
    card = json.loads(export_actor(load_policy(trained.run_dir), 0, tmp_path / "a").read_text())
    assert card["sizes"][0] == 12 + 4 and card["observed_commands"] == 2
    plain = json.loads(export_actor(load_policy(run.run_dir), 0, tmp_path / "b").read_text())
    assert "observed_commands" not in plain
    # evaluate rebuilds the run's world, commands included
    assert main(["evaluate", str(trained.run_dir), "--task", "maneuver", "--episodes", "2",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["task_config"]["observed_commands"] == 2


def test_export_rejects_a_missing_agent_and_numpy_actor_a_foreign_card(run, tmp_path):
    with pytest.raises(ValueError, match=r"agent must be in 0\.\.1, got 2"):
        export_actor(load_policy(run.run_dir), 2, tmp_path / "a")
    (tmp_path / "b.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ValueError, match="not an exported uavtrack actor"):
        NumpyActor.load(tmp_path / "b.json")
