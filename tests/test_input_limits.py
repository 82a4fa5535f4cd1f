"""Every numeric input range-checked where it enters (uavtrack.limits): a bad value of any class
is one line naming the key and the value, exit 2, before any file is written (a run directory
given with --force keeps every byte); and every shipped preset and docs/results config still
loads under the limits."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path
from typing import Any

import pytest
from _runs import TINY_CURRICULUM as CURRICULUM
from _runs import file_tree as _tree
from _runs import run_main as _main
from conftest import TINY_RUN_TOML

from uavtrack.cli import main
from uavtrack.limits import LEARNER, OPTIONS, SAFETY, TRAIN, WORLD, Range

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = Path(__file__).resolve().parents[1]


def _toml_value(v: Any) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else repr(v)


def _config(tmp: Path, table: str, key: str, value: Any) -> Path:
    """The tiny run's --config with ``[table] key = value`` added (or replaced)."""
    lines, current = [], ""
    for line in TINY_RUN_TOML.replace("[train]\n", "[train]\nepisodes = 1\n").splitlines():
        if line.startswith("["):
            current = line.strip("[]")
        elif current == table and line.split(" = ")[0] == key:
            continue  # replaced below
        lines.append(line)
        if line == f"[{table}]":
            lines.append(f"{key} = {_toml_value(value)}")
    if f"[{table}]" not in lines:
        lines += [f"[{table}]", f"{key} = {_toml_value(value)}"]
    path = tmp / "c.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny run: every refused command below is pointed at a copy with --force."""
    root = tmp_path_factory.mktemp("limits")
    (root / "tiny.toml").write_text(TINY_RUN_TOML)
    rc, _, err = _main(["train", "--task", "cv", "--episodes", "1", "--config",
                        str(root / "tiny.toml"), "--out", str(root / "run"), "--no-progress"])
    assert rc == 0, err
    return root / "run"


def _refused(argv: list[str], *expected: str) -> str:
    """Run ``argv``: exit 2 and exactly one error line holding every ``expected`` text."""
    out, captured = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(captured):
        try:
            rc: int | str | None = main(argv)
        except SystemExit as e:  # an argparse error (its one line is on stderr too)
            rc = e.code
    err = captured.getvalue()
    lines = [line for line in err.strip().splitlines() if not line.startswith("note: ")]
    assert rc == 2, err
    assert len(lines) == 1 and ": error: " in lines[0] and "Traceback" not in err, err
    for text in expected:
        assert text in lines[0], (text, lines[0])
    return lines[0]


# A value of each class, the key it is given as, and what the message must say of it.
CONFIG_CASES = [
    # past float64 later: a disturbance of 1e308, a time that overflows round(), a reward
    ("world", "wind_speed", 1e308, "WorldConfig.wind_speed must be at most 1000"),
    ("world", "gust_intensity", math.inf, "WorldConfig.gust_intensity must be finite"),
    ("world", "bearing_noise", math.nan, "WorldConfig.bearing_noise must be finite"),
    ("world", "actuator_delay", 1e308, "WorldConfig.actuator_delay must be at most 1e+09"),
    ("world", "xi1", 1e308, "WorldConfig.xi1 must be at most 1e+06"),
    ("world", "max_steps", 10**30, "WorldConfig.max_steps must be at most 1e+07"),
    ("world", "num_obstacles", -1, "WorldConfig.num_obstacles must be >= 0"),
    ("world", "uav_speed0", -0.0, "WorldConfig.uav_speed0 must be > 0"),
    ("world", "wind_speed", 10.0, "WorldConfig.wind_speed must be below v_min=10.0"),
    # a randomize range obeys its field's limits
    ("world", "randomize", {"wind_speed": {"low": 0.0, "high": 1e308}},
     "WorldConfig.randomize.wind_speed: the value 1e+308 is invalid"),
    ("world", "randomize", {"wind_speed": [0.0, 12.0]},
     "WorldConfig.wind_speed must be below v_min=10.0"),
    ("world", "randomize", 1e308, "WorldConfig.randomize must be a table, got 1e+308"),
    ("learner", "actor_lr", 1e308, "LearnerConfig.actor_lr must be in (0, 1e+12]"),
    ("learner", "critic_lr", -0.0, "LearnerConfig.critic_lr must be in (0, 1e+12]"),
    ("learner", "buffer_size", -5, "LearnerConfig.buffer_size must be an int in [1, 1e+15]"),
    ("learner", "learning_starts", 10**30, "LearnerConfig.learning_starts must be an int"),
    ("learner", "ou_sigma", 1e308, "LearnerConfig.ou_sigma must be in [0, 100]"),
    ("learner", "batch_size", 201, "LearnerConfig.batch_size must be at most buffer_size = 200"),
    ("train", "episodes", 10**30, "TrainSettings.episodes must be at most 1e+09"),
    ("train", "seeds", [2**64], "TrainSettings.seeds must be at most"),
    ("train", "eval_interval", 10**30, "TrainSettings.eval_interval must be at most 1e+15"),
    ("train", "max_validation_collisions", math.nan, "max_validation_collisions"),
    ("safety", "max_speed", 1e308, "SafetyConfig.max_speed must be at most 1000"),
    ("safety", "actuator_delay", math.inf, "SafetyConfig.actuator_delay must be finite"),
    ("safety", "memory", 10**30, "SafetyConfig.memory must be at most 1000"),
]


