r"""A property-based fuzzer of the command line (issue 13): one error path for every user mistake.

Hypothesis draws a subcommand with options and values (numbers of every sign and size, nan,
inf, strings, paths that do not exist / are files / lie under a file / are read-only folders,
device strings), small TOML config files with random tables, keys and values (unknown keys,
wrong types, sizes that cannot fit in memory, [world.randomize] entries; every numeric field
of [world], [learner], [train], [safety] and [fallback] also takes the edge values EDGES:
1e308, +-inf, nan, -0.0, 5e-324, -1, 2**63, 2**64, +-10**30), and small damaged run
directories: a finished tiny run and a tiny curriculum, made once per module, copied and damaged
(truncated or garbled JSON, missing keys, truncated CSVs, damaged checkpoints, read-only
folders), sometimes with a full disk or a denied write. ``main(argv)`` runs in process, in a
fresh temporary working directory, and the property is exactly what the guide promises
(docs/guide/command-line.md):

* the exit code (returned, or of a ``SystemExit``) is 0, 1 (training stopped), 2 (bad input) or
  130 (interrupted), and no other exception escapes;
* exit 2 prints exactly one non-empty error line on stderr (after any "note: ..." lines), exit
  1 one "training stopped" line;
* no traceback is ever printed.

CI runs 150 examples (well under a minute). The longer run is one environment variable away::

    UAVTRACK_FUZZ_EXAMPLES=10000 OMP_NUM_THREADS=1 \
        .venv/bin/python -m pytest tests/cli/test_cli_fuzz.py -q --hypothesis-show-statistics
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
import shutil
import stat
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import uavtrack.storage.files as uio
from uavtrack.cli import main

EXAMPLES = int(os.environ.get("UAVTRACK_FUZZ_EXAMPLES", "150"))

TINY = {
    "world": {"max_steps": 15},
    "learner": {"batch_size": 8, "buffer_size": 100, "learning_starts": 5, "hidden": [8, 8]},
    "train": {"episodes": 1, "eval_interval": 40, "eval_episodes": 1, "final_eval_episodes": 1,
              "checkpoint_interval": 10, "validation_episodes": 1},
}
CURRICULUM = """\
seeds = [0]
eval_episodes = 1
[world]
max_steps = 12
[learner]
batch_size = 8
buffer_size = 60
learning_starts = 5
hidden = [8, 8]
[train]
eval_interval = 100
eval_episodes = 1
checkpoint_interval = 10
[[stage]]
name = "a"
task = "cv"
episodes = 1
[[stage]]
name = "b"
task = "maneuver"
episodes = 1
init_from = "a"
"""


# ------------------------------------------------------------------------- TOML writing
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def _toml(data: dict[str, Any]) -> str:
    """TOML text of ``data``: scalars first, then one [table] per dict, [[stage]] per list."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not (k == "stage" and isinstance(v, list))]
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"[{json.dumps(key)}]")
            lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()]
        elif key == "stage" and isinstance(value, list):
            for stage in value:
                lines.append("[[stage]]")
                if isinstance(stage, dict):
                    lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in stage.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- strategies
BAD_NUMBERS = [0, -1, -(10**12), 10**12, 2**62, 1e12, 1e-7, -1e-7, 1.5, math.nan, math.inf,
               -math.inf, "x", "", True, [1], {"a": 1}]
WORLD_VALUES: dict[str, list[Any]] = {
    "max_steps": [15, 10**12, 2**62, 0, -1, 1.5, "20"],
    "target_speed": [20.0, 1e-7, 1e-300, 0.0, -1.0, math.nan, math.inf, 1e12],
    "num_obstacles": [0, 1, 3, -1, 2.5],
    "dt": [0.1, 1e-9, 0.0, -0.1, math.inf, 1e6],
    "obstacle_along_max": [600.0, 1e12, -1.0],
    "sensor_angles_deg": [[0.0], [], [400.0], "x", [math.nan]],
    "target_motion": ["cv", "ct", "random", "banana", 3],
    "observation": ["paper", "relative", "estimated", "banana"],
    "estimator": ["none", "imm", "banana"],
    "wind_speed": [0.0, 5.0, -1.0, math.nan, 1e12],
    "miss_probability": [0.0, 0.5, 1.0, -0.1],
    "brake_max": [0.0, 1.5, -1.0, math.nan],
    "collision_margin": [0.0, 0.8, -0.5, math.inf],
    # teams: M UAVs x N targets (the single world is 1 x 1)
    "num_uavs": [2, 3, 1, 0, 17, 1.5],
    "num_targets": [2, 1, 0, 17],
    "assignment": ["hungarian", "fixed", "banana"],
    "team_neighbours": [1, 3, 0, -1],
    "randomize": [{}, {"wind_speed": [0.0, 5.0]}, {"wind_speed": [5.0, 0.0]},
                  {"max_steps": [1, 2]}, {"bogus": 1}, {"wind_speed": "x"},
                  {"gnss_noise": [0.0, 1e12]}, {"beam_dropout": [0.0, 2.0]}, "oops", 3],
    "bogus_world_key": [1],
}
LEARNER_VALUES: dict[str, list[Any]] = {
    "buffer_size": [100, 1e12, 10**12, 2**62, 0, -1, "x"],
    "hidden": [[8], [100000, 100000], [10**9], [], [-1], [0], "x", 64, [8.5]],
    "batch_size": [8, 10**12, 0, -1, 1.5],
    "learning_starts": [5, 0, -1, 10**12],
    "algo": ["ddpg", "mn-ddpg", "td3", "banana", 1],
    "noise": ["ou", "gaussian", "mixed", "none", "banana"],
    "gamma": [0.99, 1.5, -1.0, math.nan],
    "actor_lr": [1e-4, 0.0, -1.0, math.inf, 1e12],
    "tau": [0.005, 2.0, math.nan],
    "policy_delay": [2, 0, -1],
    "critic_warmup": [0, 5, -1, 1.5],
    "bogus_learner_key": ["x"],
}
TRAIN_VALUES: dict[str, list[Any]] = {
    "seeds": [[0], [0, 1], [-1], [0, 0], [], "x", [2**62], [1.5], 0],
    "episodes": [1, 2, 0, -1, 1.5, "x"],
    "eval_interval": [1, 40, 10**12, 0, -1],
    "eval_episodes": [1, 0, 10**12, 2**62],
    "final_eval_episodes": [1, 0, -1, 10**12],
    "validation_episodes": [1, 0, 10**12],
    "checkpoint_interval": [1, 10, 10**12, 0],
    "keep_checkpoints": [1, 2, 0],
    "keep_best": [True, False, "yes", 1],
    "max_validation_collisions": [0.0, 0.5, 2.0, math.nan, "x"],
    "validation_conditions": ["field", "windy", 3],
    "device": ["cpu", "cuda", "cuda:7", "banana", "meta", "cpu:99", "", 3],
    "labels": [["a"], [], "x", [1]],
    "tensorboard": [False, "x"],
    "bogus_train_key": [1],
}
TEAM_VALUES: dict[str, list[Any]] = {  # the [team] table of a --task multi run
    "worlds": [1, 2, 0, -1, 10**12, "x"],
    "eval_every": [1, 0, 10**12],
    "eval_episodes": [1, 0, -1, 10**12],
    "separation": [True, False, "x"],
    "bogus_team_key": [1],
}
STAGE_VALUES: dict[str, list[Any]] = {
    "name": ["a", "b", "", "x/y", "..", 3, "checkpoints"],
    "task": ["cv", "maneuver", "obstacles", "banana", 1],
    "episodes": [1, 0, -1, 1.5, "x"],
    "algo": ["td3", "ddpg", "banana"],
    "init_from": ["a", "nope", 3],
    "transfer": [["actor"], [], ["banana"], "x"],
    "keep": [["noise"], ["banana"], "x"],
    "world": [{"max_steps": 10**12}, {"num_obstacles": 2}, "oops", {"bogus": 1},
              {"target_speed": 1e-7, "num_obstacles": 1}],
    "learner": [{"hidden": [100000, 100000]}, {"buffer_size": 10**12}, "oops", {"x": 1}],
    "keep_best": [True, "x"],
    "bogus_stage_key": [1],
}
# Numeric edge values for every numeric field of a table (issue "every input checked"): past
# float64 (1e308 times anything), not numbers, a signed zero, integers past int64 and 10**30.
EDGES: list[Any] = [1e308, -1e308, math.inf, -math.inf, math.nan, -0.0, 10**30, -(10**30),
                    2**63, 2**64, -1, 5e-324]


