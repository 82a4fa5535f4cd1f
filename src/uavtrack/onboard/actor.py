"""The onboard runners, NumPy only: :class:`NumpyActor`, one exported actor (or one agent of a
saved policy), and :class:`NumpyPolicy`, every agent of a saved policy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.obs_normalization import OBS_CLIP, frozen_normalizer
from uavtrack.errors import CheckpointError, UsageError
from uavtrack.onboard.card import (
    CARD_FORMAT,
    NORMALIZED_LAYOUT,
    card_input_clip,
    card_layers,
    card_normalization,
    card_path_of,
)
from uavtrack.onboard.checkpoint import CHECKPOINT_FORMAT, is_saved_policy, read_policy_checkpoint
from uavtrack.storage.files import read_json

__all__ = ["NumpyActor", "NumpyPolicy"]


class NumpyActor:
    """An exported actor, run with NumPy only: ``NumpyActor.load(path)(obs) -> action``.

    ``obs`` is one observation (obs_dim,) or a batch (..., obs_dim); the action has the same
    leading shape and act_dim last. Everything is float32, as in torch. One observation goes
    through buffers made once (``np.dot`` and in-place ufuncs with ``out=``), so a call makes no
    temporary arrays but the returned one (or none, given ``out``).
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]],
                 card: dict[str, Any]) -> None:
        if not layers:
            raise UsageError("NumpyActor needs at least one layer")
        self.layers = [(np.ascontiguousarray(w, dtype=np.float32),
                        np.ascontiguousarray(b, dtype=np.float32)) for w, b in layers]
        self.card = card
        self.obs_dim = int(self.layers[0][0].shape[1])
        self.act_dim = int(self.layers[-1][0].shape[0])
        # (in, out) copies: x (in,) @ w_t (in, out) is one contiguous gemv into a buffer.
        steps = [(w, b, np.empty(w.shape[0], dtype=np.float32))
                 for w, b in self.layers]
        self._hidden, self._last = steps[:-1], steps[-1]
        self._last_row = self._last[2].reshape(1, self.act_dim)
        self._x = np.empty(self.obs_dim, dtype=np.float32)
        self.obs_norm = card_normalization(card, self.obs_dim)
        """(mean, std, clip) of a policy trained on normalised observations whose card keeps
        them outside the weights (``observation_normalization`` of a card written before
        :data:`NORMALIZED_LAYOUT`), applied before the first layer; else None."""
        self.input_clip = card_input_clip(card)
        """The ``Hardtanh(-clip, clip)`` after layer 0 (:data:`NORMALIZED_LAYOUT`), else None:
        a ReLU there, as after every hidden layer."""
        if self.input_clip is not None and len(self.layers) < 2:
            raise CheckpointError(f"a {NORMALIZED_LAYOUT} card needs the normalisation layer "
                                  "and at least one actor layer")

    @classmethod
    def load(cls, path: str | Path, agent: int = 0) -> NumpyActor:
        """Read ``STEM.json`` (or ``STEM``) and the weights it names; or, for a saved policy
        (``pretrained:NAME``, a run directory, a ``policy`` checkpoint), agent ``agent``'s
        actor of :class:`NumpyPolicy`."""
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        if is_saved_policy(path):
            return NumpyPolicy.load(path).actor(agent)
        card_path = card_path_of(path)
        card = read_json(card_path, CheckpointError)
        if isinstance(card, dict) and card.get("format") == CHECKPOINT_FORMAT:
            return NumpyPolicy.load(card_path).actor(agent)
        if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
            raise CheckpointError(f"{card_path} is not an exported uavtrack actor")
        weights = card.get("weights")
        if isinstance(weights, str) and Path(weights).name != weights:
            raise CheckpointError(f"{card_path}: weights must be a file name beside the card, "
                                  f"got {weights!r}")
        if not isinstance(weights, str):
            onnx = card.get("onnx", {})
            hint = (f"; it describes the ONNX model {onnx.get('file')!r}: run that with "
                    "onnxruntime" if isinstance(onnx, dict) and onnx.get("file") else "")
            raise CheckpointError(f"{card_path} names no safetensors weights{hint}")
        weights_path = card_path.with_name(weights)
        try:
            tensors = load_file(weights_path)
        except FileNotFoundError:
            raise CheckpointError(f"{weights_path} (the weights of {card_path}) is missing"
                                  ) from None
        except (SafetensorError, OSError) as e:
            raise CheckpointError(f"{weights_path}: not readable safetensors: {e}") from None
        return cls(card_layers(tensors, card, weights_path), card)

    def __call__(self, obs: Any, out: np.ndarray | None = None) -> np.ndarray:
        """The deterministic action(s) for ``obs``; ``out`` (float32, the action's shape)
        receives them instead of a new array."""
        x = obs if type(obs) is np.ndarray and obs.dtype == np.float32 else np.asarray(
            obs, dtype=np.float32)
        if x.shape[-1:] != (self.obs_dim,):
            raise UsageError(f"observation must end with obs_dim = {self.obs_dim}, "
                             f"got shape {x.shape}")
        if x.ndim == 1:
            return self._one(x, out, self._last[2])
        if x.shape[0] == 1 and x.ndim == 2:  # a batch of one: the same buffers
            return self._one(x[0], out, self._last_row)
        y = x.reshape(-1, self.obs_dim)
        if self.obs_norm is not None:
            mean, std, clip = self.obs_norm
            y = np.clip((y - mean) / std, -clip, clip)
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            y = y @ w.T
            y += b
            if i == 0 and self.input_clip is not None:
                np.clip(y, -self.input_clip, self.input_clip, out=y)
            elif i < last:
                np.maximum(y, 0.0, out=y)
            else:
                np.tanh(y, out=y)
        y = y.reshape(*x.shape[:-1], self.act_dim)
        if out is None:
            return y
        out[...] = y
        return out

    def _one(self, x: np.ndarray, out: np.ndarray | None, result: np.ndarray) -> np.ndarray:
        """One observation x (obs_dim,); ``result``: the last buffer, or its (1, act_dim) view."""
        if self.obs_norm is not None:
            mean, std, clip = self.obs_norm
            np.subtract(x, mean, out=self._x)
            np.divide(self._x, std, out=self._x)
            x = np.clip(self._x, -clip, clip, out=self._x)
        elif not x.flags.c_contiguous:
            np.copyto(self._x, x)
            x = self._x
        dot, add, input_clip = np.dot, np.add, self.input_clip
        for i, (w, b, buf) in enumerate(self._hidden):
            dot(w, x, out=buf)
            add(buf, b, out=buf)
            if i == 0 and input_clip is not None:
                np.clip(buf, -input_clip, input_clip, out=buf)
            else:
                np.maximum(buf, 0.0, out=buf)
            x = buf
        w, b, buf = self._last
        dot(w, x, out=buf)
        add(buf, b, out=buf)
        # a new array from tanh itself (never a buffer that the next call overwrites)
        return np.tanh(result) if out is None else np.tanh(result, out=out)



