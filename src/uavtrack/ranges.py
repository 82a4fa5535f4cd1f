"""The range of every numeric setting (:data:`WORLD`, :data:`LEARNER`, :data:`TRAIN`,
:data:`SAFETY`, :data:`FALLBACK`, :data:`OPTIONS`), refused before any work with the setting
that names it. ``uavtrack.limits`` re-exports every name here.

Each bound says why it is there (its ``why``). Physical bounds come from the model
(docs/model.md): speeds, accelerations, distances and times far past any UAV, so that no valid
setting can overflow float64 (or the float32 observation) during an episode; counts are capped
where an array is indexed by them (int64) or where a larger one can only be a typo. Every bound
leaves every value of the shipped presets, the configs under docs/results and the tests valid.
Config classes check their fields with :func:`check_range`; command-line options with the same
ranges (``uavtrack.cli.common``), so a setting has one limit wherever it is given.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from uavtrack.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """The values a numeric setting may take: ``low`` <= v <= ``high`` (``<`` where open),
    finite, an integer if ``integer``; ``why`` says why the bounds are where they are."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    unit: str = ""
    why: str = ""
    whole: bool = False
    """Errors state the whole interval ("must be in [0, 1)": a probability, a fraction), not
    the bound crossed ("must be >= 0", "must be at most 1000": a physical quantity)."""

    def describe(self) -> str:
        """The range as an error message states it: "> 0", "in (0, 1]", "an int >= 1"."""
        kind = "an int " if self.integer else ""
        if self.low is not None and self.high is not None:
            return (f"{kind}in {'(' if self.low_open else '['}{_num(self.low)}, "
                    f"{_num(self.high)}{')' if self.high_open else ']'}{self.unit}")
        if self.low is not None:
            return f"{kind}{'>' if self.low_open else '>='} {_num(self.low)}{self.unit}"
        if self.high is not None:
            return f"{kind}{'<' if self.high_open else '<='} {_num(self.high)}{self.unit}"
        return f"{kind}finite".strip()

    def problem(self, value: object) -> str | None:
        """Why ``value`` is not in the range ("must be ..."), or None if it is."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be an integer" if self.integer else "must be a number"
        if self.integer and not isinstance(value, int):
            return "must be an integer"
        if isinstance(value, float) and not math.isfinite(value):
            return "must be finite"
        low, high = self.low, self.high
        below = low is not None and (value < low or (self.low_open and value == low))
        above = high is not None and (value > high or (self.high_open and value == high))
        if self.whole and (below or above):
            return f"must be {self.describe().removeprefix('an int ')}"
        if below and low is not None:
            if low > 0 and value <= 0:  # the sign first: "must be > 0" says more than "at least"
                return "must be > 0"
            if low == 0:
                return f"must be {'>' if self.low_open else '>='} 0"
            return f"must be {'above' if self.low_open else 'at least'} {_num(low)}{self.unit}"
        if above and high is not None:
            reason = f" ({self.why})" if self.why else ""
            return (f"must be {'below' if self.high_open else 'at most'} {_num(high)}"
                    f"{self.unit}{reason}")
        return None


def _num(x: float) -> str:
    """A bound as messages print it: 1, 0.5, 1e+06, 6.28319; an integer that ``g`` would
    round (2**63 - 1) in full."""
    if isinstance(x, int) and int(float(f"{x:g}")) != x:
        return str(x)
    return f"{x:g}"


def check_range(owner: str, name: str, value: object, rng: Range) -> None:
    """ConfigError ``OWNER.NAME must be ..., got VALUE`` unless ``value`` is in ``rng``."""
    check_value(f"{owner}.{name}", value, rng)


def check_value(label: str, value: object, rng: Range) -> None:
    """ConfigError ``LABEL must be ..., got VALUE`` unless ``value`` is in ``rng``."""
    why = rng.problem(value)
    if why is not None:
        raise ConfigError(f"{label} {why}, got {value!r}")


def check_ranges(owner: str, obj: object, ranges: Mapping[str, Range]) -> None:
    """:func:`check_range` for every field of ``obj`` named in ``ranges`` (None: unset, fine).

    A field given as -0.0 becomes 0.0 (``obj`` is a config dataclass, frozen or not): a draw
    uniform in [-x, x] refuses x = -0.0 (its high end below its low end)."""
    for name, rng in ranges.items():
        value = getattr(obj, name)
        if value is not None:
            check_range(owner, name, value, rng)
            if isinstance(value, float) and value == 0.0 and math.copysign(1.0, value) < 0:
                object.__setattr__(obj, name, 0.0)


MAX_COUNT = 10**15
"""Most of any count (steps, intervals, buffer rows, episodes of an evaluation): above it a
value can only be a typo, and every count below stays exact in float64 (2**53 = 9.0e15) and in
the int64 arrays that hold them. What would not fit in memory is refused by the size checks
below, whatever its range."""
MAX_EPISODES = 10**9
"""Most training episodes per agent: the run keeps one return per episode and agent (8 bytes),
and a billion episodes is centuries of training at this world's speed."""
MAX_SEED = 2**63 - 1
"""Largest seed: seeds are stored in int64 arrays (checkpoints, metrics) and feed NumPy's and
torch's generators, which take 64-bit seeds."""
SPEED_MAX = 1000.0
"""m/s: three times the speed of sound, past any UAV or ground target (the model's are 10-40);
positions after an episode stay far inside float32's range."""
ACCEL_MAX = 1000.0
"""m/s^2: 100 g, past any airframe (the model's a_max is 5)."""
TURN_MAX = 2 * math.pi
"""rad/s: a full turn each second, past any fixed-wing (the model's pi/4) or ground target."""
DISTANCE_MAX = 1e6
"""m: 1000 km, past any sensor, obstacle field or start distance; float32 observations still
resolve 0.1 m there."""
TIME_MAX = 1e9
"""s: 31 years, past any segment, correlation time or actuator response; seconds / dt stays an
exact step count, and Gauss-Markov and lag factors exp(-dt / T) stay representable."""
REWARD_MAX = 1e6
"""Largest reward weight or penalty magnitude: a return of 400 steps of it, and the critic's
squared error of such returns, stay far inside float32."""
NOISE_MAX = 100.0
"""Largest exploration noise scale: actions lie in [-1, 1]; noise a hundred times larger is
only saturation."""

