"""Onboard inference with NumPy alone: an exported actor card and :class:`NumpyActor`.

This module imports neither torch nor the training code, so an onboard computer needs only
``numpy`` and ``safetensors`` for it (see docs/guide/onboard.md). ``uavtrack export``
(:func:`uavtrack.policy.export_actor`) writes the two files it reads:

- ``STEM.safetensors``: the weights in ``torch.nn.Sequential`` layout, the state dict of
  ``Sequential(Linear, ReLU, Linear, ReLU, ..., Linear, Tanh)``: layer ``i`` is
  ``f"{2 * i}.weight"`` (out, in) and ``f"{2 * i}.bias"`` (out,), float32;
- ``STEM.json``: the card (:data:`CARD_FORMAT`): layer sizes, activations, the weights' file and
  layout, the observation layout and scaling, the action scaling, where it came from.

A policy trained on normalised observations (PPO) carries its normalisation in the network
(layout :data:`NORMALIZED_LAYOUT`): ``Sequential(Linear, Hardtanh, Linear, ReLU, ..., Linear,
Tanh)``, where the first ``Linear`` (obs_dim -> obs_dim, weight ``diag(1 / std)``, bias
``-mean / std``) is the affine part and ``Hardtanh(-clip, clip)`` the clip, so the weights alone
act on the raw observation (the card's ``observation_normalization`` says what they hold). The
affine part is a layer of its own rather than folded into the actor's first layer because the
clip lies between the two. Cards written before this layout keep the actor alone with the
normalisation in the card: :class:`NumpyActor` applies it first, as it did.

A card with a ``safety`` entry (``uavtrack export --shield``) carries the parameters of the
safety filter (:mod:`uavtrack.safety`, NumPy too): :class:`ShieldedActor` flies the actor
through it.

Cards written before the ``layout`` key existed name their layers ``l0.weight``, ``l0.bias``,
... (same shapes); :meth:`NumpyActor.load` reads both.

Saved policies too: a run's ``policy`` checkpoint or a shipped one (``pretrained:NAME``) holds
the K agents' actors stacked (``actor.l{i}.weight`` (K, in, out), ``actor.l{i}.bias``
(K, 1, out)) and, for PPO, the observation statistics. :class:`NumpyPolicy` runs all K as
:func:`uavtrack.policy.load_policy` does (actions within 1e-5: float32, another matmul), after
the same manifest, size and SHA-256 checks as :func:`uavtrack.train.checkpoint.load_checkpoint`;
``NumpyActor.load(path, agent=k)`` gives agent k alone.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.obs_normalization import OBS_CLIP, OBS_EPSILON, frozen_normalizer
from uavtrack.errors import CheckpointError, ConfigError, UsageError
from uavtrack.fallback import GuidanceFallback
from uavtrack.io import read_json
from uavtrack.safety import SafetyFilter

__all__ = ["CARD_FORMAT", "NORMALIZED_LAYOUT", "OBS_CLIP", "OBS_EPSILON", "SEQUENTIAL_LAYOUT",
           "NumpyActor", "NumpyPolicy", "SafetyFilter", "ShieldedActor", "card_path_of",
           "frozen_normalizer", "layer_names", "normalizer_layer", "read_policy_checkpoint"]

CARD_FORMAT = "uavtrack-actor"
SEQUENTIAL_LAYOUT = "torch.nn.Sequential"
NORMALIZED_LAYOUT = "torch.nn.Sequential+Hardtanh"
"""``Sequential(Linear, Hardtanh, Linear, ReLU, ..., Linear, Tanh)``: the observation
normalisation as its first two modules (the module docstring); linear layer ``i`` is still
``f"{2 * i}.weight"``. A name of its own, so that a reader that knows only
:data:`SEQUENTIAL_LAYOUT` refuses it instead of putting a ReLU where the clip is."""
CHECKPOINT_FORMAT = "uavtrack-checkpoint"
CHECKPOINT_VERSION = 1
"""The checkpoint format and the newest version read here: those of
:mod:`uavtrack.train.checkpoint` (tests/test_torchfree.py keeps them equal)."""


def normalizer_layer(mean: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(obs - mean) / std`` as a linear layer: weight ``diag(1 / std)``, bias ``-mean / std``
    (float32), the first layer of :data:`NORMALIZED_LAYOUT`."""
    scale = np.float32(1.0) / np.asarray(std, dtype=np.float32)
    return np.diag(scale), -(np.asarray(mean, dtype=np.float32) * scale)


