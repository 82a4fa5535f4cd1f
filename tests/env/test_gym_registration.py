"""The registered Gymnasium ids: gym.make's max_episode_steps reaches the world, and importing
and rendering keep the user's matplotlib backend."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from uavtrack import ENV_IDS, UAVTrackingEnv
from uavtrack.agents.guidance import PursuitGuidance

pytestmark = pytest.mark.usefixtures("cli_torch_state")


def _python(code: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env)


# ------------------------------------------------------------- gym.make(max_episode_steps)
def _fly(env: gym.Env, steps: int) -> tuple[list[np.ndarray], int, bool]:
    """Pursuit guidance for at most ``steps`` steps: (observations, steps flown, truncated)."""
    cfg = env.unwrapped.config
    policy = PursuitGuidance(cfg)
    obs, _ = env.reset(seed=3)
    seen = [obs]
    for t in range(1, steps + 1):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        seen.append(obs)
        if terminated or truncated:
            return seen, t, bool(truncated)
    return seen, steps, False


@pytest.mark.parametrize("task", ["cv", "maneuver"])
def test_gym_make_max_episode_steps_reaches_the_world(task):
    env_id = ENV_IDS[task]
    env = gym.make(env_id, max_episode_steps=450)
    assert env.unwrapped.config.max_steps == 450 and env.spec.max_episode_steps == 450
    seen, flown, truncated = _fly(env, 500)
    assert (flown, truncated) == (450, True)
    # The same world as a plain env with max_steps = 450 and as world 0 of make_vec.
    plain, _, _ = _fly(UAVTrackingEnv(task=task, max_steps=450), 500)
    np.testing.assert_array_equal(np.array(seen), np.array(plain))
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=450)
    assert vec.config.max_steps == 450
    obs, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(obs[0], seen[0])
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", max_episode_steps=450)
    assert [e.unwrapped.config.max_steps for e in sync.envs] == [450, 450]


def test_gym_make_keeps_400_without_max_episode_steps():
    assert gym.make("uavtrack/CV-v0").unwrapped.config.max_steps == 400
    assert gym.make("uavtrack/CV-v0", max_episode_steps=-1).unwrapped.config.max_steps == 400
    env = gym.make("uavtrack/CV-v0", max_episode_steps=30)
    assert env.unwrapped.config.max_steps == 30
    assert _fly(env, 100)[1:] == (30, True)
    # An explicit max_steps wins, as in the vector env.
    env = gym.make("uavtrack/CV-v0", max_episode_steps=30, max_steps=25)
    assert env.unwrapped.config.max_steps == 25


# ------------------------------------------------------------------ the matplotlib backend
@pytest.mark.parametrize("backend", [None, "svg"])
def test_import_and_rgb_render_keep_the_users_backend(backend):
    use = f"matplotlib.use({backend!r})\n" if backend else ""
    proc = _python(
        "import sys\nimport matplotlib\n" + use +
        "before = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "import gymnasium as gym\nimport uavtrack, uavtrack.plots, uavtrack.report\n"
        "env = gym.make('uavtrack/ManeuverObstacles-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\nframe = env.render()\n"
        "assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype.name == 'uint8'\n"
        "assert frame.std() > 0\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "after = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "assert after == before, (before, after)\n"
        "print(matplotlib.get_backend())\n")
    assert proc.returncode == 0, proc.stderr
    if backend:
        assert proc.stdout.strip() == backend