def _with_edges(values: dict[str, list[Any]], cls: type, skip: tuple[str, ...] = ()
                ) -> dict[str, list[Any]]:
    """``values`` plus, for every numeric field of dataclass ``cls``, its default and EDGES."""
    import dataclasses

    out = {k: list(v) for k, v in values.items()}
    for f in dataclasses.fields(cls):
        if f.name in skip or not any(t in str(f.type) for t in ("float", "int")) or \
                "tuple" in str(f.type) or "dict" in str(f.type):
            continue
        default = f.default if f.default is not None else EDGES[0]
        out.setdefault(f.name, [default])
        out[f.name] += [e for e in EDGES if e not in out[f.name] or e != e]
    return out


def _world_values() -> dict[str, list[Any]]:
    from uavtrack.config import WorldConfig

    values = _with_edges(WORLD_VALUES, WorldConfig)
    values["randomize"] += [{"wind_speed": {"low": 0.0, "high": 1e308}},
                            {"gnss_noise": [0.0, math.inf]}, {"actuator_delay": [0.0, 1e308]},
                            {"target_omega_max": {"low": -0.0, "high": 10**30}},
                            {"wind_speed": {"low": 0.0, "high": 11.0}},
                            {"bearing_noise": [math.nan]}, {"miss_probability": [-0.0, 1.0]}]
    return values


def _learner_values() -> dict[str, list[Any]]:
    from uavtrack.agents.config import LearnerConfig

    values = _with_edges(LEARNER_VALUES, LearnerConfig)
    values["batch_size"] += [101, 1000]  # more than the tiny run's buffer of 100
    return values


def _train_values() -> dict[str, list[Any]]:
    from uavtrack.train.settings import TrainSettings

    values = _with_edges(TRAIN_VALUES, TrainSettings)
    values["seeds"] += [[2**63], [2**64], [10**30], [0, 2**63 - 1]]
    return values


def _safety_values() -> dict[str, list[Any]]:
    from uavtrack.safety import SafetyConfig

    return _with_edges({"enabled": [False, True, "x"], "backup_turns": [[1.0, 0.0], [],
                                                                         [math.nan], [2.0]],
                        "bogus_safety_key": [1]}, SafetyConfig)


def _fallback_values() -> dict[str, list[Any]]:
    from uavtrack.fallback import FallbackConfig

    return _with_edges({"enabled": [False, True, "x"], "bogus_fallback_key": [1]},
                       FallbackConfig)


WORLD_VALUES = _world_values()
LEARNER_VALUES = _learner_values()
TRAIN_VALUES = _train_values()
SAFETY_VALUES = _safety_values()
FALLBACK_VALUES = _fallback_values()
EDGE_TEXTS = ["1e308", "-0", "-0.0", "inf", "nan", "1" + "0" * 30, str(2**63), str(2**64),
              "-" + "1" * 25]
NUMBER_TEXTS = ["1", "2", "0", "-1", "1e12", "1000000000000", "nan", "inf", "-inf", "1.5", "x",
                "", "99999999999999999999999", "0x10", " 1"]
SEED_TEXTS = ["0", "1", "-1", "1000000000000", "18446744073709551616", "x", "1.5", "",
              *EDGE_TEXTS]
SEED_LISTS = ["0", "0,1", "0-1", "1-0", "-1", "0,0", "x", "", "0-", "2,3", "0-1000000000000",
              "18446744073709551616", "9223372036854775807", "9223372036854775808",
              "9223372036854775806-9223372036854775808", *EDGE_TEXTS]
COUNT_TEXTS = ["1", "2", "0", "-1", "1e12", "1000000000000", "nan", "x", *EDGE_TEXTS]
DEVICES = ["cpu", "cuda", "cuda:0", "cuda:7", "banana", "meta", "cpu:99", "", "mps", "CPU",
           "cuda:-1", "cpu:0"]
OUT_KINDS = ["new", "nested", "file", "under_file", "readonly", "readonly_under", "run_copy",
             "empty_dir", "dot"]
DAMAGES = ["none", "truncate_config", "garble_config", "config_no_world", "config_world_str",
           "config_not_object", "config_learners_str", "truncate_metrics", "truncate_eval",
           "empty_metrics", "delete_metrics", "truncate_policy_json", "truncate_weights",
           "delete_policy", "damage_checkpoint", "damage_checkpoint_json", "delete_checkpoints",
           "readonly", "delete_config", "curriculum_no_source", "truncate_curriculum",
           "curriculum_source_str", "stage_truncate_config", "stage_delete_final_eval",
           # edited run files: another run's settings, no identity (an older run), a file
           # uavtrack did not write, no manifest (an older directory), a stage's policy swapped
           "edit_seeds", "edit_lr", "edit_algo", "edit_task", "edit_episodes", "edit_hidden",
           "edit_policy_hidden", "strip_identity", "user_file", "strip_manifest",
           "stage_swapped_policy"]
FAULTS = ["none", "none", "none", "enospc", "eacces", "memory"]


