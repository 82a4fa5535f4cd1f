"""Transfer learning by task decomposition: curriculum files, stages, weight transfer, restart."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest
import torch

from uavtrack.agents import PARTS, ActorCritic, LearnerConfig
from uavtrack.config import world_config
from uavtrack.experiments.report import curriculum_report
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.curriculum import (
    PRESETS,
    CurriculumError,
    load_curriculum,
    parse_curriculum,
    preset_path,
    run_curriculum,
)
from uavtrack.train.trainer import Trainer

TINY = """\
seeds = [0, 1]
eval_episodes = 3

[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10

[world]
max_steps = 30

[train]
eval_interval = 40
eval_episodes = 2
checkpoint_interval = 1000

[[stage]]
name = "N1"
task = "cv"
episodes = 2

[[stage]]
name = "N2"
task = "maneuver"
episodes = 2
init_from = "N1"

[[stage]]
name = "final"
task = "obstacles"
episodes = 2
init_from = "N2"
transfer = ["actor", "critic"]
keep_best = true
"""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny 3-stage curriculum, run once; the learner state of every stage at its start."""
    root = tmp_path_factory.mktemp("curriculum")
    (root / "tiny.toml").write_text(TINY)
    curriculum = load_curriculum(root / "tiny.toml")
    starts: dict[str, dict] = {}
    original = Trainer.start

    def spy(self: Trainer) -> None:
        original(self)
        starts[self.run_dir.name] = {"state": self.learner.state_dict(PARTS),
                                     "episode": self.learner.episode.copy()}

    mp = pytest.MonkeyPatch()
    mp.setattr(Trainer, "start", spy)
    log: list[str] = []
    try:
        dirs = run_curriculum(curriculum, root / "out", progress=False, log=log.append)
    finally:
        mp.undo()
    return {"curriculum": curriculum, "out": root / "out", "dirs": dirs, "starts": starts,
            "log": log}


def _snapshot(directory):
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in directory.rglob("*")
            if p.is_file()}


# ------------------------------------------------------------------------------- presets
def test_shipped_presets_parse():
    full = load_curriculum(preset_path("curriculum"))
    assert [(s.name, s.task, s.episodes, s.init_from) for s in full.stages] == [
        ("N1", "cv", 300, None), ("N2", "maneuver", 300, "N1"), ("final", "obstacles", 800, "N2")]
    assert full.seeds == (0, 1, 2, 3, 4) and full.eval_episodes == 200
    assert all(s.algo == "mn-ddpg" for s in full.stages)
    assert full.stages[1].transfer == PARTS and full.stages[0].transfer == ()
    assert [s.keep_best for s in full.stages] == [None, None, True]
    quick = load_curriculum(preset_path("quick"), seeds=[7])
    assert [s.episodes for s in quick.stages] == [40, 40, 200] and quick.seeds == (7,)
    # the robust preset: the final task from scratch at the default learning rates with a
    # replay buffer that holds the whole run, its snapshot chosen under the field conditions
    field = load_curriculum(preset_path("field"))
    assert [(s.name, s.task, s.episodes, s.init_from) for s in field.stages] == [
        ("final", "obstacles", 1800, None)]
    assert field.stages[0].learner == {"buffer_size": 1_000_000} and field.stages[0].keep_best
    assert field.stages[0].episodes * world_config("obstacles").max_steps <= 1_000_000
    assert field.train["validation_conditions"] == "field"
    assert field.stages[0].world["observation"] == "estimated-imu"
    # "flight": the robust preset's training in a world that brakes, responds and touches like
    # the 3D fixed-wing; the same disturbance ranges but a longer lag, snapshots chosen in the
    # matched 2D world "airframe", a stage a third longer that the replay buffer still holds
    flight = load_curriculum(preset_path("flight"))
    [fs], [ff] = flight.stages, field.stages
    assert (fs.name, fs.task, fs.init_from, fs.learner, fs.keep_best) == (
        ff.name, ff.task, None, ff.learner, True)
    assert fs.episodes == 2400
    assert fs.episodes * world_config("obstacles").max_steps <= ff.learner["buffer_size"]
    assert fs.world == {**ff.world, "brake_max": 1.5, "collision_margin": 3.0, "randomize": {
        **ff.world["randomize"], "actuator_lag": {"low": 0.2, "high": 0.6}}}
    assert flight.train == {"validation_conditions": "airframe", "max_validation_collisions": 0.05}
    # "field-fast": the robust preset's world, validation and buffer, 420 episodes, NumPy
    # thin products
    fast = load_curriculum(preset_path("field-fast"))
    [fa] = fast.stages
    assert (fa.episodes, fa.world, fast.train, fa.keep_best) == (
        420, ff.world, field.train, True)
    assert fa.learner == {**ff.learner, "thin_matmul": "numpy"}
    from uavtrack.cli import build_parser

    choices = next(a for a in build_parser()._subparsers._group_actions[0].choices[
        "curriculum"]._actions if a.dest == "preset").choices
    assert tuple(choices) == PRESETS
    with pytest.raises(CurriculumError, match="unknown preset 'slow'"):
        preset_path("slow")
    with pytest.raises(CurriculumError, match="does not exist"):
        load_curriculum("no/such/curriculum.toml")


