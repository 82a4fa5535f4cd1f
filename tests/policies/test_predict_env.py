"""``LoadedPolicy.predict`` (SB3-style) and ``LoadedPolicy.make_env`` (the env a policy is for)."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from uavtrack.cli import main
from uavtrack.config import conditions
from uavtrack.env import UAVTrackingVectorEnv
from uavtrack.errors import UsageError
from uavtrack.evaluation import METRICS, TEST_SEED_OFFSET
from uavtrack.policies.load import LoadedPolicy, load_policy

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def field() -> LoadedPolicy:
    return load_policy("pretrained:field")


def test_predict_one_observation_or_a_batch_is_that_agents_action(field):
    obs = np.random.default_rng(3).uniform(-1, 1, (40, 17)).astype(np.float32)
    every = field(np.stack([obs] * field.num_agents))  # (K, 40, 2)
    for agent in (0, 3):
        action, state = field.predict(obs, agent=agent)
        assert state is None and action.shape == (40, 2) and action.dtype == np.float32
        np.testing.assert_array_equal(action, every[agent])  # the same batch: bit for bit
        one, _ = field.predict(obs[5], agent=agent)
        assert one.shape == (2,)
        # another batch size rounds differently in torch (float32 rounding only)
        np.testing.assert_allclose(one, every[agent, 5], rtol=0, atol=1e-5)
    assert not np.array_equal(every[0], every[3])  # the agents are distinct actors
    np.testing.assert_array_equal(field.predict(obs)[0], every[0])  # agent 0 by default
    np.testing.assert_array_equal(field.predict(obs.tolist(), True, 3)[0], every[3])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"obs": np.zeros(12)}, r"obs must have shape \(17,\) or \(n, 17\), got shape \(12,\)"),
    ({"obs": np.zeros((2, 3, 17))}, r"got shape \(2, 3, 17\)"),
    ({"agent": 5}, r"agent must be an integer in 0\.\.4, got 5"),
    ({"agent": -1}, "got -1"),
    ({"agent": 1.0}, "got 1.0"),
    ({"agent": True}, "got True"),
    ({"deterministic": False}, "deterministic must be True, got False"),
])
def test_predict_refuses_bad_input_in_one_line(field, kwargs, message):
    kwargs = {"obs": np.zeros(17), **kwargs}
    with pytest.raises(UsageError, match=message) as info:
        field.predict(**kwargs)
    assert isinstance(info.value, ValueError) and "\n" not in str(info.value)


def test_make_env_builds_the_world_the_policy_was_trained_for(field):
    # The registered id gives the paper's 12 values; the policy needs its estimated-imu 17.
    assert gym.make("uavtrack/ManeuverObstaclesField-v0").observation_space.shape == (12,)
    env = field.make_env()
    assert env.spec is not None and env.spec.id == "uavtrack/ManeuverObstacles-v0"
    assert env.observation_space.shape == (17,)
    assert env.unwrapped.config.observation == "estimated-imu"
    assert env.unwrapped.config.miss_burst == 5.0  # a [world] field of its training run
    obs, _ = env.reset(seed=7)
    action, _ = field.predict(obs)
    assert env.action_space.contains(action)
    env.step(action)

    vec = field.make_env(num_envs=3, **conditions("field"))
    assert isinstance(vec, UAVTrackingVectorEnv) and vec.observation_space.shape == (3, 17)
    assert vec.config.wind_speed == conditions("field")["wind_speed"] > 0
    assert field.make_env(task="maneuver").unwrapped.config.num_obstacles == 0
    with pytest.raises(UsageError, match="has obs_dim 17 but task 'obstacles' with this config "
                                         "has 12"):
        field.make_env(observation="paper")


def _fly(policy: LoadedPolicy, agent: int, episodes: int) -> dict[str, np.ndarray]:
    """``episodes`` test episodes through make_env + predict: one vector env of that many
    worlds reset with the first test seed (the documented convention), each world's first
    episode counted as docs/model.md §5 defines the metrics."""
    env = policy.make_env(num_envs=episodes)
    cfg = env.config
    obs, _ = env.reset(seed=TEST_SEED_OFFSET)
    alive = np.ones(episodes, dtype=bool)
    sums = {k: np.zeros(episodes) for k in ("return", "length", "tracked", "distance", "accel")}
    flags = {k: np.zeros(episodes, dtype=bool) for k in ("collided", "lost", "truncated")}
    while alive.any():
        action, _ = policy.predict(obs, agent=agent)
        obs, reward, terminated, truncated, info = env.step(action)
        sums["return"] += np.where(alive, reward, 0.0)
        sums["length"] += alive
        sums["tracked"] += alive & (info["distance"] <= cfg.eligible_distance)
        sums["distance"] += np.where(alive, info["distance"], 0.0)
        accel = np.abs(np.clip(action[:, 0].astype(np.float64), -1.0, 1.0)) * cfg.a_max
        sums["accel"] += np.where(alive, accel, 0.0)
        for key, value in (("collided", info["collided"]), ("lost", info["lost"]),
                           ("truncated", truncated)):
            flags[key] |= alive & value
        alive &= ~(terminated | truncated)
    steps = np.maximum(sums["length"], 1.0)
    return {"return": sums["return"], "success": (flags["truncated"] & ~flags["collided"]
                                                  & ~flags["lost"]).astype(float),
            "tracking_ratio": sums["tracked"] / steps, "mean_distance": sums["distance"] / steps,
            "collided": flags["collided"].astype(float), "lost": flags["lost"].astype(float),
            "mean_abs_accel": sums["accel"] / steps, "length": sums["length"]}


@pytest.mark.parametrize(("name", "agent"), [("final", 1), ("field", 0), ("flight", 4)])
def test_make_env_and_predict_reproduce_uavtrack_evaluate(name, agent, capsys):
    assert main(["evaluate", f"pretrained:{name}", "--episodes", "200", "--json"]) == 0
    expected = json.loads(capsys.readouterr().out)["per_agent"]
    flown = _fly(load_policy(f"pretrained:{name}"), agent, 200)
    assert set(flown) == set(METRICS)
    for metric in METRICS:
        assert flown[metric].mean() == expected[metric][agent], metric


def test_import_uavtrack_does_not_import_torch():
    code = "import sys, uavtrack; print(sorted(m for m in sys.modules if m.startswith('torch')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == "[]"
