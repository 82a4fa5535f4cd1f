"""Hyperparameters of one learning agent, one config class per family of learners, validated.

``LearnerConfig(algo=..., **fields)`` builds the config of ``algo``'s class: DDPGConfig,
MNDDPGConfig or TD3Config (OffPolicyConfig: the actor-critic learner of actor_critic.py),
SACConfig (sac.py) or PPOConfig (ppo.py); every one is a LearnerConfig, and each holds the
fields its learner reads, with that algorithm's defaults. A field of another family is refused
in one line naming it, unless it is unset (None) or one the single config these classes
replaced gave every algorithm: those a family does not use but let change (a ``[learner]``
table shared by the algorithms of a study sets them: :attr:`LearnerConfig.INERT`) are kept as
given in ``inert``, the others must have the one value the family runs with
(:attr:`LearnerConfig.FIXED`). So every config.json's ``learners`` tables keep loading, and
:meth:`LearnerConfig.to_dict` writes their layout (:data:`LEARNER_FIELDS`, other families'
fields as given, else at their fixed value or None).

Values: docs/model.md §4.1 (learning), §4.2 (noise), §4.4 (TD3, SAC, PPO). [P] paper, [R] our
reconstruction.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NoReturn, TypeVar

import numpy as np

from uavtrack.agents.noise import NOISE_KINDS
from uavtrack.errors import ConfigError
from uavtrack.limits import HIDDEN_LAYERS, HIDDEN_WIDTH, LEARNER

ALGOS = ("ddpg", "mn-ddpg", "td3", "ppo", "sac")
THIN_MATMULS = ("torch", "numpy")  # networks.THIN_MATMULS (no import: networks needs torch)

LEARNER_FIELDS = (
    "algo", "hidden", "actor_lr", "critic_lr", "gamma", "tau", "batch_size", "buffer_size",
    "learning_starts", "start_when_full", "critic_warmup", "noise", "ou_beta", "ou_sigma",
    "ou_mean", "gauss_sigma0_sq", "gauss_delta", "twin_critics", "policy_delay",
    "target_policy_noise", "target_noise_clip", "n_worlds", "n_steps", "n_epochs",
    "minibatch_size", "lr", "clip_range", "clip_range_vf", "gae_lambda", "ent_coef", "vf_coef",
    "max_grad_norm", "log_std_init", "normalize_obs", "learn_ent_coef", "target_entropy",
    "thin_matmul")
"""Every field of every family, in the order of a config.json ``learners`` table (that of the
single LearnerConfig the families replaced)."""


class _ByAlgo(type):
    """Calling a config class builds the class of its ``algo`` (one of the class's own
    algorithms), with the other families' fields sorted out (LearnerConfig.own_fields)."""

    algo: str  # the class's default algorithm (its dataclass default)

    def __call__(cls, *args: Any, **fields: Any) -> Any:
        algo = fields.get("algo", args[0] if args else cls.algo)
        family = FAMILIES.get(algo) if isinstance(algo, str) else None
        if family is None or not issubclass(family, cls):
            allowed = ALGOS if family is None else tuple(
                a for a in ALGOS if issubclass(FAMILIES[a], cls))
            _fail("algo", f"one of {allowed}" + ("" if family is None else
                  f" for a {cls.__name__} (build a new LearnerConfig to change the algorithm)"),
                  algo)
        return type.__call__(family, *args, **family.own_fields(fields))


