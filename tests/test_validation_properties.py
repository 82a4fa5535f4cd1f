"""Property-based tests of the validators: any input is either accepted and valid, or refused
with a ValueError that names the offending field — never another exception, never a bad config
that fails later."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.options import config_keys
from uavtrack.train.curriculum import CurriculumError, parse_curriculum
from uavtrack.train.settings import TrainSettings

ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**6, max_value=10**6),
    st.booleans(),
    st.text(max_size=5),
    st.none(),
    st.lists(st.floats(-200, 200), max_size=9),
)
# Plausible values too, so that accepted configs are generated often.
NEAR_DEFAULT = st.floats(min_value=-5.0, max_value=500.0, allow_nan=False)


def _changes(cls: type) -> st.SearchStrategy[dict]:
    names = sorted(config_keys(cls))  # LearnerConfig: every family's fields
    return st.dictionaries(st.sampled_from(names), st.one_of(ANY_VALUE, NEAR_DEFAULT),
                           max_size=4)


def _assert_names_a_field(error: ValueError, prefix: str, changes: dict) -> None:
    message = str(error)
    assert message.startswith(prefix), message
    assert any(name in message for name in changes), (message, changes)


@settings(max_examples=300, deadline=None)
@given(_changes(WorldConfig))
def test_world_config_accepts_only_valid_values(changes: dict) -> None:
    try:
        cfg = WorldConfig(**changes)
    except ValueError as e:
        _assert_names_a_field(e, "WorldConfig.", changes)
        return
    # Accepted: the invariants the physics relies on hold.
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if isinstance(value, float):
            assert math.isfinite(value), f.name
    assert cfg.dt > 0 and cfg.max_steps >= 1 and isinstance(cfg.max_steps, int)
    assert 0 <= cfg.v_min < cfg.v_max and cfg.v_min <= cfg.uav_speed0 <= cfg.v_max
    assert cfg.a_max > 0 and cfg.omega_max > 0 and cfg.sensor_range > 0
    assert 0 <= cfg.obstacle_radius_min <= cfg.obstacle_radius_max
    assert len(cfg.sensor_angles_deg) >= 1 and len(cfg.reward_weights) == 4
    assert cfg.eligible_distance < cfg.detection_range
    extra = {"paper": 0, "relative": 2, "estimated": 3, "estimated-imu": 5}[cfg.observation]
    teammates = min(cfg.team_neighbours, cfg.num_uavs - 1)
    assert cfg.obs_dim == (5 + len(cfg.sensor_angles_deg) + extra + 2 * cfg.observed_commands
                           + 5 * teammates)


@settings(max_examples=300, deadline=None)
@given(_changes(LearnerConfig))
def test_learner_config_accepts_only_valid_values(changes: dict) -> None:
    try:
        cfg = LearnerConfig(**changes)
    except ValueError as e:
        _assert_names_a_field(e, "LearnerConfig.", changes)
        return
    assert cfg.algo in ("ddpg", "mn-ddpg", "td3")
    assert 0 < cfg.gamma <= 1 and 0 < cfg.tau <= 1
    assert cfg.actor_lr > 0 and cfg.critic_lr > 0
    assert cfg.batch_size >= 1 and cfg.buffer_size >= 1 and cfg.learning_starts >= 0
    assert all(isinstance(h, int) and h >= 1 for h in cfg.hidden)


@settings(max_examples=200, deadline=None)
@given(_changes(TrainSettings))
def test_train_settings_accept_only_valid_values(changes: dict) -> None:
    try:
        s = TrainSettings(**changes)
    except ValueError as e:
        _assert_names_a_field(e, "TrainSettings.", changes)
        return
    assert s.episodes >= 1 and s.seeds and len(set(s.seeds)) == len(s.seeds)
    assert not s.labels or len(s.labels) == len(s.seeds)
    assert isinstance(s.keep_best, bool) and s.validation_episodes >= 1
    assert 0 <= s.max_validation_collisions <= 1


STAGE_KEYS = ["name", "task", "episodes", "algo", "init_from", "transfer", "keep", "keep_best",
              "learner", "world", "bogus"]
STAGE_VALUES = st.one_of(ANY_VALUE, st.sampled_from(["cv", "maneuver", "obstacles", "N1", "td3",
                                                     "ddpg"]),
                         st.dictionaries(st.sampled_from(["gamma", "v_max", "nope"]), ANY_VALUE,
                                         max_size=2))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from(STAGE_KEYS), STAGE_VALUES, max_size=5),
                max_size=3),
       st.dictionaries(st.sampled_from(["seeds", "algo", "eval_episodes", "extra"]), ANY_VALUE,
                       max_size=2))
def test_curriculum_files_are_either_runnable_or_refused_clearly(stages: list, top: dict) -> None:
    base = [{"name": "N1", "task": "cv", "episodes": 3}]
    data = {**top, "stage": base + stages}
    try:
        c = parse_curriculum(data, "test.toml")
    except CurriculumError as e:
        assert str(e).startswith("test.toml: "), str(e)
        return
    for stage in c.stages:  # accepted stages build their configs without error
        stage.learner_config()
        stage.world_config()
        assert stage.episodes >= 1
        assert stage.init_from is None or any(s.name == stage.init_from for s in c.stages)
