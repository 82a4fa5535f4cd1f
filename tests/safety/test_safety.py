"""The safety filter (uavtrack.safety): its backup table against hand-computed geometry, what it
changes and what it leaves alone, its state, the wrappers, the card, the CLI, the cost signal."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.env.shield import ShieldVectorWrapper, ShieldWrapper
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError
from uavtrack.evaluation import evaluate
from uavtrack.evaluation import test_seeds as seeds_of
from uavtrack.onboard import NumpyActor, ShieldedActor
from uavtrack.policies.export import export_actor
from uavtrack.policies.load import load_policy
from uavtrack.safety import Airframe, SafetyConfig, SafetyFilter, safety_config

WORLD = world_config("obstacles")
B = len(WORLD.sensor_angles_deg)


def obs_with(speed: float, beams: list[float], cfg=WORLD) -> np.ndarray:
    """A 'paper' observation at the origin: speed [m/s] and beam ranges [m] (the rest 0)."""
    obs = np.zeros(cfg.obs_dim, dtype=np.float32)
    obs[2] = (speed - cfg.v_mid) / cfg.v_half
    obs[4] = 0.1
    obs[5:5 + B] = np.asarray(beams) / cfg.sensor_range
    return obs


FREE = [WORLD.sensor_range] * B


def test_straight_backup_table_is_the_distance_to_the_braking_line():
    # Straight on, braking at a_max from v_min: the path is the x axis from 0 to
    # sum over 30 steps of v_min dt = 30 m (at v_min already); a cell centre at (x, y) with
    # 0 < x < 30 is |y| from it, one behind the start is its distance to the origin.
    # With drift d, the clearance asked grows by d per second: the table holds the least of
    # |cell - path(s)| - d s / v_min over the distance s flown, |y| sqrt(1 - k^2) - k x with
    # k = d / v_min, where s = x + |y| k / sqrt(1 - k^2), for a cell beside the line.
    for drift in (0.0, 1.0):
        shield = SafetyFilter.for_world(WORLD, SafetyConfig(backup_turns=(0.0,), drift=drift))
        res, k = shield.config.resolution, drift / WORLD.v_min
        for x, y in ((10.3, 4.2), (20.0, -7.6), (-3.2, 2.4)):
            ix, iy = (np.floor((np.array([x, y]) - shield.low) / res)).astype(int)
            cx, cy = shield.low + (np.array([ix, iy]) + 0.5) * res
            if cx >= 0:
                expected = abs(cy) * math.sqrt(1 - k * k) - k * cx
                at = (cx + abs(cy) * k / math.sqrt(1 - k * k)) / WORLD.v_min
            else:  # behind the start: nearest to the start, at once
                expected, at = math.hypot(cx, cy), 0.0
            assert shield.table[0, 0, 0, ix, iy] == pytest.approx(expected, abs=0.01)
            assert shield.when[0, 0, 0, ix, iy] == pytest.approx(at, abs=WORLD.dt)


def test_turning_backup_at_the_least_speed_circles_its_turn_radius():
    # At v_min with the brake on, the left backup flies a circle of radius v_min / omega_max
    # (12.73 m) around (0, R), up to the horizon: its centre is R from it, and so is the
    # point (0, -R); (0, -3 R) is 3 R away, beyond the table's cap.
    cfg = SafetyConfig(horizon=8.0, drift=0.0)  # a whole circle: 2 pi / (pi / 4) = 8 s
    shield = SafetyFilter.for_world(WORLD, cfg)
    radius = WORLD.v_min / WORLD.omega_max
    # The semi-implicit polygon's vertices lie on a circle of its own: within 0.3 m.
    px, py = np.array([[[0.0]]]), np.array([[[radius]]])
    vi, wi = np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1), dtype=np.int64)
    gap = shield._lookup(shield.table, 0, vi, wi, px, py, shield.cap)[0, 0, 0]
    assert gap == pytest.approx(radius, abs=0.3 + cfg.resolution)
    below = shield._lookup(shield.table, 0, vi, wi, px, -py, shield.cap)[0, 0, 0]
    assert below == pytest.approx(radius, abs=0.3 + cfg.resolution)
    assert shield._lookup(shield.table, 0, vi, wi, px, -3 * py, shield.cap)[0, 0, 0] == shield.cap


def test_nothing_in_sight_passes_every_command_unchanged():
    shield = SafetyFilter.for_world(WORLD, SafetyConfig())
    rng = np.random.default_rng(0)
    obs = np.stack([obs_with(s, FREE) for s in rng.uniform(10, 40, 64)])
    for _ in range(5):
        action = rng.uniform(-1, 1, (64, 2))
        out = shield(obs, action)
        np.testing.assert_array_equal(out, action)
        assert not shield.active.any() and (shield.change == 0).all()


def test_an_obstacle_ahead_turns_and_brakes_the_full_throttle_proposal():
    shield = SafetyFilter.for_world(WORLD, SafetyConfig())
    beams = list(FREE)
    beams[3] = 12.0  # straight ahead, 12 m, at 30 m/s: no time to spare
    out = shield(obs_with(30.0, beams), np.array([1.0, 0.0]))
    assert shield.active[0] and shield.change[0] > 0.5
    assert out[0] < 0.0 and abs(out[1]) > 0.4
    # A far return leaves the command alone.
    far = list(FREE)
    far[0] = 45.0  # beside, 45 m away
    shield.reset()
    np.testing.assert_array_equal(shield(obs_with(20.0, far), np.array([1.0, 0.0])), [1.0, 0.0])


def fly_at_wall(shield: SafetyFilter | None, radius: float = 15.0, ahead: float = 70.0,
                speed: float = 25.0) -> tuple[bool, float]:
    """A UAV flying straight (command 0, 0) at an obstacle dead ahead; (collided, least gap)."""
    cfg = world_config("obstacles", num_obstacles=1, uav_speed0=speed)
    world = TrackingWorld(cfg, 1)
    world.reset_world(0, seeding.np_random(1)[0], sense=False)
    world.uav[0] = (0.0, 0.0, 0.0, speed)
    world.obstacles[0] = [[ahead + radius, 0.0, radius]]
    world._sense(np.array([0]), new_episode=True)
    least = np.inf
    for _ in range(120):
        action = np.zeros((1, 2))
        if shield is not None:
            action = shield(world.observation(), action)
        world.step(action)
        gap = np.hypot(*(world.uav[0, :2] - world.obstacles[0, 0, :2])) - radius
        least = min(least, gap)
        if world.collided[0]:
            return True, least
    return False, least


@pytest.mark.parametrize("speed", [15.0, 25.0, 35.0, 40.0])
@pytest.mark.parametrize("radius", [10.0, 15.0])
def test_closed_loop_the_filter_steers_a_blind_policy_around_an_obstacle(speed, radius):
    # Up to the assumed radius (10 m) and a half more, at every speed: a miss by 1 m or more.
    assert fly_at_wall(None, radius=radius, speed=speed)[0]  # the blind policy hits it
    shield = SafetyFilter.for_world(WORLD, SafetyConfig())
    hit, least = fly_at_wall(shield, radius=radius, speed=speed)
    assert not hit and least > 1.0


def test_a_batch_of_worlds_is_the_worlds_filtered_one_by_one():
    rng = np.random.default_rng(3)
    n, steps = 6, 12
    obs = rng.uniform(0, 1, (steps, n, WORLD.obs_dim)).astype(np.float32)
    obs[..., 5:5 + B] = np.where(rng.random((steps, n, B)) < 0.5, 1.0,
                                 rng.uniform(0.05, 0.9, (steps, n, B)))
    actions = rng.uniform(-1, 1, (steps, n, 2))
    cfg = SafetyConfig(backup_turns=(1.0, 0.5, 0.0))
    batch = SafetyFilter.for_world(WORLD.replace(actuator_lag=0.2, actuator_delay=0.2), cfg)
    singles = [SafetyFilter(batch.airframe, cfg) for _ in range(n)]
    for t in range(steps):
        together = batch(obs[t], actions[t])
        alone = np.stack([f(obs[t, i], actions[t, i]) for i, f in enumerate(singles)])
        np.testing.assert_array_equal(together, alone)


def test_reset_forgets_what_the_world_saw():
    shield = SafetyFilter.for_world(WORLD, SafetyConfig())
    beams = list(FREE)
    beams[3] = 15.0
    shield(np.stack([obs_with(30.0, beams)] * 2), np.zeros((2, 2)))
    assert shield.seen[:, 0].any(axis=-1).all()
    shield.reset(np.array([1]))
    assert shield.seen[0].any() and not shield.seen[1].any()


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="unknown key 'margni'"):
        safety_config({"margni": 1.0})
    for key, value in (("margin", -1.0), ("horizon", 0.0), ("memory", 0), ("blends", 2.5),
                       ("enabled", "yes"), ("backup_turns", [1.5]), ("drift", float("nan")),
                       ("resolution", 100.0)):
        with pytest.raises(ConfigError, match=f"SafetyConfig.{key}"):
            safety_config({key: value})


def test_the_airframe_comes_from_the_world_unless_overridden():
    cfg = WORLD.replace(actuator_lag=0.2, brake_max=1.5, beam_noise=1.0)
    air = Airframe.of_world(cfg)
    assert (air.lag, air.brake, air.delay_steps, air.range_tolerance) == (0.2, 1.5, 0, 3.0)
    air = Airframe.of_world(cfg, SafetyConfig(actuator_lag=0.4, actuator_delay=0.2))
    assert (air.lag, air.delay_steps) == (0.4, 2)


def test_info_cost_is_one_on_collision_and_graded_inside_the_clearance():
    cfg = world_config("obstacles", num_obstacles=1)
    world = TrackingWorld(cfg, 3)
    world.reset_worlds(np.arange(3), [seeding.np_random(s)[0] for s in range(3)])
    world.obstacles[:, 0] = [100.0, 0.0, 10.0]
    world.uav[:, :2] = [[88.0, 0.0], [85.0, 0.0], [95.0, 0.0]]  # gaps 2 m, 5 m, inside
    world._sense(np.arange(3), new_episode=False)
    cost = world.info()["cost"]
    np.testing.assert_allclose(cost, [1.0 - 2.0 / cfg.cost_clearance, 0.0, 1.0])


def test_evaluate_with_the_filter_reports_its_interventions():
    seeds = seeds_of(8)
    pursuit_cfg = world_config("obstacles")
    from uavtrack.agents.guidance import PursuitGuidance

    plain = evaluate(PursuitGuidance(pursuit_cfg), pursuit_cfg, 1, seeds)
    shield = SafetyFilter.for_world(pursuit_cfg, SafetyConfig())
    guarded = evaluate(PursuitGuidance(pursuit_cfg), pursuit_cfg, 1, seeds, shield=shield)
    assert "shield_interventions" not in plain.metrics
    share = guarded.metrics["shield_interventions"]
    assert ((share >= 0) & (share <= 1)).all() and share.max() > 0
    assert (guarded.metrics["shield_change"] <= 2 * math.sqrt(2)).all()
    # Where the filter never acted, the episode is the unfiltered one, step for step.
    untouched = share[0] == 0
    np.testing.assert_array_equal(guarded.metrics["return"][0][untouched],
                                  plain.metrics["return"][0][untouched])


def test_wrappers_send_the_filtered_command_and_say_so():
    env = ShieldWrapper(gym.make("uavtrack/ManeuverObstacles-v0"))
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2))
    obs, _ = env.reset(seed=5)
    for _ in range(50):
        obs, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
        assert {"shield_active", "shield_change", "shield_action"} <= set(info)
        assert info["shield_active"] == (info["shield_change"] > 0)
        if term or trunc:
            break
    venv = ShieldVectorWrapper(UAVTrackingVectorEnv(3, "obstacles", autoreset_mode="SameStep"))
    venv.reset(seed=5)
    _, _, _, _, info = venv.step(np.ones((3, 2)))
    assert info["shield_active"].shape == (3,) and info["shield_action"].shape == (3, 2)


def test_an_exported_actor_flies_through_the_card_filter(tmp_path):
    policy = load_policy("pretrained:final")
    shield = SafetyFilter.for_world(WORLD, SafetyConfig(margin=4.0))
    card = export_actor(policy, 0, tmp_path / "actor", shield=shield)
    onboard = ShieldedActor.load(card)
    reference = SafetyFilter.from_card(shield.to_card())
    actor = NumpyActor.load(card)
    world = TrackingWorld(WORLD, 4)
    world.reset_worlds(np.arange(4), [seeding.np_random(s)[0] for s in range(4)])
    for _ in range(60):
        obs = world.observation()
        sent = onboard(obs)
        np.testing.assert_array_equal(sent, reference(obs, actor(obs)))
        world.step(sent)
    with pytest.raises(Exception, match="has no safety filter"):
        ShieldedActor.load(export_actor(policy, 0, tmp_path / "plain"))


def test_cli_evaluate_shield_and_bad_safety_table(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[safety]\nmargin = -2\n")
    assert main(["evaluate", "pursuit", "--config", str(bad)]) == 2
    assert "SafetyConfig.margin" in capsys.readouterr().err
    ok = tmp_path / "ok.toml"
    ok.write_text("[safety]\nenabled = true\nmargin = 4.0\n")
    assert main(["evaluate", "pursuit", "--config", str(ok), "--episodes", "3", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"shield_interventions"' in out and '"margin": 4.0' in out


def test_a_recorded_episode_says_where_the_filter_acted():
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.animate import record_episode

    cfg = world_config("obstacles")
    seed = 1_000_003
    shield = SafetyFilter.for_world(cfg, SafetyConfig())
    trace = record_episode(PursuitGuidance(cfg), cfg, seed, shield=shield)
    result = evaluate(PursuitGuidance(cfg), cfg, 1, [seed], shield=shield)
    assert trace.shield_active is not None and not trace.shield_active[0]
    assert trace.shield_active.sum() == round(
        result.metrics["shield_interventions"][0, 0] * result.metrics["length"][0, 0])
    assert record_episode(PursuitGuidance(cfg), cfg, seed).shield_active is None


def shielded_run() -> str:
    """The resume tests' tiny run on the final task (obstacles within reach of 40 steps),
    through the safety filter."""
    from _runs import RESUME_TOML as TINY

    return TINY.replace("max_steps = 40", "max_steps = 40\nnum_obstacles = 3\n"
                        "obstacle_along_min = 20.0\nobstacle_along_max = 120.0") + (
        "[safety]\nenabled = true\n")


def test_training_through_the_filter_stores_what_was_sent_and_resumes_exactly(tmp_path):
    import json
    import signal
    import subprocess
    import sys

    from _runs import cli_process as _cli
    from _runs import csv_rows as _rows
    from _runs import wait_for_checkpoints as _wait_for_checkpoints

    config = tmp_path / "shielded.toml"
    config.write_text(shielded_run())
    args = ["train", "--task", "obstacles", "--algo", "td3", "--episodes", "12", "--seeds",
            "3,4", "--config", str(config), "--no-progress", "--threads", "1"]
    straight = tmp_path / "straight"
    done = subprocess.run([sys.executable, "-m", "uavtrack.cli", *args, "--out", str(straight)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    recorded = json.loads((straight / "config.json").read_text())["safety"]
    assert recorded["enabled"] and recorded["margin"] == SafetyConfig().margin
    killed = tmp_path / "killed"
    proc = _cli(*args, "--out", str(killed))
    _wait_for_checkpoints(killed, 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    if (killed / "policy.json").exists():
        pytest.skip("the run finished before it was killed")
    resumed = _cli("train", "--resume", str(killed), "--no-progress", "--threads", "1")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert _rows(killed / "metrics.csv") == _rows(straight / "metrics.csv")
    assert (killed / "policy.safetensors").read_bytes() == (
        straight / "policy.safetensors").read_bytes()
    assert main(["train", "--resume", str(killed), "--shield"]) == 2


def test_a_learning_step_stores_the_command_the_filter_sent():
    from uavtrack.agents import LearnerConfig
    from uavtrack.agents.learners import make_learner
    from uavtrack.rollout import learning_step

    class Fixed:  # a filter that always sends full brake and a left turn
        resets: list[list[int]] = []

        def __call__(self, obs, action):
            return np.tile([-1.0, 1.0], (len(obs), 1))

        def reset(self, worlds):
            self.resets.append(list(worlds))

    cfg = world_config("obstacles", max_steps=3)
    env = UAVTrackingVectorEnv(2, config=cfg, autoreset_mode="SameStep")
    obs, _ = env.reset(seed=0)
    learner = make_learner(cfg.obs_dim, 2, [LearnerConfig(learning_starts=100)] * 2, [0, 1])
    stored = []
    observe = learner.observe
    learner.observe = lambda o, a, *rest: (stored.append(a.copy()), observe(o, a, *rest))[1]
    shield = Fixed()
    active = np.ones(2, dtype=bool)
    for step in range(3):
        it = learning_step(learner, env, obs, active, step + 1, shield)
        obs = it.obs
        np.testing.assert_array_equal(stored[-1], [[-1.0, 1.0]] * 2)
        np.testing.assert_array_equal(it.action, [[-1.0, 1.0]] * 2)
    assert shield.resets == [[0, 1]]  # both episodes ended at the time limit, step 3


SHIELDED_CURRICULUM = """\
seeds = [0]
eval_episodes = 2