@dataclass(frozen=True)
class LearnerConfig(metaclass=_ByAlgo):
    """What every learner's config has; ``LearnerConfig(algo=..., **fields)`` builds the config
    of algo's family (module docstring). Networks 64-64 [P]."""

    algo: str = "mn-ddpg"
    hidden: tuple[int, ...] = (64, 64)
    gamma: float = 0.99
    # Speed (ddpg, mn-ddpg, td3, sac on CPU): "numpy" runs the products with <= 4 output
    # columns (output layers, their weight gradients, the action gradient) through NumPy's
    # BLAS instead of torch.bmm: faster (docs/model.md §4.7), other float rounding, so not
    # bit for bit the default "torch"; agents in a group still match themselves alone.
    thin_matmul: str = "torch"
    # Fields of other families this config was given and keeps for config.json and the run's
    # identity (INERT), as (name, value) pairs in LEARNER_FIELDS order: they change nothing
    # its learner computes.
    inert: tuple[tuple[str, Any], ...] = ()

    KEYS: ClassVar[tuple[str, ...]] = LEARNER_FIELDS
    """What ``LearnerConfig(**fields)`` takes (uavtrack.options.config_keys)."""
    FIXED: ClassVar[Mapping[str, Any]] = {}
    """The LEARNER_FIELDS this family does not hold but the single config gave it, at the one
    value it runs with: what :meth:`to_dict` writes, and all a config may set them to."""
    FIXED_WHY: ClassVar[str] = ""
    """Why FIXED's values cannot change (the end of the error that says so)."""
    INERT: ClassVar[frozenset[str]] = frozenset()
    """The FIXED fields that a config may give another value, kept in ``inert``."""

    @property
    def twin_critics(self) -> bool:
        """Whether the learner has two critics (a network shape; a field of OffPolicyConfig)."""
        return bool(self.FIXED.get("twin_critics", False))

    def __post_init__(self) -> None:
        _check_hidden(self)
        _check(self, "gamma")
        for name, value in self.inert:
            _check_inert(name, value)
        if self.thin_matmul not in THIN_MATMULS:
            _fail("thin_matmul", f"one of {THIN_MATMULS}", self.thin_matmul)

    @classmethod
    def own_fields(cls, fields: Mapping[str, Any]) -> dict[str, Any]:
        """``fields`` with those of other families sorted out: unset (None) or at their FIXED
        value, dropped; an INERT one of another value, moved into ``inert``; any other, a
        ConfigError naming it. Names of no family are left in."""
        own = _field_names(cls)
        foreign = {n: v for n, v in fields.items()
                   if n not in own and n in LEARNER_FIELDS and v is not None}
        algo = fields.get("algo", cls.algo)
        inert = dict(fields.get("inert", ()))
        inert.update((n, v) for n, v in foreign.items() if cls._keeps(n, v, algo))
        kept = {n: v for n, v in fields.items() if n in own or n not in LEARNER_FIELDS}
        if inert:
            kept["inert"] = tuple((n, inert[n]) for n in LEARNER_FIELDS if n in inert)
        return kept

    @classmethod
    def _keeps(cls, name: str, value: Any, algo: str) -> bool:
        """Whether another family's field ``name`` (not None) goes into ``inert``: an INERT
        field not at its FIXED value; a FIXED one at its value is dropped, else refused."""
        if name not in cls.FIXED:
            owners = " or ".join(repr(a) for a in ALGOS if name in _field_names(FAMILIES[a]))
            _fail(name, f"unset: it applies to algo {owners} only, not {algo!r}", value)
        fixed = cls.FIXED[name]
        if name in cls.INERT:
            return not (value == fixed and type(value) is type(fixed))
        if value != fixed or isinstance(value, bool) != isinstance(fixed, bool):
            _fail(name, f"{fixed!r} (or unset) for algo {algo!r}, which {cls.FIXED_WHY}", value)
        return False

    def to_dict(self) -> dict[str, Any]:
        """Every LEARNER_FIELDS entry, in that order: this config's fields, the others as given
        (``inert``), else at their FIXED value or None (the layout of config.json's
        ``learners`` tables)."""
        own, inert = dataclasses.asdict(self), dict(self.inert)
        return {n: own[n] if n in own else inert.get(n, self.FIXED.get(n))
                for n in LEARNER_FIELDS}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearnerConfig:
        """The config a :meth:`to_dict` table (a config.json ``learners`` entry) describes."""
        return cls(**data)


@dataclass(frozen=True)
class ReplayConfig(LearnerConfig):
    """What the learners with a replay buffer share (BatchedLearner: ddpg, mn-ddpg, td3, sac).
    Defaults [R]: tau, batch, buffer, learning_starts (docs/model.md §4.1)."""

    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 100_000
    learning_starts: int = 2000  # updates once the buffer holds more than this (as SB3)
    start_when_full: bool = False  # the paper's option: updates start once the buffer is full

    @property
    def noise(self) -> str:
        """The exploration noise's kind (NOISE_KINDS; a field of OffPolicyConfig)."""
        return str(self.FIXED["noise"])

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("tau", "batch_size", "buffer_size", "learning_starts"):
            _check(self, name)
        if self.batch_size > self.buffer_size:
            # A batch is drawn from the replay buffer, which never holds more than its size.
            _fail("batch_size", f"at most buffer_size = {self.buffer_size} (a batch is drawn "
                  "from the replay buffer, which holds no more)", self.batch_size)
        _check_bool("start_when_full", self.start_when_full)