@pytest.mark.parametrize(("table", "key", "value", "message"), CONFIG_CASES,
                         ids=[f"{c[0]}.{c[1]}={c[2]!r}"[:60] for c in CONFIG_CASES])
def test_a_bad_config_value_is_one_line_and_touches_no_file(
        finished: Path, tmp_path: Path, table: str, key: str, value: Any,
        message: str) -> None:
    out = shutil.copytree(finished, tmp_path / "run")
    before = _tree(out)
    config = _config(tmp_path, table, key, value)
    line = _refused(["train", "--task", "cv", "--config", str(config),
                     "--out", str(out), "--force", "--no-progress"], message, str(config))
    shown = {"seeds": "18446744073709551616", "randomize": ""}.get(key, "")
    assert shown in line
    assert _tree(out) == before  # --force removed nothing: the value was refused first


@pytest.mark.parametrize(("table", "key", "value", "message"), [
    ("safety", "horizon", 1e308, "SafetyConfig.horizon must be at most 60 s"),
    ("fallback", "handover_speed", 1e308, "FallbackConfig.handover_speed must be at most 1000"),
    ("fallback", "margin", -0.5, "FallbackConfig.margin must be >= 0"),
    ("world", "target_omega_max", 10**30, "WorldConfig.target_omega_max must be at most"),
])
def test_evaluate_refuses_bad_tables(tmp_path: Path, table: str, key: str, value: Any,
                                     message: str) -> None:
    (tmp_path / "c.toml").write_text(f"[{table}]\n{key} = {_toml_value(value)}\n")
    before = _tree(tmp_path)
    _refused(["evaluate", "pursuit", "--episodes", "1", "--config", str(tmp_path / "c.toml")],
             message)
    assert _tree(tmp_path) == before


@pytest.mark.parametrize(("argv", "message"), [
    (["--episodes", str(10**30)], "argument --episodes: must be at most 1e+09"),
    (["--episodes", "-0"], "argument --episodes: expected a positive integer, got '-0'"),
    (["--seeds", str(2**64)], "argument --seeds: seeds must be at most 9223372036854775807"),
    (["--eval-interval", str(10**30)], "argument --eval-interval: must be at most 1e+15"),
    (["--checkpoint-interval", "1e308"], "argument --checkpoint-interval: expected a positive"),
    (["--threads", "5000"], "argument --threads: must be at most 4096"),
])
def test_bad_train_options_are_one_line_and_touch_no_file(
        finished: Path, tmp_path: Path, argv: list[str], message: str) -> None:
    out = shutil.copytree(finished, tmp_path / "run")
    before = _tree(out)
    (tmp_path / "tiny.toml").write_text(TINY_RUN_TOML)
    _refused(["train", "--task", "cv", "--config", str(tmp_path / "tiny.toml"), "--out",
              str(out), "--force", "--no-progress", *argv], message, argv[1])
    assert _tree(out) == before