def _pick(options: list[Any]) -> st.SearchStrategy[Any]:
    return st.sampled_from(options)


@st.composite
def _table(draw: st.DrawFn, values: dict[str, list[Any]], base: dict[str, Any]
           ) -> dict[str, Any]:
    table = dict(base)
    count = min(draw(_mostly([0, 1, 2, 3], 2)), len(values))  # unique keys: no more than there are
    for key in draw(st.lists(_pick(sorted(values)), min_size=count, max_size=count,
                             unique=True)):
        table[key] = draw(_pick(values[key]))
    return table


@st.composite
def train_configs(draw: st.DrawFn) -> str:
    """TOML text of a --config file for train or evaluate: the tiny run, a few values changed."""
    kind = draw(_pick(["tables"] * 8 + ["garbage", "world_str", "unknown_table", "empty"]))
    if kind == "garbage":
        return draw(_pick(["[world\nmax_steps = ", "\x00\xff", "= 3", "[world]\nx = [1,"]))
    if kind == "world_str":
        return 'world = "oops"\n'
    if kind == "empty":
        return ""
    data: dict[str, Any] = {
        "world": draw(_table(WORLD_VALUES, TINY["world"])),
        "learner": draw(_table(LEARNER_VALUES, TINY["learner"])),
        "train": draw(_table(TRAIN_VALUES, TINY["train"])),
    }
    for name, values in (("safety", SAFETY_VALUES), ("fallback", FALLBACK_VALUES),
                         ("team", TEAM_VALUES)):
        if draw(st.integers(0, 3)) == 0:
            data[name] = draw(_table(values, {}))
    if kind == "unknown_table":
        data["bogus"] = {"a": 1}
    return _toml(data)


@st.composite
def curriculum_configs(draw: st.DrawFn) -> str:
    if draw(st.booleans()):
        return CURRICULUM
    stages = [draw(_table(STAGE_VALUES, {"name": "a", "task": "cv", "episodes": 1}))
              for _ in range(draw(st.integers(1, 2)))]
    data: dict[str, Any] = {
        "seeds": draw(_pick([[0], [0, 1], [-1], [], "x", [0, 0]])),
        "eval_episodes": draw(_pick([1, 1, 0, 10**12, "x"])),
        "world": draw(_table(WORLD_VALUES, {"max_steps": 12})),
        "learner": draw(_table(LEARNER_VALUES, TINY["learner"])),
        "train": draw(_table({k: v for k, v in TRAIN_VALUES.items() if k != "episodes"},
                             {"eval_interval": 100, "eval_episodes": 1,
                              "checkpoint_interval": 10})),
        "stage": stages,
    }
    if draw(st.booleans()):
        data[draw(_pick(["bogus", "stages", "world"]))] = draw(_pick(["oops", 1, {"x": 1}]))
    return _toml(data)


@st.composite
def sweep_configs(draw: st.DrawFn) -> str:
    """A sweep file: mostly valid tables with a wrong key or value now and then."""
    dimension = draw(_pick([[1e-4, 3e-4], [3], [], "x", {"grid": [0.01]}, {"uniform": [1, 0]},
                            {"loguniform": [-1, 1]}, {"choice": []}, {"bogus": [1]}]))
    data: dict[str, Any] = {
        "sweep": draw(_table({"seeds": [[0], "0-1", [], "x", [-1], "1-0"],
                              "metrics": [["return"], [], ["bogus"]],
                              "pack": ["seeds", "shapes", "x"], "samples": [1, 0, -1, "x"],
                              "cpus_per_trial": [1, 0, -1, 1e12], "threshold": [200.0, "x"]},
                             {"seeds": [0]})),
        "base": {"task": draw(_pick(["cv", "obstacles", "x"])),
                 "algo": draw(_pick(["ddpg", "mn-ddpg", "sac", "x"])),
                 "train": draw(_table({"episodes": [1, 0, -1], "seeds": [[0]]},
                                      {"episodes": 1}))},
        "space": {draw(_pick(["learner.actor_lr", "world.num_obstacles", "learner.bogus",
                              "train.seeds", "world", "stage.final.episodes"])): dimension},
    }
    if draw(st.booleans()):
        data[draw(_pick(["bogus", "space", "base"]))] = draw(_pick(["oops", 1, {"x": 1}]))
    return _toml(data)


def _mostly(options: list[Any], good: int = 1) -> st.SearchStrategy[Any]:
    """One of ``options``: one of the first ``good`` (valid) ones three times in four, so that
    an example usually makes one mistake, not five (and the valid paths are walked too)."""
    return st.integers(0, 3).flatmap(
        lambda i: _pick(options[good:] if i == 0 and len(options) > good else options[:good]))


def _maybe(draw: st.DrawFn, option: str, values: st.SearchStrategy[str],
           p_true: int = 1) -> list[str]:
    return [option, draw(values)] if draw(st.integers(0, p_true)) else []


def _demo_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    return ["demo", "--out", "{out}", *_maybe(draw, "--task", _mostly(["cv", "obstacles",
                                                                       "banana"], 2)),
            "--episodes", draw(_mostly(["1", "2", *COUNT_TEXTS[2:]], 2)),
            *_maybe(draw, "--seed", _mostly(SEED_TEXTS, 2))]


def _train_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    s["config"] = draw(train_configs())
    argv = ["train", "--no-progress", "--out", "{out}",
            *(["--config", "{config}"] if draw(st.integers(0, 5)) else []),
            "--episodes", draw(_mostly(COUNT_TEXTS, 2)),
            *_maybe(draw, "--seeds", _mostly(SEED_LISTS, 2)),
            *_maybe(draw, "--device", _mostly(DEVICES, 2)),
            *_maybe(draw, "--task", _mostly(["cv", "maneuver", "obstacles", "multi", "x"], 4),
                    3),
            *_maybe(draw, "--algo", _mostly(["ddpg", "mn-ddpg", "td3", "x"], 3), 3),
            *_maybe(draw, "--eval-interval", _mostly(["40", "1", *COUNT_TEXTS[2:]], 2), 3),
            *_maybe(draw, "--checkpoint-interval",
                    _mostly(["5", "1000000000000", "0", "x"], 2), 3),
            *_maybe(draw, "--init", _mostly(["{run}", "{damaged}", "{missing}", "{file}"],
                                            2), 3),
            *_maybe(draw, "--threads", _mostly(["1", "0", "-1", "1e12", "1000000000000",
                                                "4097", "64", *EDGE_TEXTS]), 4),
            *draw(_pick([[], [], ["--force"], ["--keep-best"], ["--keep", "replay"],
                         ["--keep", "replay,x"], ["--transfer", "actor"],
                         ["--transfer", "actor,log_std"], ["--transfer", "x"]])),
            *draw(_pick([[], [], [], ["--shield"], ["--separation"],
                         ["--separation", "--shield"]]))]
    if "{config}" not in argv:  # the default episode budget would be long
        argv = [a for a in argv if a != "--config"]
        argv += ["--config", "{tiny}"]
    return argv