def layer_names(i: int, layout: str | None = SEQUENTIAL_LAYOUT) -> tuple[str, str]:
    """Weight and bias names of linear layer ``i``: ("2i.weight", "2i.bias") in the
    ``nn.Sequential`` layouts, ("li.weight", "li.bias") in the older cards (``layout`` None)."""
    prefix = str(2 * i) if layout in (SEQUENTIAL_LAYOUT, NORMALIZED_LAYOUT) else f"l{i}"
    return f"{prefix}.weight", f"{prefix}.bias"


def card_path_of(path: str | Path) -> Path:
    """``STEM``, ``STEM.json`` -> ``STEM.json``."""
    path = Path(path)
    return path if path.suffix == ".json" else path.with_name(path.name + ".json")


def _layers_from(tensors: Mapping[str, np.ndarray], card: Mapping[str, Any],
                 where: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    layout = card.get("layout")
    if layout not in (None, SEQUENTIAL_LAYOUT, NORMALIZED_LAYOUT):
        raise CheckpointError(f"{where}: unknown weight layout {layout!r}")
    try:
        sizes = [int(s) for s in card["sizes"]]
        n = int(card["layers"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{where}: the card lacks its layer sizes") from None
    if len(sizes) != n + 1 or n < 1:
        raise CheckpointError(f"{where}: {n} layers do not fit sizes {sizes}")
    layers = []
    for i in range(n):
        w_name, b_name = layer_names(i, layout)
        if w_name not in tensors or b_name not in tensors:
            raise CheckpointError(f"{where}: no tensors {w_name!r}/{b_name!r} "
                                  f"(holds {sorted(tensors)})")
        w, b = tensors[w_name], tensors[b_name]
        if w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
            raise CheckpointError(f"{where}: layer {i} has weight {w.shape} and bias {b.shape}; "
                                  f"the card's sizes {sizes} need {(sizes[i + 1], sizes[i])} "
                                  f"and {(sizes[i + 1],)}")
        layers.append((np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)))
    return layers


def _input_clip(card: Mapping[str, Any]) -> np.float32 | None:
    """The clip of the Hardtanh after layer 0 in :data:`NORMALIZED_LAYOUT`, else None."""
    if card.get("layout") != NORMALIZED_LAYOUT:
        return None
    spec = card.get("observation_normalization")
    try:
        clip = np.float32(spec["clip"])  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"a {NORMALIZED_LAYOUT} card needs observation_normalization's "
                              "'clip'") from None
    if not clip > 0:
        raise CheckpointError(f"observation_normalization's clip must be positive, got {clip}")
    return clip


def _normalization(card: Mapping[str, Any], obs_dim: int
                   ) -> tuple[np.ndarray, np.ndarray, np.float32] | None:
    """The card's observation normalisation as float32 (mean, std, clip) when the weights do
    not hold it (cards of the older layouts), or None."""
    spec = card.get("observation_normalization")
    if spec is None or card.get("layout") == NORMALIZED_LAYOUT:
        return None
    try:
        mean, std = (np.array(spec[k], dtype=np.float32) for k in ("mean", "std"))
        clip = np.float32(spec["clip"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError("the card's observation_normalization needs 'mean', 'std' and "
                              "'clip'") from None
    if mean.shape != (obs_dim,) or std.shape != (obs_dim,) or not np.all(std > 0):
        raise CheckpointError(f"the card's observation_normalization needs {obs_dim} means and "
                              f"{obs_dim} positive stds")
    return mean, std, clip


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
        self.obs_norm = _normalization(card, self.obs_dim)
        """(mean, std, clip) of a policy trained on normalised observations whose card keeps
        them outside the weights (``observation_normalization`` of a card written before
        :data:`NORMALIZED_LAYOUT`), applied before the first layer; else None."""
        self.input_clip = _input_clip(card)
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

        if _is_saved_policy(path):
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
        return cls(_layers_from(tensors, card, weights_path), card)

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


class ShieldedActor:
    """An exported actor flown through the safety filter its card carries (NumPy only):
    ``ShieldedActor.load(path)(obs) -> action``, one world or a batch (N, obs_dim). A card with
    a ``fallback`` entry (``uavtrack export --fallback``) puts the guidance fallback
    (:mod:`uavtrack.fallback`) between the actor and the filter.

    The filter keeps state per world between calls (the obstacles it has seen, its commands on
    their way): call :meth:`reset` when an episode starts.
    """

    def __init__(self, actor: NumpyActor, shield: SafetyFilter,
                 fallback: GuidanceFallback | None = None) -> None:
        if shield.airframe.obs_dim != actor.obs_dim:
            raise UsageError(f"the safety filter reads {shield.airframe.obs_dim} observation "
                             f"values but the actor takes {actor.obs_dim}")
        self.actor, self.shield, self.fallback = actor, shield, fallback

    @classmethod
    def load(cls, path: str | Path) -> ShieldedActor:
        """Read an actor card with a ``safety`` entry (``uavtrack export --shield``)."""
        actor = NumpyActor.load(path)
        entry = actor.card.get("safety")
        if entry is None:
            raise CheckpointError(f"{card_path_of(path)} has no safety filter; export it with "
                                  "'uavtrack export --shield'")
        try:
            fallback = (GuidanceFallback.from_card(actor, actor.card, str(card_path_of(path)))
                        if "fallback" in actor.card else None)
            return cls(actor, SafetyFilter.from_card(entry), fallback)
        except ConfigError as e:
            raise CheckpointError(f"{card_path_of(path)}: {e}") from None

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """New episodes in ``worlds`` (all when None)."""
        self.shield.reset(worlds)

    def __call__(self, obs: Any) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        proposal = self.actor(obs) if self.fallback is None else self.fallback(obs)
        return self.shield(obs, proposal)


def _is_saved_policy(path: str | Path) -> bool:
    """``pretrained:NAME`` or a directory (a run, a curriculum): what NumpyPolicy reads."""
    return str(path).startswith("pretrained:") or Path(path).is_dir()


def _verified_weights(manifest_path: Path, record: Any) -> bytes:
    """The weights file a checkpoint manifest names, after its size and SHA-256 checks."""
    where = f"checkpoint {manifest_path}"
    if not isinstance(record, dict) or not all(k in record for k in ("file", "sha256", "size")):
        raise CheckpointError(f"{where}: weights entry needs 'file', 'sha256' and 'size'")
    name = record["file"]
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise CheckpointError(f"{where}: weights file name {name!r} is not a plain file name")
    path = manifest_path.with_name(name)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"weights file {path} of {where} is missing") from None
    if len(data) != record["size"]:
        state = "truncated" if len(data) < record["size"] else "too long"
        raise CheckpointError(f"weights file {path} is {state}: {len(data)} bytes, manifest "
                              f"says {record['size']}")
    if hashlib.sha256(data).hexdigest() != record["sha256"]:
        raise CheckpointError(f"weights file {path}: sha256 checksum mismatch (corrupted)")
    return data


def read_policy_checkpoint(path: str | Path) -> tuple[Path, dict[str, Any],
                                                      dict[str, np.ndarray]]:
    """(manifest path, meta, tensors as float32 NumPy arrays) of a saved policy
    (``pretrained:NAME``, a run or curriculum directory, a checkpoint's stem or files), with
    the checks of :func:`uavtrack.train.checkpoint.load_checkpoint` and without torch."""
    from safetensors.numpy import load as load_bytes

    from uavtrack.saved_policy import resolve_policy_path

    stem = resolve_policy_path(path)
    for suffix in (".state.safetensors", ".safetensors", ".json"):
        if stem.name.endswith(suffix) and len(stem.name) > len(suffix):
            stem = stem.with_name(stem.name[:-len(suffix)])
            break
    manifest_path = stem.with_name(stem.name + ".json")
    where = f"checkpoint {manifest_path}"
    if not manifest_path.is_file():
        raise CheckpointError(f"{where}: manifest file is missing")
    try:
        manifest = json.loads(manifest_path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{where}: manifest is not readable JSON (truncated?): {e}"
                              ) from None
    if not isinstance(manifest, dict) or manifest.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{where}: not a uavtrack checkpoint (no format "
                              f"{CHECKPOINT_FORMAT!r})")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise CheckpointError(f"{where}: invalid format_version {version!r}")
    if version > CHECKPOINT_VERSION:
        raise CheckpointError(f"{where}: format_version {version} is newer than supported "
                              f"{CHECKPOINT_VERSION}; upgrade uavtrack")
    if not isinstance(manifest.get("meta"), dict):
        raise CheckpointError(f"{where}: manifest lacks its 'meta' object")
    data = _verified_weights(manifest_path, manifest.get("weights"))
    try:
        tensors = load_bytes(data)
    except Exception as e:  # SafetensorError derives from Exception only
        raise CheckpointError(f"weights of {where}: not valid safetensors: {e}") from None
    return manifest_path, manifest["meta"], tensors


class NumpyPolicy:
    """Every agent of a saved policy, run with NumPy only: ``NumpyPolicy.load(path)(obs)``.

    The same callable as :class:`uavtrack.policy.LoadedPolicy`: obs (K, E, obs_dim) ->
    actions (K, E, act_dim), agent k on row k; ``predict`` and ``num_agents`` as there.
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
        a batch (n, obs_dim), as :meth:`uavtrack.policy.LoadedPolicy.predict`."""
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
