"""Onboard deployment: the torch-free runtime, the ONNX export, parity of all three forms."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import safetensors.numpy
import torch
from safetensors.torch import load_file
from torch import nn

from uavtrack.agents.config import LearnerConfig
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.errors import CheckpointError, UavtrackError, UsageError
from uavtrack.onboard import NumpyActor
from uavtrack.policies.export import ONNX_OPSET, actor_sequential, export_actor
from uavtrack.policies.load import load_policy
from uavtrack.policy import NumpyActor as PolicyNumpyActor
from uavtrack.train.settings import TrainSettings
from uavtrack.train.trainer import train

WORLD = world_config("cv", max_steps=20)
LEARNER = LearnerConfig(hidden=(32, 16), batch_size=16, buffer_size=200, learning_starts=10)
OBS_DIM = WORLD.obs_dim

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    settings = TrainSettings(episodes=2, seeds=(3, 5), eval_interval=1000, eval_episodes=2,
                             final_eval_episodes=2, progress=False)
    return train(tmp_path_factory.mktemp("onboard") / "run", WORLD, LEARNER, settings)


@pytest.fixture(scope="module")
def policy(run):
    return load_policy(run.run_dir)


@pytest.fixture(scope="module")
def exported(policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    return (export_actor(policy, 1, out / "actor"),
            export_actor(policy, 1, out / "model", format="onnx"))


def _session(path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def test_numpy_actor_is_one_class_in_both_modules():
    assert NumpyActor is PolicyNumpyActor


# A finder that refuses torch as an uninstalled package would: ImportError on any import of it.
NO_TORCH = textwrap.dedent("""
    import sys

    class NoTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError(f"No module named {name!r} (blocked by the test)")
            return None

    sys.meta_path.insert(0, NoTorch())
""")

ONBOARD_WITHOUT_TORCH = NO_TORCH + textwrap.dedent("""
    import json
    import gymnasium as gym
    import numpy as np
    import uavtrack
    from uavtrack.onboard import NumpyActor

    actor = NumpyActor.load(sys.argv[1])
    env = gym.make("uavtrack/CV-v0", max_steps=20)
    obs, _ = env.reset(seed=7)
    observations, actions = [], []
    for _ in range(5):
        action = actor(obs)
        observations.append(obs.tolist())
        actions.append(action.tolist())
        obs, *_ = env.step(action)
    vec = uavtrack.UAVTrackingVectorEnv(3, task="cv")
    batch, _ = vec.reset(seed=1)
    vec.step(actor(batch))
    try:
        import uavtrack.policies.load  # noqa: F401
    except ImportError:
        blocked = True
    else:
        blocked = False
    leaked = sorted(m for m in sys.modules if m.split(".")[0] == "torch")
    print(json.dumps({"obs": observations, "actions": actions, "blocked": blocked,
                      "leaked": leaked}))