_POS = Range(0.0, None, low_open=True)
_NONNEG = Range(0.0)
_FRACTION = Range(0.0, 1.0, whole=True)


def _pos(high: float, unit: str = "", why: str = "") -> Range:
    return Range(0.0, high, low_open=True, unit=unit, why=why)


def _nonneg(high: float, unit: str = "", why: str = "") -> Range:
    return Range(0.0, high, unit=unit, why=why)


_SPEED = "past any UAV or target"
_DIST = "1000 km: past any sensor or obstacle field"
_TIME = "31 years: past any time scale of the model"
_ANGLE = "+-180 degrees covers every direction"

MAX_TEAM = 16
"""Most UAVs or targets of a team world."""
_TEAM = ("the optimal assignment enumerates injective maps, and the neighbour observations "
         "grow with the team")

WORLD: dict[str, Range] = {
    # ``dt``: steps are counted as round(seconds / dt), so dt must stay well above 0; above 1 s
    # a UAV at 40 m/s moves past a 10 m obstacle between two range readings.
    "dt": Range(1e-6, 1.0, unit=" s", why="a step longer than a second skips over obstacles"),
    "max_steps": Range(1, 10_000_000, integer=True,
                       why="11.6 days at dt 0.1 s; per-step rows are also checked against "
                           "memory"),
    "uav_speed0": _pos(SPEED_MAX, why=_SPEED), "v_min": _nonneg(SPEED_MAX, why=_SPEED),
    "v_max": _pos(SPEED_MAX, why=_SPEED), "a_max": _pos(ACCEL_MAX, why="100 g"),
    "omega_max": _pos(TURN_MAX, why="a full turn per second"),
    # 1 nm/s: speed * dt (dt >= 1e-6) stays far from underflow; slower targets are caught by
    # obstacle placement's path limit (config.py)
    "target_speed": Range(1e-9, SPEED_MAX, why=_SPEED), "segment_min": _pos(TIME_MAX, why=_TIME),
    "segment_max": _nonneg(TIME_MAX, why=_TIME),
    "target_omega_max": _nonneg(TURN_MAX, why="a full turn per second"),
    "ct_probability": _FRACTION,
    "num_obstacles": Range(0, 10_000, integer=True,
                           why="obstacle placement checks every pair; far past any clutter"),
    "obstacle_radius_min": _nonneg(DISTANCE_MAX, why=_DIST),
    "obstacle_radius_max": _nonneg(DISTANCE_MAX, why=_DIST),
    "obstacle_along_min": _nonneg(DISTANCE_MAX, why=_DIST),
    "obstacle_along_max": _nonneg(DISTANCE_MAX, why=_DIST),
    "obstacle_lateral": _nonneg(DISTANCE_MAX, why=_DIST),
    "obstacle_gap": _nonneg(DISTANCE_MAX, why=_DIST),
    "sensor_range": _pos(DISTANCE_MAX, why=_DIST),
    "uav_heading_spread_deg": _nonneg(180.0, why=_ANGLE),
    "target_distance_min": _pos(DISTANCE_MAX, why=_DIST),
    "target_distance_max": _nonneg(DISTANCE_MAX, why=_DIST),
    "target_bearing_spread_deg": _nonneg(180.0, why=_ANGLE),
    "target_heading_spread_deg": _nonneg(180.0, why=_ANGLE),
    "detection_range": _pos(DISTANCE_MAX, why=_DIST),
    "eligible_distance": _pos(DISTANCE_MAX, why=_DIST),
    "xi1": _nonneg(REWARD_MAX, why="rewards must stay inside float32"),
    "xi2": _nonneg(REWARD_MAX, why="rewards must stay inside float32"),
    "lost_penalty": Range(-REWARD_MAX, REWARD_MAX, why="rewards must stay inside float32"),
    "collision_penalty": Range(-REWARD_MAX, REWARD_MAX, why="rewards must stay inside float32"),
    "observed_commands": Range(0, 10_000, integer=True, why="two observation values each"),
    # positions / scale enter the float32 observation: 1 mm keeps 1000 km inside its range
    "position_scale": Range(1e-3, DISTANCE_MAX, why=_DIST),
    # wind below v_min is a rule between fields (config.py): the UAV must make headway
    "wind_speed": _nonneg(SPEED_MAX, why=_SPEED),
    "distance_noise": _nonneg(DISTANCE_MAX, why=_DIST),
    # a bearing error of half a turn carries no bearing at all
    "bearing_noise": _nonneg(math.pi, why="half a turn: no bearing is left to measure"),
    "gust_intensity": _nonneg(SPEED_MAX, why=_SPEED), "gust_time": _pos(TIME_MAX, why=_TIME),
    "gnss_noise": _nonneg(DISTANCE_MAX, why=_DIST), "gnss_bias": _nonneg(DISTANCE_MAX, why=_DIST),
    "gnss_bias_time": _pos(TIME_MAX, why=_TIME),
    "miss_probability": Range(0.0, 1.0, high_open=True, whole=True),
    "miss_burst": Range(1.0, 1e6, why="a million steps: 28 hours at dt 0.1 s"),
    "beam_noise": _nonneg(DISTANCE_MAX, why=_DIST), "beam_dropout": _FRACTION,
    "actuator_lag": _nonneg(TIME_MAX, why=_TIME), "actuator_delay": _nonneg(TIME_MAX, why=_TIME),
    "brake_max": _nonneg(ACCEL_MAX, why="100 g"),
    "collision_margin": _nonneg(DISTANCE_MAX, why=_DIST),
    "cost_clearance": _pos(DISTANCE_MAX, why=_DIST),
    "target_accel_max": _nonneg(ACCEL_MAX, why="100 g"),
    "target_speed_min": Range(1e-9, SPEED_MAX, why=_SPEED),
    "target_speed_max": _nonneg(SPEED_MAX, why=_SPEED),
    "num_uavs": Range(1, MAX_TEAM, integer=True, why=_TEAM),
    "num_targets": Range(1, MAX_TEAM, integer=True, why=_TEAM),
    "separation": _pos(DISTANCE_MAX, why=_DIST),
    "team_neighbours": Range(0, MAX_TEAM - 1, integer=True, why="the other UAVs of a team"),
    "reassign_margin": _nonneg(DISTANCE_MAX, why=_DIST),
}
"""Every numeric WorldConfig field; [world.randomize] bounds obey the same ranges (each bound
is checked as the field's value)."""

