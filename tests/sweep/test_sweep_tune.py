"""uavtrack sweep under a Tune scheduler or searcher: the keys' checks, a tiny ASHA sweep that
stops trials early (and --resume over a damaged Tune state), a seeded Optuna search with an
invalid sample, the CPU request a cluster cannot meet, and --address probes of servers that
are not Ray."""

from __future__ import annotations

import csv
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import TINY_RUN_TOML

from uavtrack.cli import main
from uavtrack.errors import UsageError

if os.environ.get("CI"):  # CI installs the sweep extra: these tests must run there
    import ray  # noqa: F401
else:
    pytest.importorskip("ray")
pytestmark = pytest.mark.usefixtures("cli_torch_state")

ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1",
       "RAY_USAGE_STATS_ENABLED": "0"}
BASE = ('[base]\ntask = "cv"\nconfig = "tiny.toml"\n[base.train]\nepisodes = 10\n'
        'keep_best = true\nvalidation_episodes = 3\n')


def _write(root: Path, body: str, name: str = "sweep.toml") -> Path:
    (root / "tiny.toml").write_text(TINY_RUN_TOML)
    path = root / name
    path.write_text(body)
    return path


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uavtrack.cli", *args], env=ENV,
                          capture_output=True, text=True, timeout=400)


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with path.open() as f:
        return {r["config"]: r for r in csv.DictReader(f)}


# ------------------------------------------------------------------------- the keys
@pytest.mark.parametrize(("sweep", "base", "message"), [
    ('scheduler = "hyperband"', BASE, "[sweep] scheduler must be one of ['asha', 'pbt'], got "
     "'hyperband'"),
    ('search = "bayes"', BASE, "[sweep] search must be one of ['grid', 'optuna', 'hyperopt'], "
     "got 'bayes'"),
    ('scheduler = "asha"\nobjective = "tracking_ratio"', BASE,
     "[sweep] objective must be one of"),
    ('scheduler = "asha"\nmode = "up"', BASE, "[sweep] mode must be 'max' or 'min', got 'up'"),
    ('scheduler = "asha"\ngrace_period = 0', BASE, "[sweep] grace_period must be a positive"),
    ('scheduler = "asha"\nreduction_factor = 1', BASE, "[sweep] reduction_factor must be a "
     "number > 1, got 1"),
    ('grace_period = 2', BASE, "[sweep] grace_period needs scheduler = 'asha' | 'pbt'"),
    ('scheduler = "asha"', BASE.replace("keep_best = true\n", ""),
     "set [base.train] keep_best = true"),
    ('scheduler = "asha"\npack = "shapes"', BASE, "needs pack = 'seeds'"),
    ('search = "optuna"\nsamples = 0', BASE, "[sweep] samples (the searcher's trials) must be"),
    ('scheduler = "pbt"', BASE, "scheduler = 'pbt' mutates learner fields of numbers only"),
])
def test_scheduler_and_search_keys_are_checked_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], sweep: str, base: str,
        message: str) -> None:
    space = ('[space]\n"world.max_steps" = [20, 30]\n' if "pbt" in sweep
             else '[space]\n"learner.critic_lr" = [1e-3, 2e-3]\n')
    path = _write(tmp_path, f"[sweep]\n{sweep}\n{base}{space}")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"uavtrack sweep: error: {path}: ") and err.count("\n") == 1, err
    assert message in err
    assert not out.exists()


