"""What a policy argument names, and the policy it gives, with or without torch.

``uavtrack evaluate`` and ``uavtrack animate`` take one of:

- a saved policy: a run directory, its ``policy.json``, a curriculum directory (its final
  stage) or ``pretrained:NAME`` (:mod:`uavtrack.policies.saved`). With torch it loads as
  :func:`uavtrack.policies.load.load_policy`'s :class:`~uavtrack.policies.load.LoadedPolicy`
  (the numbers of every earlier release); without torch as
  :class:`~uavtrack.onboard.NumpyPolicy`, the same K actors in NumPy (actions within 1e-5);
- an exported actor card (``uavtrack export``: ``STEM.json`` of the safetensors form, run by
  :class:`~uavtrack.onboard.NumpyActor`, or of the ONNX form, run by onnxruntime);
- an ONNX file (``.onnx``; onnxruntime, the ``onnx`` extra);
- a Stable-Baselines3 model file (``.zip``; the ``sb3`` extra).

Each is a callable obs (K, E, obs_dim) -> actions (K, E, 2) with ``num_agents``, ``meta`` and
``path``: ``meta`` holds ``obs_dim`` and, where the file records them, the task and the world
(``config``), from which :func:`uavtrack.policies.saved.policy_world` builds the world it flies
in. This module imports no torch.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import CheckpointError, UsageError

__all__ = ["EXTERNAL_SUFFIXES", "ActorCardPolicy", "OnnxPolicy", "SB3Policy", "load_any_policy",
           "torch_available"]

EXTERNAL_SUFFIXES = (".onnx", ".zip")
"""Model files of other tools that evaluate and animate fly: ONNX and Stable-Baselines3."""


def torch_available() -> bool:
    """Whether torch imports here (the torch-free install has none)."""
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def load_any_policy(path: str | Path) -> Any:
    """The policy ``path`` names (the module docstring): an actor card, an ONNX or
    Stable-Baselines3 file, else a saved policy (a LoadedPolicy with torch, a NumpyPolicy
    without)."""
    from uavtrack.onboard import CARD_FORMAT, NumpyPolicy
    from uavtrack.policies import pretrained

    text = str(path)
    if not pretrained.is_pretrained(text):
        file = Path(path)
        if file.suffix == ".onnx":
            return OnnxPolicy.load(file)
        if file.suffix == ".zip":
            return SB3Policy.load(file)
        card = _json_beside(file)
        if isinstance(card, dict) and card.get("format") == CARD_FORMAT:
            return ActorCardPolicy.load(file)
    if torch_available():  # the numbers of every earlier release
        from uavtrack.policies.load import load_policy

        return load_policy(path)
    return NumpyPolicy.load(path)


def _json_beside(path: Path) -> Any:
    """The JSON object of ``STEM.json`` for ``STEM``, ``STEM.json`` or ``STEM.safetensors``
    (None where there is none or it is not JSON)."""
    if path.is_dir():
        return None
    name = path.name.removesuffix(".safetensors").removesuffix(".json")
    card = path.with_name(name + ".json")
    try:
        return json.loads(card.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _card_meta(card: dict[str, Any], obs_dim: int | None) -> dict[str, Any]:
    """``meta`` of a model exported with an actor card: its task and test world where the
    card records them (``task``, ``world``), else the world its scaling fields describe."""
    world = card.get("world")
    if not isinstance(world, dict):  # a card written before 'world': what its scaling says
        world = {k: v for table in ("observation_scaling", "action_scaling")
                 for k, v in (card.get(table) or {}).items() if v is not None}
        world["observation"] = card.get("observation", "paper")
        if card.get("observed_commands"):
            world["observed_commands"] = card["observed_commands"]
    config: dict[str, Any] = {"world": world}
    if isinstance(card.get("task"), str):
        config["task"] = card["task"]
    sizes = card.get("sizes")
    if obs_dim is None and isinstance(sizes, list) and sizes:
        obs_dim = int(sizes[0])
    return {"obs_dim": obs_dim, "observation": world.get("observation", "paper"),
            "config": config}


class _SingleAgent:
    """One actor as a K = 1 policy: obs (1, E, obs_dim) -> actions (1, E, 2)."""

    num_agents = 1

    def __init__(self, meta: dict[str, Any], path: Path) -> None:
        self.meta, self.path = meta, path

    def act(self, obs: np.ndarray) -> np.ndarray:  # (n, obs_dim) float32 -> (n, act_dim)
        raise NotImplementedError

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        return np.asarray(self.act(x.reshape(-1, x.shape[-1]))).reshape(*x.shape[:-1], -1)


class ActorCardPolicy(_SingleAgent):
    """An exported actor card (``uavtrack export``): the safetensors form by
    :class:`~uavtrack.onboard.NumpyActor`, the ONNX form by :class:`OnnxPolicy`."""

    def __init__(self, runner: Any, card: dict[str, Any], path: Path) -> None:
        super().__init__(_card_meta(card, None), path)
        self.runner, self.card = runner, card

    @classmethod
    def load(cls, path: Path) -> _SingleAgent:
        from uavtrack.onboard import NumpyActor, card_path_of

        card_path = card_path_of(path.with_name(path.name.removesuffix(".safetensors")))
        card = _json_beside(path)
        onnx = card.get("onnx") if isinstance(card, dict) else None
        if isinstance(onnx, dict) and "weights" not in card:  # the ONNX form's card
            if not isinstance(onnx.get("file"), str) or Path(onnx["file"]).name != onnx["file"]:
                raise CheckpointError(f"{card_path}: its 'onnx' entry names no file beside it")
            return OnnxPolicy.load(card_path.with_name(onnx["file"]), card)
        actor = NumpyActor.load(card_path)
        return cls(actor, actor.card, card_path)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.runner(obs))


class OnnxPolicy(_SingleAgent):
    """An ONNX model run by onnxruntime (the ``onnx`` extra): input (batch, obs_dim) float32,
    output (batch, 2); its task and world from the actor card in its metadata
    (``uavtrack_card``), where it has one."""

    def __init__(self, session: Any, meta: dict[str, Any], path: Path) -> None:
        super().__init__(meta, path)
        self.session = session
        self.input = session.get_inputs()[0].name
        self.output = session.get_outputs()[0].name

    @classmethod
    def load(cls, path: Path, card: dict[str, Any] | None = None) -> OnnxPolicy:
        try:
            import onnxruntime as ort
        except ImportError:
            raise UsageError(f"{path}: an ONNX model needs onnxruntime: pip install "
                             "'uavtrack[onnx]' (or pip install onnxruntime)") from None
        if not path.is_file():
            raise UsageError(f"{path}: no such ONNX file")
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        options.log_severity_level = 3  # errors only: a bad file is our one-line error
        try:
            session = ort.InferenceSession(str(path), options,
                                           providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime's errors (InvalidProtobuf, Fail) are Exceptions
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise UsageError(f"{path} is not an ONNX model onnxruntime can run: {first}"
                             ) from None
        inputs, outputs = session.get_inputs(), session.get_outputs()
        if len(inputs) != 1 or len(outputs) < 1 or len(inputs[0].shape) != 2:
            raise UsageError(f"{path}: an ONNX policy takes one input (batch, obs_dim) and "
                             "gives the action (batch, 2) first")
        if card is None:
            embedded = session.get_modelmeta().custom_metadata_map.get("uavtrack_card")
            try:
                card = json.loads(embedded) if embedded else None
            except ValueError:
                card = None
        width = inputs[0].shape[1]
        obs_dim = width if isinstance(width, int) else None
        meta = (_card_meta(card, obs_dim) if isinstance(card, dict)
                else {"obs_dim": obs_dim, "config": {}})
        return cls(session, meta, path)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.session.run([self.output], {self.input: obs})[0])


_SB3_ALGOS = {"common": ("PPO", "A2C"), "sac": ("SAC",), "td3": ("TD3", "DDPG")}
"""The Stable-Baselines3 algorithms with a continuous action, by their policy's module
(``stable_baselines3.<module>.policies``): PPO and A2C share ``ActorCriticPolicy``, DDPG uses
TD3's. Any of them runs the file's policy the same (``predict`` is the policy's)."""


class SB3Policy(_SingleAgent):
    """A Stable-Baselines3 model file (``model.save("x")`` writes ``x.zip``; the ``sb3``
    extra): its deterministic action, ``model.predict(obs, deterministic=True)``. It records
    no task (pass ``--task``) and no world: the world is the task's with ``--config``'s
    ``[world]`` (a ``VecNormalize`` wrapper's statistics are not in the file)."""

    def __init__(self, model: Any, path: Path, algo: str = "sb3") -> None:
        shape = getattr(model.observation_space, "shape", None)
        act = getattr(model.action_space, "shape", None)
        if not shape or len(shape) != 1 or act != (2,):
            raise UsageError(f"{path}: a policy for this world observes a vector and sends 2 "
                             f"values; this model observes {shape} and sends {act}")
        super().__init__({"obs_dim": int(shape[0]), "config": {},
                          "algos": [f"sb3-{algo.lower()}"]}, path)
        self.model = model

    @classmethod
    def load(cls, path: Path) -> SB3Policy:
        try:
            import stable_baselines3
        except ImportError:
            raise UsageError(f"{path}: a Stable-Baselines3 model needs stable-baselines3: pip "
                             "install 'uavtrack[sb3]'") from None
        first = ""
        for algo in _sb3_algos(path):
            try:
                model = getattr(stable_baselines3, algo).load(str(path), device="cpu")
            except Exception as e:  # whatever SB3's loader raises for a damaged file
                first = first or (str(e).splitlines()[0] if str(e) else type(e).__name__)
                continue
            model.policy.set_training_mode(False)
            return cls(model, path, algo)
        raise UsageError(f"{path}: Stable-Baselines3 cannot load it: {first}")

    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)


def _sb3_algos(path: Path) -> tuple[str, ...]:
    """The algorithm classes that can load an SB3 model file, from its policy class."""
    if not path.is_file():
        raise UsageError(f"{path}: no such Stable-Baselines3 model file")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError, UnicodeDecodeError, OSError):
        raise UsageError(f"{path} is not a Stable-Baselines3 model (a .zip written by "
                         "model.save, with a 'data' entry)") from None
    policy_class = data.get("policy_class") if isinstance(data, dict) else None
    module = policy_class.get("__module__", "") if isinstance(policy_class, dict) else ""
    parts = str(module).split(".")
    if len(parts) < 2 or parts[0] != "stable_baselines3" or parts[1] not in _SB3_ALGOS:
        names = ", ".join(a for algos in _SB3_ALGOS.values() for a in algos)
        raise UsageError(f"{path}: not a Stable-Baselines3 model with a continuous action "
                         f"({names}); its policy is from {module or 'nowhere'!r}")
    return _SB3_ALGOS[parts[1]]