# Adam moves each weight by about lr a step: rates above ~1 diverge within a few updates, a
# run that training stops with one "training stopped" line (exit 1, its last good checkpoint
# kept), so such a rate stays a valid request (a sweep may probe one); above 1e12 it can only
# be a typo.
LR_MAX = 1e12
_LR = _pos(LR_MAX, why="a larger learning rate can only be a typo")
_NOISE = _nonneg(NOISE_MAX, why="actions lie in [-1, 1]")
_COUNT = Range(1, MAX_COUNT, integer=True)
LEARNER: dict[str, Range] = {
    "actor_lr": _LR, "critic_lr": _LR, "lr": _LR,
    "gamma": Range(0.0, 1.0, low_open=True), "tau": Range(0.0, 1.0, low_open=True),
    "batch_size": _COUNT, "buffer_size": _COUNT,
    "learning_starts": Range(0, MAX_COUNT, integer=True),
    "critic_warmup": Range(0, MAX_COUNT, integer=True),
    "ou_beta": Range(0.0, 1.0, low_open=True), "ou_sigma": _NOISE,
    "ou_mean": Range(-NOISE_MAX, NOISE_MAX, why="actions lie in [-1, 1]"),
    "gauss_sigma0_sq": _nonneg(NOISE_MAX**2, why="actions lie in [-1, 1]"),
    "gauss_delta": _nonneg(1e6, why="a faster decay is none at all"),
    "policy_delay": _COUNT,
    "target_policy_noise": _NOISE, "target_noise_clip": _NOISE,
    "n_worlds": Range(1, 1_000_000, integer=True, why="worlds per agent, side by side"),
    "n_steps": _COUNT, "n_epochs": Range(1, 1_000_000, integer=True),
    "minibatch_size": _COUNT,
    "clip_range": _pos(10.0, why="a probability ratio clipped beyond 10 is not clipped"),
    "clip_range_vf": _pos(REWARD_MAX, why="values must stay inside float32"),
    "gae_lambda": _FRACTION,
    "ent_coef": _nonneg(1e3, why="the entropy bonus would drown every reward"),
    "vf_coef": _nonneg(1e3, why="the value loss would drown the policy loss"),
    "max_grad_norm": _pos(1e6),
    # SB3 clamps a policy's log std to [-20, 2]: exp() of it stays inside float32
    "log_std_init": Range(-20.0, 2.0, why="the log std range of Stable-Baselines3"),
    "target_entropy": Range(-1e3, 1e3, why="the action has 2 dimensions"),
}
"""Every numeric LearnerConfig field (hidden widths: ``HIDDEN_WIDTH``). Which of them apply to
which algorithm, and their lower bounds as types, are LearnerConfig's own checks."""
HIDDEN_WIDTH = Range(1, 1_000_000, integer=True, why="sizes are also checked against memory")
HIDDEN_LAYERS = 100
"""Most hidden layers of a network."""