def test_a_curriculum_base_refuses_a_scheduler(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, '[sweep]\nscheduler = "asha"\n[base]\ncurriculum = "quick"\n'
                  '[space]\n"stage.final.episodes" = [3, 4]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "scheduler = 'asha' needs a run base" in capsys.readouterr().err


def test_a_sweep_without_the_keys_plans_as_before(tmp_path: Path) -> None:
    from uavtrack.sweep import load_sweep
    from uavtrack.sweep.results import result_columns

    plan = load_sweep(_write(tmp_path, "[sweep]\nseeds = [0]\n" + BASE
                             + '[space]\n"learner.critic_lr" = [1e-3, 2e-3]\n'))
    assert plan.adaptive is None
    assert "env_steps" not in result_columns(plan, [])  # results.csv keeps its columns


# ---------------------------------------------------------------- CPUs a trial asks for
def test_a_trial_asking_more_cpus_than_the_local_ray_has_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "[sweep]\ncpus_per_trial = 3\n" + BASE
                  + '[space]\n"learner.critic_lr" = [1e-3]\n')
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert main(["sweep", str(path), "--out", str(out), "--cpus", "2"]) == 2
    assert time.monotonic() - t0 < 10  # before Ray starts, not Tune's endless wait
    err = capsys.readouterr().err
    assert err == ("uavtrack sweep: error: [sweep] cpus_per_trial = 3 but the local Ray has 2 "
                   "CPUs, so no trial could start; lower cpus_per_trial or raise --cpus\n")
    assert not out.exists()


def test_a_trial_asking_more_cpus_than_any_cluster_node_has_is_refused() -> None:
    from uavtrack.sweep.driver import check_fits

    class Cluster:  # ray.nodes() of a cluster of a 4-CPU and a dead 16-CPU node
        @staticmethod
        def nodes() -> list[dict]:
            return [{"Alive": True, "Resources": {"CPU": 4.0}},
                    {"Alive": False, "Resources": {"CPU": 16.0}}]

    check_fits(Cluster, 4, "head:6379")
    with pytest.raises(UsageError, match=r"cpus_per_trial = 6 but the largest node of "
                                         r"head:6379 has 4 CPUs.*add a larger node"):
        check_fits(Cluster, 6, "head:6379")


# ------------------------------------------------------------------- --address probes
def _server(payload: bytes | None) -> tuple[socket.socket, int]:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def answer() -> None:  # accepts; then says nothing, or sends garbage, and holds on
        conn, _ = server.accept()
        with conn:
            if payload:
                conn.sendall(payload)
            time.sleep(8)

    threading.Thread(target=answer, daemon=True).start()
    return server, server.getsockname()[1]


@pytest.mark.parametrize("payload", [
    None,  # silent
    random.Random(0).randbytes(64),  # garbage (seeded: the same test ids in every process)
    b"\x00\x00\x07\x04\x00\x00\x00\x00\x01garbage",  # type 4 but not a SETTINGS frame
    b"HTTP/1.1 400 Bad Request\r\n\r\n",
], ids=["silent", "garbage", "not-settings", "http1"])
def test_the_address_probe_refuses_a_server_that_is_not_ray_within_seconds(
        payload: bytes | None) -> None:
    from uavtrack.sweep.driver import probe_address

    server, port = _server(payload)
    t0 = time.monotonic()
    try:
        with pytest.raises(UsageError) as info:
            probe_address(f"127.0.0.1:{port}", timeout=2.0)
    finally:
        server.close()
    assert time.monotonic() - t0 < 5
    message = str(info.value)
    assert "\n" not in message
    assert f"127.0.0.1:{port} accepts connections but is not a Ray head" in message


def test_the_address_probe_accepts_an_http2_server() -> None:
    from uavtrack.sweep.driver import probe_address

    # What Ray's GCS (gRPC) answers the preface with: SETTINGS, 4 settings of 6 bytes.
    server, port = _server(b"\x00\x00\x18\x04\x00\x00\x00\x00\x00" + bytes(24))
    try:
        probe_address(f"127.0.0.1:{port}", timeout=2.0)
    finally:
        server.close()


