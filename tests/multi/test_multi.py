"""Teams of UAVs (uavtrack.multi, env/team_world.py): the single world as the 1 x 1 case bit for
bit, hand-computed separation, beams, tracking and loss, the assignment against scipy, the
PettingZoo API, the batched env against it, the baseline and the team trainer."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from gymnasium.utils import seeding

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import world_config
from uavtrack.env.assignment import assignment_cost, injective_maps, optimal_assignment
from uavtrack.env.team_world import TeamWorld
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError
from uavtrack.evaluation import evaluate, validation_seeds
from uavtrack.multi import TeamVectorEnv, parallel_env
from uavtrack.multi.evaluation import evaluate_team
from uavtrack.multi.guidance import TeamPursuit
from uavtrack.multi.separation import SeparationConfig, SeparationFilter, TeamFilter

FIELDISH = {"distance_noise": 2.0, "bearing_noise": 0.05, "wind_speed": 3.0,
            "gust_intensity": 1.0, "gnss_noise": 1.0, "miss_probability": 0.2,
            "beam_noise": 1.0, "beam_dropout": 0.05, "actuator_lag": 0.3,
            "observation": "estimated", "randomize": {"wind_speed": {"low": 0.0, "high": 4.0}}}


def _rngs(n: int, base: int = 100) -> list[np.random.Generator]:
    return [seeding.np_random(base + i)[0] for i in range(n)]


@pytest.mark.parametrize("overrides", [{}, FIELDISH, {"target_accel_max": 1.0}],
                         ids=["clean", "field", "agile"])
def test_one_uav_one_target_is_the_single_world_bit_for_bit(overrides):
    cfg = world_config("obstacles", **overrides)
    n = 4
    single, team = TrackingWorld(cfg, n), TeamWorld(cfg, n)
    single.reset_worlds(np.arange(n), _rngs(n))
    team.reset_worlds(np.arange(n), _rngs(n))
    assert np.array_equal(single.obstacles, team.obstacles)
    rng = np.random.default_rng(0)
    alive = np.ones(n, dtype=bool)
    for _ in range(150):
        action = rng.uniform(-1, 1, (n, 2))
        a, b = single.step(action), team.step(action)
        for x, y in zip(a, b, strict=True):
            pairs = [(x[k], y[k]) for k in x] if isinstance(x, dict) else [(x, y)]
            for u, v in pairs:
                assert np.array_equal(u[alive], v[alive])
        assert np.array_equal(single.observation()[alive], team.observation()[alive])
        si, ti = single.info(), team.info()
        for key in si:
            assert np.array_equal(si[key][alive], ti[key][alive], equal_nan=True), key
        alive &= ~(a[2] | a[3])


def _placed(cfg, uavs, targets, num_worlds=1) -> TeamWorld:
    """A team world with the UAVs (M, 4) and targets (N, 4) put where a test wants them."""
    world = TeamWorld(cfg, num_worlds)
    world.reset_worlds(np.arange(num_worlds), _rngs(num_worlds))
    world.uav[:] = np.tile(np.asarray(uavs, dtype=float), (num_worlds, 1))
    world.world_targets[:] = np.tile(np.asarray(targets, dtype=float), (num_worlds, 1))
    world.target[:] = world.world_targets[world._assigned_rows()]
    world.obstacles[:] = 1e6  # far away, radius 1e6 would cover: shrink them
    world.obstacles[:, :, 2] = 1.0
    world._sense(slice(None), new_episode=True)
    world._team_flags()
    return world


def test_a_teammate_ahead_reads_on_the_front_beam_at_its_disc_edge():
    cfg = world_config("multi", num_targets=1, num_obstacles=0)
    world = _placed(cfg, [[0, 0, 0, 20], [30, 0, math.pi, 20]], [[0, 60, 0, 20]])
    front = cfg.sensor_angles_deg.index(0.0)
    assert world.readings[0, front] == pytest.approx(30.0 - cfg.separation / 2)
    assert world.readings[1, front] == pytest.approx(30.0 - cfg.separation / 2)
    # A beam at 30 degrees misses a 2.5 m disc 30 m ahead.
    assert world.readings[0, front + 1] == cfg.sensor_range


def test_two_uavs_nearer_than_the_separation_are_out_and_the_third_flies_on():
    cfg = world_config("multi", num_uavs=3, num_targets=1, num_obstacles=0)
    world = _placed(cfg, [[0, 0, 0, 20], [0, 6.5, -math.pi / 2, 20], [0, -40, 0, 20]],
                    [[50, 0, 0, 20]])
    # One step straight on at 20 m/s: UAV 0 to (2, 0), UAV 1 (flying south) to (0, 4.5).
    _, _, terminated, _ = world.step(np.zeros((3, 2)))
    gap = math.hypot(*(world.uav[0, :2] - world.uav[1, :2]))
    assert gap == pytest.approx(math.hypot(2.0, 4.5)) and gap < cfg.separation
    assert terminated.tolist() == [True, True, False]
    assert world.uav_collided.tolist() == [True, True, False]
    frozen = world.uav[:2].copy()
    reward, _, terminated, _ = world.step(np.zeros((3, 2)))
    assert np.array_equal(world.uav[:2], frozen)  # out: where they came down
    assert reward[:2].tolist() == [0.0, 0.0] and not terminated[2]
    assert world.info()["cost"][:2].tolist() == [0.0, 0.0]


def test_a_target_is_tracked_by_any_uav_and_lost_only_when_no_uav_is_in_range():
    cfg = world_config("multi", num_obstacles=0, assignment="fixed")
    d_e, l_t = cfg.eligible_distance, cfg.detection_range
    # UAV 0 on target 1's tail, UAV 1 far from both: target 1 tracked by UAV 0, target 0 not.
    world = _placed(cfg, [[0, 0, 0, 20], [0, 300, 0, 20]],
                    [[-(l_t - 10), 0, 0, 20], [d_e - 5, 0, 0, 20]])
    assert world.target_tracked.tolist() == [[False, True]]
    assert world.target_lost.tolist() == [[False, False]]
    # Target 0 beyond L_T of both UAVs: lost, and every UAV's episode ends.
    world.world_targets[0, 0] = -(l_t + 50)
    _, _, terminated, _ = world.step(np.zeros((2, 2)))
    assert world.target_lost[0, 0] and terminated.all()


def test_the_teammate_block_holds_the_nearest_teammates_in_the_body_frame():
    cfg = world_config("multi", num_uavs=3, num_targets=1, num_obstacles=0, team_neighbours=1)
    heading = math.pi / 2  # UAV 0 flies north: a teammate east of it is on its right (-y body)
    world = _placed(cfg, [[0, 0, heading, 20], [30, 0, 0, 25], [0, 40, 0, 20]],
                    [[0, 50, heading, 20]])
    block = world.observation()[0, -5:]
    vx, vy = 25 - 20 * math.cos(heading), 0 - 20 * math.sin(heading)  # world frame
    body = (math.cos(heading) * vx + math.sin(heading) * vy,
            -math.sin(heading) * vx + math.cos(heading) * vy)
    expected = [1.0, 0.0, -30 / cfg.sensor_range, body[0] / cfg.v_max, body[1] / cfg.v_max]
    assert block == pytest.approx(expected, abs=1e-6)
    world.out[1] = True  # an absent teammate is not observed: the next nearest is
    # UAV 2 40 m north, flying east at 20 m/s: 20 m/s back and 20 m/s to the right of UAV 0.
    assert world.observation()[0, -5:] == pytest.approx(
        [1.0, 40 / cfg.sensor_range, 0.0, -20 / cfg.v_max, -20 / cfg.v_max], abs=1e-6)


def test_the_near_miss_cost_grows_inside_the_clearance_of_a_teammate():
    cfg = world_config("multi", num_targets=1, num_obstacles=0)
    world = _placed(cfg, [[0, 0, 0, 20], [0, 7, 0, 20]], [[0, 60, 0, 20]])
    gap = 7 - cfg.separation
    assert world.info()["cost"].tolist() == pytest.approx([1 - gap / cfg.cost_clearance] * 2)


@pytest.mark.parametrize("shape", [(2, 2), (3, 2), (4, 4), (2, 5), (5, 2)])
def test_the_enumerated_assignment_is_the_hungarian_optimum(shape):
    from scipy.optimize import linear_sum_assignment

    m, n = shape
    cost = np.random.default_rng(m * 10 + n).uniform(0, 100, (300, m, n))
    got = optimal_assignment(cost, injective_maps(m, n))
    columns = n * -(-m // n)
    for i in range(len(cost)):
        rows, cols = linear_sum_assignment(cost[i][:, np.arange(columns) % n])
        assert assignment_cost(cost[i:i + 1], got[i:i + 1])[0] == pytest.approx(
            cost[i][rows, cols % n].sum())
        # with more UAVs than targets every target has a UAV
        assert len(set(got[i])) == min(m, n)
    assert injective_maps(8, 8) is None  # large teams use the solver
    big = np.random.default_rng(1).uniform(0, 1, (2, 8, 8))
    assert sorted(optimal_assignment(big)[0]) == list(range(8))


def test_the_pettingzoo_env_passes_the_api_and_seed_tests():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    parallel_api_test(parallel_env(), num_cycles=400)
    parallel_api_test(parallel_env(num_uavs=3, num_targets=2), num_cycles=200)
    parallel_seed_test(lambda: parallel_env(num_uavs=2, num_targets=1))


def test_the_batched_env_flies_world_i_as_the_pettingzoo_env_seeded_seed_plus_i():
    vec = TeamVectorEnv(3, autoreset_mode="NextStep")
    obs, _ = vec.reset(seed=40)
    guide = TeamPursuit(vec.config)
    envs = [parallel_env() for _ in range(3)]
    for i, env in enumerate(envs):
        first = env.reset(seed=40 + i)[0]
        assert np.array_equal(np.stack([first[a] for a in env.possible_agents]), obs[i])
    compared = 0
    for _ in range(150):
        action = guide(obs)
        obs, reward, terminated, _, _ = vec.step(action)
        for i, env in enumerate(envs):
            if not env.agents:  # its episode is over (the batched world restarts)
                continue
            got, rewards, terms, _, _ = env.step({a: action[i, env.possible_agents.index(a)]
                                                  for a in env.agents})
            for a, r in rewards.items():
                m = env.possible_agents.index(a)
                assert r == reward[i, m] and terms[a] == terminated[i, m]
                assert np.array_equal(got[a], obs[i, m])
                compared += 1
    assert compared > 500


def test_team_evaluation_of_one_uav_is_the_single_evaluation():
    cfg = world_config("obstacles")
    seeds = validation_seeds(20)
    single = evaluate(PursuitGuidance(cfg), cfg, 1, seeds).metrics
    team = evaluate_team(TeamPursuit(cfg), cfg, 1, seeds).metrics
    assert np.array_equal(single["tracking_ratio"], team["team_tracking_ratio"])
    assert np.array_equal(single["collided"], team["collided"])
    assert np.array_equal(single["success"], team["success"])
    assert np.array_equal(single["length"], team["length"])


def test_bad_team_sizes_and_separations_are_one_line_errors():
    for bad, field in [({"num_uavs": 0}, "num_uavs"), ({"num_targets": 17}, "num_targets"),
                       ({"separation": 0.0}, "separation"), ({"separation": 60.0}, "separation"),
                       ({"num_uavs": 2.5}, "num_uavs"), ({"assignment": "auction"},
                                                         "assignment")]:
        with pytest.raises(ConfigError, match=field) as e:
            world_config("multi", **bad)
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="uavtrack.multi"):
        TrackingWorld(world_config("multi"), 1)


# ------------------------------------------------------------------ learning and the CLI
def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    from uavtrack.cli import main

    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_a_team_run_starts_from_the_single_policy_and_saves_a_policy_evaluate_reads(
        tmp_path, capsys):
    from uavtrack.multi.train import TeamTrainer, TeamTrainSettings, train_team
    from uavtrack.policies.load import load_policy

    single = load_policy("pretrained:final")
    cfg = world_config("multi")
    settings = TeamTrainSettings(episodes=2, seeds=(0, 3), eval_every=1, eval_episodes=4,
                                 learner={"algo": "td3", "learning_starts": 200})
    trainer = TeamTrainer(cfg, settings, settings.learner_config(), single, None)
    obs = np.random.default_rng(0).uniform(-1, 1, (2, 6, cfg.obs_dim)).astype(np.float32)
    own = cfg.obs_dim - 5 * cfg.neighbours
    # Transferred: seed k flies as the single policy's agent k on the own observation.
    expected = np.stack([single.predict(obs[i, :, :own], agent=i)[0] for i in range(2)])
    np.testing.assert_allclose(trainer.learner.policy_numpy(obs), expected, atol=1e-6)
    result = train_team(cfg, settings, init=single, out=tmp_path / "team")
    assert len(result.best) == 2 and len(result.history) >= 4  # initial + every episode
    policy = load_policy(tmp_path / "team")
    assert policy.num_agents == 2 and policy.meta["obs_dim"] == cfg.obs_dim
    code, out, _ = _main(["evaluate", str(tmp_path / "team"), "--episodes", "3", "--json"],
                         capsys)
    report = json.loads(out)
    assert code == 0 and report["task_config"]["num_uavs"] == 2
    assert len(report["per_agent"]["team_tracking_ratio"]) == 2
    rows = (tmp_path / "team" / "eval.csv").read_text().splitlines()
    assert rows[0].startswith("seed,episodes,team_tracking_ratio")
    before = {f.name: f.read_bytes() for f in (tmp_path / "team").iterdir() if f.is_file()}
    code, _, err = _main(["train", "--resume", str(tmp_path / "team")], capsys)
    assert code == 2 and "is a team run: team runs do not resume" in err
    assert len(err.strip().splitlines()) == 1
    assert before == {f.name: f.read_bytes() for f in (tmp_path / "team").iterdir()
                      if f.is_file()}


def test_evaluate_flies_pursuit_and_a_single_policy_in_a_team(capsys):
    code, out, _ = _main(["evaluate", "pursuit", "--task", "multi", "--episodes", "4",
                          "--json"], capsys)
    report = json.loads(out)
    cfg = world_config("multi")
    direct = evaluate_team(TeamPursuit(cfg), cfg, 1, list(range(1_000_000, 1_000_004)))
    assert report["per_agent"]["team_tracking_ratio"] == [
        pytest.approx(float(direct.metrics["team_tracking_ratio"].mean()))]
    code, out, _ = _main(["evaluate", "pretrained:final", "--task", "multi", "--episodes",
                          "2"], capsys)
    assert code == 0 and "team_tracking_ratio" in out and "2 UAVs x 2 targets" in out


@pytest.mark.parametrize("argv, message", [
    (["train", "--task", "multi", "--flight3d", "--out", "X"], "--flight3d is not available"),
    (["evaluate", "pursuit", "--separation"], "--separation keeps the UAVs of a team apart"),
    (["evaluate", "pursuit", "--task", "multi", "--grid"], "--grid is not available"),
    (["train", "--task", "multi", "--algo", "sac", "--out", "X"], "algo must be one of"),
    (["train", "--task", "multi", "--keep-best", "--out", "X"], "--keep-best is not"),
])
def test_what_teams_do_not_have_is_a_one_line_error(argv, message, capsys, tmp_path):
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    code, _, err = _main(argv, capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "X").exists()


# ----------------------------------------------------------------- the separation filter
def _one_mate(cfg, speed: float, at: tuple[float, float], rel_v: tuple[float, float]
              ) -> np.ndarray:
    """An observation of a team UAV flying at ``speed`` with one teammate at body-frame
    offset ``at`` [m] and relative velocity ``rel_v`` [m/s]."""
    obs = np.zeros((1, cfg.obs_dim))
    obs[0, 2] = (speed - cfg.v_mid) / cfg.v_half
    block = cfg.obs_dim - 5 * cfg.neighbours
    obs[0, block:block + 5] = [1.0, at[0] / cfg.sensor_range, at[1] / cfg.sensor_range,
                               rel_v[0] / cfg.v_max, rel_v[1] / cfg.v_max]
    return obs


def test_the_separation_filter_predicts_the_gap_by_hand():
    cfg = world_config("multi")
    filt = SeparationFilter(cfg, SeparationConfig(horizon=1.0))
    # A teammate 40 m ahead, standing still in the world (relative velocity -20 m/s): flying
    # straight at 20 m/s the gap after 1 s is 40 - 20 = 20 m; a teammate 40 m abeam moving
    # with the UAV keeps 40 m.
    ahead = _one_mate(cfg, 20.0, (40.0, 0.0), (-20.0, 0.0))
    abeam = _one_mate(cfg, 20.0, (0.0, 40.0), (0.0, 0.0))
    straight = np.zeros((1, 1, 2))
    assert filt.clearance(ahead, straight)[0, 0] == pytest.approx(20.0, abs=1e-9)
    assert filt.clearance(abeam, straight)[0, 0] == pytest.approx(40.0, abs=1e-9)
    # Braking at a_max (speed 20 - a_max t) closes less: 40 - (20 t - a_max t^2 / 2) summed
    # per step as the world integrates it (speed first, then the move).
    brake = np.array([[[-1.0, 0.0]]])
    t = cfg.dt * np.arange(1, 11)
    expected = 40.0 - np.sum((20.0 - cfg.a_max * t) * cfg.dt)
    assert filt.clearance(ahead, brake)[0, 0] == pytest.approx(expected, abs=1e-9)


def test_the_separation_filter_keeps_a_clear_command_and_turns_away_from_a_head_on_one():
    cfg = world_config("multi")
    filt = SeparationFilter(cfg)
    proposal = np.array([[0.3, -0.2]])
    far = _one_mate(cfg, 25.0, (0.0, 45.0), (0.0, 0.0))  # abeam, same velocity
    assert np.array_equal(filt(far, proposal), proposal) and not filt.active[0]
    head_on = _one_mate(cfg, 25.0, (35.0, 5.0), (-30.0, 0.0))  # closing at 30 m/s
    sent = filt(head_on, proposal)
    assert filt.active[0] and filt.change[0] > 0
    need = cfg.separation + filt.config.margin
    assert filt.clearance(head_on, proposal[:, None])[0, 0] < need
    assert filt.clearance(head_on, sent[:, None])[0, 0] >= need


def test_the_separation_filter_removes_the_collisions_of_a_single_policy_flying_a_team():
    # Measured on validation seeds 2,000,000-2,000,099 (5 agents): UAV-UAV collisions 0.306
    # without the filter, 0.000 through it; tracking 0.693 -> 0.827.
    from uavtrack.multi.guidance import team_policy
    from uavtrack.policies.load import load_policy

    cfg = world_config("multi")
    policy = load_policy("pretrained:final")
    team = team_policy(policy, cfg)
    seeds = validation_seeds(20)
    alone = evaluate_team(team, cfg, policy.num_agents, seeds)
    filt = TeamFilter(cfg, SeparationFilter(cfg))
    through = evaluate_team(team, cfg, policy.num_agents, seeds, command_filter=filt)
    assert alone.metrics["uav_collided"].mean() >= 0.15
    assert through.metrics["uav_collided"].mean() <= 0.02
    assert through.metrics["team_tracking_ratio"].mean() > \
        alone.metrics["team_tracking_ratio"].mean()
    assert 0 < through.metrics["shield_interventions"].mean() < 0.2


def test_bad_separation_settings_name_the_field():
    with pytest.raises(ConfigError, match="SeparationConfig.turns must be an odd integer"):
        SeparationConfig(turns=4)
    with pytest.raises(ConfigError, match="SeparationConfig.horizon must be in"):
        SeparationConfig(horizon=math.inf)


def test_evaluate_separation_and_shield_report_the_interventions(capsys):
    code, out, _ = _main(["evaluate", "pursuit", "--task", "multi", "--episodes", "2",
                          "--separation", "--shield", "--json"], capsys)
    report = json.loads(out)
    assert code == 0 and 0 < report["per_agent"]["shield_interventions"][0] < 1


def test_a_team_table_for_a_single_uav_run_is_a_one_line_error(capsys, tmp_path):
    config = tmp_path / "team.toml"
    config.write_text("[team]\nworlds = 2\n")
    code, _, err = _main(["train", "--task", "cv", "--config", str(config), "--out",
                          str(tmp_path / "run")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"{config}: [team] sets a team run; this world has one UAV" in err
    assert not (tmp_path / "run").exists()


def test_e9_trains_evaluates_and_reports_a_shape(tmp_path):
    from uavtrack.experiments.e9_teams import e9

    written = e9(tmp_path, num_seeds=1, scale=0.01, progress=False, shapes=((2, 1),), gif=False)
    record = json.loads((tmp_path / "results.json").read_text())
    subjects = record["shapes"]["2x1"]["subjects"]
    assert set(subjects) == {"assignment + pursuit", "pretrained:final zero-shot",
                             "pretrained:final zero-shot + separation", "learned, transferred",
                             "learned, transferred + separation", "learned, scratch"}
    assert record["test_episodes"] == 2 and record["team_episodes"] == 3
    assert len(written) == 2
    assert "## 2 UAVs x 1 targets" in (tmp_path / "results.md").read_text()
    # A second call evaluates the finished runs again without training them again.
    before = (tmp_path / "runs" / "2x1-scratch" / "policy.safetensors").read_bytes()
    e9(tmp_path, num_seeds=1, scale=0.01, progress=False, shapes=((2, 1),), gif=False)
    assert (tmp_path / "runs" / "2x1-scratch" / "policy.safetensors").read_bytes() == before


def test_animate_writes_a_gif_of_the_team(tmp_path, capsys):
    code, out, _ = _main(["animate", "pursuit", "--task", "multi", "--every", "100", "--out",
                          str(tmp_path / "team.gif")], capsys)
    data = (tmp_path / "team.gif").read_bytes()
    assert code == 0 and data[:6] == b"GIF89a" and "every UAV" in out
    import imageio.v3 as iio

    assert len(iio.imread(tmp_path / "team.gif", index=None)) >= 2


def test_a_recorded_team_flight_holds_each_uav_and_target_step_by_step():
    cfg = world_config("multi", num_uavs=3, num_targets=2)
    seeds = [5, 6]
    result = evaluate_team(TeamPursuit(cfg), cfg, 1, seeds, record=True)
    traj = result.trajectories
    assert traj is not None
    world = TeamWorld(cfg, 2)
    world.reset_worlds(np.arange(2), [seeding.np_random(s)[0] for s in seeds])
    guide = TeamPursuit(cfg)
    for t in range(1, 6):
        world.step(guide(world.observation()))
        for e in range(2):
            assert np.array_equal(traj["uav"][0, e, t], world.uav[e * 3:(e + 1) * 3])
            assert np.array_equal(traj["targets"][0, e, t],
                                  world.world_targets[e * 2:(e + 1) * 2])