@dataclass(frozen=True)
class OffPolicyConfig(ReplayConfig):
    """DDPG, MN-DDPG and TD3 (actor_critic.py): MN-DDPG's defaults (MNDDPGConfig), overridden
    per algorithm by DDPGConfig and TD3Config. Defaults [R] unless noted: lr (docs/model.md
    §4.1); OU beta 0.1, sigma 0.2 [P], mean 0 [R]; mn-ddpg: OU + decaying Gaussian,
    sigma2(0)^2 = 0.5, delta = 0.001 [P]."""

    algo: str = "mn-ddpg"
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    # Critic updates before the actor's first (0: none): a fresh critic under a carried actor
    # (a shipped policy holds the actor only) first learns its values.
    critic_warmup: int = 0
    noise: str = "mixed"  # "ou" | "gaussian" | "mixed" | "none"
    ou_beta: float = 0.1
    ou_sigma: float = 0.2
    ou_mean: float = 0.0
    gauss_sigma0_sq: float = 0.5
    gauss_delta: float = 0.001
    twin_critics: bool = False
    policy_delay: int = 1
    target_policy_noise: float = 0.0
    target_noise_clip: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("actor_lr", "critic_lr", "critic_warmup"):
            _check(self, name)
        if self.noise not in NOISE_KINDS:
            _fail("noise", f"one of {NOISE_KINDS}", self.noise)
        for name in ("ou_beta", "ou_sigma", "ou_mean", "gauss_sigma0_sq", "gauss_delta"):
            _check(self, name)
        _check_bool("twin_critics", self.twin_critics)
        for name in ("policy_delay", "target_policy_noise", "target_noise_clip"):
            _check(self, name)


@dataclass(frozen=True)
class MNDDPGConfig(OffPolicyConfig):
    """MN-DDPG: OffPolicyConfig's defaults are its own."""


@dataclass(frozen=True)
class DDPGConfig(OffPolicyConfig):
    """DDPG: OU noise only, the classic DDPG choice [R]; the Gaussian values are the paper's,
    used if noise is switched to "gaussian"/"mixed"."""

    algo: str = "ddpg"
    noise: str = "ou"


@dataclass(frozen=True)
class TD3Config(OffPolicyConfig):
    """TD3: twin critics, policy delay 2, target smoothing 0.2 clipped at 0.5 (Fujimoto et
    al., SB3 defaults) and constant Gaussian exploration with std 0.1 (sigma0_sq 0.01, delta 0,
    the usual SB3 setup) [R]."""

    algo: str = "td3"
    noise: str = "gaussian"
    gauss_sigma0_sq: float = 0.01
    gauss_delta: float = 0.0
    twin_critics: bool = True
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5


def _defaults(cls: type, names: tuple[str, ...]) -> dict[str, Any]:
    """The dataclass defaults of ``cls``'s fields ``names``."""
    return {f.name: f.default for f in dataclasses.fields(cls) if f.name in names}


_UNUSED_BY_SAC_AND_PPO = _defaults(OffPolicyConfig, (
    "actor_lr", "critic_lr", "critic_warmup", "ou_beta", "ou_sigma", "ou_mean", "policy_delay",
    "target_policy_noise", "target_noise_clip"))
"""The off-policy learners' fields SAC and PPO do not hold, at OffPolicyConfig's defaults."""


@dataclass(frozen=True)
class SACConfig(ReplayConfig):
    """SAC (sac.py, docs/model.md §4.4 "SAC"): SB3's SAC defaults [R]: one learning rate 3e-4
    for actor, critic and entropy coefficient, twin critics, entropy coefficient learned from
    1.0 toward the target entropy -|A|; it explores by sampling its policy, with a standard
    normal eps (the "gaussian" noise stream at variance 1: FIXED)."""

    algo: str = "sac"
    lr: float = 3e-4
    # The entropy coefficient alpha: its initial value when learned, else its fixed value.
    ent_coef: float = 1.0
    learn_ent_coef: bool = True  # tune alpha toward target_entropy (SB3's ent_coef="auto")
    target_entropy: float | None = None  # None: -act_dim (SB3's "auto")

    FIXED: ClassVar[Mapping[str, Any]] = {
        **_UNUSED_BY_SAC_AND_PPO, "noise": "gaussian", "gauss_sigma0_sq": 1.0,
        "gauss_delta": 0.0, "twin_critics": True}
    FIXED_WHY: ClassVar[str] = ("explores by sampling its policy, has twin critics, one lr and "
                                "no policy delay, target smoothing or critic warm-up")
    INERT: ClassVar[frozenset[str]] = frozenset(
        {"actor_lr", "critic_lr", "ou_beta", "ou_sigma", "ou_mean"})

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(self, "lr")
        _check(self, "ent_coef")
        if self.ent_coef == 0:  # alpha is learned as log(alpha), and a fixed 0 is no SAC
            _fail("ent_coef", "> 0 for algo 'sac'", self.ent_coef)
        _check_bool("learn_ent_coef", self.learn_ent_coef)
        if self.target_entropy is not None:
            _check(self, "target_entropy")


