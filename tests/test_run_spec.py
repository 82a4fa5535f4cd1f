"""A run's specification (train/spec.py) and its one entry point (train/entry.py): config.json
and back, the identity of a run on disk, start / resume / skip, refusals."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import world_config
from uavtrack.env.flight_config import FlightConfig
from uavtrack.errors import ConfigError
from uavtrack.safety import SafetyConfig
from uavtrack.storage.run_directory import read_marker
from uavtrack.train.curriculum import parse_curriculum, stage_spec
from uavtrack.train.entry import FinishedCheck, plan_run, run_or_resume
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunOrigin, RunSpec, resolved_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# The tiny world, learner and settings of benchmarks/output_hashes.py (SMALL, TINY).
WORLD = world_config("cv", max_steps=20)
LEARNER = LearnerConfig(algo="td3", batch_size=16, buffer_size=200, learning_starts=10)
SETTINGS = TrainSettings(episodes=2, seeds=(0, 1), eval_interval=25, eval_episodes=2,
                         final_eval_episodes=3, checkpoint_interval=30, progress=False)
ORIGIN = RunOrigin(task="cv", records_init=True, command=("uavtrack", "train", "--task", "cv"))
CURRICULUM = """\
seeds = [0, 1]
eval_episodes = 2
[world]
max_steps = 20
[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10
[train]
eval_interval = 25
eval_episodes = 2
checkpoint_interval = 30
validation_episodes = 2
[[stage]]
name = "a"
task = "cv"
episodes = 3
[[stage]]
name = "b"
task = "obstacles"
episodes = 3
init_from = "a"
transfer = ["actor", "critic"]
keep_best = true
[stage.safety]
enabled = true
"""


def _plain() -> RunSpec:
    return RunSpec.of(WORLD, LEARNER, SETTINGS, origin=ORIGIN)


def _trial() -> RunSpec:
    from uavtrack.sweep.trial import trial_spec

    payload = {"kind": "run", "task": "cv", "world": {"max_steps": 20},
               "learners": [LEARNER.to_dict()],
               "train": {"episodes": 2, "seeds": [0, 1]}, "extra": {"experiment": "e2"}}
    return trial_spec(payload, Path("runs") / "g0")


def _specs() -> dict[str, RunSpec]:
    curriculum = parse_curriculum(tomllib.loads(CURRICULUM))
    return {
        "plain": _plain(),
        "3d": dataclasses.replace(_plain(), simulator=FlightConfig(altitude=60.0)),
        "shielded": dataclasses.replace(_plain(), safety=SafetyConfig(enabled=True, margin=5.0)),
        "from a policy": dataclasses.replace(_plain(), origin=dataclasses.replace(
            ORIGIN, init="runs/a", transfer=("actor",), keep=("replay",))),
        "stage": stage_spec(curriculum, curriculum.stages[1]),
        "trial": _trial(),
    }


@pytest.mark.parametrize("name", list(_specs()))
def test_a_spec_is_its_config_read_back(name: str) -> None:
    spec = _specs()[name]
    assert RunSpec.from_config(spec.config()) == spec
    on_disk = json.loads(json.dumps(spec.config()))  # as config.json holds it
    assert json.loads(json.dumps(RunSpec.from_config(on_disk).config())) == on_disk
    assert RunSpec.from_config(on_disk).identity() == spec.identity()


def test_the_config_is_the_one_the_extra_config_gave() -> None:
    """Each caller's keys, values and order, as config.json held them before the spec."""
    flight, safety = FlightConfig(), SafetyConfig(enabled=True)
    extra = {"task": "cv", "init": None, "command": ["uavtrack", "train"],
             "transfer": ["actor"], "keep": ["replay"], "flight3d": dataclasses.asdict(flight),
             "safety": dataclasses.asdict(safety)}
    spec = RunSpec.of(WORLD, LEARNER, SETTINGS, simulator=flight, safety=safety,
                      origin=RunOrigin(task="cv", records_init=True, command=("uavtrack", "train"),
                                       transfer=("actor",), keep=("replay",)))
    expected = resolved_config(WORLD, [LEARNER] * 2, SETTINGS, extra)
    assert spec.config() == expected and list(spec.config()) == list(expected)
    assert list(_specs()["stage"].config())[3:] == ["stage", "curriculum", "safety"]
    assert list(_specs()["trial"].config())[3:] == ["task", "init", "sweep", "experiment"]
    scratch = RunSpec.of(WORLD, LEARNER, SETTINGS, origin=RunOrigin(task="cv",
                                                                    experiment="e2"))
    assert list(scratch.config())[3:] == ["task", "experiment"]  # no "init": None


ROOT = Path(__file__).resolve().parents[1]
OLDER_RUNS = ["docs/results/e8/field-wide30-shield/config.json",
              *(f"src/uavtrack/pretrained/{n}/policy.json" for n in ("field", "final", "flight"))]


@pytest.mark.parametrize("path", OLDER_RUNS)
def test_a_run_written_by_an_older_version_keeps_its_identity(path: str) -> None:
    """Its safety table lacks fields added since (max_speed): the spec leaves them out again;
    its world, learners and settings may gain fields at their defaults, which no identity holds."""
    from uavtrack.train.identity import identity

    config = json.loads((ROOT / path).read_text())
    config = config["meta"]["config"] if "meta" in config else config
    spec = RunSpec.from_config(config)
    assert spec.identity() == identity(config)
    written = json.loads(json.dumps(spec.config()))
    assert {k: written[k] for k in config if k not in ("world", "learners", "train")} == {
        k: config[k] for k in config if k not in ("world", "learners", "train")}


def test_keys_of_an_older_config_are_kept_as_they_are() -> None:
    config = {**_plain().config(), "written_by": {"version": "0.1"}}
    spec = RunSpec.from_config(config)
    assert spec.origin.notes == (("written_by", {"version": "0.1"}),)
    assert spec.config() == config


@pytest.mark.parametrize(("edit", "message"), [
    (lambda c: c.pop("train"), r"^here: not a run config: it lacks \['train'\]$"),
    (lambda c: c.update(learners={}), r"^here: 'learners' must be a list of tables$"),
    (lambda c: c.update(flight3d=3), r"^flight3d must be a table of FlightConfig fields"),
    (lambda c: c.update(safety={"margin": "wide"}), r"^the run's safety table: "),
    (lambda c: c.update(transfer="actor"), r"^here: 'transfer' must be a list of names"),
])
def test_a_damaged_config_is_a_one_line_error(edit, message: str) -> None:
    config = _plain().config()
    edit(config)
    with pytest.raises(ConfigError, match=message) as e:
        RunSpec.from_config(config, "here")
    assert "\n" not in str(e.value)


def test_a_damaged_config_file_is_a_one_line_error(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="config.json") as e:
        RunSpec.from_run_dir(tmp_path)
    assert "\n" not in str(e.value)


# --------------------------------------------------------------------- the entry point
@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """A tiny run trained by run_or_resume into an empty directory."""
    directory = tmp_path_factory.mktemp("spec") / "run"
    return directory, run_or_resume(_plain(), directory)


def test_a_new_run_is_trained_and_its_identity_is_the_specs(finished) -> None:
    directory, outcome = finished
    assert outcome.action == "trained" and outcome.resumed_from is None
    assert outcome.result is not None and outcome.result.run_dir == directory
    stored = read_marker(directory)["identity"]
    policy = json.loads((directory / "policy.json").read_text())["meta"]["identity"]
    spec = RunSpec.from_run_dir(directory)
    assert spec.identity() == stored == policy == _plain().identity()
    assert json.loads((directory / "config.json").read_text()) == json.loads(
        json.dumps(_plain().config()))


def test_a_finished_run_is_skipped(finished) -> None:
    directory, _ = finished
    before = (directory / "final_eval.json").read_bytes()
    outcome = run_or_resume(_plain(), directory, check=FinishedCheck("the test's run", "fix"))
    assert (outcome.action, outcome.resumed_from, outcome.result) == ("skipped", None, None)
    assert (directory / "final_eval.json").read_bytes() == before


def test_a_finished_run_of_another_spec_is_refused(finished) -> None:
    directory, _ = finished
    other = dataclasses.replace(_plain(), learners=(dataclasses.replace(LEARNER, tau=0.01),) * 2)
    with pytest.raises(ConfigError, match=r"^learners\[0\]\.tau is 0\.01 in the test's run but "
                                          r".* in .*policy\.json: not the same run; fix$"):
        run_or_resume(other, directory, check=FinishedCheck("the test's run", "fix"))


def test_an_interrupted_run_resumes_from_its_last_checkpoint(finished, tmp_path: Path) -> None:
    import shutil

    directory = tmp_path / "run"
    shutil.copytree(finished[0], directory)
    (directory / "final_eval.json").unlink()  # as if stopped after its last checkpoint
    outcome = run_or_resume(_plain(), directory)
    assert outcome.action == "resumed" and outcome.resumed_from is not None
    assert outcome.resumed_from.parent == directory / "checkpoints"
    assert outcome.resumed_from.name.startswith("ckpt-")
    assert (directory / "final_eval.json").is_file()


def test_a_resumed_run_of_another_spec_is_refused_naming_the_field(finished,
                                                                   tmp_path: Path) -> None:
    import shutil

    directory = tmp_path / "run"
    shutil.copytree(finished[0], directory)
    (directory / "final_eval.json").unlink()
    other = dataclasses.replace(_plain(), world=dataclasses.replace(WORLD, max_steps=21))
    assert plan_run(other, directory).action == "resumed"
    with pytest.raises(ConfigError, match=r"^world\.max_steps is 21 in the run in .* but 20 in "
                                          r"checkpoint .*: not the same run"):
        run_or_resume(other, directory)


def test_fresh_and_resume_modes(finished) -> None:
    directory, _ = finished
    assert plan_run(_plain(), directory, "fresh").action == "trained"
    plan = plan_run(_plain(), directory, "resume")  # a finished run: its end again
    assert plan.action == "resumed" and plan.checkpoint is not None
