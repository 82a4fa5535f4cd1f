"""The guidance fallback (uavtrack.fallback): the target-speed estimate against the world's
truth, the hand-over rule, its parameters, evaluation's fallback_share and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavtrack.agents.guidance import PursuitGuidance, estimated_target_speed
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.env.dynamics import HEADING, SPEED
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError
from uavtrack.evaluation import evaluate, validation_seeds
from uavtrack.fallback import (
    FallbackConfig,
    GuidanceFallback,
    fallback_config,
    trained_target_speed,
    training_world,
)

pytestmark = pytest.mark.usefixtures("cli_torch_state")


def test_the_speed_estimate_is_the_targets_speed_on_the_relative_observation():
    cfg = world_config("maneuver", observation="relative")
    world = TrackingWorld(cfg, 4)
    world.reset_worlds(np.arange(4), [np.random.default_rng(s) for s in range(4)])
    world.uav[:, SPEED] = [12.0, 20.0, 31.0, 38.0]
    world.uav[:, HEADING] = [0.0, 1.0, -2.5, 3.0]
    world.target[:, SPEED] = [5.0, 20.0, 28.0, 33.0]
    world.target[:, HEADING] = [0.3, -1.0, 2.0, 3.1]
    # float32 observation, over v_max = 40 m/s: about 1e-5 m/s of rounding
    np.testing.assert_allclose(estimated_target_speed(world.observation(), cfg),
                               [5.0, 20.0, 28.0, 33.0], atol=1e-4)


def _obs(cfg, target_speed: float, beams: float) -> np.ndarray:
    """An 'estimated' observation: UAV at 20 m/s, the target straight ahead at 40 m, moving
    along the UAV's heading at ``target_speed``; every beam reads ``beams`` of its range."""
    obs = np.zeros(cfg.obs_dim, dtype=np.float32)
    obs[2] = (20.0 - cfg.v_mid) / cfg.v_half
    obs[4] = 40.0 / cfg.detection_range
    obs[5:12] = beams
    obs[12] = (target_speed - 20.0) / cfg.v_max
    return obs


def test_guidance_flies_only_past_the_speed_with_nothing_in_sight():
    cfg = world_config("obstacles", observation="estimated")
    def policy(o):
        return np.full((*o.shape[:-1], 2), 0.25)
    fallback = GuidanceFallback(policy, cfg, handover_speed=23.0, clear_fraction=0.9)
    obs = np.stack([_obs(cfg, 30.0, 1.0), _obs(cfg, 22.0, 1.0), _obs(cfg, 30.0, 0.95),
                    _obs(cfg, 30.0, 0.85)])
    action = fallback(obs)
    np.testing.assert_array_equal(fallback.fallback_active, [True, False, True, False])
    guidance = PursuitGuidance(cfg, speed_from_estimate=True)(obs)
    np.testing.assert_array_equal(action[[0, 2]], guidance[[0, 2]])
    np.testing.assert_array_equal(action[[1, 3]], 0.25)
    # Pursuit on the estimate closes in at 30 m/s + 0.6 * (40 - 8) = 49.2 wanted: full throttle.
    assert guidance[0, 0] == 1.0


def test_pursuit_on_the_estimated_speed_matches_the_nominal_one_at_that_speed():
    cfg = world_config("obstacles", observation="estimated", target_speed=20.0)
    obs = np.stack([_obs(cfg, 20.0, 1.0), _obs(cfg, 20.0, 0.6)])
    obs[:, 4] = 8.0 / cfg.detection_range  # at the standoff: the speed loop holds 20 m/s
    nominal = PursuitGuidance(cfg)(obs)
    np.testing.assert_allclose(PursuitGuidance(cfg, speed_from_estimate=True)(obs), nominal,
                               atol=1e-5)
    faster = obs.copy()
    faster[:, 12] = 2.0 / cfg.v_max  # a 22 m/s target: 1.5 * 2 m/s^2 more acceleration wanted
    np.testing.assert_allclose(
        PursuitGuidance(cfg, speed_from_estimate=True)(faster)[0, 0] - nominal[0, 0],
        1.5 * 2.0 / cfg.a_max, atol=1e-5)
    with pytest.raises(ConfigError, match="observation"):
        PursuitGuidance(world_config("obstacles"), speed_from_estimate=True)


