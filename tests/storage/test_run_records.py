"""No lost runs, no silent conflicts: --force checks its sources and removes only what the run's
manifest (or, in a directory from before it, the guide's list matched to the run) proves
uavtrack wrote; resume and curriculum stages check the run's identity; an option given twice
with different values is an error naming both places."""

from __future__ import annotations

import csv
import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest
from _runs import TINY_CURRICULUM as SAFETY_CURRICULUM
from _runs import file_tree
from _runs import run_main as _main
from test_run_safety import TRAIN

from uavtrack.storage.run_directory import MANIFEST, MARKER, foreign_paths
from uavtrack.train.identity import differs, identity

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# The CLI tests' tiny run and the safety tests' two-stage curriculum (its final stage on
# "maneuver" here: no obstacles needed).
TINY = TRAIN
CURRICULUM = SAFETY_CURRICULUM.replace('task = "obstacles"', 'task = "maneuver"')


def _train(config: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--task", "cv", "--episodes", "3", "--config", str(config), "--out",
            str(out), "--no-progress", *extra]


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A finished two-seed run (plotted, with TensorBoard files) and a finished curriculum."""
    root = tmp_path_factory.mktemp("records")
    (root / "tiny.toml").write_text(TINY)
    (root / "cur.toml").write_text(CURRICULUM)
    run = root / "run"
    rc, _, err = _main(_train(root / "tiny.toml", run, "--seeds", "0,1", "--tensorboard"))
    assert rc == 0, err
    rc, _, err = _main(["plot", str(run)])
    assert rc == 0, err
    cur = root / "cur"
    rc, _, err = _main(["curriculum", "--config", str(root / "cur.toml"), "--out", str(cur),
                        "--no-progress"])
    assert rc == 0, err
    return {"run": run, "cur": cur, "toml": root / "tiny.toml", "cur_toml": root / "cur.toml"}


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# -------------------------------------------------------------------- the manifest
def test_the_manifest_records_every_file_a_run_writes(made: dict[str, Path]) -> None:
    run = made["run"]
    manifest = json.loads((run / MANIFEST).read_text())
    assert manifest["complete"] is True
    on_disk = {p.relative_to(run).as_posix() for p in run.rglob("*")
               if p.is_file() and p.name not in (MANIFEST, MARKER, ".lock")}
    assert set(manifest["files"]) == on_disk  # pruned checkpoints are gone from it too
    assert {"learning_curve.png", "eval_curve.png", "episode.png", "config.json",
            "policy.safetensors"} <= on_disk
    assert sum(n.startswith("tensorboard/") for n in on_disk) == 2  # one per agent
    for name, entry in manifest["files"].items():
        if "sha256" in entry:
            assert hashlib.sha256((run / name).read_bytes()).hexdigest() == entry["sha256"]
    assert foreign_paths(run) == []
    cur = made["cur"]
    top = json.loads((cur / MANIFEST).read_text())["files"]
    assert {"curriculum.json", "report.md", "curve_N1.png", "episode_final.png"} <= set(top)
    assert foreign_paths(cur) == []


def test_a_changed_file_is_no_longer_uavtracks(made: dict[str, Path], tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    with (run / "metrics.csv").open("a") as f:
        f.write("my own row\n")
    assert foreign_paths(run) == [run / "metrics.csv"]


# ------------------------------------------------------------------------ --force
@pytest.mark.parametrize("place", ["notes.png", "report.md", "learning_curve2.png",
                                   "checkpoints/ckpt-mine.json", "tensorboard/mine/events.x"])
def test_force_keeps_a_users_file_and_the_tree(made: dict[str, Path], tmp_path: Path,
                                               place: str) -> None:
    run = _copy(made["run"], tmp_path / "run")
    (run / place).parent.mkdir(parents=True, exist_ok=True)
    (run / place).write_text("the user's\n")
    before = file_tree(run)
    rc, _, err = _main(_train(made["toml"], run, "--force"))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert f"--force refused: {run / place} " in err
    assert file_tree(run) == before


def test_force_replaces_a_run_of_uavtracks_only(made: dict[str, Path], tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    rc, _, err = _main(_train(made["toml"], run, "--force", "--seeds", "5"))
    assert rc == 0, err
    assert not (run / "learning_curve.png").exists() and not (run / "tensorboard").exists()
    assert json.loads((run / "config.json").read_text())["train"]["seeds"] == [5]
    assert foreign_paths(run) == []


def test_force_refuses_an_init_inside_out(made: dict[str, Path], tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    before = file_tree(run)
    for init in (run, run / "policy.json"):
        rc, _, err = _main(["train", "--task", "maneuver", "--init", str(init), "--out",
                            str(run), "--force", "--episodes", "2", "--no-progress"])
        assert rc == 2 and len(err.strip().splitlines()) == 1
        assert f"--init {init} lies in --out {run}" in err
        assert file_tree(run) == before
    cur = _copy(made["cur"], tmp_path / "cur")
    before = file_tree(cur)
    rc, _, err = _main(["train", "--task", "obstacles", "--init", str(cur / "final"), "--out",
                        str(cur), "--force", "--episodes", "2", "--no-progress"])
    assert rc == 2 and f"--init {cur / 'final'} lies in --out {cur}" in err
    assert file_tree(cur) == before
    (cur / "more.toml").write_text(CURRICULUM)  # a --config of the curriculum's own folder
    before = file_tree(cur)
    rc, _, err = _main(["curriculum", "--config", str(cur / "more.toml"), "--out", str(cur),
                        "--force", "--no-progress"])
    assert rc == 2 and f"--config {cur / 'more.toml'} lies in --out {cur}" in err
    assert file_tree(cur) == before


def _strip_manifests(root: Path) -> None:
    for path in root.rglob(MANIFEST):
        path.unlink()


def test_force_in_a_run_from_before_the_manifest(made: dict[str, Path], tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    _strip_manifests(run)
    assert foreign_paths(run) == []  # every file the guide names, matched to the run
    for place, text in (("notes.png", "x"), ("report.md", "# mine\n"),
                        ("tensorboard/ppo-seed9/events.out.tfevents.1", "x")):
        (run / place).parent.mkdir(exist_ok=True)
        (run / place).write_text(text)
        before = file_tree(run)
        rc, _, err = _main(_train(made["toml"], run, "--force"))
        assert rc == 2 and f"--force refused: {run / place} " in err
        assert file_tree(run) == before
        (run / place).unlink()
    # a checkpoint of another run is not this run's
    other = _copy(made["cur"] / "N1" / "checkpoints", tmp_path / "other")
    theirs = sorted(other.glob("ckpt-*.json"))[-1]
    shutil.copy(theirs, run / "checkpoints" / "ckpt-999999999.json")
    assert run / "checkpoints" / "ckpt-999999999.json" in foreign_paths(run)
    (run / "checkpoints" / "ckpt-999999999.json").unlink()
    rc, _, err = _main(_train(made["toml"], run, "--force"))
    assert rc == 0, err


def test_force_in_a_curriculum_from_before_the_manifest(made: dict[str, Path],
                                                        tmp_path: Path) -> None:
    cur = _copy(made["cur"], tmp_path / "cur")
    _strip_manifests(cur)
    assert foreign_paths(cur) == []  # report.md and the figures it shows
    (cur / "curve_other.png").write_bytes((cur / "curve_N1.png").read_bytes())
    assert foreign_paths(cur) == [cur / "curve_other.png"]  # not in the report


# ------------------------------------------------------------------- the identity
def _edit(run: Path, change: str) -> None:
    path = run / "config.json"
    config = json.loads(path.read_text())
    if change == "seeds swapped":
        config["train"]["seeds"] = config["train"]["seeds"][::-1]
    elif change == "actor_lr":
        config["learners"][0]["actor_lr"] = 0.01
    elif change == "algo":
        for c in config["learners"]:
            c["algo"] = "td3"
    elif change == "episodes":
        config["train"]["episodes"] = 5
    elif change == "task":
        config["task"] = "maneuver"
    elif change == "num_obstacles":
        config["world"]["num_obstacles"] = 3
    elif change == "hidden":
        for c in config["learners"]:
            c["hidden"] = [32, 32]
    path.write_text(json.dumps(config))


FIELDS = {"seeds swapped": "train.seeds", "actor_lr": "learners[0].actor_lr",
          "algo": "learners[0].algo", "episodes": "train.episodes", "task": "task",
          "num_obstacles": "world.num_obstacles", "hidden": "learners[0].hidden"}


@pytest.mark.parametrize("change", list(FIELDS))
def test_resume_refuses_an_edited_config(made: dict[str, Path], tmp_path: Path,
                                         change: str) -> None:
    run = _copy(made["run"], tmp_path / "run")
    _edit(run, change)
    before = file_tree(run)
    rc, _, err = _main(["train", "--resume", str(run), "--no-progress"])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"error: {FIELDS[change]} is " in err and "not the same run" in err
    assert file_tree(run) == before


def _unfinish(run: Path) -> None:
    """Make a finished run look interrupted after its first checkpoint."""
    for name in ("policy.json", "policy.safetensors", "final_eval.json"):
        (run / name).unlink()
    last = sorted((run / "checkpoints").glob("ckpt-*.json"))[-1]
    for path in run.glob(f"checkpoints/{last.stem}.*"):
        path.unlink()


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def test_a_run_from_before_the_identity_resumes(made: dict[str, Path], tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    _unfinish(run)
    for path in [run / MARKER, *(run / "checkpoints").glob("ckpt-*.json")]:
        data = json.loads(path.read_text())
        (data.get("meta", data)).pop("identity")
        path.write_text(json.dumps(data))
    (run / MANIFEST).unlink()
    rc, _, err = _main(["train", "--resume", str(run), "--no-progress"])
    assert rc == 0, err
    assert _rows(run / "metrics.csv") == _rows(made["run"] / "metrics.csv")  # exactly
    assert _rows(run / "eval.csv") == _rows(made["run"] / "eval.csv")


def test_resume_accepts_settings_that_change_no_number(made: dict[str, Path],
                                                       tmp_path: Path) -> None:
    run = _copy(made["run"], tmp_path / "run")
    _unfinish(run)
    config = json.loads((run / "config.json").read_text())
    config["train"].update(progress=False, tensorboard=False, checkpoint_interval=1000)
    (run / "config.json").write_text(json.dumps(config))
    rc, _, err = _main(["train", "--resume", str(run), "--no-progress"])
    assert rc == 0, err
    assert _rows(run / "metrics.csv") == _rows(made["run"] / "metrics.csv")


def test_the_identity_keeps_defaults_out(made: dict[str, Path]) -> None:
    config = json.loads((made["run"] / "config.json").read_text())
    record = identity(config)
    assert set(record["fields"]) >= {"task", "train.seeds", "train.episodes",
                                     "learners[0].batch_size", "world.max_steps"}
    # A field a later version adds, at its default, is absent from older runs' configs: an
    # older config without a field that is at its default has the same digest.
    older = json.loads(json.dumps(config))
    assert "target_noise_clip" not in record["fields"]
    for c in older["learners"]:
        del c["target_noise_clip"]
    del older["world"]["collision_margin"]
    assert identity(older)["digest"] == record["digest"]
    for key in ("progress", "tensorboard", "device", "keep_checkpoints"):
        changed = json.loads(json.dumps(config))
        changed["train"][key] = "cuda" if key == "device" else not changed["train"][key] \
            if isinstance(changed["train"][key], bool) else 7
        assert identity(changed)["digest"] == record["digest"], key
    changed = json.loads(json.dumps(config))
    changed["learners"][1]["gamma"] = 0.5
    assert differs(record, identity(changed)) == ("learners[1].gamma", "<default>", 0.5)
    assert differs({"version": 99, "digest": "x"}, record) is None  # another version


def test_a_policy_and_checkpoint_carry_the_identity(made: dict[str, Path]) -> None:
    run = made["run"]
    record = identity(json.loads((run / "config.json").read_text()))
    policy = json.loads((run / "policy.json").read_text())["meta"]
    assert policy["identity"] == record
    assert json.loads((run / MARKER).read_text())["identity"] == record
    for path in (run / "checkpoints").glob("ckpt-*.json"):
        assert json.loads(path.read_text())["meta"]["identity"] == record


def test_a_curriculum_refuses_a_stage_of_another_run(made: dict[str, Path],
                                                     tmp_path: Path) -> None:
    cur = _copy(made["cur"], tmp_path / "cur")
    shutil.rmtree(cur / "N1")
    _copy(made["run"], cur / "N1")  # a finished run of another kind where N1 was
    shutil.rmtree(cur / "final")  # so that N1 is used again
    before = file_tree(cur)
    rc, _, err = _main(["curriculum", "--resume", str(cur), "--no-progress"])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "stage N1 of the curriculum" in err and "not the same run" in err
    assert file_tree(cur) == before


def test_a_curriculum_resume_skips_its_own_stages(made: dict[str, Path], tmp_path: Path) -> None:
    cur = _copy(made["cur"], tmp_path / "cur")
    rc, out, err = _main(["curriculum", "--resume", str(cur), "--no-progress"])
    assert rc == 0, err
    assert "[N1] finished earlier: skipped" in out and "[final] finished earlier" in out


# ------------------------------------------------------------------ one rule for conflicts
@pytest.mark.parametrize(("option", "table"), [
    (["--algo", "sac"], '[learner]\nalgo = "ppo"\n'),
    (["--episodes", "3"], "[train]\nepisodes = 4\n"),
    (["--seeds", "0,1"], "[train]\nseeds = [1, 0]\n"),
    (["--keep-best"], "[train]\nkeep_best = false\n"),
    (["--shield"], "[safety]\nenabled = false\n")])
def test_an_option_and_the_config_disagreeing_is_an_error(tmp_path: Path, option: list[str],
                                                          table: str) -> None:
    config = tmp_path / "c.toml"
    config.write_text(table)
    out = tmp_path / "out"
    rc, text, err = _main(["train", "--task", "cv", "--out", str(out), "--config", str(config),
                           "--no-progress", *option])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert option[0] in err and "on the command line and [" in err and str(config) in err
    assert "disagree" in err and not out.exists() and text == ""


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_a_world_value_and_its_randomisation_is_an_error(tmp_path: Path, command: str) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[world]\nwind_speed = 3.0\n[world.randomize]\nwind_speed = [0.0, 5.0]\n")
    out = tmp_path / "out"
    argv = (["train", "--task", "cv", "--out", str(out), "--no-progress"] if command == "train"
            else ["evaluate", "pursuit", "--episodes", "1"])
    rc, text, err = _main([*argv, "--config", str(config)])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert (f"{config}: [world] wind_speed = 3.0 and [world.randomize] wind_speed = [0.0, 5.0]"
            " both set wind_speed") in err
    assert not out.exists() and text == ""


def test_the_config_alone_names_the_learner(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text(TINY.replace("[learner]\n", '[learner]\nalgo = "td3"\n'))
    out = tmp_path / "out"
    rc, text, err = _main(["train", "--task", "cv", "--episodes", "2", "--config", str(config),
                           "--out", str(out), "--no-progress", "--algo", "td3"])  # agreeing
    assert rc == 0, err
    rc, text, err = _main(["train", "--task", "cv", "--episodes", "2", "--config", str(config),
                           "--no-progress", "--out", str(tmp_path / "o2")])
    assert rc == 0, err
    assert "training 1 x td3 on 'cv'" in text
    assert json.loads((tmp_path / "o2" / "config.json").read_text())["learners"][0]["algo"] \
        == "td3"


def test_a_stage_that_starts_from_another_but_takes_nothing_is_an_error(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text('seeds = [0]\n[[stage]]\nname = "a"\ntask = "cv"\nepisodes = 1\n'
                      '[[stage]]\nname = "b"\ntask = "cv"\nepisodes = 1\ninit_from = "a"\n'
                      'transfer = []\n')
    rc, _, err = _main(["curriculum", "--config", str(config), "--out", str(tmp_path / "c"),
                        "--no-progress"])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "stage 2 (b): init_from 'a' with transfer = [] and no keep takes nothing" in err
    assert not (tmp_path / "c").exists()


def test_a_swept_setting_set_in_the_base_too_is_an_error(tmp_path: Path) -> None:
    from uavtrack.sweep.spec import SweepError, load_sweep

    path = tmp_path / "s.toml"
    for base, message in (
            ('[base.learner]\ncritic_lr = 1e-3\n', "learner.critic_lr is set in [base.learner] "
             "(critic_lr = 0.001) and swept in [space]"),
            ('algo = "td3"\n', "algo is set in [base] (algo = 'td3') and swept in [space]")):
        path.write_text('[sweep]\nseeds = [0]\n[base]\ntask = "cv"\n' + base + '[space]\n'
                        '"learner.critic_lr" = [1e-3, 2e-3]\nalgo = ["ddpg", "td3"]\n')
        with pytest.raises(SweepError, match=re.escape(message)):
            load_sweep(path)


def test_curriculum_conflicts_and_notes(made: dict[str, Path], tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text(CURRICULUM.replace("[[stage]]", "[safety]\nenabled = false\n[[stage]]", 1))
    rc, _, err = _main(["curriculum", "--config", str(config), "--shield", "--out",
                        str(tmp_path / "c"), "--no-progress"])
    assert rc == 2 and "--shield on the command line and [safety] enabled = false" in err
    assert not (tmp_path / "c").exists()


# ------------------------------------------------------------------ sweep trials
def test_a_missing_trial_is_trained_again_and_a_foreign_one_fails(made: dict[str, Path],
                                                                  tmp_path: Path) -> None:
    from uavtrack.sweep.command import settle_done
    from uavtrack.sweep.spec import load_sweep
    from uavtrack.sweep.trial import run_dir, run_group

    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "s.toml").write_text('[sweep]\nseeds = [0]\n[base]\ntask = "cv"\n'
                                     'config = "tiny.toml"\n[base.train]\nepisodes = 2\n'
                                     '[space]\n"learner.critic_lr" = [1e-3, 2e-3, 3e-3]\n')
    plan = load_sweep(tmp_path / "s.toml")
    out = tmp_path / "out"
    records = {g.name: run_group(g.to_dict(), out) for g in plan.groups}
    assert all(r["status"] == "done" for r in records.values())
    dirs = [run_dir(out, g.to_dict()) for g in plan.groups]
    kept = file_tree(dirs[0])
    shutil.rmtree(dirs[1])  # deleted: trained again
    shutil.rmtree(dirs[2])
    _copy(made["run"], dirs[2])  # another run in its place: reported, left as it is
    foreign = file_tree(dirs[2])
    log: list[str] = []
    settle_done(plan, out, records, log.append)
    assert records[plan.groups[0].name]["status"] == "done" and file_tree(dirs[0]) == kept
    assert records[plan.groups[1].name]["status"] == "done"
    assert (dirs[1] / "final_eval.json").is_file() and "training it again" in log[0]
    third = records[plan.groups[2].name]
    assert third["status"] == "failed" and "not the same run" in third["error"]
    assert file_tree(dirs[2]) == foreign