def _resume_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    return ["train", "--no-progress", "--resume", "{damaged}",
            *draw(_pick([[], [], [], ["--episodes", "5"], ["--tensorboard"],
                         ["--device", "banana"], ["--threads", "0"]]))]


def _evaluate_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    s["config"] = draw(train_configs())
    argv = ["evaluate", draw(_pick(["{damaged}", "{damaged}", "pursuit", "{missing}",
                                    "{file}", "pretrained:nope"])),
            "--episodes", draw(_mostly(["1", "2", *COUNT_TEXTS[2:]], 2)),
            *_maybe(draw, "--first-seed", _mostly(SEED_TEXTS, 2)),
            *draw(_pick([[], [], [], ["--shield"], ["--fallback"], ["--separation"],
                         ["--separation", "--shield"]])),
            *_maybe(draw, "--task", _mostly(["cv", "maneuver", "obstacles", "multi", "x"], 4),
                    3),
            *_maybe(draw, "--config", _pick(["{config}", "{missing}", "{file}"])),
            *draw(_pick([[], [], [], ["--grid"], ["--grid", "--flight3d"]])),
            *draw(_pick([[], ["--json"]]))]
    return argv


def _plot_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    return ["plot", draw(_pick(["{damaged}", "{damaged}", "{missing}", "{file}"])),
            *_maybe(draw, "--window", _pick(["1", "20", *COUNT_TEXTS[2:]]))]


def _curriculum_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    s["config"] = draw(curriculum_configs())
    argv = ["curriculum", "--no-progress", "--out", "{out}",
            "--config", draw(_pick(["{config}", "{config}", "{config}", "{missing}",
                                    "{file}"])),
            *_maybe(draw, "--seeds", _pick(SEED_LISTS), 3),
            *draw(_pick([[], [], ["--force"], ["--threads", "0"],
                         ["--threads", "1000000000000"], ["--tensorboard"]]))]
    return argv


def _curriculum_resume_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    s["source"] = "curriculum"
    argv = ["curriculum", "--no-progress", "--resume", "{damaged}",
            *draw(_pick([[], [], ["--seeds", "3"], ["--force"], ["--preset", "quick"]]))]
    return argv


def _reproduce_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    """Always something wrong: a right one trains for hours."""
    return ["reproduce", draw(_pick(["e1", "e5", "all", "e9"])),
            "--scale", draw(_pick(["0", "-1", "nan", "inf", "11", "1e12", "x", *EDGE_TEXTS])),
            *_maybe(draw, "--seeds", _pick(["0", "-1", "1e12", "x", "1000000000000",
                                            *EDGE_TEXTS])),
            *_maybe(draw, "--threads", _pick(["0", "4097", "64", *EDGE_TEXTS])),
            *_maybe(draw, "--cpus", _pick(["0", "64", *EDGE_TEXTS])),
            *_maybe(draw, "--transfer-algos", _pick(["", "banana", "td3,x", ","])),
            *_maybe(draw, "--scratch-algos", _pick(["", "ddpg", "sac,sac", "sac,x"])),
            "--out", "{out}", "--no-progress"]


def _sweep_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    """A closed --address: every valid sweep stops before Ray."""
    s["config"] = draw(sweep_configs())
    target = draw(_pick([["{config}"], ["{config}"], ["{missing}"], ["{file}"], ["quick"],
                         ["--resume", "{damaged}"], []]))
    argv = ["sweep", *target, *([] if "--resume" in target else ["--out", "{out}"]),
            "--address", draw(_pick(["127.0.0.1:1", "127.0.0.1:1", "nohostport",
                                     "127.0.0.1:0", "[::1]:1", "x:99999"]))]
    return argv


def _export_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    return ["export", draw(_pick(["{damaged}", "{damaged}", "{missing}", "{file}",
                                  "pretrained:nope"])),
            "--out", draw(_pick(["{out}/actor", "{file}/actor", "actor", "{out}"])),
            *_maybe(draw, "--agent", _pick(["0", "1", "-1", "1000000000000", "x"])),
            *_maybe(draw, "--format", _pick(["safetensors", "onnx", "x"]))]


def _animate_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    argv = ["animate", draw(_pick(["{damaged}", "pursuit", "{missing}"])),
            "--out", draw(_pick(["{tmp}/e.gif", "{tmp}/e.txt", "{file}/e.gif",
                                 "{tmp}/e.mp4"])),
            "--every", draw(_pick(["5", "0", "-1", "1000000000000", *EDGE_TEXTS])),
            *_maybe(draw, "--seed", _pick(SEED_TEXTS)),
            *_maybe(draw, "--agent", _pick(["0", "3", "-1"])),
            *_maybe(draw, "--fps", _pick(["5", "0", "1e12", "101", *EDGE_TEXTS])),
            *_maybe(draw, "--config", _pick(["{config}"]))]
    s["config"] = draw(train_configs())
    return argv


def _other_argv(draw: st.DrawFn, s: dict[str, Any]) -> list[str]:
    return draw(_pick([["bogus"], [], ["--version"], ["train", "--bogus"],
                       ["evaluate"], ["demo", "--help"]]))


ARGV_OF: dict[str, Any] = {
    "demo": _demo_argv,
    "train": _train_argv,
    "resume": _resume_argv,
    "evaluate": _evaluate_argv,
    "plot": _plot_argv,
    "curriculum": _curriculum_argv,
    "curriculum_resume": _curriculum_resume_argv,
    "reproduce": _reproduce_argv,
    "sweep": _sweep_argv,
    "export": _export_argv,
    "animate": _animate_argv,
}
"""The command line of each kind of scenario (one function each, its draws in order)."""


@st.composite
def scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """One command line, the files it needs, and a fault to inject."""
    command = draw(_pick(["demo", "train", "train", "train", "evaluate", "evaluate", "plot",
                          "curriculum", "curriculum", "reproduce", "export", "animate",
                          "resume", "resume", "curriculum_resume", "sweep", "bogus"]))
    s: dict[str, Any] = {"command": command, "fault": draw(_pick(FAULTS)),
                         "out": draw(_mostly(OUT_KINDS, 2)), "damage": draw(_pick(DAMAGES)),
                         "source": draw(_pick(["run", "run", "curriculum", "stage"])),
                         "config": None, "argv": []}
    argv: list[str]
    argv = ARGV_OF.get(command, _other_argv)(draw, s)
    if draw(st.integers(0, 4)) == 0:  # a valid command line now and then: the paths that work
        argv = _clean(draw, command, argv)
        s["out"] = "new"
    s["argv"] = argv
    return s


