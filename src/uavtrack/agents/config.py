"""Hyperparameters of one learning agent (DDPG, MN-DDPG, TD3): defaults per algorithm, validated.

Values: docs/model.md §4.1 (learning), §4.2 (noise), §4.4 (TD3). [P] paper, [R] our reconstruction.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.agents.noise import NOISE_KINDS
from uavtrack.errors import ConfigError

ALGOS = ("ddpg", "mn-ddpg", "td3")

# Values of the config fields left as None, per algorithm. [P] paper, [R] our reconstruction.
# - ddpg: OU noise only, the classic DDPG choice [R]; the Gaussian values are the paper's, used if
#   noise is switched to "gaussian"/"mixed".
# - mn-ddpg: OU + decaying Gaussian, sigma2(0)^2 = 0.5, delta = 0.001 [P].
# - td3: twin critics, policy delay 2, target smoothing 0.2 clipped at 0.5 (Fujimoto et al., SB3
#   defaults) and constant Gaussian exploration with std 0.1 (sigma0_sq 0.01, delta 0, the
#   usual SB3 setup) [R].
ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    "ddpg": dict(noise="ou", gauss_sigma0_sq=0.5, gauss_delta=0.001, twin_critics=False,
                 policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0),
    "mn-ddpg": dict(noise="mixed", gauss_sigma0_sq=0.5, gauss_delta=0.001, twin_critics=False,
                    policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0),
    "td3": dict(noise="gaussian", gauss_sigma0_sq=0.01, gauss_delta=0.0, twin_critics=True,
                policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5),
}


@dataclass(frozen=True)
class LearnerConfig:
    """Hyperparameters of one agent. Fields left None take ``ALGO_DEFAULTS[algo]``.

    The defaults are resolved in ``__post_init__``, so ``dataclasses.replace(cfg, algo="td3")``
    keeps the resolved values of the old algo: build a new config to change the algorithm.
    Defaults [R] unless noted: lr, gamma, tau, batch, buffer, learning_starts (docs/model.md §4.1);
    networks 64-64 [P]; OU beta 0.1, sigma 0.2 [P], mean 0 [R].
    """

    algo: str = "mn-ddpg"
    hidden: tuple[int, ...] = (64, 64)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 100_000
    learning_starts: int = 2000  # updates once the buffer holds more than this (as SB3)
    start_when_full: bool = False  # the paper's option: updates start once the buffer is full
    noise: str | None = None  # "ou" | "gaussian" | "mixed" | "none"
    ou_beta: float = 0.1
    ou_sigma: float = 0.2
    ou_mean: float = 0.0
    gauss_sigma0_sq: float | None = None
    gauss_delta: float | None = None
    twin_critics: bool | None = None
    policy_delay: int | None = None
    target_policy_noise: float | None = None
    target_noise_clip: float | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            _fail("algo", f"one of {ALGOS}", self.algo)
        for name, value in ALGO_DEFAULTS[self.algo].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        hidden = self.hidden
        if isinstance(hidden, list):
            hidden = tuple(hidden)
            object.__setattr__(self, "hidden", hidden)
        if (
            not isinstance(hidden, tuple)
            or not hidden
            or not all(_is_int(h) and h >= 1 for h in hidden)
        ):
            _fail("hidden", "a non-empty tuple of positive ints", hidden)
        _check(self, "actor_lr", lambda v: v > 0, "> 0")
        _check(self, "critic_lr", lambda v: v > 0, "> 0")
        _check(self, "gamma", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "tau", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "batch_size", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "buffer_size", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "learning_starts", lambda v: v >= 0, ">= 0", integer=True)
        if not isinstance(self.start_when_full, bool):
            _fail("start_when_full", "a bool", self.start_when_full)
        if self.noise not in NOISE_KINDS:
            _fail("noise", f"one of {NOISE_KINDS}", self.noise)
        _check(self, "ou_beta", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "ou_sigma", lambda v: v >= 0, ">= 0")
        _check(self, "ou_mean", lambda v: True, "finite")
        _check(self, "gauss_sigma0_sq", lambda v: v >= 0, ">= 0")
        _check(self, "gauss_delta", lambda v: v >= 0, ">= 0")
        if not isinstance(self.twin_critics, bool):
            _fail("twin_critics", "a bool", self.twin_critics)
        _check(self, "policy_delay", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "target_policy_noise", lambda v: v >= 0, ">= 0")
        _check(self, "target_noise_clip", lambda v: v >= 0, ">= 0")


def _fail(name: str, what: str, value: object) -> None:
    raise ConfigError(f"LearnerConfig.{name} must be {what}, got {value!r}")


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _check(
    cfg: LearnerConfig, name: str, ok: Callable[[Any], bool], what: str, integer: bool = False
) -> None:
    v = getattr(cfg, name)
    kind_ok = _is_int(v) if integer else (_is_int(v) or isinstance(v, float | np.floating))
    if not kind_ok or not math.isfinite(v) or not ok(v):
        _fail(name, ("an int " if integer else "") + what, v)
