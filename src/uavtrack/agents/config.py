"""Hyperparameters of one learning agent (DDPG, MN-DDPG, TD3): defaults per algorithm, validated.

Values: docs/model.md §4.1 (learning), §4.2 (noise), §4.4 (TD3). [P] paper, [R] our reconstruction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.agents.noise import NOISE_KINDS
from uavtrack.errors import ConfigError
from uavtrack.limits import HIDDEN_LAYERS, HIDDEN_WIDTH, LEARNER

ALGOS = ("ddpg", "mn-ddpg", "td3", "ppo", "sac")
THIN_MATMULS = ("torch", "numpy")  # networks.THIN_MATMULS (no import: networks needs torch)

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
    # ppo (agents/ppo.py, docs/model.md §4.4 "PPO"): SB3's PPO defaults [R] for lr, epochs,
    # clip range, GAE lambda, entropy and value coefficients, gradient norm and log-std; many
    # worlds per agent and short rollouts instead of SB3's 1 x 2048 steps, with minibatches
    # of 512 instead of 64 (measured: docs/model.md); the off-policy fields are unused.
    "ppo": dict(noise="none", gauss_sigma0_sq=0.0, gauss_delta=0.0, twin_critics=False,
                policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0,
                n_worlds=64, n_steps=64, n_epochs=10, minibatch_size=512, lr=3e-4,
                clip_range=0.2, gae_lambda=0.95, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                log_std_init=0.0, normalize_obs=True),
    # sac (agents/sac.py, docs/model.md §4.4 "SAC"): SB3's SAC defaults [R]: one learning rate
    # 3e-4 for actor, critic and entropy coefficient, twin critics, entropy coefficient learned
    # from 1.0 toward the target entropy -|A| (target_entropy None); it explores by sampling
    # its policy, with a standard normal eps (the "gaussian" noise stream at variance 1). The
    # noise and TD3 fields are fixed at these values (SAC_FIXED); actor_lr, critic_lr unused.
    "sac": dict(noise="gaussian", gauss_sigma0_sq=1.0, gauss_delta=0.0, twin_critics=True,
                policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0, lr=3e-4,
                ent_coef=1.0, learn_ent_coef=True),
}
SAC_FIXED = ("noise", "gauss_sigma0_sq", "gauss_delta", "twin_critics", "policy_delay",
             "target_policy_noise", "target_noise_clip")
"""LearnerConfig fields that SAC does not let change from ALGO_DEFAULTS["sac"]."""
SAC_FIELDS = ("learn_ent_coef", "target_entropy")
"""LearnerConfig fields of SAC only (it also uses lr and ent_coef): None for the others."""
PPO_FIELDS = ("n_worlds", "n_steps", "n_epochs", "minibatch_size", "lr", "clip_range",
              "clip_range_vf", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm",
              "log_std_init", "normalize_obs")
"""LearnerConfig fields of PPO only: None (unused) for the other algorithms."""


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
    # Critic updates before the actor's first (ddpg, mn-ddpg, td3; 0: none): a fresh critic
    # under a carried actor (a shipped policy holds the actor only) first learns its values.
    critic_warmup: int = 0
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
    # PPO only (None for the others; ALGO_DEFAULTS["ppo"]). Worlds per agent, steps per world
    # and rollout, passes over it, minibatch size (must divide n_worlds * n_steps), Adam's lr.
    n_worlds: int | None = None
    n_steps: int | None = None
    n_epochs: int | None = None
    minibatch_size: int | None = None
    lr: float | None = None
    clip_range: float | None = None
    clip_range_vf: float | None = None  # None: no value clipping (SB3's default)
    gae_lambda: float | None = None
    ent_coef: float | None = None
    vf_coef: float | None = None
    max_grad_norm: float | None = None
    log_std_init: float | None = None
    normalize_obs: bool | None = None  # running mean/var of the observations, as VecNormalize
    # SAC only (None for the others; ALGO_DEFAULTS["sac"]); SAC also uses lr (actor, critic and
    # entropy coefficient) and ent_coef (the entropy coefficient alpha: its initial value when
    # learned, else its fixed value). learn_ent_coef: tune alpha toward target_entropy (SB3's
    # ent_coef="auto"); target_entropy None: -act_dim (SB3's "auto").
    learn_ent_coef: bool | None = None
    target_entropy: float | None = None
    # Speed (ddpg, mn-ddpg, td3, sac on CPU): "numpy" runs the products with <= 4 output
    # columns (output layers, their weight gradients, the action gradient) through NumPy's
    # BLAS instead of torch.bmm: faster (docs/model.md §4.7), other float rounding, so not
    # bit for bit the default "torch"; agents in a group still match themselves alone.
    thin_matmul: str = "torch"

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            _fail("algo", f"one of {ALGOS}", self.algo)
        for name, value in ALGO_DEFAULTS[self.algo].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        _check_hidden(self)
        _check_updates(self)
        if self.noise not in NOISE_KINDS:
            _fail("noise", f"one of {NOISE_KINDS}", self.noise)
        _check(self, "ou_beta")
        _check(self, "ou_sigma")
        _check(self, "ou_mean")
        _check(self, "gauss_sigma0_sq")
        _check(self, "gauss_delta")
        if not isinstance(self.twin_critics, bool):
            _fail("twin_critics", "a bool", self.twin_critics)
        _check(self, "policy_delay")
        _check(self, "target_policy_noise")
        _check(self, "target_noise_clip")
        if self.thin_matmul not in THIN_MATMULS:
            _fail("thin_matmul", f"one of {THIN_MATMULS}", self.thin_matmul)
        _check_ppo(self)
        _check_sac(self)


def _check_hidden(cfg: LearnerConfig) -> None:
    """``hidden``: a list becomes the tuple; at most HIDDEN_LAYERS layers of HIDDEN_WIDTH."""
    hidden = cfg.hidden
    if isinstance(hidden, list):
        hidden = tuple(hidden)
        object.__setattr__(cfg, "hidden", hidden)
    if (
        not isinstance(hidden, tuple)
        or not hidden
        or not all(_is_int(h) and h >= 1 for h in hidden)
    ):
        _fail("hidden", "a non-empty tuple of positive ints", hidden)
    if len(hidden) > HIDDEN_LAYERS or any(h > (HIDDEN_WIDTH.high or 0) for h in hidden):
        _fail("hidden", f"at most {HIDDEN_LAYERS} layers of at most "
              f"{HIDDEN_WIDTH.high:g} units", hidden)


def _check_updates(cfg: LearnerConfig) -> None:
    """The learning rates, discount and the replay's sizes and start."""
    for name in ("actor_lr", "critic_lr", "gamma", "tau", "batch_size", "buffer_size",
                 "learning_starts", "critic_warmup"):
        _check(cfg, name)
    if cfg.algo != "ppo" and cfg.batch_size > cfg.buffer_size:
        # A batch is drawn from the replay buffer, which never holds more than its size.
        _fail("batch_size", f"at most buffer_size = {cfg.buffer_size} (a batch is drawn "
              "from the replay buffer, which holds no more)", cfg.batch_size)
    if cfg.critic_warmup and cfg.algo in ("sac", "ppo"):
        _fail("critic_warmup", f"0 for algo {cfg.algo!r} (it holds the actor of ddpg, "
              "mn-ddpg and td3)", cfg.critic_warmup)
    if not isinstance(cfg.start_when_full, bool):
        _fail("start_when_full", "a bool", cfg.start_when_full)