""")


def test_env_and_numpy_actor_run_without_torch(exported, policy):
    card, _ = exported
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run([sys.executable, "-c", ONBOARD_WITHOUT_TORCH, str(card)],
                            capture_output=True, text=True, env=env, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    # the blocker works (the torch side refuses to import) and nothing reached torch
    assert out["blocked"] and out["leaked"] == []
    obs = np.asarray(out["obs"], dtype=np.float32)
    expected = policy(np.stack([obs, obs]))[1]
    np.testing.assert_allclose(np.asarray(out["actions"]), expected, rtol=0, atol=1e-6)


def test_onnx_model_has_the_documented_interface(exported, policy):
    card_path = exported[1]
    card = json.loads(card_path.read_text())
    assert card["onnx"] == {"file": "model.onnx", "opset": ONNX_OPSET, "input": "obs",
                            "output": "action"}
    assert "weights" not in card and "layout" not in card
    model = onnx.load(card_path.with_name("model.onnx"))
    onnx.checker.check_model(model)
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [ONNX_OPSET]
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.name == "obs" and out.name == "action"
    in_dims = [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim]
    out_dims = [d.dim_param or d.dim_value for d in out.type.tensor_type.shape.dim]
    assert in_dims == ["batch", OBS_DIM] and out_dims == ["batch", 2]
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["uavtrack_card"]) == card
    # the ONNX card names no safetensors weights: NumpyActor says what to do instead
    with pytest.raises(CheckpointError, match="ONNX model 'model.onnx': run that with onnxr"):
        NumpyActor.load(card_path)


@pytest.mark.parametrize("agent", [0, 1])
def test_onnxruntime_torch_and_numpy_actor_agree(policy, agent, tmp_path):
    card = export_actor(policy, agent, tmp_path / "a")
    export_actor(policy, agent, tmp_path / "b", format="onnx")
    numpy_actor = NumpyActor.load(card)
    session = _session(tmp_path / "b.onnx")
    net = actor_sequential(policy, agent)
    rng = np.random.default_rng(agent)
    for batch in (1, 7, 256):
        obs = rng.uniform(-1.5, 1.5, (batch, OBS_DIM)).astype(np.float32)
        with torch.no_grad():
            reference = net(torch.from_numpy(obs)).numpy()
        actor_path = policy(np.stack([obs] * policy.num_agents))[agent]
        (onnx_action,) = session.run(["action"], {"obs": obs})
        np.testing.assert_allclose(actor_path, reference, rtol=0, atol=1e-6)
        for action in (onnx_action, numpy_actor(obs)):
            assert action.dtype == np.float32 and action.shape == (batch, 2)
            np.testing.assert_allclose(action, reference, rtol=0, atol=1e-5)
        singles = np.stack([numpy_actor(o) for o in obs])  # the preallocated batch-1 path
        np.testing.assert_allclose(singles, reference, rtol=0, atol=1e-5)


def test_safetensors_load_into_a_plain_sequential(exported, policy):
    card, _ = exported
    # as the guide shows it (docs/guide/onboard.md)
    net = nn.Sequential(nn.Linear(OBS_DIM, 32), nn.ReLU(), nn.Linear(32, 16), nn.ReLU(),
                        nn.Linear(16, 2), nn.Tanh())
    net.load_state_dict(load_file(card.with_name("actor.safetensors")))
    reference = actor_sequential(policy, 1)
    for a, b in zip(net.state_dict().values(), reference.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_numpy_actor_reads_cards_of_the_older_layout(policy, tmp_path):
    card_path = export_actor(policy, 0, tmp_path / "new")
    card = json.loads(card_path.read_text())
    weights = safetensors.numpy.load_file(tmp_path / "new.safetensors")
    old = {f"l{i}.{kind}": weights[f"{2 * i}.{kind}"] for i in range(3)
           for kind in ("weight", "bias")}
    (tmp_path / "old.safetensors").write_bytes(safetensors.numpy.save(old))
    del card["layout"]
    card["weights"] = "old.safetensors"
    (tmp_path / "old.json").write_text(json.dumps(card))
    obs = np.random.default_rng(1).uniform(-1, 1, (5, OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(NumpyActor.load(tmp_path / "old")(obs),
                                  NumpyActor.load(card_path)(obs))


def test_numpy_actor_shapes_out_and_no_aliasing(exported):
    actor = NumpyActor.load(exported[0])
    obs = np.random.default_rng(2).uniform(-1, 1, (4, 3, OBS_DIM)).astype(np.float32)
    assert actor(obs).shape == (4, 3, 2)
    np.testing.assert_allclose(actor(obs)[1, 2], actor(obs[1, 2]), rtol=0, atol=1e-6)
    first = actor(obs[0, 0])
    kept = first.copy()
    actor(obs[0, 1])
    np.testing.assert_array_equal(first, kept)  # a result is never a reused buffer
    out = np.empty(2, dtype=np.float32)
    assert actor(obs[0, 0], out=out) is out
    np.testing.assert_array_equal(out, kept)
    row, out_row = actor(obs[0, :1]), np.empty((1, 2), dtype=np.float32)
    assert row.shape == (1, 2) and actor(obs[0, :1], out=out_row) is out_row
    np.testing.assert_array_equal(row[0], kept)
    np.testing.assert_array_equal(out_row, row)
    out_batch = np.empty((3, 2), dtype=np.float32)
    assert actor(obs[0], out=out_batch) is out_batch
    np.testing.assert_array_equal(out_batch, actor(obs[0]))
    np.testing.assert_allclose(actor(obs[:, 0, :][0]), kept, rtol=0, atol=0)
    np.testing.assert_array_equal(actor(obs[0, 0].astype(np.float64).tolist()), kept)
    strided = np.asarray(obs[0, :, :], order="F")[0]  # not C-contiguous
    np.testing.assert_array_equal(actor(strided), kept)


def test_numpy_actor_buffers_give_the_bits_of_plain_numpy(exported):
    """The preallocated one-observation path computes exactly ``x @ w.T + b`` in float32."""
    actor = NumpyActor.load(exported[0])

    def plain(x):
        for i, (w, b) in enumerate(actor.layers):
            x = x @ w.T + b
            x = np.maximum(x, 0.0) if i < len(actor.layers) - 1 else np.tanh(x)
        return x

    obs = np.random.default_rng(3).uniform(-2, 2, (300, OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(np.stack([actor(o) for o in obs]),
                                  np.stack([plain(o) for o in obs]))
    np.testing.assert_array_equal(actor(obs), plain(obs))
    np.testing.assert_array_equal(actor(obs[:1]), plain(obs[0])[None])


def test_numpy_actor_errors_are_uavtrack_errors(exported, tmp_path):
    actor = NumpyActor.load(exported[0])
    with pytest.raises(UsageError, match=f"must end with obs_dim = {OBS_DIM}, got shape"):
        actor(np.zeros(OBS_DIM + 1, dtype=np.float32))
    card = json.loads(exported[0].read_text())
    (tmp_path / "gone.json").write_text(json.dumps(dict(card, weights="gone.safetensors")))
    with pytest.raises(CheckpointError, match="gone.safetensors .* is missing"):
        NumpyActor.load(tmp_path / "gone.json")
    (tmp_path / "bad.safetensors").write_bytes(b"not safetensors")
    (tmp_path / "bad.json").write_text(json.dumps(dict(card, weights="bad.safetensors")))
    with pytest.raises(CheckpointError, match="not readable safetensors"):
        NumpyActor.load(tmp_path / "bad.json")
    shutil.copy(exported[0].with_name("actor.safetensors"), tmp_path)
    (tmp_path / "sizes.json").write_text(json.dumps(dict(card, sizes=[OBS_DIM, 16, 32, 2])))
    with pytest.raises(CheckpointError, match="layer 0 has weight"):
        NumpyActor.load(tmp_path / "sizes.json")
    (tmp_path / "path.json").write_text(json.dumps(dict(card, weights="../actor.safetensors")))
    with pytest.raises(CheckpointError, match="weights must be a file name beside the card"):
        NumpyActor.load(tmp_path / "path.json")
    (tmp_path / "layout.json").write_text(json.dumps(dict(card, layout="keras")))
    with pytest.raises(UavtrackError, match="unknown weight layout 'keras'"):
        NumpyActor.load(tmp_path / "layout.json")


def test_cli_export_onnx_and_its_format_choice(run, tmp_path, capsys):
    assert main(["export", str(run.run_dir), "--format", "onnx", "--out", str(tmp_path / "m")]) == 0
    out = capsys.readouterr().out
    assert "onnxruntime.InferenceSession" in out and (tmp_path / "m.onnx").is_file()
    assert not (tmp_path / "m.safetensors").exists()
    obs = np.zeros((3, OBS_DIM), dtype=np.float32)
    (action,) = _session(tmp_path / "m.onnx").run(None, {"obs": obs})
    assert action.shape == (3, 2)
    with pytest.raises(SystemExit) as e:
        main(["export", str(run.run_dir), "--format", "tflite"])
    assert e.value.code == 2
    assert "invalid choice: 'tflite'" in capsys.readouterr().err
    with pytest.raises(UsageError, match="format must be one of"):
        export_actor(load_policy(run.run_dir), 0, tmp_path / "x", format="tflite")


def test_inference_latency_benchmark_runs(capsys):
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "inference_latency.py"
    spec = importlib.util.spec_from_file_location("inference_latency", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--calls", "300", "--warmup", "30", "--rounds", "3"]) in (0, 1)
    out = capsys.readouterr().out
    for row in ("| NumpyActor |", "| onnxruntime |", "| torch nn.Sequential (baseline) |",
                "| NumpyActor + SafetyFilter |"):
        assert row in out
    assert out.count("PASS: ") + out.count("FAIL: ") == 3


@pytest.fixture(scope="module")
def ppo_policy(tmp_path_factory):
    """A short PPO run's policy: trained observation statistics, some nearly constant (the cv
    task's range readings)."""
    learner = LearnerConfig(algo="ppo", hidden=(32, 16), n_worlds=4, n_steps=8, n_epochs=2,
                            minibatch_size=16)
    settings = TrainSettings(episodes=12, seeds=(0, 1), eval_interval=1000, eval_episodes=2,
                             final_eval_episodes=2, progress=False)
    out = tmp_path_factory.mktemp("ppo") / "run"
    return load_policy(train(out, world_config("cv", max_steps=10), learner, settings).run_dir)