@pytest.mark.parametrize(("argv", "message"), [
    (["evaluate", "pursuit", "--episodes", str(10**30)], "--episodes: must be at most 1e+15"),
    (["evaluate", "pursuit", "--first-seed", str(2**64)], "--first-seed: must be at most"),
    (["demo", "--episodes", "nan", "--out", "d"], "--episodes: expected a positive integer"),
    (["demo", "--seed", str(2**63), "--out", "d"], "--seed: must be at most"),
    (["animate", "pursuit", "--fps", "1000", "--out", "e.gif"],
     "--fps: must be at most 100 (GIF frame times are hundredths of a second)"),
    (["animate", "pursuit", "--seed", "-1", "--out", "e.gif"], "--seed: expected a non-negative"),
    (["reproduce", "e1", "--scale", "1e308", "--out", "r"], "--scale must be in (0, 10]"),
    (["reproduce", "e1", "--scale", "-0.0", "--out", "r"], "--scale must be in (0, 10]"),
    (["reproduce", "e1", "--seeds", str(10**30), "--out", "r"], "--seeds: must be at most"),
    (["curriculum", "--threads", "0", "--out", "c"], "--threads: expected a positive integer"),
    (["plot", ".", "--window", str(10**30)], "--window: must be at most"),
])
def test_bad_numeric_options_of_every_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              argv: list[str], message: str) -> None:
    monkeypatch.chdir(tmp_path)
    before = _tree(tmp_path)
    _refused(argv, message)
    assert _tree(tmp_path) == before  # no output file or directory was made


@pytest.mark.parametrize(("change", "message"), [
    (('task = "cv"\nepisodes = 2', f'task = "cv"\nepisodes = {10**30}'),
     "stage 1 (N1): episodes must be at most 1e+09"),
    (("eval_episodes = 2\n[learner]", f"eval_episodes = {10**30}\n[learner]"),
     "eval_episodes must be at most 1e+15"),
    (("max_steps = 20", "max_steps = 20\nwind_speed = 1e308"), "wind_speed must be at most"),
    (("buffer_size = 200", "buffer_size = 8"), "batch_size must be at most buffer_size = 8"),
])
def test_a_bad_curriculum_value_writes_nothing(tmp_path: Path, change: tuple[str, str],
                                               message: str) -> None:
    old, new = change
    assert old in CURRICULUM
    (tmp_path / "c.toml").write_text(CURRICULUM.replace(old, new, 1))
    _refused(["curriculum", "--config", str(tmp_path / "c.toml"), "--out",
              str(tmp_path / "cur"), "--no-progress"], message)
    assert not (tmp_path / "cur").exists()