def _clean(draw: st.DrawFn, command: str, argv: list[str]) -> list[str]:
    """A valid command line for ``command`` (a fault may still be injected)."""
    if command == "train" and draw(st.integers(0, 3)) == 0:  # a team of 2 UAVs x 2 targets
        return ["train", "--no-progress", "--out", "{out}", "--config", "{tiny_team}",
                "--task", "multi", "--episodes", "1",
                *draw(_pick([[], ["--seeds", "0,1"], ["--init", "{run}", "--seeds", "0,1"]]))]
    if command == "train":
        return ["train", "--no-progress", "--out", "{out}", "--config", "{tiny}", "--episodes",
                "1", *_maybe(draw, "--algo", _pick(["ddpg", "mn-ddpg", "td3"])),
                *_maybe(draw, "--task", _pick(["cv", "maneuver", "obstacles"])),
                *_maybe(draw, "--seeds", _pick(["0", "0,1", "3"])),
                *draw(_pick([[], ["--keep-best"], ["--init", "{run}", "--seeds", "0,1"]]))]
    if command == "curriculum":
        return ["curriculum", "--no-progress", "--out", "{out}", "--config", "{curriculum}"]
    if command == "evaluate":
        return ["evaluate", draw(_pick(["{run}", "pursuit", "{finished_curriculum}"])),
                "--episodes", "1", *draw(_pick([[], ["--json"], ["--first-seed", "0"],
                                                ["--task", "multi"]]))]
    if command == "demo":
        return ["demo", "--out", "{out}", "--episodes", "1"]
    return argv


# ------------------------------------------------------------------------------ fixtures
def _quiet_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A finished tiny run and a finished tiny two-stage curriculum, made once per module."""
    threads, mkldnn = torch.get_num_threads(), torch.backends.mkldnn.enabled
    base = tmp_path_factory.mktemp("fuzz-base")
    tiny = base / "tiny.toml"
    tiny.write_text(_toml(TINY))
    tiny_team = base / "tiny-team.toml"  # a team run takes [train] episodes/seeds and [team]
    tiny_team.write_text(_toml({"world": TINY["world"], "learner": TINY["learner"],
                                "team": {"worlds": 1, "eval_every": 1, "eval_episodes": 1}}))
    rc, _, err = _quiet_main(["train", "--episodes", "1", "--seeds", "0,1", "--config",
                              str(tiny), "--out", str(base / "run"), "--no-progress"])
    assert rc == 0, err
    cur = base / "cur.toml"
    cur.write_text(CURRICULUM)
    rc, _, err = _quiet_main(["curriculum", "--config", str(cur), "--out", str(base / "cur"),
                              "--no-progress"])
    assert rc == 0, err
    yield {"run": base / "run", "curriculum": base / "cur", "tiny": tiny,
           "tiny_team": tiny_team, "curriculum_toml": cur}
    torch.set_num_threads(threads)
    torch.backends.mkldnn.enabled = mkldnn
    torch.set_flush_denormal(False)


def _truncate(path: Path, keep: float = 0.5) -> None:
    if path.is_file():
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * keep)])


def _edit_json(path: Path, edit: Callable[[Any], Any]) -> None:
    if path.is_file():
        path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def _without(key: str) -> Callable[[Any], Any]:
    def edit(d: Any) -> Any:
        d.pop(key, None)
        return d
    return edit


def _with(key: str, value: Any) -> Callable[[Any], Any]:
    def edit(d: Any) -> Any:
        d[key] = value
        return d
    return edit


def _damage(run: Path, damage: str) -> None:
    """Damage a copied run (or curriculum) directory in one way."""
    stage = run / "b" if (run / "b").is_dir() else run
    ckpts = sorted((stage / "checkpoints").glob("ckpt-*"))
    actions: dict[str, Callable[[], None]] = {
        "none": lambda: None,
        "truncate_config": lambda: _truncate(stage / "config.json"),
        "garble_config": lambda: (stage / "config.json").write_bytes(b"\xff\x00{garbage"),
        "config_no_world": lambda: _edit_json(stage / "config.json", _without("world")),
        "config_world_str": lambda: _edit_json(stage / "config.json", _with("world", "oops")),
        "config_not_object": lambda: (stage / "config.json").write_text("[1, 2]"),
        "config_learners_str": lambda: _edit_json(stage / "config.json",
                                                  _with("learners", "x")),
        "truncate_metrics": lambda: _truncate(stage / "metrics.csv"),
        "truncate_eval": lambda: _truncate(stage / "eval.csv", 0.3),
        "empty_metrics": lambda: (stage / "metrics.csv").write_text(""),
        "delete_metrics": lambda: (stage / "metrics.csv").unlink(missing_ok=True),
        "truncate_policy_json": lambda: _truncate(stage / "policy.json"),
        "truncate_weights": lambda: _truncate(stage / "policy.safetensors"),
        "delete_policy": lambda: (stage / "policy.json").unlink(missing_ok=True),
        "damage_checkpoint": lambda: [_truncate(p, 0.7) for p in ckpts
                                      if p.suffix == ".safetensors"] and None,
        "damage_checkpoint_json": lambda: [p.write_text("{") for p in ckpts
                                           if p.suffix == ".json"] and None,
        "delete_checkpoints": lambda: shutil.rmtree(stage / "checkpoints", ignore_errors=True),
        "readonly": lambda: _read_only(run),
        "delete_config": lambda: (stage / "config.json").unlink(missing_ok=True),
        "curriculum_no_source": lambda: _edit_json(run / "curriculum.json", _without("source")),
        "truncate_curriculum": lambda: _truncate(run / "curriculum.json"),
        "curriculum_source_str": lambda: _edit_json(run / "curriculum.json",
                                                    _with("source", "x")),
        "stage_truncate_config": lambda: _truncate(run / "a" / "config.json"),
        "stage_delete_final_eval": lambda: (stage / "final_eval.json").unlink(missing_ok=True),
    }
    actions.update(_edits(run, stage))
    actions[damage]()


def _edit_learners(key: str, value: Any) -> Callable[[Any], Any]:
    def edit(d: Any) -> Any:
        for c in d.get("learners", []):
            c[key] = value
        return d
    return edit


def _edit_train(key: str, value: Callable[[Any], Any]) -> Callable[[Any], Any]:
    def edit(d: Any) -> Any:
        d["train"][key] = value(d["train"][key])
        return d
    return edit


def _edits(run: Path, stage: Path) -> dict[str, Callable[[], None]]:
    """Edits of a run's files as a user (or another run) makes them."""
    config = stage / "config.json"

    def strip_identity() -> None:
        for path in [stage / ".uavtrack-run", *(stage / "checkpoints").glob("ckpt-*.json")]:
            _edit_json(path, lambda d: (d.get("meta", d).pop("identity", None), d)[1])

    def policy_hidden(d: Any) -> Any:
        d["meta"]["hidden"] = [9, 9]
        return d

    return {
        "edit_seeds": lambda: _edit_json(config, _edit_train("seeds", lambda v: v[::-1])),
        "edit_lr": lambda: _edit_json(config, _edit_learners("actor_lr", 0.5)),
        "edit_algo": lambda: _edit_json(config, _edit_learners("algo", "td3")),
        "edit_task": lambda: _edit_json(config, _with("task", "obstacles")),
        "edit_episodes": lambda: _edit_json(config, _edit_train("episodes", lambda v: v + 1)),
        "edit_hidden": lambda: _edit_json(config, _edit_learners("hidden", [4, 4])),
        "edit_policy_hidden": lambda: _edit_json(stage / "policy.json", policy_hidden),
        "strip_identity": strip_identity,
        "user_file": lambda: (stage / "notes.png").write_text("the user's\n"),
        "strip_manifest": lambda: [p.unlink() for p in run.rglob(".uavtrack-files.json")]
        and None,
        "stage_swapped_policy": lambda: [shutil.copy(run / "b" / n, run / "a" / n)
                                         for n in ("policy.json", "policy.safetensors")
                                         if (run / "b").is_dir()] and None,
    }


