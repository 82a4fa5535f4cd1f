"""The torch-free install: the CLI's demo, evaluate and animate with torch blocked, and the
shipped policies in NumPy (uavtrack.onboard.NumpyPolicy) against the torch loader.

Tolerances. Actions: NumPy's float32 products against torch's, within 1e-5 on every agent
(measured: at most 8e-6). Evaluation numbers: pursuit guidance computes in NumPy on both paths,
so they are equal bit for bit; a learned policy's torch-free numbers are those of NumpyPolicy
bit for bit, and equal the torch path's in every discrete outcome (success, collision, loss of
the target, length) on the test seeds; the closed loop amplifies the 1e-6 action differences
into trajectories that differ slightly (every episode's return), so the per-agent means of
return and distance agree within 1% (relative) and the tracking ratio within 0.01, not to
float precision.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from uavtrack import evaluation
from uavtrack.cli import main
from uavtrack.errors import CheckpointError, UsageError
from uavtrack.onboard import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, NumpyActor, NumpyPolicy
from uavtrack.policies.load import load_policy
from uavtrack.policies.pretrained import NAMES
from uavtrack.policies.saved import policy_world
from uavtrack.train import checkpoint as ckpt

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SRC = Path(__file__).resolve().parents[1] / "src"

# torch as an uninstalled package: ModuleNotFoundError (name "torch") on any import of it.
NO_TORCH = textwrap.dedent("""
    import sys

    class NoTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, NoTorch())
    from uavtrack.cli import main

    code = main(sys.argv[1:])
    leaked = sorted(m for m in sys.modules if m.split(".")[0] == "torch")
    print("LEAKED", json.dumps(leaked), file=sys.stderr)
    sys.exit(code)