def test_more_threads_than_cpus_is_a_note(monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """--threads above the CPUs present warns (the run is the same, only slower); the
    thread count is restored after."""
    import torch

    from uavtrack import limits
    from uavtrack.options import set_threads

    threads = torch.get_num_threads()
    monkeypatch.setattr(limits, "cpu_count", lambda: 2)
    try:
        set_threads(3)
        assert "note: --threads 3 is more than the 2 CPU(s)" in capsys.readouterr().err
        set_threads(2)
        assert capsys.readouterr().err == ""
    finally:
        torch.set_num_threads(threads)


def test_every_range_is_well_formed() -> None:
    """Bounds in order; every upper bound of a field that can overflow is written down."""
    tables: dict[str, dict[str, Range]] = {"world": WORLD, "learner": LEARNER, "train": TRAIN,
                                           "safety": SAFETY, "options": OPTIONS}
    for name, table in tables.items():
        for key, rng in table.items():
            assert rng.high is not None, f"{name}.{key} has no upper bound"
            assert rng.low is None or rng.low <= rng.high, f"{name}.{key}"


# ------------------------------------------------------------------ shipped configs load
def _shipped_tomls() -> list[Path]:
    return sorted([*(ROOT / "src" / "uavtrack" / "presets").rglob("*.toml"),
                   *(ROOT / "docs" / "results").rglob("*.toml")])


@pytest.mark.parametrize("path", _shipped_tomls(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_toml_still_loads(path: Path) -> None:
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.cli.common import read_overrides
    from uavtrack.options import checked_world, make_config
    from uavtrack.storage.files import read_toml
    from uavtrack.train.curriculum import check_curriculum, parse_curriculum
    from uavtrack.train.settings import TrainSettings

    data = read_toml(path)
    if "stage" in data:  # a curriculum: every stage's world, learner and settings
        check_curriculum(parse_curriculum(data, str(path)), str(path))
    elif "sweep" in data:  # a sweep: its base and every value of its space
        pytest.importorskip("ray")
        from uavtrack.sweep.spec import load_sweep

        load_sweep(path)
    else:  # a --config file: each of its tables
        tables = read_overrides(path)
        for task in ("cv", "maneuver", "obstacles", "multi"):
            checked_world(task, tables.get("world", {}), str(path))
        make_config(LearnerConfig, tables.get("learner", {}), str(path))
        make_config(TrainSettings, tables.get("train", {}), str(path))
        if "team" in tables:  # a team run's settings (uavtrack.multi.train)
            from uavtrack.multi.train import TeamTrainSettings

            team = dict(tables["team"])
            assert team.pop("separation", False) in (True, False)  # the CLI's switch
            TeamTrainSettings(**team, learner=tables.get("learner", {}))


def _run_configs() -> list[Path]:
    """Run configs and policies under docs/results, and the shipped policies."""
    return sorted(p for p in [*(ROOT / "docs" / "results").rglob("*.json"),
                              *(ROOT / "src" / "uavtrack" / "pretrained").rglob("*.json")]
                  if '"learners"' in p.read_text(errors="replace")[:100_000])


@pytest.mark.parametrize("path", _run_configs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_recorded_run_config_still_loads(path: Path) -> None:
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import WorldConfig
    from uavtrack.options import make_config
    from uavtrack.train.settings import TrainSettings

    data = json.loads(path.read_text())
    config = data if "learners" in data else data["meta"]["config"]  # a run's, or a policy's
    make_config(WorldConfig, config["world"], str(path))
    for learner in config["learners"]:
        make_config(LearnerConfig, learner, str(path))
    make_config(TrainSettings, config["train"], str(path))


def test_a_run_that_can_never_update_says_so(tmp_path: Path) -> None:
    config = _config(tmp_path, "learner", "learning_starts", 20)  # 1 episode x 20 steps
    out, captured = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(captured):
        rc = main(["train", "--task", "cv", "--config", str(config), "--out",
                   str(tmp_path / "run"), "--no-progress"])
    assert rc == 0, captured.getvalue()
    assert ("note: " + str(config) + ": learning_starts = 20 is not below the 20 transitions"
            in captured.getvalue())


def test_resource_requests_that_cannot_fit_are_refused() -> None:
    """A PPO rollout and the per-episode returns are sized before any work."""
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import world_config
    from uavtrack.errors import ConfigError
    from uavtrack.limits import check_run
    from uavtrack.train.settings import TrainSettings

    world = world_config("cv")
    ppo = LearnerConfig(algo="ppo", n_worlds=10**6, n_steps=10**6, minibatch_size=10**6)
    with pytest.raises(ConfigError, match=r"^x: n_worlds x n_steps = 1000000 x 1000000 for 1 "):
        check_run(world, [ppo], TrainSettings(), "x")
    with pytest.raises(ConfigError, match=r"^x: episodes = 1000000000 for 100000 agent\(s\)"):
        check_run(world, [LearnerConfig(buffer_size=10, batch_size=8, hidden=(4,))],
                  TrainSettings(episodes=10**9, seeds=tuple(range(100_000)),
                                final_eval_episodes=1, eval_episodes=1), "x")


@pytest.mark.parametrize("field", ["target_omega_max", "obstacle_lateral",
                                   "uav_heading_spread_deg", "target_bearing_spread_deg",
                                   "target_heading_spread_deg"])
def test_a_negative_zero_is_zero(field: str) -> None:
    """-0.0 reads as 0.0: a draw uniform in [-x, x] refused x = -0.0 at the first reset."""
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.config import world_config
    from uavtrack.evaluation import evaluate

    cfg = world_config("obstacles", max_steps=5, **{field: -0.0})
    assert math.copysign(1.0, getattr(cfg, field)) == 1.0
    evaluate(PursuitGuidance(cfg), cfg, 1, [0])


@pytest.mark.parametrize(("changes", "message"), [
    ({"target_speed": 5e-324}, "WorldConfig.target_speed must be at least 1e-09"),
    ({"target_accel_max": 1.0, "target_speed_min": 1e-6},
     "WorldConfig.target_speed_min is too slow to place obstacles behind an agile target"),
    ({"randomize": {"target_accel_max": [0.0, 1.0]}, "target_speed_min": 1e-6},
     "WorldConfig.target_speed_min is too slow"),
])
def test_slow_targets_are_refused_before_placement(changes: dict[str, Any], message: str
                                                   ) -> None:
    """Obstacle placement lays out the target's path at its lowest speed: a target that
    would take gigabytes of path steps (or divide by an underflowed speed) is refused."""
    from uavtrack.config import world_config
    from uavtrack.errors import ConfigError

    with pytest.raises(ConfigError, match=f"^{message}"):
        world_config("obstacles", **changes)


def test_a_safety_table_that_cannot_fit_is_refused_before_any_file(finished: Path,
                                                                    tmp_path: Path) -> None:
    out = shutil.copytree(finished, tmp_path / "run")
    before = _tree(out)
    config = tmp_path / "c.toml"
    config.write_text(TINY_RUN_TOML.replace("[train]\n", "[train]\nepisodes = 1\n")
                      + "[safety]\nenabled = true\nhorizon = 60.0\nresolution = 0.05\n")
    message = "the safety filter's backup table (horizon = 60.0, resolution = 0.05"
    _refused(["train", "--task", "obstacles", "--config", str(config), "--out", str(out),
              "--force", "--no-progress"], message, "GiB of memory")
    assert _tree(out) == before
    _refused(["evaluate", "pursuit", "--episodes", "1", "--config", str(config)], message)


def test_a_vector_env_of_too_many_worlds_is_refused() -> None:
    from uavtrack.env.vector_env import UAVTrackingVectorEnv
    from uavtrack.errors import ConfigError

    with pytest.raises(ConfigError, match=r"num_envs must be at most 1e\+15"):
        UAVTrackingVectorEnv(10**30, "cv")
    with pytest.raises(ConfigError, match=r"^UAVTrackingVectorEnv: num_envs = 1000000000000 "
                                          r"worlds needs about"):
        UAVTrackingVectorEnv(10**12, "cv")


@pytest.mark.parametrize(("extra", "learner", "message"), [
    (["--algo", "sac"], "", "holds a mn-ddpg policy; a sac run cannot start from it"),
    ([], "hidden = [8, 8]\n", "hidden"),
])
def test_an_init_that_does_not_fit_costs_force_nothing(finished: Path, tmp_path: Path,
                                                       extra: list[str], learner: str,
                                                       message: str) -> None:
    """--init is read and checked before --force clears --out: a refused start keeps the run
    it would have replaced."""
    out = shutil.copytree(finished, tmp_path / "run")
    before = _tree(out)
    (tmp_path / "tiny.toml").write_text(TINY_RUN_TOML.replace("[learner]\n",
                                                              "[learner]\n" + learner))
    _refused(["train", "--task", "cv", "--episodes", "1", "--config", str(tmp_path / "tiny.toml"),
              "--init", str(finished), "--out", str(out), "--force", "--no-progress", *extra],
             message)
    assert _tree(out) == before
