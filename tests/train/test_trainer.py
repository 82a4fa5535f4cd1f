"""The trainer: run files, reproducibility, batch = alone, episode ends, init, guards, resume."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from uavtrack.agents import PARTS, ActorCritic, LearnerConfig
from uavtrack.config import conditions, world_config
from uavtrack.errors import ConfigError, TrainingError
from uavtrack.evaluation import (
    METRICS,
    TEST_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    evaluate,
    validation_seeds,
)
from uavtrack.evaluation import test_seeds as eval_seeds
from uavtrack.policies.load import load_policy
from uavtrack.storage.files import read_csv
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.off_policy import OffPolicyLoop
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.trainer import EPISODE_COLUMNS, EVAL_COLUMNS, Trainer, train

SMALL = dict(batch_size=16, buffer_size=400, learning_starts=20)
WORLD = world_config("cv", max_steps=25)
LEARNER = LearnerConfig(algo="mn-ddpg", **SMALL)


def settings(seeds=(0, 1), episodes=3, **kw) -> TrainSettings:
    base = dict(episodes=episodes, seeds=seeds, eval_interval=30, eval_episodes=2,
                final_eval_episodes=5, checkpoint_interval=10_000, progress=False)
    return TrainSettings(**{**base, **kw})


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished K=2 run of 3 episodes each."""
    run_dir = tmp_path_factory.mktemp("trainer") / "run"
    return train(run_dir, WORLD, LEARNER, settings())


def _without_wall_time(path) -> tuple[list[str], list[list[str]]]:
    header, rows = read_csv(path)
    keep = [i for i, name in enumerate(header) if name != "wall_time"]
    return [header[i] for i in keep], [[r[i] for i in keep] for r in rows]


# ------------------------------------------------------------------------------- run files
def test_run_writes_config_metrics_eval_policy_and_final_eval(run):
    d = run.run_dir
    config = json.loads((d / "config.json").read_text())
    assert config["world"]["max_steps"] == 25 and config["world"]["target_motion"] == "cv"
    assert [c["algo"] for c in config["learners"]] == ["mn-ddpg", "mn-ddpg"]
    assert config["learners"][0]["batch_size"] == 16
    assert config["train"]["seeds"] == [0, 1] and config["train"]["episodes"] == 3

    header, rows = read_csv(d / "metrics.csv")
    assert header == EPISODE_COLUMNS
    col = {name: header.index(name) for name in header}
    pairs = sorted((int(r[col["agent"]]), int(r[col["episode"]])) for r in rows)
    assert pairs == [(k, e) for k in range(2) for e in range(3)]  # one row per (agent, episode)
    for r in rows:
        agent, episode = int(r[col["agent"]]), int(r[col["episode"]])
        assert int(r[col["seed"]]) == agent and r[col["algo"]] == "mn-ddpg"
        assert 1 <= int(r[col["length"]]) <= 25
        assert float(r[col["return"]]) == run.returns[agent, episode]
        assert 0.0 <= float(r[col["tracking_ratio"]]) <= 1.0
        # success = reached the step limit without termination
        ended = int(r[col["collided"]]) or int(r[col["lost"]])
        assert int(r[col["success"]]) == (not ended) == (int(r[col["length"]]) == 25)
    assert np.isfinite(run.returns).all()
    # env_step counts the batch's steps: each agent's episodes end at increasing steps
    for k in range(2):
        steps = [int(r[col["env_step"]]) for r in rows if int(r[col["agent"]]) == k]
        lengths = [int(r[col["length"]]) for r in rows if int(r[col["agent"]]) == k]
        assert steps == list(np.cumsum(lengths))

    header, rows = read_csv(d / "eval.csv")
    assert header == EVAL_COLUMNS
    total_steps = max(int(r[col["env_step"]]) for r in read_csv(d / "metrics.csv")[1])
    evals_at = sorted({int(r[header.index("env_step")]) for r in rows})
    assert evals_at == list(range(0, total_steps + 1, 30))
    assert len(rows) == 2 * len(evals_at)

    policy = ckpt.load_checkpoint(d / "policy")
    assert (d / "policy.safetensors").is_file()
    assert policy.meta["kind"] == "policy" and policy.meta["num_agents"] == 2
    assert policy.meta["obs_dim"] == 12 and policy.meta["seeds"] == [0, 1]
    final_state = run.learner.state_dict(PARTS)
    assert set(policy.tensors) == set(final_state)
    for name, t in final_state.items():
        assert torch.equal(policy.tensors[name], t), name

    final = json.loads((d / "final_eval.json").read_text())
    assert final["test_seeds"] == {"first": TEST_SEED_OFFSET, "count": 5}
    assert [a["seed"] for a in final["agents"]] == [0, 1]
    again = evaluate(load_policy(d), WORLD, 2, eval_seeds(5)).agent_means()
    for i, agent in enumerate(final["agents"]):
        assert set(METRICS) <= set(agent)
        for m in METRICS:
            assert agent[m] == pytest.approx(float(again[m][i]), abs=1e-9), m


