"""uavtrack evaluate / animate on other tools' model files: a Stable-Baselines3 .zip (trained
a few hundred steps on the project's SB3 VecEnv) and an ONNX file (an exported actor's)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from uavtrack import evaluation
from uavtrack.cli import main
from uavtrack.config import world_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def sb3_zip(tmp_path_factory):
    sb3 = pytest.importorskip("stable_baselines3")
    from uavtrack.integrations.sb3 import make_vec_env

    env = make_vec_env("uavtrack/CV-v0", n_envs=4, seed=0, max_steps=50)
    model = sb3.PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0,
                    device="cpu")
    model.learn(256)
    path = tmp_path_factory.mktemp("sb3") / "ppo-cv.zip"
    model.save(path)
    return path, model


def _json(capsys, *argv: str) -> dict:
    capsys.readouterr()
    assert main([*argv, "--json", "--no-progress"]) == 0
    return json.loads(capsys.readouterr().out)


def _error(capsys, *argv: str) -> str:
    capsys.readouterr()
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err.strip()


def test_evaluate_flies_an_sb3_model_as_its_predict_does(sb3_zip, capsys):
    path, model = sb3_zip
    out = _json(capsys, "evaluate", str(path), "--task", "cv", "--episodes", "3")
    assert out["agents"] == ["sb3-ppo"] and world_config(**out["task_config"]) == world_config("cv")

    def predict(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs.reshape(-1, obs.shape[-1]), deterministic=True)[0][None]

    expected = evaluation.evaluate(predict, world_config("cv"), 1, evaluation.test_seeds(3))
    for metric, values in expected.agent_means().items():
        assert out["per_agent"][metric] == values.tolist(), metric


def test_an_sb3_model_animates(sb3_zip, tmp_path, capsys):
    pytest.importorskip("imageio")
    gif = tmp_path / "sb3.gif"
    assert main(["animate", str(sb3_zip[0]), "--task", "cv", "--every", "50",
                 "--out", str(gif)]) == 0
    assert gif.read_bytes()[:6] == b"GIF89a"


def test_sb3_errors_are_one_line(sb3_zip, tmp_path, capsys, monkeypatch):
    path, _ = sb3_zip
    assert "cannot tell its task; pass --task" in _error(capsys, "evaluate", str(path))
    toml = tmp_path / "imu.toml"
    toml.write_text('[world]\nobservation = "estimated-imu"\n')
    err = _error(capsys, "evaluate", str(path), "--task", "cv", "--config", str(toml))
    assert "has obs_dim 12" in err and "has 17" in err  # both sizes named
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    assert "is not a Stable-Baselines3 model" in _error(capsys, "evaluate", str(junk),
                                                        "--task", "cv")
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # the sb3 extra missing
    err = _error(capsys, "animate", str(path), "--task", "cv", "--out", str(tmp_path / "a.gif"))
    assert "needs stable-baselines3: pip install 'uavtrack[sb3]'" in err


@pytest.fixture(scope="module")
def onnx_card(tmp_path_factory):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    out = tmp_path_factory.mktemp("onnx") / "field"
    assert main(["export", "pretrained:field", "--agent", "1", "--format", "onnx",
                 "--out", str(out)]) == 0
    return out


def test_evaluate_flies_an_onnx_file_in_its_policys_world(onnx_card, capsys):
    import onnxruntime as ort

    model = onnx_card.with_name("field.onnx")
    out = _json(capsys, "evaluate", str(model), "--episodes", "3")
    shipped = _json(capsys, "evaluate", "pretrained:field", "--episodes", "3")
    assert out["task_config"] == shipped["task_config"]  # from the card in its metadata
    via_card = _json(capsys, "evaluate", f"{onnx_card}.json", "--episodes", "3")
    assert via_card["per_agent"] == out["per_agent"]  # the card names the same model
    session = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])

    def run(obs: np.ndarray) -> np.ndarray:
        x = obs.reshape(-1, obs.shape[-1]).astype(np.float32)
        return session.run(["action"], {"obs": x})[0][None]

    cfg = world_config(**shipped["task_config"])
    expected = evaluation.evaluate(run, cfg, 1, evaluation.test_seeds(3)).agent_means()
    for metric, values in expected.items():
        assert out["per_agent"][metric] == values.tolist(), metric
    for metric in ("success", "collided", "lost"):  # the shipped agent 1 flies alike
        assert out["per_agent"][metric] == [shipped["per_agent"][metric][1]], metric


def test_onnx_errors_are_one_line(onnx_card, tmp_path, capsys, monkeypatch):
    model = str(onnx_card.with_name("field.onnx"))
    toml = tmp_path / "paper.toml"
    toml.write_text('[world]\nobservation = "paper"\n')
    err = _error(capsys, "evaluate", model, "--config", str(toml))
    assert "has obs_dim 17" in err and "has 12" in err
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not onnx")
    assert "is not an ONNX model" in _error(capsys, "evaluate", str(junk), "--task", "cv")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # the onnx extra missing
    assert "needs onnxruntime: pip install 'uavtrack[onnx]'" in _error(capsys, "evaluate",
                                                                        model)