[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10

[world]
max_steps = 30
num_obstacles = 3
obstacle_along_min = 20.0
obstacle_along_max = 120.0

[train]
eval_interval = 40
eval_episodes = 2
validation_episodes = 2

[[stage]]
name = "plain"
task = "cv"
episodes = 2

[[stage]]
name = "shielded"
task = "obstacles"
episodes = 2
init_from = "plain"
[stage.safety]
enabled = true
margin = 5.0
"""


def test_a_curriculum_stage_trains_through_the_filter_its_table_names(tmp_path, capsys):
    import json

    config = tmp_path / "c.toml"
    config.write_text(SHIELDED_CURRICULUM)
    out = tmp_path / "run"
    assert main(["curriculum", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
    assert "through the safety filter" in capsys.readouterr().out
    recorded = {s: json.loads((out / s / "config.json").read_text()).get("safety")
                for s in ("plain", "shielded")}
    assert recorded["plain"] is None
    assert recorded["shielded"]["enabled"] and recorded["shielded"]["margin"] == 5.0
    # --shield switches every stage on; the stage's own margin stays; --resume keeps it
    everywhere = tmp_path / "everywhere"
    assert main(["curriculum", "--config", str(config), "--out", str(everywhere), "--shield",
                 "--no-progress"]) == 0
    plain = json.loads((everywhere / "plain" / "config.json").read_text())["safety"]
    assert plain["enabled"] and plain["margin"] == SafetyConfig().margin
    saved = json.loads((everywhere / "curriculum.json").read_text())["source"]
    assert saved["safety"] == {"enabled": True}
    assert main(["curriculum", "--resume", str(everywhere), "--shield"]) == 2
    capsys.readouterr()


@pytest.mark.parametrize(("change", "message"), [
    ({"margin": -1.0}, r"stage 2 \(shielded\): \[safety\]: SafetyConfig.margin"),
    ({"colour": "red"}, r"colour"),
])
def test_a_bad_stage_safety_table_is_refused_before_training(change, message):
    import tomllib

    from uavtrack.train.curriculum import CurriculumError, parse_curriculum

    data = tomllib.loads(SHIELDED_CURRICULUM)
    data["stage"][1]["safety"].update(change)
    with pytest.raises(CurriculumError, match=rf"^c\.toml: .*{message}"):
        parse_curriculum(data, "c.toml")


def test_ppo_through_the_filter_stores_its_own_sample_and_the_world_gets_the_filtered_command(
        tmp_path):
    from uavtrack.agents import LearnerConfig
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.spec import RunSpec
    from uavtrack.train.trainer import trainer_class

    class Fixed:  # a filter that always sends full brake and a left turn
        def __call__(self, obs, action):
            return np.tile([-1.0, 1.0], (len(obs), 1))

        def reset(self, worlds=None, n=None):
            self.n = n or getattr(self, "n", 0)

    cfg = world_config("obstacles", max_steps=40)
    learner = LearnerConfig(algo="ppo", n_worlds=3, n_steps=8, n_epochs=1, minibatch_size=24)
    settings = TrainSettings(episodes=2, seeds=(0,), eval_interval=10_000, eval_episodes=1,
                             final_eval_episodes=1, progress=False)
    trainer = trainer_class([learner])(tmp_path / "run", RunSpec.of(
        cfg, [learner], settings, safety=SafetyConfig(enabled=True)))
    assert trainer.shield is not None
    trainer.shield = Fixed()
    trainer.start()
    assert trainer.shield.n == 3  # one filter row per world of the agent
    sent: list[np.ndarray] = []
    step = trainer.env.step
    trainer.env.step = lambda a: (sent.append(np.array(a)), step(a))[1]
    trainer.loop.advance(None, 0.0)
    assert len(sent) == 8
    np.testing.assert_array_equal(np.concatenate(sent), np.tile([-1.0, 1.0], (24, 1)))
    stored = trainer.loop.rollout.actions.reshape(-1, 2)
    assert not np.allclose(stored, [-1.0, 1.0])  # the policy's own samples, not the command
    assert np.isfinite(trainer.loop.rollout.log_probs).all()


def test_the_speed_governor_holds_the_speed_and_counts_as_a_change():
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.rollout import step_world

    # a target at 28 m/s that pursuit guidance chases at full throttle, nothing in the way
    cfg = world_config("cv", target_speed=28.0)
    world = TrackingWorld(cfg, 2)
    world.reset_worlds(np.arange(2), [seeding.np_random(s)[0] for s in (1, 2)])
    governed = SafetyFilter.for_world(cfg, SafetyConfig(max_speed=25.0))
    governed.reset(n=2)
    obs, policy, top, cut = world.observation(), PursuitGuidance(cfg), 0.0, 0
    for _ in range(150):
        asked = np.asarray(policy(obs[None]), dtype=np.float64).reshape(2, 2)
        sent = governed(obs, asked)
        speed = world.uav[:, 3].copy()
        fast = speed >= 25.0
        np.testing.assert_array_equal(sent[fast, 0], np.minimum(asked[fast, 0], 0.0))
        np.testing.assert_array_equal(sent[~fast], asked[~fast])  # open sky: nothing else
        np.testing.assert_array_equal(governed.active, (sent != asked).any(1))
        cut += int(governed.active.sum())
        obs = step_world(world, sent).next_obs
        top = max(top, float(world.uav[:, 3].max()))
    assert cut > 100  # it held the speed most of the time
    assert 25.0 <= top <= 25.0 + cfg.a_max * cfg.dt  # one step of acceleration past it at most


def test_a_policy_trained_through_the_filter_is_flown_through_its_parameters(tmp_path, capsys):
    import json

    config = tmp_path / "c.toml"
    config.write_text("[world]\nmax_steps = 30\n[learner]\nbatch_size = 16\nbuffer_size = 200\n"
                      "learning_starts = 10\n[train]\neval_interval = 1000\neval_episodes = 1\n"
                      "final_eval_episodes = 1\n[safety]\nenabled = true\nmargin = 5.0\n")
    run = tmp_path / "run"
    assert main(["train", "--task", "obstacles", "--episodes", "2", "--config", str(config),
                 "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    out = capsys.readouterr()
    assert "was trained through the safety filter" in out.err
    assert '"safety"' not in out.out  # never switched on by itself
    assert main(["evaluate", str(run), "--episodes", "2", "--json", "--shield"]) == 0
    assert json.loads(capsys.readouterr().out)["safety"]["margin"] == 5.0  # the training's
    other = tmp_path / "other.toml"
    other.write_text("[safety]\nmargin = 3.0\n")
    assert main(["evaluate", str(run), "--episodes", "2", "--json", "--shield", "--config",
                 str(other)]) == 0
    assert json.loads(capsys.readouterr().out)["safety"]["margin"] == 3.0  # the given table