def test_same_seed_twice_gives_identical_files(run, tmp_path):
    again = train(tmp_path / "again", WORLD, LEARNER, settings())
    # wall_time is the only column that may differ
    assert _without_wall_time(again.run_dir / "metrics.csv") == _without_wall_time(
        run.run_dir / "metrics.csv")
    assert (again.run_dir / "eval.csv").read_bytes() == (run.run_dir / "eval.csv").read_bytes()
    assert (again.run_dir / "policy.safetensors").read_bytes() == (
        run.run_dir / "policy.safetensors").read_bytes()
    other = train(tmp_path / "other", WORLD, LEARNER, settings(seeds=(2, 3)))
    assert not np.array_equal(other.returns, run.returns)


def test_agent_in_a_batch_follows_its_solo_run(tmp_path):
    """Acceptance criterion: agent k in a K=3 batch (other seeds, another algo, another lr)
    has the per-episode returns it has when trained alone."""
    batch_cfgs = [LearnerConfig(algo="ddpg", **SMALL), LEARNER,
                  LearnerConfig(algo="mn-ddpg", actor_lr=3e-4, **SMALL)]
    batch = train(tmp_path / "batch", WORLD, batch_cfgs, settings(seeds=(3, 5, 7), episodes=4))
    alone = train(tmp_path / "alone", WORLD, LEARNER, settings(seeds=(5,), episodes=4))
    assert (batch.learner.n_updates > 0).all()  # it did learn
    np.testing.assert_allclose(batch.returns[1], alone.returns[0], rtol=0, atol=1e-5)
    assert not np.allclose(batch.returns[0], batch.returns[1])
    labels = {r[2] for r in read_csv(tmp_path / "batch" / "metrics.csv")[1]}
    assert labels == {"ddpg", "mn-ddpg"}


def test_terminated_stored_for_loss_not_for_truncation(tmp_path):
    """Losses (terminated) are stored with terminated = 1 and not bootstrapped; time-limit
    truncations with terminated = 0 and bootstrapped; the last next_obs is the real one."""
    world = world_config("cv", max_steps=40, detection_range=45.0, target_distance_min=30.0,
                         target_distance_max=40.0)
    result = train(tmp_path / "ends", world, LearnerConfig(**{**SMALL, "buffer_size": 1000}),
                   settings(episodes=8, eval_interval=1000))
    header, rows = read_csv(tmp_path / "ends" / "metrics.csv")
    col = {name: header.index(name) for name in header}
    buf = result.learner.buffer
    seen = {"lost": 0, "truncated": 0}
    for k in range(2):
        mine = sorted((r for r in rows if int(r[col["agent"]]) == k),
                      key=lambda r: int(r[col["episode"]]))
        lengths = np.array([int(r[col["length"]]) for r in mine])
        assert buf.size[k] == lengths.sum() <= buf.capacity
        ends = np.cumsum(lengths) - 1
        term = buf.terminated[k, : buf.size[k], 0]
        expected = np.zeros_like(term)
        for r, end in zip(mine, ends, strict=True):
            lost, truncated = int(r[col["lost"]]), int(r[col["success"]])
            assert lost + truncated == 1  # no obstacles here: every episode ends one of the two
            expected[end] = lost
            seen["lost" if lost else "truncated"] += 1
            if lost:  # the stored next observation is the final one: D beyond L_T
                assert buf.next_obs[k, end, 4] > 1.0
        np.testing.assert_array_equal(term, expected)
        # Within an episode next_obs[t] is obs[t+1]; across an end it is not (autoreset).
        inside = np.setdiff1d(np.arange(buf.size[k] - 1), ends)
        np.testing.assert_array_equal(buf.next_obs[k, inside], buf.obs[k, inside + 1])
        for end in ends[:-1]:
            assert not np.array_equal(buf.next_obs[k, end], buf.obs[k, end + 1])
    assert seen["lost"] > 0 and seen["truncated"] > 0  # the run shows both kinds of end

    # The critic targets built from these flags: y = r at a loss, r + gamma Q' at a truncation.
    n = int(buf.size.min())
    as_t = {f: torch.from_numpy(getattr(buf, f)[:, :n].copy())
            for f in ("reward", "terminated", "next_obs")}
    y = result.learner.target_values(as_t["reward"], as_t["terminated"], as_t["next_obs"])
    term = as_t["terminated"].bool()
    assert term.any() and (~term).any()
    assert torch.equal(y[term], as_t["reward"][term])
    assert (y[~term] != as_t["reward"][~term]).all()