TRAIN: dict[str, Range] = {
    "episodes": Range(1, MAX_EPISODES, integer=True, why="one return is kept per episode"),
    "eval_interval": _COUNT, "checkpoint_interval": _COUNT,
    "eval_episodes": _COUNT, "final_eval_episodes": _COUNT, "validation_episodes": _COUNT,
    "keep_checkpoints": Range(1, 1_000_000, integer=True),
    "max_validation_collisions": _FRACTION,
}
"""Every numeric TrainSettings field; each seed: ``SEED``."""
SEED = Range(0, MAX_SEED, integer=True, why="seeds are 64-bit")

SAFETY: dict[str, Range] = {
    "margin": _nonneg(1000.0, unit=" m"), "assumed_radius": Range(1e-3, 1000.0, unit=" m"),
    "horizon": Range(1e-3, 60.0, unit=" s", why="the backup table's time steps"),
    "memory": Range(1, 1000, integer=True), "blends": Range(1, 100, integer=True),
    "resolution": Range(0.05, 10.0, unit=" m", why="the backup table's cells"),
    "drift": _nonneg(100.0), "wind_window": _nonneg(TIME_MAX, why=_TIME),
    "range_tolerance": _nonneg(DISTANCE_MAX, why=_DIST),
    "actuator_lag": _nonneg(TIME_MAX, why=_TIME), "actuator_delay": _nonneg(TIME_MAX, why=_TIME),
    "brake_max": _nonneg(ACCEL_MAX, why="100 g"), "max_speed": _nonneg(SPEED_MAX, why=_SPEED),
}
"""Every numeric SafetyConfig field (its backup turn fractions lie in [0, 1])."""
FALLBACK: dict[str, Range] = {
    "handover_speed": _nonneg(SPEED_MAX, why=_SPEED), "margin": _nonneg(100.0),
    "clear_fraction": _FRACTION,
}
"""Every numeric FallbackConfig field."""

NUM_ENVS = Range(1, MAX_COUNT, integer=True, why="worlds are also checked against memory")
"""Worlds of a vector env (``UAVTrackingVectorEnv(num_envs, ...)``)."""

MAX_THREADS = 4096
"""Most torch CPU threads --threads may ask for (more than this machine has: a warning)."""
OPTIONS: dict[str, Range] = {
    "--episodes": Range(1, MAX_COUNT, integer=True),  # train: TRAIN["episodes"] too
    "--seed": SEED, "--first-seed": SEED,
    "--threads": Range(1, MAX_THREADS, integer=True), "--cpus": Range(1, MAX_THREADS,
                                                                      integer=True),
    "--window": _COUNT, "--every": _COUNT,
    "--fps": Range(1, 100, integer=True, why="GIF frame times are hundredths of a second"),
    "--scale": Range(0.0, 10.0, low_open=True, whole=True),
}
"""Command-line options that are no config field, by flag."""
