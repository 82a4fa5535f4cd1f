"""Readable reference learners: read these first (docs/model.md §4.8).

One agent, plain ``torch.nn`` + autograd + ``torch.optim``, the loss written once, top to
bottom, in the manner of CleanRL:

- ``td3.py``: TD3, with DDPG and MN-DDPG as its settings (one critic, no target smoothing,
  policy delay 1, their noise): mirrors ``agents/actor_critic.py`` (``ActorCritic``);
- ``sac.py``: SAC with a learned entropy coefficient: mirrors ``agents/sac.py`` (``SAC``);
- ``ppo.py``: PPO with GAE, clipping, observation normalisation: mirrors ``agents/ppo.py``
  (``PPOLearner``);
- ``replay.py``: the uniform replay buffer of one agent (TD3 and SAC).

The fused learners train K agents at once with stacked weights and hand-derived gradients, for
speed; these are the same algorithms for one agent, with the same hyperparameters
(``LearnerConfig``), initialisation, random streams and update order, so that agent k of a fused
learner with seed s_k follows the reference built with s_k to float32 rounding
(tests/agents/test_reference_learners.py). To change a loss: change it here first, then re-derive
the fused gradient until those tests pass again.

Nothing here is imported by ``uavtrack`` or ``uavtrack.agents``: import the modules directly.
"""

from __future__ import annotations

__all__: list[str] = []