# ------------------------------------------------------------------------------------ init
def test_init_starts_from_the_saved_networks(run, tmp_path):
    init = ckpt.load_checkpoint(run.run_dir / "policy")
    trainer = Trainer(tmp_path / "t", RunSpec.of(WORLD, LEARNER, settings()), init=init)
    state = trainer.learner.state_dict(PARTS)
    for name, t in init.tensors.items():
        assert torch.equal(state[name], t), name
    fresh = ActorCritic(12, 2, LEARNER, [0, 1]).state_dict(PARTS)
    assert not torch.equal(state["actor.l0.weight"], fresh["actor.l0.weight"])

    # Only the actor: the critic keeps its fresh initialisation; the targets start as their
    # online networks.
    trainer = Trainer(tmp_path / "t", RunSpec.of(WORLD, LEARNER, settings()), init=init,
                      init_parts=("actor",))
    state = trainer.learner.state_dict(PARTS)
    for layer in ("l0.weight", "l2.bias"):
        assert torch.equal(state[f"actor.{layer}"], init.tensors[f"actor.{layer}"])
        assert torch.equal(state[f"actor_target.{layer}"], init.tensors[f"actor.{layer}"])
        assert torch.equal(state[f"critic.{layer}"], fresh[f"critic.{layer}"])
        assert torch.equal(state[f"critic_target.{layer}"], fresh[f"critic.{layer}"])
    assert not torch.equal(init.tensors["actor_target.l0.weight"], init.tensors["actor.l0.weight"])

    # A single-agent policy starts every agent; another agent count is refused.
    single = train(tmp_path / "one", WORLD, LEARNER, settings(seeds=(9,), episodes=1))
    one = ckpt.load_checkpoint(single.run_dir / "policy")
    trainer = Trainer(tmp_path / "t", RunSpec.of(WORLD, LEARNER, settings()), init=one)
    state = trainer.learner.state_dict()
    for k in range(2):
        assert torch.equal(state["actor.l1.bias"][k], one.tensors["actor.l1.bias"][0])
    with pytest.raises(ckpt.CheckpointError, match="holds 2 agents but this run trains 3"):
        Trainer(tmp_path / "t", RunSpec.of(WORLD, LEARNER, settings(seeds=(0, 1, 2))), init=init)


def test_init_with_another_observation_size_names_both(tmp_path):
    relative = world_config("cv", max_steps=10, observation="relative")
    src = train(tmp_path / "rel", relative, LEARNER, settings(seeds=(0,), episodes=1))
    init = ckpt.load_checkpoint(src.run_dir / "policy")
    with pytest.raises(ckpt.CheckpointError, match=r"obs_dim 14 but the environment has 12"):
        Trainer(tmp_path / "t", RunSpec.of(WORLD, LEARNER, settings(seeds=(0,))), init=init)


# ---------------------------------------------------------------------------------- guards
def test_nan_loss_stops_training_naming_the_step(monkeypatch, tmp_path):
    original = ActorCritic.update

    def diverged(self, active=None):
        out = original(self, active)
        out.critic_loss[~np.isnan(out.critic_loss)] = np.nan
        return out

    monkeypatch.setattr(ActorCritic, "update", diverged)
    # learning_starts = 20: the first gradient step is taken at env step 21
    with pytest.raises(TrainingError, match=r"non-finite critic_loss at env step 21 for agents "
                                            r"\[0, 1\]"):
        train(tmp_path / "nan", WORLD, LEARNER, settings())


