"""Onboard inference with NumPy alone: an exported actor card and :class:`NumpyActor`.

This module imports neither torch nor the training code, so an onboard computer needs only
``numpy`` and ``safetensors`` for it (see docs/guide/onboard.md). ``uavtrack export``
(:func:`uavtrack.policies.export.export_actor`) writes the two files it reads:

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
:func:`uavtrack.policies.load.load_policy` does (actions within 1e-5: float32, another
matmul), after the same manifest, size and SHA-256 checks as
:func:`uavtrack.train.checkpoint.load_checkpoint`; ``NumpyActor.load(path, agent=k)`` gives
agent k alone.

The package, one part per module: ``card.py`` the card's format, ``checkpoint.py`` the checks
and reading of a saved policy's files, ``actor.py`` :class:`NumpyActor` and
:class:`NumpyPolicy`, ``shielded.py`` :class:`ShieldedActor`.
"""

from uavtrack.agents.obs_normalization import OBS_CLIP, OBS_EPSILON, frozen_normalizer
from uavtrack.onboard.actor import NumpyActor, NumpyPolicy
from uavtrack.onboard.card import (
    CARD_FORMAT,
    NORMALIZED_LAYOUT,
    SEQUENTIAL_LAYOUT,
    card_path_of,
    layer_names,
    normalizer_layer,
)
from uavtrack.onboard.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    read_policy_checkpoint,
)
from uavtrack.onboard.shielded import ShieldedActor
from uavtrack.safety import SafetyFilter

__all__ = ["CARD_FORMAT", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "NORMALIZED_LAYOUT",
           "OBS_CLIP", "OBS_EPSILON", "SEQUENTIAL_LAYOUT", "NumpyActor", "NumpyPolicy",
           "SafetyFilter", "ShieldedActor", "card_path_of", "frozen_normalizer", "layer_names",
           "normalizer_layer", "read_policy_checkpoint"]