def test_the_trained_envelope_of_a_world():
    assert trained_target_speed(world_config("obstacles")) == 20.0
    assert trained_target_speed(world_config("obstacles", target_accel_max=1.0,
                                             target_speed_max=27.0)) == 27.0
    assert trained_target_speed(world_config(  # agile in some episodes
        "obstacles", target_speed_max=26.0,
        randomize={"target_accel_max": {"low": 0.0, "high": 1.0}})) == 26.0
    cfg = world_config("obstacles", observation="estimated")
    meta = {"config": {"world": {**cfg.to_dict(), "target_speed": 18.0}}}
    assert training_world(meta).target_speed == 18.0
    assert GuidanceFallback.for_policy(np.tanh, cfg, meta).handover_speed == 21.0
    assert GuidanceFallback.for_policy(np.tanh, cfg, meta, FallbackConfig(
        handover_speed=25.0)).handover_speed == 25.0
    with pytest.raises(ConfigError, match="training world"):
        GuidanceFallback.for_policy(np.tanh, cfg, {})


@pytest.mark.parametrize("table, key", [({"margn": 2.0}, "margn"), ({"margin": -1.0}, "margin"),
                                        ({"clear_fraction": 1.5}, "clear_fraction"),
                                        ({"enabled": 1}, "enabled"),
                                        ({"handover_speed": float("nan")}, "handover_speed")])
def test_bad_fallback_tables_name_the_key(table, key):
    with pytest.raises(ConfigError, match=key):
        fallback_config(table)
    with pytest.raises(ConfigError, match="observation"):
        GuidanceFallback(np.tanh, world_config("obstacles"), 23.0)


def test_evaluation_counts_the_guidance_steps_and_is_the_policy_where_none_are_taken():
    from uavtrack.policies.load import load_policy

    policy = load_policy("pretrained:field")
    base = {**world_config("obstacles").to_dict(), "observation": "estimated-imu"}
    seeds = validation_seeds(3)
    for speed, handed in ((20.0, False), (30.0, True)):
        cfg = world_config(**{**base, "target_speed": speed})
        fallback = GuidanceFallback.for_policy(policy, cfg, policy.meta)
        with_fallback = evaluate(fallback, cfg, policy.num_agents, seeds).metrics
        alone = evaluate(policy, cfg, policy.num_agents, seeds).metrics
        share = with_fallback.pop("fallback_share")
        assert share.shape == (policy.num_agents, 3)
        if handed:  # a 30 m/s target, past the 23 m/s hand-over: guidance flies the open stretches
            assert share.mean() > 0.3
            assert with_fallback["tracking_ratio"].mean() > alone["tracking_ratio"].mean() + 0.2
        else:
            assert (share == 0).all()
            for name, values in alone.items():
                np.testing.assert_array_equal(with_fallback[name], values)


