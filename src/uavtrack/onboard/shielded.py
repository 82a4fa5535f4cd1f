"""An exported actor flown through the safety filter (and the guidance fallback) its card
carries: :class:`ShieldedActor`, NumPy only."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import CheckpointError, ConfigError, UsageError
from uavtrack.fallback import GuidanceFallback
from uavtrack.onboard.actor import NumpyActor
from uavtrack.onboard.card import card_path_of
from uavtrack.safety import SafetyFilter

__all__ = ["ShieldedActor"]


class ShieldedActor:
    """An exported actor flown through the safety filter its card carries (NumPy only):
    ``ShieldedActor.load(path)(obs) -> action``, one world or a batch (N, obs_dim). A card with
    a ``fallback`` entry (``uavtrack export --fallback``) puts the guidance fallback
    (:mod:`uavtrack.fallback`) between the actor and the filter.

    The filter keeps state per world between calls (the obstacles it has seen, its commands on
    their way): call :meth:`reset` when an episode starts. ``load(path, kernel="numba")`` runs
    its one-world step compiled (the ``fast`` extra; the same commands bit for bit, faster:
    docs/guide/safety.md), whatever kernel the card names.
    """

    def __init__(self, actor: NumpyActor, shield: SafetyFilter,
                 fallback: GuidanceFallback | None = None) -> None:
        if shield.airframe.obs_dim != actor.obs_dim:
            raise UsageError(f"the safety filter reads {shield.airframe.obs_dim} observation "
                             f"values but the actor takes {actor.obs_dim}")
        self.actor, self.shield, self.fallback = actor, shield, fallback

    @classmethod
    def load(cls, path: str | Path, kernel: str | None = None) -> ShieldedActor:
        """Read an actor card with a ``safety`` entry (``uavtrack export --shield``); its
        filter's kernel is ``kernel`` ("numpy" or "numba"), or the card's (default numpy)."""
        actor = NumpyActor.load(path)
        entry = actor.card.get("safety")
        if entry is None:
            raise CheckpointError(f"{card_path_of(path)} has no safety filter; export it with "
                                  "'uavtrack export --shield'")
        try:
            fallback = (GuidanceFallback.from_card(actor, actor.card, str(card_path_of(path)))
                        if "fallback" in actor.card else None)
            return cls(actor, SafetyFilter.from_card(entry, kernel), fallback)
        except ConfigError as e:
            raise CheckpointError(f"{card_path_of(path)}: {e}") from None

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """New episodes in ``worlds`` (all when None)."""
        self.shield.reset(worlds)

    def __call__(self, obs: Any) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        proposal = self.actor(obs) if self.fallback is None else self.fallback(obs)
        return self.shield(obs, proposal)