def _read_only(root: Path) -> None:
    for path in [root, *root.rglob("*")]:
        mode = path.stat().st_mode
        path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _writable(root: Path) -> None:
    for path in [root, *root.rglob("*")]:
        with contextlib.suppress(OSError):
            path.chmod(path.stat().st_mode | stat.S_IWUSR)


def _prepare(s: dict[str, Any], tmp: Path, finished: dict[str, Path]) -> list[str]:
    """Make the files the scenario names; return its argv with the placeholders filled in."""
    (tmp / "file.txt").write_text("a user's file\n")
    source = {"run": finished["run"], "curriculum": finished["curriculum"],
              "stage": finished["curriculum"] / "b"}[s["source"]]
    damaged = tmp / "damaged"
    shutil.copytree(source, damaged)
    _damage(damaged, s["damage"])
    outs = {"new": tmp / "out", "nested": tmp / "a" / "b" / "out", "file": tmp / "file.txt",
            "under_file": tmp / "file.txt" / "out", "readonly": tmp / "ro",
            "readonly_under": tmp / "ro" / "out", "run_copy": tmp / "copy",
            "empty_dir": tmp / "empty", "dot": Path(".")}
    out = outs[s["out"]]
    if s["out"].startswith("readonly"):
        (tmp / "ro").mkdir()
        (tmp / "ro").chmod(0o555)
    elif s["out"] == "run_copy":
        shutil.copytree(finished["run"], out)
    elif s["out"] == "empty_dir":
        out.mkdir()
    config = tmp / "config.toml"
    if s["config"] is not None:
        config.write_bytes(s["config"].encode("utf-8", "surrogateescape"))
    names = {"{out}": str(out), "{config}": str(config), "{tiny}": str(finished["tiny"]),
             "{tiny_team}": str(finished["tiny_team"]),
             "{run}": str(finished["run"]), "{damaged}": str(damaged),
             "{missing}": str(tmp / "no" / "such"), "{file}": str(tmp / "file.txt"),
             "{tmp}": str(tmp), "{curriculum}": str(finished["curriculum_toml"]),
             "{finished_curriculum}": str(finished["curriculum"])}
    argv = []
    for arg in s["argv"]:
        for key, value in names.items():
            arg = arg.replace(key, value)
        argv.append(arg)
    return argv


@contextlib.contextmanager
def _fault(kind: str) -> Iterator[None]:
    """A full disk or a denied write on every atomic write; or no memory for the worlds of
    an evaluation (a MemoryError where the up-front size checks saw none)."""
    if kind == "none":
        yield
        return
    if kind == "memory":
        def no_memory(*args: Any, **kwargs: Any) -> Any:
            raise MemoryError("Unable to allocate 1.00 TiB for an array")

        with mock.patch("uavtrack.evaluation.TrackingWorld", no_memory):
            yield
        return
    code, text = ((errno.ENOSPC, "No space left on device") if kind == "enospc"
                  else (errno.EACCES, "Permission denied"))
    real = uio.atomic_write_bytes

    def failing(path: Any, data: bytes) -> Path:
        raise OSError(code, text, str(path))

    with mock.patch.object(uio, "atomic_write_bytes", failing):
        assert real is not failing
        yield


# ---------------------------------------------------------------------------- the property
def _invoke(argv: list[str], cwd: Path, fault: str) -> tuple[int | str | None, str, str]:
    out, err = io.StringIO(), io.StringIO()
    old = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings(), _fault(fault):
            warnings.simplefilter("ignore")  # the CLI's warnings are not its errors
            try:
                rc: int | str | None = main(argv)
            except SystemExit as e:
                rc = e.code
    finally:
        os.chdir(old)
    return rc, out.getvalue(), err.getvalue()


def check_one_error_path(rc: int | str | None, out: str, err: str, argv: list[str]) -> None:
    """The property: an exit code in {0, 1, 2, 130}, one line for 1 and 2, no traceback."""
    where = f"argv={argv}\nrc={rc!r}\nstderr={err!r}"
    assert "Traceback" not in err and "Traceback" not in out, where
    assert rc in (0, 1, 2, 130), where
    # A "note: ..." line (an option that is not used, say) may come before; it is no error.
    lines = [line for line in err.strip().splitlines() if not line.startswith("note: ")]
    if rc == 2:
        assert len(lines) == 1 and lines[0].strip(), where
        assert lines[0].startswith("uavtrack") and ": error: " in lines[0], where
    if rc == 1:
        assert len(lines) == 1 and "training stopped" in lines[0], where


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(scenario=scenarios())
def test_every_command_line_ends_in_one_error_path(scenario: dict[str, Any],
                                                   finished: dict[str, Path]) -> None:
    with tempfile.TemporaryDirectory(prefix="uavtrack-fuzz-") as name:
        tmp = Path(name)
        try:
            argv = _prepare(scenario, tmp, finished)
            before = _trees(tmp)
            rc, out, err = _invoke(argv, tmp, scenario["fault"])
        finally:
            _writable(tmp)
        event(f"{scenario['command']}: exit {rc}")  # --hypothesis-show-statistics counts them
        check_one_error_path(rc, out, err, argv)
        check_nothing_lost(rc, err, argv, before, scenario["fault"])
        check_no_silent_conflict(rc, argv, tmp)