def _raw_observations() -> np.ndarray:
    """Observations of the world as it gives them, and wide random ones (some clipped)."""
    import uavtrack

    env = uavtrack.UAVTrackingVectorEnv(20, task="cv", max_steps=10)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    seen = [obs]
    for _ in range(9):
        obs, *_ = env.step(rng.uniform(-1, 1, (20, 2)))
        seen.append(obs)
    return np.concatenate([*seen, rng.normal(scale=3.0, size=(50, OBS_DIM))]).astype(np.float32)


@pytest.mark.parametrize("which", ["ppo", "mn-ddpg"])
def test_exports_act_on_the_raw_observation_alike(which, policy, ppo_policy, tmp_path):
    """safetensors in a plain nn.Sequential, onnxruntime and NumpyActor: the same action on the
    raw observation, within 1e-5 of each other and of the loaded policy."""
    loaded = ppo_policy if which == "ppo" else policy
    assert (loaded.obs_norm is not None) == (which == "ppo")
    card_path = export_actor(loaded, 1, tmp_path / "a")
    export_actor(loaded, 1, tmp_path / "b", format="onnx")
    card = json.loads(card_path.read_text())
    hidden = [nn.Linear(OBS_DIM, 32), nn.ReLU(), nn.Linear(32, 16), nn.ReLU(), nn.Linear(16, 2),
              nn.Tanh()]
    if which == "ppo":  # as the guide shows it: the normalisation as the first two modules
        assert card["layout"] == "torch.nn.Sequential+Hardtanh"
        assert card["sizes"] == [OBS_DIM, OBS_DIM, 32, 16, 2] and card["layers"] == 4
        net = nn.Sequential(nn.Linear(OBS_DIM, OBS_DIM), nn.Hardtanh(-10, 10), *hidden)
    else:
        assert card["layout"] == "torch.nn.Sequential" and card["sizes"] == [OBS_DIM, 32, 16, 2]
        net = nn.Sequential(*hidden)
    net.load_state_dict(load_file(tmp_path / "a.safetensors"))
    net.eval()
    for a, b in zip(net.state_dict().values(), actor_sequential(loaded, 1).state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)
    obs = _raw_observations()
    expected = loaded(np.stack([obs] * loaded.num_agents))[1]
    np.testing.assert_array_equal(loaded.predict(obs, agent=1)[0], expected)  # its own path
    with torch.no_grad():
        sequential = net(torch.from_numpy(obs)).numpy()
    (onnx_action,) = _session(tmp_path / "b.onnx").run(["action"], {"obs": obs})
    numpy_actor = NumpyActor.load(card_path)
    assert numpy_actor.obs_norm is None  # the weights hold it: nothing applied twice
    singles = np.stack([numpy_actor(o) for o in obs])
    for action in (sequential, onnx_action, numpy_actor(obs), singles):
        np.testing.assert_allclose(action, expected, rtol=0, atol=1e-5)
    if which == "ppo":  # the normalisation matters for these actions: it is really in there
        with torch.no_grad():
            bare = nn.Sequential(*list(net)[2:])(torch.from_numpy(obs)).numpy()
        assert np.abs(bare - expected).max() > 1e-3
        w, b = (t.detach().numpy() for t in (net[0].weight, net[0].bias))
        assert np.abs(obs @ w.T + b).max() > 10  # some are clipped


def test_a_card_written_before_the_normalisation_moved_in_acts_as_it_did():
    """A PPO export of the earlier layout (actor weights, normalisation in the card), written
    by the code before this layout existed: the same actions, bit for bit."""
    data = Path(__file__).parents[1] / "data"
    actor = NumpyActor.load(data / "ppo_actor_before_in_network.json")
    recorded = json.loads((data / "ppo_actor_before_in_network.actions.json").read_text())
    assert actor.obs_norm is not None and actor.input_clip is None
    obs = np.asarray(recorded["obs"], dtype=np.float32)
    np.testing.assert_array_equal(actor(obs), np.asarray(recorded["actions"], np.float32))
    np.testing.assert_array_equal(np.stack([actor(o) for o in obs]),
                                  np.asarray(recorded["actions_one"], np.float32))


def test_a_normalised_card_needs_its_clip(ppo_policy, tmp_path):
    card = json.loads(export_actor(ppo_policy, 0, tmp_path / "a").read_text())
    del card["observation_normalization"]["clip"]
    (tmp_path / "a.json").write_text(json.dumps(card))
    with pytest.raises(CheckpointError, match="needs observation_normalization's 'clip'"):
        NumpyActor.load(tmp_path / "a.json")