def test_nan_action_stops_training(monkeypatch, tmp_path):
    original = ActorCritic.act

    def broken(self, obs, explore=True, active=None):
        action = original(self, obs, explore, active)
        action[1] = np.nan
        return action

    monkeypatch.setattr(ActorCritic, "act", broken)
    with pytest.raises(TrainingError, match=r"non-finite action at env step 1 for agents \[1\]"):
        train(tmp_path / "nan", WORLD, LEARNER, settings())


def test_td3_skipped_actor_steps_are_not_failures(tmp_path):
    # TD3 reports NaN actor_loss on the critic-only steps of its policy delay: not an error.
    result = train(tmp_path / "td3", WORLD, LearnerConfig(algo="td3", **SMALL),
                   settings(episodes=2))
    assert (result.learner.n_updates > 1).all() and np.isfinite(result.returns).all()


# --------------------------------------------------------------------------- checkpoints
def test_interrupted_run_resumes_exactly(run, monkeypatch, tmp_path):
    original = OffPolicyLoop._iteration

    def stop_at_37(self):
        finished = original(self)
        if self.run.step == 37:  # mid-episode, as Ctrl-C would
            self.run._stop_requested = True
        return finished

    monkeypatch.setattr(OffPolicyLoop, "_iteration", stop_at_37)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "r", WORLD, LEARNER, settings())
    monkeypatch.setattr(OffPolicyLoop, "_iteration", original)
    assert (tmp_path / "r" / "checkpoints" / "ckpt-000000037.json").is_file()
    assert not (tmp_path / "r" / "policy.json").exists()
    resumed = train(tmp_path / "r", WORLD, LEARNER, settings(), resume=True)
    np.testing.assert_array_equal(resumed.returns, run.returns)
    assert _without_wall_time(tmp_path / "r" / "metrics.csv") == _without_wall_time(
        run.run_dir / "metrics.csv")
    assert (tmp_path / "r" / "eval.csv").read_bytes() == (run.run_dir / "eval.csv").read_bytes()
    assert (tmp_path / "r" / "policy.safetensors").read_bytes() == (
        run.run_dir / "policy.safetensors").read_bytes()


def test_fresh_run_removes_an_earlier_runs_checkpoints(tmp_path):
    d = tmp_path / "r"
    train(d, WORLD, LEARNER, settings(episodes=3, checkpoint_interval=30))
    old = sorted(p.name for p in (d / "checkpoints").glob("*.json"))
    train(d, WORLD, LEARNER, settings(episodes=1, checkpoint_interval=10))
    new = sorted(p.name for p in (d / "checkpoints").glob("*.json"))
    assert not set(old) & set(new)
    # the kept checkpoints are this run's last ones, not the earlier run's later steps
    latest = ckpt.latest_good_checkpoint(d / "checkpoints")
    assert latest.meta["step"] == max(int(r[4]) for r in read_csv(d / "metrics.csv")[1])


# ------------------------------------------------------------------------------- keep_best
# The target starts 10-30 m away, about D_e: tracking ratios differ from snapshot to snapshot.
NEAR = world_config("cv", max_steps=25, target_distance_min=10.0, target_distance_max=30.0)


def _validation_means(policy, k: int, episodes: int) -> dict[str, np.ndarray]:
    return evaluate(policy, NEAR, k, validation_seeds(episodes)).agent_means()


@pytest.fixture(scope="module")
def best_run(tmp_path_factory):
    """A K=2 run that keeps each agent's best validation snapshot (6 candidates each)."""
    run_dir = tmp_path_factory.mktemp("best") / "run"
    return train(run_dir, NEAR, LEARNER,
                 settings(episodes=5, keep_best=True, validation_episodes=4))


def test_validation_score_prefers_safe_snapshots_then_tracking():
    s = settings(keep_best=True, max_validation_collisions=0.25)
    score = s.validation_score({"tracking_ratio": np.array([0.9, 0.8, 0.5, 0.95, 0.02]),
                                "collided": np.array([0.0, 0.25, 0.5, 0.55, 0.3]),
                                "lost": np.array([0.0, 0.0, 0.0, 0.1, 0.7])})
    # 0.25 is still acceptable; beyond the limit the fewest failures (collided + lost) win, so
    # an untrained policy that loses the target in 70% of the episodes ranks last
    np.testing.assert_allclose(score, [0.9, 0.8, -1.5, -1.65, -2.0])
    assert np.argsort(-score).tolist() == [0, 1, 2, 3, 4]


