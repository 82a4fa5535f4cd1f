"""The observation layout (uavtrack.observation_layout): one declaration that obs_dim, the
worlds' observation, the spaces, the env docstring and the actor card derive from."""

from __future__ import annotations

import numpy as np
import pytest

from uavtrack.config import WorldConfig
from uavtrack.env import UAVTrackingEnv
from uavtrack.env.team_world import TeamWorld
from uavtrack.env.world import TrackingWorld
from uavtrack.observation_layout import CORE_FIELDS, OBSERVATION_MODES

CONFIGS = [WorldConfig(observation=mode, observed_commands=k)
           for mode in OBSERVATION_MODES for k in (0, 1, 3)]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c.observation}-{c.observed_commands}")
def test_the_fields_lie_end_to_end_and_size_the_world_and_its_space(cfg):
    layout = cfg.observation_layout
    assert [f.name for f in layout.fields[:len(CORE_FIELDS)]] == list(CORE_FIELDS)
    assert [f.offset for f in layout.fields] == list(
        np.cumsum([0] + [f.size for f in layout.fields])[:-1])
    assert layout.size == cfg.obs_dim == layout.own_size
    assert ("commands" in layout) == (cfg.observed_commands > 0)
    world = TrackingWorld(cfg, 2)
    world.reset_worlds(np.arange(2), [np.random.default_rng(s) for s in range(2)])
    assert world.observation().shape == (2, cfg.obs_dim)
    np.testing.assert_array_equal(world.obs_high, layout.high())


def test_the_team_block_comes_last():
    cfg = WorldConfig(num_uavs=3, num_targets=2, observed_commands=1)
    layout = cfg.observation_layout
    team = layout["teammates"]
    assert team.offset == layout.own_size == layout["commands"].slice.stop
    assert team.slice.stop == cfg.obs_dim and team.size == 5 * cfg.neighbours
    world = TeamWorld(cfg, 1)
    world.reset_worlds(np.arange(1), [np.random.default_rng(0)])
    presence = world.observation()[:, team.offset::5]
    np.testing.assert_array_equal(presence, 1.0)  # both teammates in play at the start


def test_an_unknown_field_names_the_fields_there_are():
    with pytest.raises(KeyError, match="'ranges'"):
        WorldConfig().observation_layout["relative_velocity"]


def test_the_card_records_the_scaling_of_the_core_values():
    # the exported card's observation_scaling table: its keys, in this order, are its format
    assert WorldConfig(observation="estimated-imu").observation_layout.scaling_fields() == (
        "position_scale", "v_min", "v_max", "detection_range", "sensor_range",
        "sensor_angles_deg")


def test_the_env_docstring_lists_the_default_fields():
    doc = UAVTrackingEnv.__doc__ or ""
    assert "| 0, 1 | UAV x, y | / 1000 m (position_scale) |" in doc
    assert "| 5-11 | range readings (-90..90 deg) | / L_s = 50 m (sensor_range) |" in doc
