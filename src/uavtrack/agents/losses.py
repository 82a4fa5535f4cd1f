"""What one update of a learner family reports, per agent: :class:`OffPolicyLosses` (DDPG,
MN-DDPG, TD3, SAC) and :class:`OnPolicyLosses` (PPO). Every field is (K,) float64, NaN where
the agent took no such step."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class OffPolicyLosses(NamedTuple):
    """One gradient step of an off-policy learner (``update(active)``)."""

    critic_loss: np.ndarray
    """The batch-mean squared TD error summed over the (twin) critics (SAC: half that sum), as
    SB3."""
    actor_loss: np.ndarray
    """-Q1(s, mu(s)) (SAC: alpha log pi(a~|s) - min_j Q_j(s, a~)), batch mean."""
    ent_coef_loss: np.ndarray | None = None
    """SAC: -mean_B log_alpha (log pi(a~|s) + target_entropy), NaN where alpha is fixed; None
    for the deterministic learners."""
    ent_coef: np.ndarray | None = None
    """SAC: the alpha used in this step; None for the deterministic learners."""


class OnPolicyLosses(NamedTuple):
    """One PPO update (``n_epochs`` passes of minibatch steps): each loss term's mean over its
    minibatch steps."""

    loss: np.ndarray
    """The total minimised: policy_loss + ent_coef entropy_loss + vf_coef value_loss."""
    policy_loss: np.ndarray
    """The clipped surrogate's negative (SB3's policy_gradient_loss)."""
    value_loss: np.ndarray
    entropy_loss: np.ndarray
    """Minus the mean entropy."""
    clip_fraction: np.ndarray
    """The share of samples whose probability ratio was clipped."""
    approx_kl: np.ndarray


__all__ = ["OffPolicyLosses", "OnPolicyLosses"]
