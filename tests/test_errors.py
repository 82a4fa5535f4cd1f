"""The error hierarchy and how the command line reports it: the project's own errors (and
OSErrors) are one line on stderr and exit code 2, anything else is a bug with a traceback."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

import uavtrack.cli as cli
from uavtrack import errors
from uavtrack.cli import reproduce
from uavtrack.config import load_world_config, world_config
from uavtrack.errors import (
    CheckpointError,
    ConfigError,
    CurriculumError,
    DataError,
    TrainingError,
    UavtrackError,
    UsageError,
)
from uavtrack.storage.files import read_csv, read_json, read_toml

ERROR_CLASSES = [getattr(errors, name) for name in errors.__all__]
# Every project error except TrainingError (exit 1): exit 2.
INPUT_ERRORS = [c for c in ERROR_CLASSES if not issubclass(c, TrainingError)]


# ------------------------------------------------------------------------------ hierarchy
@pytest.mark.parametrize("cls", ERROR_CLASSES, ids=lambda c: c.__name__)
def test_every_error_class_is_a_uavtrack_error(cls):
    assert issubclass(cls, UavtrackError)
    assert issubclass(cls, Exception) and not issubclass(cls, KeyboardInterrupt)


def test_builtin_bases_are_kept():
    # Code that catches ValueError / RuntimeError (and pytest.raises(ValueError)) still works.
    for cls in (ConfigError, UsageError, CheckpointError, CurriculumError, DataError):
        assert issubclass(cls, ValueError), cls
    assert issubclass(CurriculumError, ConfigError)
    assert issubclass(TrainingError, RuntimeError)
    assert not issubclass(UavtrackError, ValueError | RuntimeError)


def test_the_modules_export_the_same_classes():
    from uavtrack.train import checkpoint, curriculum

    assert checkpoint.CheckpointError is CheckpointError
    assert curriculum.CurriculumError is CurriculumError
    assert cli.UsageError is UsageError


# ------------------------------------------------------------- the command line's handling
def _fail_with(monkeypatch, exc: BaseException) -> None:
    """Make `uavtrack plot` raise ``exc``."""
    def command(args: argparse.Namespace) -> int:
        raise exc

    monkeypatch.setitem(cli.COMMANDS, "plot", command)


def _plot(capsys, tmp_path) -> tuple[int, str, str]:
    rc = cli.main(["plot", str(tmp_path)])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


@pytest.mark.parametrize("cls", INPUT_ERRORS, ids=lambda c: c.__name__)
def test_project_errors_exit_2_with_one_line(cls, monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("UAVTRACK_DEBUG", raising=False)
    _fail_with(monkeypatch, cls("bad input named here\nsecond line of detail"))
    rc, out, err = _plot(capsys, tmp_path)
    assert rc == 2
    assert err == "uavtrack plot: error: bad input named here\n"
    assert out == ""


def test_os_errors_exit_2_with_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("UAVTRACK_DEBUG", raising=False)
    _fail_with(monkeypatch, PermissionError(13, "Permission denied", "/no/write"))
    rc, _, err = _plot(capsys, tmp_path)
    assert rc == 2
    assert err == "uavtrack plot: error: [Errno 13] Permission denied: '/no/write'\n"


def test_training_error_exits_1_with_one_line(monkeypatch, capsys, tmp_path):
    _fail_with(monkeypatch, TrainingError("non-finite critic_loss at env step 3"))
    rc, _, err = _plot(capsys, tmp_path)
    assert rc == 1
    assert err == "uavtrack plot: training stopped: non-finite critic_loss at env step 3\n"


def test_keyboard_interrupt_exits_130(monkeypatch, capsys, tmp_path):
    _fail_with(monkeypatch, KeyboardInterrupt())
    rc, _, err = _plot(capsys, tmp_path)
    assert rc == 130 and len(err.splitlines()) == 1 and "interrupted" in err


@pytest.mark.parametrize("exc", [ValueError("a bug"), ZeroDivisionError("division by zero"),
                                 KeyError("world"), TypeError("a bug"), RuntimeError("a bug"),
                                 json.JSONDecodeError("Expecting value", "", 0)],
                         ids=lambda e: type(e).__name__)
def test_internal_bugs_propagate_with_a_traceback(exc, monkeypatch, capsys, tmp_path):
    _fail_with(monkeypatch, exc)
    with pytest.raises(type(exc)) as info:
        cli.main(["plot", str(tmp_path)])
    assert info.value is exc
    assert capsys.readouterr().err == ""  # nothing swallowed into an "error:" line


def test_uavtrack_debug_shows_the_traceback(monkeypatch, tmp_path):
    monkeypatch.setenv("UAVTRACK_DEBUG", "1")
    _fail_with(monkeypatch, ConfigError("bad value"))
    with pytest.raises(ConfigError, match="bad value"):
        cli.main(["plot", str(tmp_path)])


# ------------------------------------------------------- real inputs through the commands
def _one_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"uavtrack {command}: error: ")
    return lines[0]


def test_bad_world_value_in_the_config_names_file_and_field(capsys, tmp_path):
    bad = tmp_path / "hard.toml"
    bad.write_text("[world]\ndt = -1.0\n")
    assert cli.main(["evaluate", "pursuit", "--config", str(bad), "--episodes", "1"]) == 2
    line = _one_line(capsys, "evaluate")
    assert f"{bad}: WorldConfig.dt must be > 0, got -1.0" in line
    bad.write_text("[world]\nmax_stepz = 3\n")
    assert cli.main(["evaluate", "pursuit", "--config", str(bad), "--episodes", "1"]) == 2
    assert "unknown keys ['max_stepz']" in _one_line(capsys, "evaluate")
    bad.write_text("world = 3\n")
    assert cli.main(["evaluate", "pursuit", "--config", str(bad), "--episodes", "1"]) == 2
    assert f"{bad}: [world] must be a table" in _one_line(capsys, "evaluate")


def test_config_file_that_is_not_toml(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\ndt = 0.1\n")
    assert cli.main(["evaluate", "pursuit", "--config", str(bad), "--episodes", "1"]) == 2
    assert f"{bad}: not valid TOML" in _one_line(capsys, "evaluate")
    bad.write_bytes(b"\xff\xfe\x00binary")
    assert cli.main(["evaluate", "pursuit", "--config", str(bad), "--episodes", "1"]) == 2
    assert f"{bad}: not valid TOML" in _one_line(capsys, "evaluate")


def test_truncated_config_json_on_resume(capsys, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"world": {"dt": 0.1}, "learn')
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert f"{run / 'config.json'}: not valid JSON" in _one_line(capsys, "train")
    (run / "config.json").write_text('{"world": {}}')
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert "lacks ['learners', 'train']" in _one_line(capsys, "train")
    (run / "config.json").write_text('{"world": {"v_min": "slow"}, "learners": [], "train": {}}')
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    line = _one_line(capsys, "train")
    assert f"{run / 'config.json'}: WorldConfig.v_min must be a number" in line


def test_damaged_curriculum_record_on_resume(capsys, tmp_path):
    (tmp_path / "curriculum.json").write_text('{"source": {"stage": [')
    assert cli.main(["curriculum", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "curriculum.json: not valid JSON" in _one_line(capsys, "curriculum")
    (tmp_path / "curriculum.json").write_text("[1, 2]")
    assert cli.main(["curriculum", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "no 'source' table" in _one_line(capsys, "curriculum")


def test_plot_of_damaged_run_files(capsys, tmp_path):
    (tmp_path / "config.json").write_text("{}")
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "holds no metrics.csv" in _one_line(capsys, "plot")
    (tmp_path / "metrics.csv").write_text("")
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "metrics.csv is empty" in _one_line(capsys, "plot")
    (tmp_path / "metrics.csv").write_text("agent,episode\n0,1\n")
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "metrics.csv lacks the columns ['algo', 'return']" in _one_line(capsys, "plot")
    (tmp_path / "metrics.csv").write_text("agent,algo,episode,return\n0,ddpg,1,2.5\n0,ddpg,x\n")
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "metrics.csv, line 3: cannot read the row" in _one_line(capsys, "plot")
    (tmp_path / "config.json").write_text("[")
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "config.json: not valid JSON" in _one_line(capsys, "plot")


@pytest.mark.parametrize("scale", ["0", "-1", "11", "nan", "inf"])
def test_scale_out_of_range(scale, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("no experiment may start")

    monkeypatch.setattr(reproduce, "reproduce", never)
    monkeypatch.setattr(reproduce, "set_threads", lambda threads: None)
    assert cli.main(["reproduce", "e2", "--scale", scale]) == 2
    assert "--scale must be in (0, 10]" in _one_line(capsys, "reproduce")


# ------------------------------------------------------------------ library entry points
def test_config_helpers_raise_config_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"^WorldConfig\.dt must be > 0"):
        world_config("cv", dt=0.0)
    with pytest.raises(ConfigError, match="unknown task"):
        world_config(["cv"])  # not even hashable
    path = tmp_path / "w.toml"
    path.write_text("[world]\nv_min = 50.0\n")
    with pytest.raises(ConfigError, match=rf"^{path}: WorldConfig\.v_min must be below"):
        load_world_config(path)
    path.write_text("[world\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_toml(path)
    with pytest.raises(ConfigError, match="does not exist"):
        read_toml(tmp_path / "nope.toml")


def test_read_json_and_csv_raise_data_errors(tmp_path):
    path = tmp_path / "r.json"
    path.write_text('{"a": ')
    with pytest.raises(DataError, match=r"r\.json: not valid JSON"):
        read_json(path)
    with pytest.raises(ConfigError, match=r"r\.json: not valid JSON"):
        read_json(path, ConfigError)
    path.write_text('{"a": [1, 2]}')
    assert read_json(path) == {"a": [1, 2]}
    with pytest.raises(FileNotFoundError):
        read_json(tmp_path / "nope.json")
    csv = tmp_path / "m.csv"
    csv.write_bytes(b"\xff\xfe\xfa")
    with pytest.raises(DataError, match=r"m\.csv: not a readable CSV file"):
        read_csv(csv)


@dataclasses.dataclass(frozen=True)
class _Settings:
    rate: float = 1.0

    def __post_init__(self) -> None:
        if self.rate <= 0:  # a TypeError for a string, like a real validator that compares
            raise ValueError(f"_Settings.rate must be > 0, got {self.rate!r}")


def test_make_config_turns_validation_errors_into_config_errors():
    assert cli.make_config(_Settings, {"rate": 2.0}, "x.toml") == _Settings(2.0)
    with pytest.raises(ConfigError, match=r"^x\.toml: _Settings\.rate must be > 0, got -1"):
        cli.make_config(_Settings, {"rate": -1}, "x.toml")
    with pytest.raises(ConfigError, match=r"^x\.toml: .*not supported between"):
        cli.make_config(_Settings, {"rate": "fast"}, "x.toml")
    with pytest.raises(ConfigError, match=r"^x\.toml: unknown keys \['speed'\] for _Settings"):
        cli.make_config(_Settings, {"speed": 1}, "x.toml")
    with pytest.raises(ConfigError, match=r"^x\.toml: the _Settings settings must be a table"):
        cli.make_config(_Settings, [1], "x.toml")
