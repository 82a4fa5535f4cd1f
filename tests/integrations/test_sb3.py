"""uavtrack.integrations.sb3: the batched world as an SB3 VecEnv, against SB3's DummyVecEnv."""

from __future__ import annotations

import importlib
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecEnv  # noqa: E402

from uavtrack.env.vector_env import UAVTrackingVectorEnv  # noqa: E402
from uavtrack.errors import ConfigError  # noqa: E402
from uavtrack.integrations.sb3 import UAVTrackingSB3VecEnv, make_vec_env  # noqa: E402

ENV_ID = "uavtrack/ManeuverObstacles-v0"
# Short episodes; a smaller detection range so that hard turns lose the target (terminations).
SHORT = {"max_steps": 30, "detection_range": 100.0}


def _assert_info_equal(ours: dict, ref: dict, where: str) -> None:
    ref = {k: v for k, v in ref.items() if k != "episode"}
    ours = {k: v for k, v in ours.items() if k != "episode"}
    assert ours.keys() == ref.keys(), where
    for key, value in ref.items():
        if isinstance(value, dict):
            assert ours[key] == value, f"{where} {key}"
        elif isinstance(value, np.ndarray):
            np.testing.assert_array_equal(ours[key], value, err_msg=f"{where} {key}")
        else:
            assert type(ours[key]) is type(value) and ours[key] == value, f"{where} {key}"