# ----------------------------------------------------------------------------- a tiny run
def test_every_stage_runs_and_writes_its_run(tiny):
    assert list(tiny["dirs"]) == ["N1", "N2", "final"]
    for name, d in tiny["dirs"].items():
        assert d == tiny["out"] / name
        for f in ("config.json", "metrics.csv", "eval.csv", "policy.json", "final_eval.json"):
            assert (d / f).is_file(), (name, f)
    log = tiny["log"]
    assert log[0] == "[N1] task cv, mn-ddpg, 2 episodes x 2 seeds"
    assert "[N2] task maneuver, mn-ddpg, 2 episodes x 2 seeds, from N1" in log
    assert "[final] task obstacles, mn-ddpg, 2 episodes x 2 seeds, from N2" in log
    assert sum(line.startswith("[final] test return") for line in log) == 1


def test_a_stage_may_keep_its_best_snapshot(tiny):
    policies = {name: json.loads((d / "final_eval.json").read_text())["policy"]
                for name, d in tiny["dirs"].items()}
    assert policies == {"N1": "last weights", "N2": "last weights",
                        "final": "best on validation"}


def test_stages_start_from_the_previous_stage(tiny):
    starts, dirs = tiny["starts"], tiny["dirs"]
    fresh = ActorCritic(12, 2, LearnerConfig(batch_size=16, buffer_size=200), [0, 1])
    fresh = fresh.state_dict(PARTS)
    # N1 starts from scratch and trains away from its start
    n1 = ckpt.load_checkpoint(dirs["N1"] / "policy").tensors
    for name, t in starts["N1"]["state"].items():
        assert torch.equal(t, fresh[name]), name
    assert not torch.equal(n1["actor.l0.weight"], fresh["actor.l0.weight"])
    # N2 starts from all four networks of N1
    for name, t in starts["N2"]["state"].items():
        assert torch.equal(t, n1[name]), name
    # final takes over actor and critic of N2 only: its targets start as those networks
    n2 = ckpt.load_checkpoint(dirs["N2"] / "policy").tensors
    state = starts["final"]["state"]
    for name in state:
        assert torch.equal(state[name], n2[name.replace("_target.", ".", 1)]), name
    assert not torch.equal(n2["actor_target.l0.weight"], n2["actor.l0.weight"])
    # the Gaussian noise schedule restarts at episode 0 in every stage (docs/model.md §4.2)
    for name in ("N1", "N2", "final"):
        assert starts[name]["episode"].tolist() == [0, 0]


def test_restart_skips_finished_stages(tiny):
    before = _snapshot(tiny["out"] / "N1") | _snapshot(tiny["out"] / "N2") | _snapshot(
        tiny["out"] / "final")
    log: list[str] = []
    run_curriculum(tiny["curriculum"], tiny["out"], progress=False, log=log.append)
    assert log == [f"[{n}] finished earlier: skipped" for n in ("N1", "N2", "final")]
    after = _snapshot(tiny["out"] / "N1") | _snapshot(tiny["out"] / "N2") | _snapshot(
        tiny["out"] / "final")
    assert after == before