""")


def _without_torch(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", "import json\n" + NO_TORCH, *argv],
                          capture_output=True, text=True, env=env, timeout=300, check=False,
                          cwd=cwd)


def _json(done: subprocess.CompletedProcess[str]) -> dict:
    assert done.returncode == 0, done.stderr
    assert 'LEAKED []' in done.stderr  # nothing reached torch
    return json.loads(done.stdout)


def _cli_json(capsys, *argv: str) -> dict:
    capsys.readouterr()
    assert main([*argv, "--json", "--no-progress"]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_numpy_reader_knows_the_checkpoint_format_of_the_torch_one():
    assert (CHECKPOINT_FORMAT, CHECKPOINT_VERSION) == (ckpt.FORMAT, ckpt.FORMAT_VERSION)


def _observations(policy) -> np.ndarray:
    """(5, 400, obs_dim): what the obstacle world shows the policy (its observation mode) on 10
    steps in each of 200 worlds, each agent flying 40 of them, every third command random."""
    import uavtrack

    env = uavtrack.UAVTrackingVectorEnv(200, task="obstacles",
                                        observation=policy.meta["observation"])
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(4)
    seen = []
    for step in range(10):
        seen.append(obs.reshape(5, 40, -1))
        action = policy(obs.reshape(5, 40, -1)).reshape(200, 2)
        if step % 3 == 2:
            action = rng.uniform(-1, 1, (200, 2))
        obs, *_ = env.step(action)
    return np.concatenate(seen, axis=1).astype(np.float32)


@pytest.mark.parametrize("name", NAMES)
def test_numpy_policy_acts_as_load_policy_on_every_agent_of_a_shipped_policy(name):
    torch_policy, numpy_policy = load_policy(f"pretrained:{name}"), NumpyPolicy.load(
        f"pretrained:{name}")
    assert numpy_policy.num_agents == torch_policy.num_agents == 5
    assert numpy_policy.meta == torch_policy.meta and numpy_policy.path == torch_policy.path
    obs = _observations(torch_policy)
    expected = torch_policy(obs)
    got = numpy_policy(obs)
    assert got.dtype == np.float32 and got.shape == expected.shape == (5, 400, 2)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    for k in range(5):
        actor = NumpyActor.load(f"pretrained:{name}", agent=k)
        np.testing.assert_allclose(actor(obs[k]), expected[k], rtol=0, atol=1e-5)
        action, state = numpy_policy.predict(obs[k, 0], agent=k)
        assert state is None and action.shape == (2,)
        np.testing.assert_allclose(action, torch_policy.predict(obs[k, 0], agent=k)[0],
                                   rtol=0, atol=1e-5)


def test_numpy_policy_applies_a_ppo_policys_observation_statistics(tmp_path):
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import world_config
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.trainer import train

    learner = LearnerConfig(algo="ppo", hidden=(32, 16), n_worlds=4, n_steps=8, n_epochs=2,
                            minibatch_size=16)
    settings = TrainSettings(episodes=12, seeds=(0, 1), eval_interval=1000, eval_episodes=2,
                             final_eval_episodes=2, progress=False)
    run = train(tmp_path / "run", world_config("cv", max_steps=10), learner, settings).run_dir
    torch_policy, numpy_policy = load_policy(run), NumpyPolicy.load(run)
    assert numpy_policy.obs_norm is not None and torch_policy.obs_norm is not None
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=3.0, size=(2, 300, 12)).astype(np.float32)
    np.testing.assert_allclose(numpy_policy(obs), torch_policy(obs), rtol=0, atol=1e-5)
    np.testing.assert_allclose(NumpyActor.load(run / "policy.json", agent=1)(obs[1]),
                               torch_policy(obs)[1], rtol=0, atol=1e-5)


def test_numpy_reader_refuses_a_damaged_checkpoint_as_the_torch_one_does(tmp_path):
    source = Path(load_policy("pretrained:final").path)
    for part in ("policy.json", "policy.safetensors"):
        (tmp_path / part).write_bytes((source.parent / part).read_bytes())
    weights = tmp_path / "policy.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[:-10])
    for load in (ckpt.load_checkpoint, NumpyPolicy.load):
        with pytest.raises(CheckpointError, match="truncated"):
            load(tmp_path / "policy")
    weights.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))
    for load in (ckpt.load_checkpoint, NumpyPolicy.load):
        with pytest.raises(CheckpointError, match="checksum"):
            load(tmp_path / "policy")
    manifest = json.loads((tmp_path / "policy.json").read_text())
    (tmp_path / "policy.json").write_text(json.dumps({**manifest, "format_version": 99}))
    for load in (ckpt.load_checkpoint, NumpyPolicy.load):
        with pytest.raises(CheckpointError, match="newer than supported"):
            load(tmp_path / "policy")
    with pytest.raises(UsageError, match="agent must be an integer in 0..4"):
        NumpyActor.load("pretrained:final", agent=5)


def test_evaluate_pursuit_without_torch_gives_the_torch_installs_numbers(capsys):
    argv = ("evaluate", "pursuit", "--task", "maneuver", "--episodes", "6")
    blocked = _json(_without_torch(*argv, "--json"))
    assert blocked == _cli_json(capsys, *argv)  # NumPy on both paths: bit for bit


def test_evaluate_a_shipped_policy_without_torch(capsys):
    argv = ("evaluate", "pretrained:field", "--episodes", "8")
    blocked = _json(_without_torch(*argv, "--json"))
    with_torch = _cli_json(capsys, *argv)
    assert blocked["task_config"] == with_torch["task_config"]
    assert blocked["agents"] == with_torch["agents"] == ["mn-ddpg"] * 5
    # bit for bit what NumpyPolicy flies (the torch-free path is that policy) ...
    policy = NumpyPolicy.load("pretrained:field")
    ours = evaluation.evaluate(policy, policy_world(policy), 5,
                               evaluation.test_seeds(8)).agent_means()
    for metric, values in blocked["per_agent"].items():
        assert values == ours[metric].tolist(), metric
    # ... and the torch path's discrete outcomes exactly, its continuous ones closely (the
    # module docstring)
    b, t = ({m: np.asarray(v) for m, v in r["per_agent"].items()} for r in (blocked, with_torch))
    for metric in ("success", "collided", "lost", "length"):
        np.testing.assert_array_equal(b[metric], t[metric], err_msg=metric)
    for metric in ("return", "mean_distance"):
        np.testing.assert_allclose(b[metric], t[metric], rtol=0.01, err_msg=metric)
    np.testing.assert_allclose(b["tracking_ratio"], t["tracking_ratio"], rtol=0, atol=0.01)


def test_an_exported_card_flies_its_policys_world_without_torch(tmp_path, capsys):
    card = tmp_path / "actor"
    assert main(["export", "pretrained:field", "--agent", "2", "--out", str(card)]) == 0
    blocked = _json(_without_torch("evaluate", f"{card}.json", "--episodes", "4", "--json"))
    with_torch = _cli_json(capsys, "evaluate", f"{card}.json", "--episodes", "4")
    assert blocked == {**with_torch, "policy": blocked["policy"]}  # NumpyActor on both paths
    shipped = _cli_json(capsys, "evaluate", "pretrained:field", "--episodes", "4")
    assert blocked["task_config"] == shipped["task_config"]  # the card's task and world
    for metric in ("success", "collided", "lost"):
        assert blocked["per_agent"][metric] == [shipped["per_agent"][metric][2]], metric


def test_demo_and_animate_run_without_torch(tmp_path):
    done = _without_torch("demo", "--out", str(tmp_path / "demo"), "--episodes", "2")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "demo" / "trajectory.png").is_file()
    pytest.importorskip("imageio")
    gif = tmp_path / "field.gif"
    done = _without_torch("animate", "pretrained:field", "--agent", "3", "--every", "40",
                          "--out", str(gif))
    assert done.returncode == 0, done.stderr
    assert gif.read_bytes()[:6] == b"GIF89a" and "LEAKED []" in done.stderr


@pytest.mark.parametrize("argv", [("train", "--episodes", "1"),
                                  ("export", "pretrained:final"),
                                  ("curriculum", "--preset", "quick")])
def test_commands_that_need_torch_say_what_to_install(argv, tmp_path):
    done = _without_torch(*argv, "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.splitlines()[0] == (
        f"uavtrack {argv[0]}: error: this command needs PyTorch, which is not installed: pip "
        "install torch (without it, demo, evaluate and animate run)")
    assert "Traceback" not in done.stderr
