"""Seed groups (train/grouping.py, agents/grouped.py): a run of K agents trained as groups of
smaller learners is the same run, bit for bit and file for file; the choice is cached."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from uavtrack.agents import LearnerConfig
from uavtrack.agents.grouped import GroupedLearner, group_bounds
from uavtrack.agents.learners import make_learner
from uavtrack.agents.state import ALL_PARTS, learner_state
from uavtrack.config import world_config
from uavtrack.errors import ConfigError
from uavtrack.storage.files import read_csv
from uavtrack.train import checkpoint as ckpt
from uavtrack.train import grouping
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.state import TrainingState
from uavtrack.train.trainer import Trainer, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = dict(batch_size=16, buffer_size=300, learning_starts=20)
WORLD = world_config("cv", max_steps=25)
SEEDS = (3, 0, 7, 1, 5)


def _settings(**kw) -> TrainSettings:
    base = dict(episodes=4, seeds=SEEDS, eval_interval=30, eval_episodes=2,
                final_eval_episodes=3, checkpoint_interval=40, keep_checkpoints=10,
                progress=False, keep_best=True, validation_episodes=3)
    return TrainSettings(**{**base, **kw})


# ----------------------------------------------------------------------------- the groups
def test_group_bounds_are_consecutive_near_equal_and_at_most_the_size():
    assert group_bounds(5, 2) == [(0, 1), (1, 3), (3, 5)]
    assert group_bounds(32, 8) == [(0, 8), (8, 16), (16, 24), (24, 32)]
    assert group_bounds(3, 8) == [(0, 3)]
    for k in range(1, 40):
        for size in (1, 3, 8):
            b = group_bounds(k, size)
            assert b[0][0] == 0 and b[-1][1] == k
            assert all(x[1] == y[0] for x, y in zip(b[:-1], b[1:], strict=True))
            assert all(0 < hi - lo <= size for lo, hi in b)


def _feed(learner, rng, steps: int, k: int) -> list:
    """``steps`` act / observe / update rounds on random transitions, some agents inactive."""
    losses = []
    for t in range(steps):
        obs = rng.standard_normal((k, 12)).astype(np.float32)
        active = np.ones(k, dtype=bool)
        active[t % k] = t % 3 != 0
        action = learner.act(obs, explore=True, active=active)
        learner.observe(obs, action, rng.standard_normal(k).astype(np.float32),
                        rng.standard_normal((k, 12)).astype(np.float32),
                        (rng.random(k) < 0.05).astype(np.float32), active)
        losses.append(learner.update(active))
        if t % 10 == 9:
            learner.episode_start(rng.random(k) < 0.5)
    return losses


@pytest.mark.parametrize("algo", ["mn-ddpg", "td3", "sac"])
def test_grouped_learner_is_the_learner_bit_for_bit(algo):
    """Actions, losses, saved tensors, replay, noise and every generator: identical."""
    cfg = LearnerConfig(algo=algo, **SMALL)
    k = len(SEEDS)
    one = make_learner(12, 2, cfg, SEEDS)
    grouped = GroupedLearner(12, 2, cfg, SEEDS, 2)
    assert [b - a for a, b in grouped.bounds] == [1, 2, 2]
    out_one = _feed(one, np.random.default_rng(1), 60, k)
    out_grouped = _feed(grouped, np.random.default_rng(1), 60, k)
    for a, b in zip(out_one, out_grouped, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    s1, s2 = one.state_dict(ALL_PARTS), grouped.state_dict(ALL_PARTS)
    assert list(s1) == list(s2)
    for name in s1:
        assert torch.equal(s1[name], s2[name]), name
    l1, l2 = learner_state(one), grouped.learner_state()
    a1, a2 = l1.arrays(), l2.arrays()
    assert sorted(a1) == sorted(a2)
    for name in a1:
        np.testing.assert_array_equal(a1[name], a2[name], err_msg=name)
    assert l1.generators == l2.generators
    obs = np.random.default_rng(2).standard_normal((k, 4, 12)).astype(np.float32)
    np.testing.assert_array_equal(one.policy_numpy(obs), grouped.policy_numpy(obs))
    np.testing.assert_array_equal(one.ready(), grouped.ready())
    np.testing.assert_array_equal(one.n_updates, grouped.n_updates)

    # Loading either's state into a fresh one of the other kind continues the same way.
    fresh = GroupedLearner(12, 2, cfg, SEEDS, 3)
    fresh.load_state_dict(s1, ALL_PARTS)
    fresh.load_learner_state(l1)
    more_one = _feed(one, np.random.default_rng(3), 10, k)
    more_fresh = _feed(fresh, np.random.default_rng(3), 10, k)
    for a, b in zip(more_one, more_fresh, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="shape"):
        fresh.load_state_dict({n: t[:2] for n, t in s1.items()}, ALL_PARTS)


# --------------------------------------------------------------------------- whole runs
def _rows(path):
    header, rows = read_csv(path)
    keep = [i for i, name in enumerate(header) if name != "wall_time"]
    return [header[i] for i in keep], [[r[i] for i in keep] for r in rows]


def _same_run(a, b) -> None:
    """Every file two runs write, byte for byte, but for the wall times (metrics.csv's column,
    and the checkpoints' record of that file) and the files' creation times."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files:
        if rel.name == "metrics.csv":
            assert _rows(a / rel) == _rows(b / rel)
        elif rel.name == ".uavtrack-files.json":  # digests of files with times in them
            assert (json.loads((a / rel).read_text())["files"].keys()
                    == json.loads((b / rel).read_text())["files"].keys())
        elif rel.suffix == ".json" and rel.name != "config.json":
            ja, jb = (_without_times(json.loads((d / rel).read_text())) for d in (a, b))
            assert ja == jb, rel
        else:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    for name in sorted(p.name for p in (a / "checkpoints").glob("ckpt-*.json")):
        sa, sb = (TrainingState.load(ckpt.load_checkpoint(d / "checkpoints" / name))
                  for d in (a, b))
        assert sa.learner.generators == sb.learner.generators


def _without_times(data):
    """A JSON file's content without creation times and metrics.csv's size and digest."""
    if isinstance(data, dict):
        return {k: _without_times(v) for k, v in data.items()
                if k not in ("created", "metrics.csv", "wall", "wall_s")}
    if isinstance(data, list):
        return [_without_times(v) for v in data]
    return data


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same 5-agent run, as one learner and as groups of at most 2 (1 + 2 + 2)."""
    root = tmp_path_factory.mktemp("grouping")
    mp = pytest.MonkeyPatch()
    learner = LearnerConfig(algo="td3", **SMALL)
    try:
        mp.setenv(grouping.ENV_VAR, "off")
        whole = train(root / "whole", WORLD, learner, _settings())
        mp.setenv(grouping.ENV_VAR, "2")
        split = train(root / "split", WORLD, learner, _settings())
    finally:
        mp.undo()
    return root, whole, split, learner


def test_a_run_split_into_groups_is_the_unsplit_run(runs):
    root, whole, split, _ = runs
    assert not isinstance(whole.learner, GroupedLearner)
    assert isinstance(split.learner, GroupedLearner) and len(split.learner.groups) == 3
    np.testing.assert_array_equal(whole.returns, split.returns)
    for m, v in whole.final.agent_means().items():
        np.testing.assert_array_equal(v, split.final.agent_means()[m])
    _same_run(root / "whole", root / "split")


def test_a_grouped_checkpoint_resumes_ungrouped_and_the_other_way(runs, tmp_path, monkeypatch):
    root, _, _, learner = runs
    for source, env in (("split", "off"), ("whole", "3")):
        again = tmp_path / f"from-{source}"
        shutil.copytree(root / source, again)
        first = sorted((again / "checkpoints").glob("ckpt-*.json"))[0]
        monkeypatch.setenv(grouping.ENV_VAR, env)
        train(again, WORLD, learner, _settings(),
              resume_from=ckpt.load_checkpoint(ckpt.checkpoint_stem(first)))
        _same_run(root / "whole", again)


def test_small_runs_ppo_mixed_noise_and_off_are_never_grouped(monkeypatch):
    monkeypatch.delenv(grouping.ENV_VAR, raising=False)
    monkeypatch.setattr(grouping, "group_size", lambda *a, **k: pytest.fail("measured"))
    cpu = dict(hidden=(64, 64), batch_size=16, obs_dim=12, device="cpu")
    assert grouping.run_group_size(["ddpg"] * 8, ["ou"] * 8, **cpu) is None  # <= AUTO_MIN
    assert grouping.run_group_size(["ppo"] * 40, ["ou"] * 40, **cpu) is None
    assert grouping.run_group_size(["ddpg"] * 40, ["ou"] * 20 + ["mixed"] * 20, **cpu) is None
    assert grouping.run_group_size(["ddpg"] * 40, ["ou"] * 40,
                                   **{**cpu, "device": "cuda"}) is None
    monkeypatch.setenv(grouping.ENV_VAR, "off")
    assert grouping.run_group_size(["ddpg"] * 40, ["ou"] * 40, **cpu) is None
    monkeypatch.setenv(grouping.ENV_VAR, "4")
    assert grouping.run_group_size(["ddpg"] * 40, ["ou"] * 40, **cpu) == 4
    assert grouping.run_group_size(["ddpg"] * 4, ["ou"] * 4, **cpu) is None  # fits one group
    for bad in ("-1", "two", "1.5"):
        monkeypatch.setenv(grouping.ENV_VAR, bad)
        with pytest.raises(ConfigError, match=grouping.ENV_VAR):
            grouping.run_group_size(["ddpg"] * 40, ["ou"] * 40, **cpu)


def test_the_trainer_groups_a_large_run_by_the_measured_size(tmp_path, monkeypatch):
    monkeypatch.delenv(grouping.ENV_VAR, raising=False)
    monkeypatch.setattr(grouping, "group_size", lambda *a, **k: 8)
    seeds = tuple(range(12))
    t = Trainer(tmp_path / "r", RunSpec.of(WORLD, LearnerConfig(algo="ddpg", **SMALL),
                                           _settings(seeds=seeds)))
    assert t.loop.group_size == 8 and isinstance(t.learner, GroupedLearner)
    assert [b - a for a, b in t.learner.bounds] == [6, 6]
    monkeypatch.setattr(grouping, "group_size", lambda *a, **k: 32)
    t = Trainer(tmp_path / "r", RunSpec.of(WORLD, LearnerConfig(algo="ddpg", **SMALL),
                                           _settings(seeds=seeds)))
    assert t.loop.group_size is None and not isinstance(t.learner, GroupedLearner)


# ------------------------------------------------------------------- choice and the cache
def test_choose_takes_the_largest_k_within_the_tolerance():
    assert grouping.choose({1: 100.0, 2: 180.0, 4: 300.0, 8: 330.0, 16: 320.0, 32: 250.0}) == 16
    assert grouping.choose({1: 1.0, 8: 2.0, 32: 2.2}) == 32
    assert grouping.choose({1: 1.0, 8: 2.0, 32: 1.8}) == 8


def test_the_group_size_is_measured_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv(grouping.CACHE_ENV_VAR, str(tmp_path / "cache"))
    calls = []

    def fake(*args, **kw):
        calls.append(args)
        return {1: 10.0, 2: 19.0, 4: 30.0, 8: 40.0, 16: 41.0, 32: 30.0}

    monkeypatch.setattr(grouping, "measure", fake)
    assert grouping.group_size("td3", (64, 64), 128) == 16
    assert grouping.group_size("td3", (64, 64), 128) == 16
    assert len(calls) == 1
    data = json.loads(grouping.cache_path().read_text())
    (entry,) = data["entries"].values()
    assert entry["group_size"] == 16 and entry["rates"]["32"] == 30.0
    assert grouping.group_size("td3", (32, 32), 128) == 16  # another shape: measured
    assert len(calls) == 2
    assert grouping.clear_cache() and not grouping.cache_path().exists()
    grouping.group_size("td3", (64, 64), 128)
    assert len(calls) == 3
    grouping.cache_path().write_text("{ damaged")
    assert grouping.group_size("td3", (64, 64), 128) == 16  # measured again, rewritten
    assert len(calls) == 4 and json.loads(grouping.cache_path().read_text())["version"] == 1


def test_cache_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv(grouping.CACHE_ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert grouping.cache_dir() == tmp_path / "xdg" / "uavtrack"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert grouping.cache_dir() == tmp_path / "home" / ".cache" / "uavtrack"
    monkeypatch.setenv(grouping.CACHE_ENV_VAR, str(tmp_path / "own"))
    assert grouping.cache_dir() == tmp_path / "own"


def test_measure_reports_a_rate_per_k_without_touching_global_streams():
    state = torch.get_rng_state()
    np_state = np.random.get_state()[1].copy()  # noqa: NPY002 (the global one)
    rates = grouping.measure("ddpg", (16, 16), 8, ks=(1, 2), window_s=0.01, windows=1)
    assert set(rates) == {1, 2} and all(r > 0 for r in rates.values())
    assert torch.equal(state, torch.get_rng_state())
    np.testing.assert_array_equal(np_state, np.random.get_state()[1])  # noqa: NPY002
