"""Bridges to other RL libraries; each submodule imports its library only when imported itself.

- :mod:`uavtrack.integrations.sb3`: the batched world as a Stable-Baselines3 ``VecEnv``.
"""