def test_equals_sb3_dummy_vec_env_of_single_envs_step_for_step():
    n, steps = 4, 300
    ours = make_vec_env(ENV_ID, n, seed=3, **SHORT)
    ref = sb3_make_vec_env(ENV_ID, n, seed=3, env_kwargs={**SHORT, "render_mode": None})
    assert isinstance(ref, DummyVecEnv) and isinstance(ours.unwrapped, UAVTrackingSB3VecEnv)
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    for i in range(n):
        _assert_info_equal(ours.unwrapped.reset_infos[i], ref.reset_infos[i], f"reset {i}")
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, size=(n, 2)).astype(np.float32)
        actions[n // 2 :] = (1.0, 1.0)  # full speed in a hard turn
        o, r, d, infos = ours.step(actions)
        ro, rr, rd, rinfos = ref.step(actions)
        np.testing.assert_array_equal(o, ro, err_msg=f"obs t={t}")
        assert o.dtype == ro.dtype and r.dtype == rr.dtype and d.dtype == rd.dtype
        np.testing.assert_array_equal(r, rr, err_msg=f"reward t={t}")
        np.testing.assert_array_equal(d, rd, err_msg=f"done t={t}")
        for i in range(n):
            where = f"t={t} world {i}"
            assert ("terminal_observation" in infos[i]) == bool(rd[i]), where
            if rd[i]:
                np.testing.assert_array_equal(infos[i].pop("terminal_observation"),
                                              rinfos[i].pop("terminal_observation"))
                assert infos[i]["episode"]["r"] == pytest.approx(rinfos[i]["episode"]["r"])
                assert infos[i]["episode"]["l"] == rinfos[i]["episode"]["l"], where
                ends["truncated" if rinfos[i]["TimeLimit.truncated"] else "terminated"] += 1
                _assert_info_equal(ours.unwrapped.reset_infos[i], ref.reset_infos[i], where)
            _assert_info_equal(infos[i], rinfos[i], where)
    assert ends["terminated"] > 0 and ends["truncated"] > 0, ends


def test_seed_is_used_by_the_next_reset_only():
    env = make_vec_env("cv", 3, seed=5)
    first = env.reset()
    assert env.seed(5) == [5, 6, 7]
    np.testing.assert_array_equal(env.reset(), first)
    assert not np.array_equal(env.reset(), first)  # no seed set: the streams go on
    single = gym.make("uavtrack/CV-v0")
    np.testing.assert_array_equal(first[2], single.reset(seed=7)[0])


def test_vec_env_api():
    env = make_vec_env("uavtrack/CV-v0", 3, seed=0, max_steps=12)
    adapter = env.unwrapped
    assert isinstance(env, VecEnv) and env.num_envs == 3
    assert env.get_attr("config")[0].max_steps == 12 and len(env.get_attr("config")) == 3
    rngs = env.get_attr("np_random", indices=[0, 2])
    assert rngs[0] is adapter.venv.np_random_list[0] and rngs[1] is adapter.venv.np_random_list[2]
    assert env.has_attr("world") and not env.has_attr("no_such_attribute")
    assert env.env_is_wrapped(Monitor) == [False, False, False]
    assert env.env_method("reset", seed=1)[0][0].shape == (3, env.observation_space.shape[0])
    with pytest.raises(ValueError, match="one object"):
        env.set_attr("render_mode", None, indices=[1])
    with pytest.raises(ValueError, match="one object"):
        env.env_method("reset", indices=0)
    env.set_attr("foo", 1)
    assert env.get_attr("foo", indices=1) == [1]
    # SB3's NaN checker over a few episodes (12 steps each).
    checked = VecCheckNan(env, raise_exception=True)
    checked.reset()
    for _ in range(30):
        checked.step(np.array([env.action_space.sample() for _ in range(3)]))
    with pytest.warns(UserWarning, match="rgb_array"):
        assert env.get_images() == [None, None, None]
    env.close()


def test_rgb_array_render_tiles_the_worlds():
    env = make_vec_env("cv", 2, seed=0, render_mode="rgb_array", max_steps=5)
    env.reset()
    env.step(np.zeros((2, 2), dtype=np.float32))
    images = env.get_images()
    assert len(images) == 2 and images[0].ndim == 3
    tiled = env.render()
    assert tiled is not None and tiled.shape[1] == images[0].shape[1]  # 2 worlds: 2 rows x 1
    assert tiled.shape[0] == 2 * images[0].shape[0]


def test_bad_arguments():
    with pytest.raises(ConfigError, match="env_id"):
        make_vec_env("CartPole-v1", 2)
    with pytest.raises(ConfigError, match="SameStep"):
        make_vec_env("cv", 2, autoreset_mode="NextStep")
    with pytest.raises(ConfigError, match="SameStep"):
        UAVTrackingSB3VecEnv(UAVTrackingVectorEnv(2, "cv"))


def test_ppo_learns_through_the_adapter():
    env = make_vec_env(ENV_ID, 4, seed=0, **SHORT)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})
    model.learn(256)
    assert model.num_timesteps == 256
    assert len(model.ep_info_buffer) > 0  # episodes of 30 steps ended and were reported
    # evaluate_policy finds the VecMonitor (no "not wrapped with a Monitor" warning) and counts
    # whole episodes.
    mean, _ = evaluate_policy(model, env, n_eval_episodes=4, warn=True)
    assert np.isfinite(mean)


def test_sac_learns_through_the_adapter():
    env = make_vec_env("cv", 2, seed=0, **SHORT)
    model = SAC("MlpPolicy", env, learning_starts=64, batch_size=32, buffer_size=1000, seed=0,
                device="cpu", policy_kwargs={"net_arch": [16, 16]})
    model.learn(200)
    assert model.num_timesteps == 200 and len(model.ep_info_buffer) > 0
    # Truncations are flagged as timeouts (bootstrapped), as SB3's replay buffer expects.
    assert model.replay_buffer.timeouts[: model.replay_buffer.pos].any()


def test_without_sb3_the_error_says_how_to_install_it(monkeypatch):
    for name in [m for m in sys.modules if m.startswith("stable_baselines3")]:
        monkeypatch.setitem(sys.modules, name, None)  # None in sys.modules blocks the import
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    monkeypatch.delitem(sys.modules, "uavtrack.integrations.sb3")
    with pytest.raises(ImportError, match="pip install stable-baselines3"):
        importlib.import_module("uavtrack.integrations.sb3")