def test_keep_best_keeps_the_snapshot_with_the_best_validation_score(best_run):
    d = best_run.run_dir
    record = json.loads((d / "final_eval.json").read_text())
    assert record["policy"] == "best on validation"
    assert record["validation_seeds"] == {"first": VALIDATION_SEED_OFFSET, "count": 4}
    kept = record["kept"]
    # Candidates: the evaluations every 30 steps and the last weights (5 episodes x 25 steps).
    assert all(k["env_step"] in {0, 30, 60, 90, 120, 125} for k in kept)
    assert any(k["env_step"] != 125 for k in kept)  # an earlier snapshot won: not the last
    # The saved policy is the kept snapshot: re-evaluated, it scores what was recorded ...
    s = settings(keep_best=True, validation_episodes=4)
    got = s.validation_score(_validation_means(load_policy(d / "policy.json"), 2, 4))
    np.testing.assert_allclose(got, [k["validation_score"] for k in kept], rtol=1e-12)
    # ... which is at least what the last weights score (they were a candidate).
    last = ckpt.load_checkpoint(ckpt.latest_good_checkpoint(d / "checkpoints").path)
    learner = ActorCritic(NEAR.obs_dim, 2, LEARNER, [0, 1])
    learner.load_state_dict(last.tensors, PARTS)
    assert np.all(got >= s.validation_score(_validation_means(learner.policy_numpy, 2, 4)))
    # validation.csv logs every candidate; an agent's last "best so far" row is the kept one.
    header, rows = read_csv(d / "validation.csv")
    col = {name: header.index(name) for name in header}
    assert len(rows) == 2 * 6 and header[-1] == "best_so_far"
    for i, k in enumerate(kept):
        mine = [r for r in rows if int(r[col["agent"]]) == i]
        scores = s.validation_score({m: np.array([float(r[col[f"validation_{m}"]])
                                                  for r in mine])
                                     for m in ("tracking_ratio", "collided", "lost")})
        best = [j for j, r in enumerate(mine) if r[col["best_so_far"]] == "1"][-1]
        assert int(mine[best][col["env_step"]]) == k["env_step"]
        assert scores[best] == pytest.approx(k["validation_score"]) == scores.max()
    # The test metrics of the last weights are recorded next to those of the kept policy.
    assert [a["seed"] for a in record["last_weights"]] == [0, 1]
    final = best_run.final.agent_means()
    assert [a["return"] for a in record["agents"]] == pytest.approx(final["return"].tolist())


def test_keep_best_can_validate_under_a_condition_set(tmp_path):
    """validation_conditions = "field": the kept snapshots are scored under the field
    conditions, not in the run's own (here clean) world."""
    s = settings(episodes=4, keep_best=True, validation_episodes=4,
                 validation_conditions="field")
    d = train(tmp_path / "run", NEAR, LEARNER, s).run_dir
    kept = json.loads((d / "final_eval.json").read_text())["kept"]
    field = dataclasses.replace(NEAR, **conditions("field"))
    policy = load_policy(d / "policy.json")
    under_field = evaluate(policy, field, 2, validation_seeds(4)).agent_means()
    np.testing.assert_allclose(s.validation_score(under_field),
                               [k["validation_score"] for k in kept], rtol=1e-12)
    # the run's own world scores the same policy differently: the option made the difference
    assert not np.allclose(s.validation_score(_validation_means(policy, 2, 4)),
                           [k["validation_score"] for k in kept])
    assert json.loads((d / "config.json").read_text())["train"]["validation_conditions"] == "field"