def _trees(tmp: Path) -> dict[str, bytes]:
    """Every file of the scenario's run directories (not the lock files)."""
    return {str(p): p.read_bytes() for sub in ("damaged", "copy") if (tmp / sub).is_dir()
            for p in (tmp / sub).rglob("*") if p.is_file() and p.name != ".lock"}


REFUSALS = ("--force refused", "not the same run", "disagree")


def check_nothing_lost(rc: int | str | None, err: str, argv: list[str],
                       before: dict[str, bytes], fault: str = "none") -> None:
    """A command refused for --force, a run's identity or a conflict changed no file; and a
    new run refused for bad input (no fault injected) did not clear its --out first."""
    new_run = argv[:1] in (["train"], ["curriculum"]) and "--resume" not in argv
    if rc == 2 and (any(r in err for r in REFUSALS) or (new_run and fault == "none")):
        after = {k: Path(k).read_bytes() for k in before if Path(k).is_file()}
        assert after == before, f"argv={argv}\nstderr={err!r}: files changed or removed"


def check_no_silent_conflict(rc: int | str | None, argv: list[str], tmp: Path) -> None:
    """A new run that trained has what its options said (the --config agreeing)."""
    if rc != 0 or argv[:1] != ["train"] or "--resume" in argv or "--out" not in argv:
        return
    out = Path(argv[argv.index("--out") + 1])
    path = (out if out.is_absolute() else tmp / out) / "config.json"
    if not path.is_file():
        return
    config = json.loads(path.read_text())
    team = config.get("team_train")  # a team run: one learner shared by the UAVs
    if "--algo" in argv:
        algo = argv[argv.index("--algo") + 1]
        learners = [config["learner"]] if team else config["learners"]
        assert all(c["algo"] == algo for c in learners), f"argv={argv}"
    if "--episodes" in argv:
        settings = team if team else config["train"]
        assert settings["episodes"] == int(argv[argv.index("--episodes") + 1]), argv


# -------------------------------------------------------- the cases, one by one
def _error(argv: list[str], tmp: Path, fault: str = "none") -> str:
    rc, out, err = _invoke(argv, tmp, fault)
    check_one_error_path(rc, out, err, argv)
    assert rc == 2, (rc, err)
    return err.strip()


def _tiny_config(tmp: Path, **tables: dict[str, Any]) -> str:
    data = {k: {**v, **tables.get(k, {})} for k, v in TINY.items()}
    path = tmp / "c.toml"
    path.write_text(_toml(data))
    return str(path)


@pytest.mark.parametrize("command", ["train", "demo"])
def test_out_that_is_a_file_or_under_a_file(command: str, tmp_path: Path) -> None:
    (tmp_path / "f").write_text("mine\n")
    extra = (["--episodes", "1", "--no-progress", "--config", _tiny_config(tmp_path)]
             if command == "train" else ["--episodes", "1"])
    assert "--out f is a file" in _error([command, "--out", "f", *extra], tmp_path)
    assert "lies under f, which is a file" in _error([command, "--out", "f/x", *extra], tmp_path)
    assert (tmp_path / "f").read_text() == "mine\n"


@pytest.mark.parametrize(("device", "message"), [
    ("banana", "is not a torch device"), ("meta", "trains on cpu or cuda"), ("cuda:7", "cuda")])
def test_bad_devices_leave_nothing_behind(device: str, message: str, tmp_path: Path) -> None:
    if device == "cuda:7" and torch.cuda.device_count() > 7:
        pytest.skip("this machine has 8 GPUs")
    err = _error(["train", "--episodes", "1", "--no-progress", "--config",
                  _tiny_config(tmp_path), "--out", "o", "--device", device], tmp_path)
    assert message in err.lower()
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("table", "setting"), [
    ({"learner": {"buffer_size": 10**12}}, "buffer_size = 1000000000000"),
    ({"learner": {"hidden": [100000, 100000]}}, "hidden = [100000, 100000]"),
    ({"learner": {"batch_size": 10**12}},
     "LearnerConfig.batch_size must be at most buffer_size = 100 (a batch is drawn from"),
    ({"learner": {"batch_size": 10**6, "buffer_size": 10**6, "hidden": [4096, 4096]}},
     "batch_size = 1000000"),
    ({"train": {"final_eval_episodes": 10**12}}, "final_eval_episodes = 1000000000000"),
    ({"world": {"max_steps": 10**12}}, "max_steps must be at most 1e+07"),
    ({"world": {"target_speed": 1e-7}}, "target_speed is too slow"),
])
def test_sizes_that_cannot_fit_are_refused_up_front(table: dict[str, Any], setting: str,
                                                    tmp_path: Path) -> None:
    err = _error(["train", "--task", "obstacles", "--episodes", "1", "--no-progress",
                  "--config", _tiny_config(tmp_path, **table), "--out", "o"], tmp_path)
    assert setting in err and str(tmp_path / "c.toml") in err
    assert not (tmp_path / "o").exists()


def test_evaluate_episodes_that_cannot_fit(finished: dict[str, Path], tmp_path: Path) -> None:
    err = _error(["evaluate", str(finished["run"]), "--episodes", "1000000000000"], tmp_path)
    assert "--episodes" in err and "1000000000000 episodes" in err and "GiB" in err
    err = _error(["demo", "--episodes", "1000000000000", "--out", "d"], tmp_path)
    assert "1000000000000 episodes" in err and not (tmp_path / "d").exists()


def test_a_memory_error_anywhere_is_one_line(tmp_path: Path) -> None:
    err = _error(["evaluate", "pursuit", "--episodes", "1"], tmp_path, fault="memory")
    assert err.startswith("uavtrack evaluate: error: out of memory (Unable to allocate")


@pytest.mark.parametrize("fault", ["enospc", "eacces"])
def test_full_disk_or_denied_write_is_one_line(fault: str, tmp_path: Path) -> None:
    err = _error(["train", "--episodes", "1", "--no-progress", "--config",
                  _tiny_config(tmp_path), "--out", "o"], tmp_path, fault=fault)
    assert ("No space left on device" if fault == "enospc" else "Permission denied") in err
    assert str(Path("o")) in err


@pytest.mark.parametrize(("damage", "command", "message"), [
    ("config_no_world", "resume", "lacks ['world']"),
    ("config_no_world", "plot", "config.json"),
    ("truncate_config", "resume", "config.json: not valid JSON"),
    ("truncate_config", "plot", "config.json: not valid JSON"),
    ("curriculum_no_source", "curriculum_resume", "no 'source' table"),
])
def test_damaged_run_files_are_named(damage: str, command: str, message: str,
                                     finished: dict[str, Path], tmp_path: Path) -> None:
    source = finished["curriculum"] if command == "curriculum_resume" else finished["run"]
    damaged = tmp_path / "d"
    shutil.copytree(source, damaged)
    _damage(damaged, damage)
    argv = {"resume": ["train", "--resume", str(damaged), "--no-progress"],
            "plot": ["plot", str(damaged)],
            "curriculum_resume": ["curriculum", "--resume", str(damaged), "--no-progress"]}
    assert message in _error(argv[command], tmp_path)