class NumpyPolicy:
    """Every agent of a saved policy, run with NumPy only: ``NumpyPolicy.load(path)(obs)``.

    The same callable as :class:`uavtrack.policies.load.LoadedPolicy`: obs (K, E, obs_dim)
    -> actions (K, E, act_dim), agent k on row k; ``predict`` and ``num_agents`` as there.
    float32 throughout, as in torch; the products are NumPy's, so the actions equal torch's
    within 1e-5 (not bit for bit).
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], meta: dict[str, Any],
                 path: Path, obs_norm: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        if not layers:
            raise UsageError("NumpyPolicy needs at least one layer")
        self.layers = [(np.ascontiguousarray(w, dtype=np.float32),
                        np.ascontiguousarray(b, dtype=np.float32)) for w, b in layers]
        """Per layer: weight (K, in, out), bias (K, 1, out), as in the checkpoint."""
        self.meta, self.path, self.obs_norm = meta, path, obs_norm
        self.num_agents = int(self.layers[0][0].shape[0])
        self.obs_dim = int(self.layers[0][0].shape[1])
        self.act_dim = int(self.layers[-1][0].shape[2])

    @classmethod
    def load(cls, path: str | Path) -> NumpyPolicy:
        """Read a saved policy (:func:`read_policy_checkpoint`): all its agents' actors."""
        manifest_path, meta, tensors = read_policy_checkpoint(path)
        try:
            sizes = [int(meta["obs_dim"]), *(int(h) for h in meta["hidden"]),
                     int(meta["act_dim"])]
            k = int(meta["num_agents"])
        except (KeyError, TypeError, ValueError):
            raise CheckpointError(f"{manifest_path} lacks the policy metadata (obs_dim, "
                                  "act_dim, hidden, num_agents): not a uavtrack policy") from None
        layers = []
        for i in range(len(sizes) - 1):
            w_name, b_name = f"actor.l{i}.weight", f"actor.l{i}.bias"
            shapes = (k, sizes[i], sizes[i + 1]), (k, 1, sizes[i + 1])
            got = tuple(tuple(tensors[n].shape) if n in tensors else None
                        for n in (w_name, b_name))
            if got != shapes:
                raise CheckpointError(f"actor of {manifest_path}: tensors {w_name}/{b_name} "
                                      f"have shapes {got}, expected {shapes}")
            layers.append((tensors[w_name], tensors[b_name]))
        extra = [n for n in tensors if n.startswith("actor.")
                 and n not in {f"actor.l{i}.{p}" for i in range(len(sizes) - 1)
                               for p in ("weight", "bias")}]
        if extra:
            raise CheckpointError(f"actor of {manifest_path}: unexpected tensor(s) {extra}")
        norm = None
        if "obs_norm.mean" in tensors:  # a PPO policy: its observation statistics
            norm = frozen_normalizer(tensors["obs_norm.mean"], tensors["obs_norm.var"])
        return cls(layers, meta, manifest_path, norm)

    def __call__(self, obs: Any) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        k = self.num_agents
        y = x.reshape(k, -1, x.shape[-1])
        if y.shape[-1] != self.obs_dim:
            raise UsageError(f"observation must end with obs_dim = {self.obs_dim}, "
                             f"got shape {x.shape}")
        return self._forward(y, slice(None)).reshape(*x.shape[:-1], -1)

    def _forward(self, y: np.ndarray, agents: slice) -> np.ndarray:
        """Agents ``agents``'s actors on y (agents, B, obs_dim), float32."""
        if self.obs_norm is not None:
            mean, std = (a[agents, None] for a in self.obs_norm)
            y = np.clip((y - mean) / std, -OBS_CLIP, OBS_CLIP)
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            y = np.matmul(y, w[agents])
            y += b[agents]
            if i < last:
                np.maximum(y, 0.0, out=y)
            else:
                np.tanh(y, out=y)
        return y

    def predict(self, obs: Any, deterministic: bool = True, agent: int = 0
                ) -> tuple[np.ndarray, None]:
        """SB3-style ``(action, None)`` of agent ``agent`` for one observation (obs_dim,) or
        a batch (n, obs_dim), as :meth:`uavtrack.policies.load.LoadedPolicy.predict`."""
        if deterministic is not True:
            raise UsageError(f"deterministic must be True, got {deterministic!r}: a saved "
                             "policy holds only its deterministic actors")
        agent = self._agent(agent)
        x = np.asarray(obs, dtype=np.float32)
        d = self.obs_dim
        if x.ndim not in (1, 2) or x.shape[-1] != d:
            raise UsageError(f"obs must have shape ({d},) or (n, {d}), got shape {x.shape}")
        action = self._forward(x.reshape(1, -1, d), slice(agent, agent + 1))[0]
        return (action[0] if x.ndim == 1 else action), None

    def _agent(self, agent: Any) -> int:
        k = self.num_agents
        if isinstance(agent, bool) or not isinstance(agent, int | np.integer) \
                or not 0 <= agent < k:
            raise UsageError(f"agent must be an integer in 0..{k - 1}, got {agent!r}")
        return int(agent)

    def actor(self, agent: int = 0) -> NumpyActor:
        """Agent ``agent``'s actor alone, as a :class:`NumpyActor` (its observation
        normalisation, if any, in front)."""
        agent = self._agent(agent)
        layers = [(w[agent].T, b[agent, 0]) for w, b in self.layers]
        card: dict[str, Any] = {
            "format": CARD_FORMAT, "layers": len(layers),
            "sizes": [self.obs_dim, *(int(w.shape[2]) for w, _ in self.layers)],
            "observation": self.meta.get("observation", "paper"),
            "source": {"checkpoint": str(self.path), "agent": agent}}
        if self.obs_norm is not None:
            card["observation_normalization"] = {
                "mean": self.obs_norm[0][agent].tolist(), "std": self.obs_norm[1][agent].tolist(),
                "clip": OBS_CLIP}
        return NumpyActor(layers, card)