# ------------------------------------------------------------------ a tiny ASHA sweep
@pytest.fixture(scope="module")
def asha_sweep(tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """Four critic learning rates, one seed, compared on the validation return after each
    evaluation; ASHA (grace 1, factor 2) on a local Ray of one CPU (trials in sequence)."""
    root = tmp_path_factory.mktemp("asha")
    path = _write(root, '[sweep]\nseeds = [0]\nmetrics = ["return"]\nscheduler = "asha"\n'
                  'objective = "validation_return"\ngrace_period = 1\nreduction_factor = 2\n'
                  + BASE + '[space]\n"learner.critic_lr" = [1e-3, 2e-3, 3e-3, 1e-2]\n')
    out = root / "out"
    return out, _cli("sweep", str(path), "--out", str(out), "--cpus", "1")


def test_asha_stops_trials_early_and_the_results_show_it(asha_sweep) -> None:
    out, proc = asha_sweep
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out / "results.csv")
    assert set(rows) == {"c000", "c001", "c002", "c003"}
    done = [r for r in rows.values() if r["status"] == "done"]
    stopped = [r for r in rows.values() if r["status"] == "early-stopped"]
    assert done and stopped and len(done) + len(stopped) == 4
    full = int(done[0]["env_steps"])
    assert full == 200  # 10 episodes of 20 steps
    for r in stopped:  # stopped at an evaluation (every 25 env steps), with what it used
        steps = int(r["env_steps"])
        assert 0 < steps < full and steps % 25 == 0
        assert int(r["episodes"]) < int(done[0]["episodes"])
        assert r["return_mean"] == ""  # no final test evaluation of a stopped run
        assert not (out / "runs" / r["config"] / "final_eval.json").exists()
        record = json.loads((out / "trials" / f"{r['config']}.json").read_text())
        assert (record["status"], record["env_steps"]) == ("early-stopped", steps)
    for r in done:
        assert r["return_mean"] != "" and r["seeds"] == "1"
        assert (out / "runs" / r["config"] / "final_eval.json").is_file()
    md = (out / "results.md").read_text()
    assert f"| {stopped[0]['config']} | " in md and "| early-stopped |" in md
    assert f"{len(done)}/4 trials done, {len(stopped)} early-stopped by the scheduler" \
        in proc.stdout