def test_report_references_existing_pngs(tiny):
    report = curriculum_report(tiny["curriculum"], tiny["out"])
    text = report.read_text()
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    pngs = [name for name in images if name.endswith(".png")]
    assert len(pngs) == 6  # a learning curve and an episode per stage
    for name in pngs:
        assert (report.parent / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # ... and an animation of the final stage's policy, right after its episode PNG.
    assert images[len(pngs):] == ["episode_final.gif"]
    assert text.index("(episode_final.png)") < text.index("(episode_final.gif)")
    for stage in ("N1", "N2", "final"):
        assert f"## Stage {stage}" in text
    assert "| success |" in text
    # The final stage kept its best snapshots: the report shows the last weights beside them.
    last = json.loads((tiny["dirs"]["final"] / "final_eval.json").read_text())["last_weights"]
    header = "| metric | final policy | last weights | pursuit guidance | target |"
    assert header in text
    row = next(line for line in text.splitlines() if line.startswith("| success |"))
    assert row.split(" | ")[2] == f"{sum(a['success'] for a in last) / len(last):.3f}"


def test_report_animation_opens_as_a_gif(tiny):
    import imageio.v3 as iio  # the dev extra has it (the report's animation needs it)

    report = curriculum_report(tiny["curriculum"], tiny["out"])
    gif = report.parent / "episode_final.gif"
    assert gif.read_bytes()[:6] == b"GIF89a"
    frames = iio.imread(gif)
    assert frames.ndim == 4 and frames.shape[0] >= 2 and frames.shape[-1] == 3
    # agent 0 on the first test episode (max_steps = 30), a frame every 4 steps and the last
    assert frames.shape[0] <= 30 // 4 + 2


def test_interrupted_stage_resumes_from_its_checkpoint(tiny, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    (out / "final" / "final_eval.json").unlink()  # as if stopped before its final evaluation
    kept = _snapshot(out / "N1") | _snapshot(out / "N2")
    log: list[str] = []
    run_curriculum(tiny["curriculum"], out, progress=False, log=log.append)
    assert log[:2] == ["[N1] finished earlier: skipped", "[N2] finished earlier: skipped"]
    assert log[2].startswith("[final]") and log[2].endswith("(resuming)")
    assert (out / "final" / "final_eval.json").read_bytes() == (
        tiny["out"] / "final" / "final_eval.json").read_bytes()
    assert _snapshot(out / "N1") | _snapshot(out / "N2") == kept


def test_a_stage_started_after_a_restart_equals_the_uninterrupted_one(tmp_path, capsys):
    """Stopped between stages, `curriculum --resume` starts the next stage from the saved
    curriculum.json (its keys sorted) and trains exactly as the run that went through: here
    with randomised fields listed out of alphabetical order, whose draws must keep their
    order."""
    import shutil

    from uavtrack.cli import main

    (tmp_path / "c.toml").write_text(TINY.replace("[train]", """\
[world.randomize]
wind_speed = {low = 0.0, high = 4.0}
gnss_noise = {low = 0.0, high = 1.0}
beam_noise = [0.0, 1.0]

[train]"""))
    whole, restarted = tmp_path / "whole", tmp_path / "restarted"
    assert main(["curriculum", "--config", str(tmp_path / "c.toml"), "--out", str(whole),
                 "--no-progress"]) == 0
    shutil.copytree(whole, restarted)
    shutil.rmtree(restarted / "final")
    assert main(["curriculum", "--resume", str(restarted), "--no-progress"]) == 0
    capsys.readouterr()

    def episodes(run: Path) -> list[list[str]]:  # every column but the wall time
        return [row.split(",")[:-1] for row in (run / "metrics.csv").read_text().splitlines()]

    assert episodes(restarted / "final") == episodes(whole / "final")
    assert (restarted / "final" / "final_eval.json").read_bytes() == (
        whole / "final" / "final_eval.json").read_bytes()


# ---------------------------------------------------------------------------------- errors
def _with(stage_index: int | None = None, **changes) -> dict:
    data = tomllib.loads(TINY)
    target = data if stage_index is None else data["stage"][stage_index]
    for key, value in changes.items():
        if value is None:
            target.pop(key, None)
        else:
            target[key] = value
    return data


@pytest.mark.parametrize(("data", "message"), [
    (_with(bogus=1), r"unknown keys \['bogus'\]"),
    (_with(1, colour="red"), r"stage 2 \(N2\): unknown keys \['colour'\]"),
    (_with(1, init_from="final"), r"stage 2 \(N2\): init_from 'final' is not an earlier stage"),
    (_with(1, init_from="N7"), r"init_from 'N7' is not an earlier stage \(earlier: \['N1'\]\)"),
    (_with(0, init_from="N1"), r"stage 1 \(N1\): init_from 'N1' is not an earlier stage"),
    (_with(0, task="mars"), r"stage 1 \(N1\): task must be one of .*got 'mars'"),
    (_with(2, episodes=0), r"stage 3 \(final\): episodes must be a positive integer, got 0"),
    (_with(0, episodes=None), r"stage 1 \(N1\): episodes must be a positive integer, got None"),
    (_with(1, learner={"warp": 9}), r"stage 2 \(N2\): .*unexpected keyword argument 'warp'"),
    (_with(learner={"batch_size": 0}), r"stage 1 \(N1\): LearnerConfig\.batch_size must be"),
    (_with(2, transfer=["actor", "brain"]), r"stage 3 \(final\): transfer may list .*\['brain'\]"),
    (_with(0, transfer=["actor"]), r"stage 1 \(N1\): transfer needs init_from"),
    (_with(1, algo="a2c"), r"stage 2 \(N2\): algo must be one of"),
    (_with(1, name="N1"), r"duplicate stage name 'N1'"),
    (_with(2, keep_best="yes"), r"stage 3 \(final\): keep_best must be true or false, got 'yes'"),
    (_with(1, world={"max_steps": -1}), r"stage 2 \(N2\): WorldConfig\.max_steps"),
    (_with(stage=[]), r"needs at least one \[\[stage\]\] table"),
    (_with(seeds=[]), r"seeds must be a non-empty list of integers"),
    (_with(train={"checkpoint_interval": 0}), r"\[train\]: TrainSettings\.checkpoint_interval"),
    (_with(2, algo="td3"), r"stage 3 \(final\): cannot start from 'N2': its twin_critics is "
                           r"False, this stage's is True"),
    (_with(1, world={"observation": "relative"}),
     r"stage 2 \(N2\): cannot start from 'N1': its obs_dim is 12, this stage's is 14"),
])
def test_broken_curriculum_files_are_refused_with_a_clear_message(data, message):
    with pytest.raises(CurriculumError, match=rf"^my\.toml: .*{message}"):
        parse_curriculum(data, "my.toml")


def test_not_toml_is_a_curriculum_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[stage]\nname = ")
    with pytest.raises(CurriculumError, match=rf"{re.escape(str(bad))}: not valid TOML"):
        load_curriculum(bad)