@dataclass(frozen=True)
class PPOConfig(LearnerConfig):
    """PPO (ppo.py, docs/model.md §4.4 "PPO"): SB3's PPO defaults [R] for lr, epochs, clip
    range, GAE lambda, entropy and value coefficients, gradient norm and log-std; many worlds
    per agent and short rollouts instead of SB3's 1 x 2048 steps, with minibatches of 512
    instead of 64 (measured: docs/model.md)."""

    algo: str = "ppo"
    # Worlds per agent, steps per world and rollout, passes over it, minibatch size (must
    # divide n_worlds * n_steps), Adam's lr.
    n_worlds: int = 64
    n_steps: int = 64
    n_epochs: int = 10
    minibatch_size: int = 512
    lr: float = 3e-4
    clip_range: float = 0.2
    clip_range_vf: float | None = None  # None: no value clipping (SB3's default)
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = 0.0
    normalize_obs: bool = True  # running mean/var of the observations, as VecNormalize

    FIXED: ClassVar[Mapping[str, Any]] = {
        **_UNUSED_BY_SAC_AND_PPO, **_defaults(ReplayConfig, (
            "tau", "batch_size", "buffer_size", "learning_starts", "start_when_full")),
        "noise": "none",
        "gauss_sigma0_sq": 0.0, "gauss_delta": 0.0, "twin_critics": False}
    FIXED_WHY: ClassVar[str] = ("learns on policy: no replay, exploration noise, critics or "
                                "target networks")
    INERT: ClassVar[frozenset[str]] = frozenset(FIXED) - {"critic_warmup", "twin_critics"}

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("n_worlds", "n_steps", "n_epochs", "minibatch_size", "lr", "clip_range"):
            _check(self, name)
        if self.clip_range_vf is not None:
            _check(self, "clip_range_vf")
        for name in ("gae_lambda", "ent_coef", "vf_coef", "max_grad_norm", "log_std_init"):
            _check(self, name)
        _check_bool("normalize_obs", self.normalize_obs)
        rollout = int(self.n_worlds) * int(self.n_steps)  # checked above
        if rollout % int(self.minibatch_size) != 0:
            _fail("minibatch_size", f"a divisor of n_worlds * n_steps = {rollout}",
                  self.minibatch_size)


FAMILIES: dict[str, type[LearnerConfig]] = {
    "ddpg": DDPGConfig, "mn-ddpg": MNDDPGConfig, "td3": TD3Config, "ppo": PPOConfig,
    "sac": SACConfig}
"""The config class of each algorithm."""


F = TypeVar("F", bound=LearnerConfig)


def configs_of(family: type[F], cfgs: Sequence[LearnerConfig], what: str) -> list[F]:
    """``cfgs``, each a ``family`` config (ConfigError naming the first that is not, for
    ``what``, e.g. "PPO's loop")."""
    bad = next((c.algo for c in cfgs if not isinstance(c, family)), None)
    if bad is not None:
        algos = [a for a in ALGOS if issubclass(FAMILIES[a], family)]
        raise ConfigError(f"{what} trains algo {' or '.join(map(repr, algos))} agents, got "
                          f"{bad!r}")
    return [c for c in cfgs if isinstance(c, family)]


def _field_names(cls: type) -> set[str]:
    """The LEARNER_FIELDS a config class holds."""
    return {f.name for f in dataclasses.fields(cls)} & set(LEARNER_FIELDS)


def _check_inert(name: str, value: Any) -> None:
    """Another family's field kept in ``inert``: checked as that family checks it."""
    if name == "noise":
        if value not in NOISE_KINDS:
            _fail("noise", f"one of {NOISE_KINDS}", value)
    elif name == "start_when_full":
        _check_bool(name, value)
    else:
        _check_value(name, value)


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


def _fail(name: str, what: str, value: object) -> NoReturn:
    raise ConfigError(f"LearnerConfig.{name} must be {what}, got {value!r}")


def _check_bool(name: str, value: object) -> None:
    if not isinstance(value, bool):
        _fail(name, "a bool", value)


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _check(cfg: LearnerConfig, name: str) -> None:
    """Field ``name`` in its range (uavtrack.limits.LEARNER), else "must be <range>"."""
    _check_value(name, getattr(cfg, name))


def _check_value(name: str, v: Any) -> None:
    rng = LEARNER[name]
    plain = int(v) if _is_int(v) else float(v) if isinstance(v, np.floating) else v
    if rng.problem(plain) is not None:
        _fail(name, rng.describe(), v)


ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    a: {n: v for n, v in dataclasses.asdict(FAMILIES[a]()).items() if n in LEARNER_FIELDS}
    for a in ALGOS}
"""Each algorithm's default config, field by field (its class's defaults)."""