def test_resume_over_a_damaged_tune_state_restarts_cleanly(asha_sweep) -> None:
    out, proc = asha_sweep
    assert proc.returncode == 0, proc.stderr
    (state,) = (out / "ray" / "tune").glob("experiment_state-*.json")
    text = state.read_text()
    state.write_text(text[: len(text) // 2])  # torn
    again = _cli("sweep", "--resume", str(out), "--cpus", "1")
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    lines = [line for line in again.stdout.splitlines() if "damaged" in line]
    assert len(lines) == 1 and state.name in lines[0]
    assert list((out / "ray").glob("tune.damaged-*"))  # kept aside, not deleted
    rows = _rows(out / "results.csv")
    assert {r["status"] for r in rows.values()} <= {"done", "early-stopped"}


# ---------------------------------------------------------------- a seeded Optuna search
OPTUNA = ('[sweep]\nseeds = [0]\nmetrics = ["return"]\nsearch = "optuna"\nsamples = 3\n'
          'seed = 0\nobjective = "validation_return"\n'
          + BASE.replace("episodes = 10", "episodes = 3")
          + '[space]\n"learner.tau" = {uniform = [-0.02, 0.02]}\n'
          '"learner.critic_lr" = [1e-3, 2e-3]\n')


def _suggestions(path: Path, count: int) -> list[dict]:
    """What the sweep's searcher suggests, outside Ray, as the sweep builds it."""
    from ray import tune

    from uavtrack.sweep import load_sweep
    from uavtrack.sweep.tune_search import adaptive_setup

    plan = load_sweep(path)
    _, space, kwargs = adaptive_setup(plan, tune, [], path.parent, 1)
    searcher = kwargs["search_alg"]
    searcher.set_search_properties(kwargs["metric"], kwargs["mode"], space)
    return [searcher.suggest(f"t{i}")["params"] for i in range(count)]


def test_a_seeded_optuna_search_repeats_and_a_bad_sample_is_a_failed_trial(
        tmp_path: Path) -> None:
    path = _write(tmp_path, OPTUNA)
    expected = _suggestions(path, 3)
    assert expected == _suggestions(path, 3)  # the seed decides the samples
    assert expected != _suggestions(_write(tmp_path, OPTUNA.replace("seed = 0", "seed = 1"),
                                           "other.toml"), 3)
    bad = [i for i, p in enumerate(expected) if p["learner.tau"] <= 0]
    assert 0 < len(bad) < 3  # seed 0: some samples valid, some not (tau must be > 0)
    out = tmp_path / "out"
    proc = _cli("sweep", str(path), "--out", str(out), "--cpus", "1")
    assert proc.returncode == 1, proc.stderr  # a failed trial, not a crash
    assert "Traceback" not in proc.stderr
    rows = _rows(out / "results.csv")
    assert list(rows) == ["c000", "c001", "c002"]
    for i, params in enumerate(expected):
        row = rows[f"c{i:03d}"]
        assert float(row["learner.tau"]) == pytest.approx(params["learner.tau"], rel=1e-5)
        assert float(row["learner.critic_lr"]) == params["learner.critic_lr"]
        if i in bad:
            assert row["status"] == "failed"
            assert row["error"].startswith(f"{path}: configuration c{i:03d} (learner.tau=")
            assert "LearnerConfig.tau must be in (0, 1]" in row["error"]
            assert "\n" not in row["error"]
        else:
            assert row["status"] == "done" and row["return_mean"] != ""
            assert int(row["env_steps"]) == 60
    assert f"trial c{bad[0]:03d} failed: " in proc.stdout


def test_the_shipped_tuning_sweep_runs_asha_on_the_final_task() -> None:
    from uavtrack.sweep import load_sweep
    from uavtrack.sweep.command import sweep_file

    plan = load_sweep(sweep_file("tune-final"))
    assert plan.adaptive is not None and plan.adaptive.scheduler == "asha"
    assert plan.adaptive.objective == "validation_score" and plan.adaptive.mode == "max"
    assert len(plan.configurations) == 18 and plan.seeds == (0, 1, 2)
    payload = plan.groups[0].payload
    assert payload["task"] == "obstacles" and payload["train"]["keep_best"] is True
    # 300 episodes of at most 400 steps, an evaluation every 10,000: 12 and the last
    assert plan.adaptive.max_evaluations == 13


def test_a_reporting_run_pauses_at_evaluations_and_pbt_adopts_another_run(
        tmp_path: Path) -> None:
    """Without Ray: a trial's reports come one per evaluation; closed between two it is
    early-stopped; PBT's exploit continues a donor's checkpoint with the trial's own values."""
    from uavtrack.sweep import load_sweep
    from uavtrack.sweep.spec import sampled_group
    from uavtrack.sweep.trial import ReportingRun, adopt_run, read_record

    path = _write(tmp_path, '[sweep]\nseeds = [0, 1]\nscheduler = "pbt"\n' + BASE
                  + '[space]\n"learner.critic_lr" = [1e-3, 2e-3]\n')
    plan = load_sweep(path)
    out = tmp_path / "out"
    donor = ReportingRun(sampled_group(plan, "c000", {"learner.critic_lr": 1e-3}).to_dict(),
                         out, params={"learner.critic_lr": 1e-3})
    reports = donor.reports()
    first, second = next(reports), next(reports)
    assert (first["env_steps"], second["env_steps"]) == (25, 50)  # eval_interval 25
    assert first["episodes"] == 2 and set(first) >= {"validation_tracking_ratio",
                                                     "validation_score"}
    checkpoint = donor.save_checkpoint()
    assert checkpoint == "ckpt-000000050.json"
    reports.close()  # what a scheduler's stop does
    record = read_record(out, "c000")
    assert record is not None
    assert (record["status"], record["env_steps"]) == ("early-stopped", 50)

    group = sampled_group(plan, "c001", {"learner.critic_lr": 2e-3}).to_dict()
    adopt_run(out / "runs" / "c000", checkpoint, group, out)
    taker = ReportingRun(group, out, params={"learner.critic_lr": 2e-3})
    steps = [r["env_steps"] for r in taker.reports() if not r.get("done")]
    assert steps[0] == 75  # continued after the donor's step 50, not from 0
    config = json.loads((out / "runs" / "c001" / "config.json").read_text())
    assert config["learners"][0]["critic_lr"] == 2e-3
    final = json.loads((out / "runs" / "c001" / "final_eval.json").read_text())
    assert len(final["agents"]) == 2
    assert read_record(out, "c001")["status"] == "done"