def test_cli_fallback(tmp_path, capsys):
    faster = tmp_path / "faster.toml"
    faster.write_text("[world]\ntarget_speed = 30.0\n[fallback]\nenabled = true\nmargin = 2.0\n")
    assert main(["evaluate", "pretrained:field", "--config", str(faster), "--episodes", "2",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["fallback"] == {"handover_speed": 22.0, "clear_fraction": 0.9}
    assert np.mean(data["per_agent"]["fallback_share"]) > 0.3
    assert main(["evaluate", "pretrained:field", "--episodes", "2", "--fallback",
                 "--grid", "--json"]) == 0
    grid = json.loads(capsys.readouterr().out)["grid"]
    assert "fallback_share" in grid["agile 1.0"]
    for argv, words in ((["evaluate", "pursuit", "--fallback"], "nothing to hand over"),
                        (["evaluate", "pretrained:final", "--fallback"], "observation"),
                        (["train", "--config", str(faster), "--out", str(tmp_path / "r")],
                         "train does not use it")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_e8s_fallback_rows_are_what_evaluate_fallback_flies(tmp_path, capsys):
    from pathlib import Path

    from uavtrack.experiments.e8_safety import PAST_RANGE, fly, subjects

    subject = next(s for s in subjects() if s.label == "pretrained:field + fallback")
    grid = {"target 28 m/s": PAST_RANGE["target 28 m/s"]}
    off, on = fly(tmp_path, 1, None, grid, [subject], progress=False)
    condition = Path(__file__).parents[1] / "docs/results/e8/conditions/target28.toml"
    for path, extra in ((off, []), (on, ["--shield"])):
        assert main(["evaluate", "pretrained:field", "--task", "obstacles", "--episodes", "1",
                     "--config", str(condition), "--fallback", "--json", *extra]) == 0
        direct = json.loads(capsys.readouterr().out)["per_agent"]
        saved = json.loads(path.read_text())["per_agent"]
        assert saved == direct and np.mean(saved["fallback_share"]) > 0.3


def test_an_exported_card_carries_the_fallback_and_flies_it_with_numpy(tmp_path):
    from uavtrack.onboard import NumpyActor, ShieldedActor
    from uavtrack.policies.export import export_actor
    from uavtrack.policies.load import load_policy
    from uavtrack.safety import SafetyConfig, SafetyFilter

    policy = load_policy("pretrained:field")
    cfg = world_config(**{**world_config("obstacles").to_dict(), "observation": "estimated-imu",
                          "target_speed": 30.0})
    fallback = GuidanceFallback.for_policy(policy, cfg, policy.meta)
    card = export_actor(policy, 2, tmp_path / "actor", shield=SafetyFilter.for_world(cfg),
                        fallback=fallback)
    saved = json.loads(card.read_text())
    assert saved["fallback"] == {"handover_speed": 23.0, "clear_fraction": 0.9}
    onboard = ShieldedActor.load(card)
    assert onboard.fallback is not None and onboard.fallback.handover_speed == 23.0
    # The card's fallback on the NumPy actor acts as the library's on agent 2 of the policy,
    # and the onboard stack sends what a filter of the same parameters makes of that.
    world = TrackingWorld(cfg, 1)
    world.reset_worlds(np.arange(1), [np.random.default_rng(5)])
    shield = SafetyFilter.for_world(cfg, SafetyConfig())
    handed = 0
    for _ in range(60):
        obs = world.observation()
        library = GuidanceFallback(lambda o: policy(np.repeat(o, 5, 0))[2:3], cfg, 23.0)(obs)
        sent = onboard(obs[0])
        np.testing.assert_allclose(sent, shield(obs, library)[0], atol=1e-4)
        handed += bool(onboard.fallback.fallback_active)
        world.step(sent[None])
    assert handed > 10
    assert GuidanceFallback.from_card(NumpyActor.load(card), saved).handover_speed == 23.0
    with pytest.raises(ConfigError, match="no fallback"):
        GuidanceFallback.from_card(np.tanh, {"world": saved["world"]})


def test_cli_export_fallback(tmp_path, capsys):
    from uavtrack.onboard import ShieldedActor

    assert main(["export", "pretrained:field", "--fallback", "--shield", "--agent", "1",
                 "--out", str(tmp_path / "actor")]) == 0
    assert "ShieldedActor.load" in capsys.readouterr().out
    onboard = ShieldedActor.load(tmp_path / "actor.json")
    assert onboard.fallback is not None and onboard.fallback.handover_speed == 23.0
    assert main(["export", "pretrained:field", "--out", str(tmp_path / "plain")]) == 0
    assert "fallback" not in json.loads((tmp_path / "plain.json").read_text())
    assert main(["export", "pretrained:final", "--fallback", "--out", str(tmp_path / "x")]) == 2
    assert "observation" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