def _check_ppo(cfg: LearnerConfig) -> None:
    """The PPO fields: set (by ALGO_DEFAULTS) and valid for ppo, unset for the others."""
    if cfg.algo != "ppo":
        # lr and ent_coef are SAC's too (set by its defaults, checked by _check_sac)
        for name in (n for n in PPO_FIELDS if n not in ALGO_DEFAULTS[cfg.algo]):
            if getattr(cfg, name) is not None:
                _fail(name, f"unset: it applies to algo 'ppo' only, not {cfg.algo!r}",
                      getattr(cfg, name))
        return
    for name in ("n_worlds", "n_steps", "n_epochs", "minibatch_size"):
        _check(cfg, name)
    _check(cfg, "lr")
    _check(cfg, "clip_range")
    if cfg.clip_range_vf is not None:
        _check(cfg, "clip_range_vf")
    _check(cfg, "gae_lambda")
    _check(cfg, "ent_coef")
    _check(cfg, "vf_coef")
    _check(cfg, "max_grad_norm")
    _check(cfg, "log_std_init")
    if not isinstance(cfg.normalize_obs, bool):
        _fail("normalize_obs", "a bool", cfg.normalize_obs)
    n_worlds, n_steps, minibatch = (int(getattr(cfg, n)) for n in
                                    ("n_worlds", "n_steps", "minibatch_size"))  # checked above
    rollout = n_worlds * n_steps
    if rollout % minibatch != 0:
        _fail("minibatch_size", f"a divisor of n_worlds * n_steps = {rollout}",
              cfg.minibatch_size)


def _check_sac(cfg: LearnerConfig) -> None:
    """The SAC fields: valid for sac, unset for the others; SAC_FIXED as SAC's defaults."""
    if cfg.algo != "sac":
        for name in SAC_FIELDS:
            if getattr(cfg, name) is not None:
                _fail(name, f"unset: it applies to algo 'sac' only, not {cfg.algo!r}",
                      getattr(cfg, name))
        return
    for name in SAC_FIXED:
        want = ALGO_DEFAULTS["sac"][name]
        if getattr(cfg, name) != want:
            _fail(name, f"{want!r} (or unset) for algo 'sac', which explores by sampling its "
                  "policy and has no policy delay or target smoothing", getattr(cfg, name))
    _check(cfg, "lr")
    _check(cfg, "ent_coef")
    if cfg.ent_coef == 0:  # alpha is learned as log(alpha), and a fixed 0 is no SAC
        _fail("ent_coef", "> 0 for algo 'sac'", cfg.ent_coef)
    if not isinstance(cfg.learn_ent_coef, bool):
        _fail("learn_ent_coef", "a bool", cfg.learn_ent_coef)
    if cfg.target_entropy is not None:
        _check(cfg, "target_entropy")


def _fail(name: str, what: str, value: object) -> None:
    raise ConfigError(f"LearnerConfig.{name} must be {what}, got {value!r}")


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _check(cfg: LearnerConfig, name: str) -> None:
    """Field ``name`` in its range (uavtrack.limits.LEARNER), else "must be <range>"."""
    v, rng = getattr(cfg, name), LEARNER[name]
    plain = int(v) if _is_int(v) else float(v) if isinstance(v, np.floating) else v
    if rng.problem(plain) is not None:
        _fail(name, rng.describe(), v)