def test_validation_under_a_condition_set_judges_contact_not_the_training_margin(tmp_path):
    """A collision margin is a device to train with: snapshots validated under "field" are
    judged by what they touch."""
    near_obstacles = world_config("obstacles", max_steps=60, obstacle_along_min=30.0,
                                  obstacle_along_max=80.0, collision_margin=15.0)
    s = settings(episodes=2, keep_best=True, validation_episodes=6,
                 validation_conditions="field")
    d = train(tmp_path / "run", near_obstacles, LEARNER, s).run_dir
    kept = [k["validation_score"] for k in json.loads((d / "final_eval.json").read_text())["kept"]]
    policy = load_policy(d / "policy.json")
    field = dataclasses.replace(near_obstacles, **conditions("field"))
    contact, margin = (evaluate(policy, dataclasses.replace(field, collision_margin=m), 2,
                                validation_seeds(6)).agent_means() for m in (0.0, 15.0))
    np.testing.assert_allclose(s.validation_score(contact), kept, rtol=1e-12)
    assert np.all(margin["collided"] > contact["collided"])  # the margin would have counted more


def test_validation_conditions_must_be_a_shipped_condition_set_or_world_fields():
    with pytest.raises(ConfigError, match="validation_conditions.*'windy'"):
        settings(validation_conditions="windy")
    with pytest.raises(ConfigError, match="validation_conditions: .*actuator_delay must be >= 0"):
        settings(validation_conditions={"actuator_delay": -0.2})
    with pytest.raises(ConfigError, match="validation_conditions: .*unknown.*'gale'"):
        settings(validation_conditions={"gale": 1.0})


def test_keep_best_can_validate_under_a_table_of_world_fields(tmp_path):
    """The same as a shipped set, from the fields themselves: "field" spelled out."""
    named = settings(episodes=3, keep_best=True, validation_episodes=4,
                     validation_conditions="field")
    spelled = dataclasses.replace(named, validation_conditions=conditions("field"))
    runs = [train(tmp_path / name, NEAR, LEARNER, s).run_dir
            for name, s in (("named", named), ("spelled", spelled))]
    kept = [json.loads((d / "final_eval.json").read_text())["kept"] for d in runs]
    assert [k["validation_score"] for k in kept[0]] == [k["validation_score"] for k in kept[1]]
    clean = train(tmp_path / "clean", NEAR, LEARNER,
                  dataclasses.replace(named, validation_conditions=None)).run_dir
    own = json.loads((clean / "final_eval.json").read_text())["kept"]
    assert [k["validation_score"] for k in own] != [k["validation_score"] for k in kept[0]]


def test_keep_best_snapshots_all_four_networks_together(best_run):
    d = best_run.run_dir
    policy = ckpt.load_checkpoint(d / "policy")
    last = ckpt.load_checkpoint(ckpt.latest_good_checkpoint(d / "checkpoints").path)
    kept = json.loads((d / "final_eval.json").read_text())["kept"]
    for name, t in policy.tensors.items():
        torch.testing.assert_close(t, last.tensors[f"best.{name}"], rtol=0, atol=0)
    for i, k in enumerate(kept):
        same = all(torch.equal(policy.tensors[n][i], last.tensors[n][i]) for n in policy.tensors)
        assert same == (k["env_step"] == last.meta["step"]), (i, k)


def test_keep_best_run_resumes_exactly(best_run, monkeypatch, tmp_path):
    original = OffPolicyLoop._iteration

    def stop_at_70(self):
        finished = original(self)
        if self.run.step == 70:
            self.run._stop_requested = True
        return finished

    monkeypatch.setattr(OffPolicyLoop, "_iteration", stop_at_70)
    s = settings(episodes=5, keep_best=True, validation_episodes=4)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "r", NEAR, LEARNER, s)
    monkeypatch.setattr(OffPolicyLoop, "_iteration", original)
    train(tmp_path / "r", NEAR, LEARNER, s, resume=True)
    for name in ("policy.safetensors", "final_eval.json", "validation.csv"):
        assert (tmp_path / "r" / name).read_bytes() == (best_run.run_dir / name).read_bytes()


def test_without_keep_best_the_policy_is_the_last_weights(run):
    record = json.loads((run.run_dir / "final_eval.json").read_text())
    assert record["policy"] == "last weights" and "kept" not in record
    assert not (run.run_dir / "validation.csv").exists()
    policy = ckpt.load_checkpoint(run.run_dir / "policy")
    last = ckpt.load_checkpoint(ckpt.latest_good_checkpoint(run.run_dir / "checkpoints").path)
    for name, t in policy.tensors.items():
        assert torch.equal(t, last.tensors[name]), name