def test_demo_negative_seed_is_an_argument_error(tmp_path: Path) -> None:
    err = _error(["demo", "--seed", "-1", "--out", "d"], tmp_path)
    assert "--seed: expected a non-negative seed, got '-1'" in err


# ------------------------------------------------------------------------- message nits
def test_negative_train_seed_names_the_field(tmp_path: Path) -> None:
    err = _error(["train", "--episodes", "1", "--no-progress", "--out", "o", "--config",
                  _tiny_config(tmp_path, train={"seeds": [-1]})], tmp_path)
    assert "TrainSettings.seeds must be non-negative integers, got [-1]" in err
    assert str(tmp_path / "c.toml") in err


def test_world_that_is_no_table_says_so(tmp_path: Path) -> None:
    (tmp_path / "w.toml").write_text('world = "oops"\n')
    for argv in (["train", "--episodes", "1", "--no-progress", "--out", "o", "--config",
                  "w.toml"], ["evaluate", "pursuit", "--episodes", "1", "--config", "w.toml"]):
        err = _error(argv, tmp_path)
        assert "[world] must be a table" in err and "unknown keys" not in err
    from uavtrack.config import load_world_config
    from uavtrack.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\[world\] must be a table"):
        load_world_config(tmp_path / "w.toml")


def test_evaluate_first_seed_zero_is_accepted(finished: dict[str, Path], tmp_path: Path
                                              ) -> None:
    rc, out, err = _invoke(["evaluate", str(finished["run"]), "--episodes", "1",
                            "--first-seed", "0", "--json"], tmp_path, "none")
    assert rc == 0, err
    assert json.loads(out)["test_seeds"] == {"first": 0, "count": 1}
    assert "non-negative" in _error(["evaluate", str(finished["run"]), "--first-seed", "-1"],
                                    tmp_path)


def test_nan_stop_says_which_checkpoint_is_kept(tmp_path: Path) -> None:
    """Without a checkpoint yet, the message says none exists; with one, it names it."""
    import numpy as np

    from uavtrack.agents.actor_critic import Losses
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import world_config
    from uavtrack.errors import TrainingError
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.spec import RunSpec
    from uavtrack.train.trainer import Trainer

    world = world_config("cv", max_steps=15)
    learner = LearnerConfig(batch_size=8, buffer_size=100, learning_starts=5, hidden=(8, 8))
    trainer = Trainer(tmp_path / "run", RunSpec.of(
        world, learner, TrainSettings(episodes=1, eval_interval=40, eval_episodes=1,
                                      final_eval_episodes=1, checkpoint_interval=10,
                                      progress=False)))
    trainer.start()
    nan = Losses(critic_loss=np.array([np.nan]), actor_loss=np.array([np.nan]))
    with pytest.raises(TrainingError, match="no checkpoint exists yet"):
        trainer.loop._guard(nan, np.array([True]))
    kept = trainer.save_checkpoint()
    with pytest.raises(TrainingError, match="the last good checkpoint .*ckpt-.* is kept"):
        trainer.loop._guard(nan, np.array([True]))
    assert kept.name.startswith("ckpt-")


@pytest.mark.parametrize(("argv", "message"), [
    (["--threads", "1000000000000"], "--threads: must be at most 4096"),
    (["--seeds", "0-1000000000000"], "at most 100000 seeds"),
])
def test_huge_thread_and_seed_counts_are_refused(argv: list[str], message: str,
                                                 tmp_path: Path) -> None:
    err = _error(["train", "--episodes", "1", "--no-progress", "--out", "o", "--config",
                  _tiny_config(tmp_path), *argv], tmp_path)
    assert message in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize(("world", "message"), [
    ({"target_omega_max": 1e308}, "WorldConfig.target_omega_max must be at most 6.28319"),
    ({"obstacle_lateral": 1e308}, "WorldConfig.obstacle_lateral must be at most 1e+06"),
    ({"segment_max": 1e308}, "WorldConfig.segment_max must be at most 1e+09"),
    ({"dt": 1e-308}, "WorldConfig.dt must be at least 1e-06 s"),
    ({"num_obstacles": 2**62}, "WorldConfig.num_obstacles must be at most 10000"),
    ({"max_steps": 2**62}, "WorldConfig.max_steps must be at most 1e+07"),
    ({"actuator_delay": 1e308}, "WorldConfig.actuator_delay must be at most 1e+09"),
    ({"bearing_noise": 1e308}, "WorldConfig.bearing_noise must be at most 3.14159"),
    ({"xi1": 1e308}, "WorldConfig.xi1 must be at most 1e+06"),
    ({"wind_speed": 1e308}, "WorldConfig.wind_speed must be at most 1000"),
    ({"wind_speed": 10.0}, "WorldConfig.wind_speed must be below v_min=10.0"),
    ({"position_scale": 5e-324}, "WorldConfig.position_scale must be at least 0.001"),
    ({"reward_weights": [1.0, 1.0, 1.0, 1e308]}, "WorldConfig.reward_weights must be at most"),
    ({"randomize": {"wind_speed": {"low": 0.0, "high": 1e308}}},
     "WorldConfig.randomize.wind_speed: the value 1e+308 is invalid: WorldConfig.wind_speed "
     "must be at most 1000"),
    ({"randomize": {"actuator_delay": [0.0, 1e308]}},
     "WorldConfig.randomize.actuator_delay: the value 1e+308 is invalid"),
])
def test_world_values_that_would_overflow_are_named(world: dict[str, Any], message: str,
                                                    tmp_path: Path) -> None:
    (tmp_path / "w.toml").write_text(_toml({"world": world}))
    err = _error(["evaluate", "pursuit", "--episodes", "1", "--config", "w.toml"], tmp_path)
    assert message in err and "w.toml" in err


def test_ctrl_c_is_130_with_one_line(tmp_path: Path) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    with mock.patch("uavtrack.evaluation.TrackingWorld", interrupted):
        rc, out, err = _invoke(["evaluate", "pursuit", "--episodes", "1"], tmp_path, "none")
    assert rc == 130 and len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert "Traceback" not in err


def test_curriculum_sizes_are_checked_before_the_first_stage(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text(CURRICULUM.replace(
        'init_from = "a"\n', 'init_from = "a"\nlearner = {buffer_size = 1000000000000}\n'))
    err = _error(["curriculum", "--config", "c.toml", "--out", "cur", "--no-progress"],
                 tmp_path)
    assert "stage b: buffer_size = 1000000000000" in err
    assert not (tmp_path / "cur" / "a").exists()
