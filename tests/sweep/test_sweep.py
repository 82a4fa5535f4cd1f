"""uavtrack sweep on Ray Tune: bad sweep files, a local sweep end to end (a failing trial
among them), SIGKILL of the driver and --resume, and a real two-node cluster (two `ray start`
processes on this machine) that loses its worker node mid-sweep."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from conftest import TINY_RUN_TOML

from uavtrack.cli import main

if os.environ.get("CI"):  # CI installs the sweep extra: these tests must run there
    import ray  # noqa: F401
else:
    pytest.importorskip("ray")
pytestmark = pytest.mark.usefixtures("cli_torch_state")

RAY = str(Path(sys.executable).with_name("ray"))
# Ray's own processes: quiet, no usage reports, and as few threads as a tiny trial needs.
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1",
       "RAY_USAGE_STATS_ENABLED": "0"}


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "uavtrack.cli", *args], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _write(root: Path, body: str, name: str = "sweep.toml") -> Path:
    (root / "tiny.toml").write_text(TINY_RUN_TOML)
    path = root / name
    path.write_text(body)
    return path


def _record(out: Path, name: str) -> dict:
    return json.loads((out / "trials" / f"{name}.json").read_text())


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------ bad sweep files
BASE = '[base]\ntask = "cv"\nconfig = "tiny.toml"\n'


@pytest.mark.parametrize(("body", "message"), [
    (BASE + '[space]\n"learner.actor_lrr" = [1e-4]\n', "unknown field of [learner]"),
    (BASE + '[space]\n"wrld.num_obstacles" = [1]\n', "'wrld.num_obstacles': unknown field"),
    (BASE + '[space]\n"learner.actor_lr" = []\n', "grid needs a non-empty list"),
    (BASE + '[space]\n"learner.tau" = {uniform = [0.1]}\n', "needs [low, high]"),
    (BASE + '[space]\n"learner.tau" = {normal = [0, 1]}\n', "unknown kind 'normal'"),
    (BASE + '[space]\n"learner.tau" = "0.1"\n', "must be a list of values"),
    (BASE + '[space]\n"learner.tau" = {uniform = [0.001, 0.01]}\n', "samples is needed"),
    (BASE + '[space]\n"learner.actor_lr" = [1e-4, -1.0]\n',
     "configuration c001 (learner.actor_lr=-1.0): [learner]: LearnerConfig.actor_lr"),
    (BASE + '[space]\n"world.num_obstacles" = [2, -3]\n', "configuration c001"),
    (BASE + '[space]\n"train.seeds" = [[1]]\n', "unknown field of [train]"),
    ('[sweep]\nseeds = "3-1"\n' + BASE, "[sweep] seeds"),
    ('[sweep]\nmetrics = ["speed"]\n' + BASE, "[sweep] metrics"),
    ('[sweep]\nbogus = 1\n' + BASE, "unknown keys ['bogus']"),
    ('[base]\ncurriculum = "quick"\n[space]\n"stage.nope.episodes" = [3]\n', "no stage 'nope'"),
    ('[base]\ncurriculum = "quick"\n[space]\n"stage.final.episodes" = [3, 0]\n',
     "episodes must be a positive integer"),
    ('[space]\n"learner.tau" = [0.01]\n', "needs a [base] table"),
])
def test_a_bad_sweep_file_is_one_line_and_exit_2_before_ray_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, message: str) -> None:
    path = _write(tmp_path, body)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"uavtrack sweep: error: {path}: ") and err.count("\n") == 1, err
    assert message in err
    assert not out.exists()  # nothing written, no Ray started


def test_an_unreachable_address_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, BASE + '[space]\n"learner.tau" = [0.01]\n')
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--address", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert err == (f"uavtrack sweep: error: cannot reach a Ray cluster at 127.0.0.1:{port}: "
                   f"Connection refused; start one with `ray start --head --port {port}` "
                   "there, or leave out --address to run on this machine\n")
    assert not out.exists()
    assert main(["sweep", str(path), "--address", "nohostport"]) == 2
    assert "--address must be HOST:PORT" in capsys.readouterr().err


@pytest.mark.parametrize("banner", [b"", b"SSH-2.0-OpenSSH_9.6\r\n"])
def test_an_address_that_is_not_a_ray_head_is_one_line_within_seconds(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], banner: bytes) -> None:
    import threading
    import time

    path = _write(tmp_path, BASE + '[space]\n"learner.tau" = [0.01]\n')
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]

    def answer() -> None:  # a service that is not gRPC: silent, or an SSH banner
        conn, _ = server.accept()
        with conn:
            conn.sendall(banner)
            time.sleep(8)

    threading.Thread(target=answer, daemon=True).start()
    t0 = time.monotonic()
    try:
        assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--address",
                     f"127.0.0.1:{port}"]) == 2
    finally:
        server.close()
    assert time.monotonic() - t0 < 7
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"127.0.0.1:{port} accepts connections but is not a Ray head" in err
    assert not (tmp_path / "out").exists()


def test_without_ray_the_sweep_says_how_to_install_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, BASE + '[space]\n"learner.tau" = [0.01]\n')
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray: ImportError
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavtrack sweep: error: uavtrack sweep needs Ray Tune")
    assert "pip install 'uavtrack[sweep]'" in err and not out.exists()


def test_packing_by_network_shapes_batches_configurations_of_equal_shapes(
        tmp_path: Path) -> None:
    from uavtrack.sweep import load_sweep

    path = _write(tmp_path, '[sweep]\nseeds = [0, 1]\npack = "shapes"\nmax_agents = 6\n' + BASE
                  + '[space]\nalgo = ["ddpg", "mn-ddpg", "td3"]\n"learner.tau" = [0.01, 0.02]\n')
    plan = load_sweep(path)
    # TD3's twin critics change the shapes; DDPG and MN-DDPG share them (3 per process at most).
    assert [g.configs for g in plan.groups] == [("c000", "c001", "c002"), ("c003",),
                                                 ("c004", "c005")]
    first = plan.groups[0].payload
    assert first["train"]["seeds"] == [0, 1, 100_000, 100_001, 200_000, 200_001]
    assert first["train"]["labels"] == ["c000"] * 2 + ["c001"] * 2 + ["c002"] * 2
    assert [c["algo"] for c in first["learners"]] == ["ddpg"] * 4 + ["mn-ddpg"] * 2


def test_random_draws_are_seeded_and_repeat(tmp_path: Path) -> None:
    from uavtrack.sweep import load_sweep

    body = ('[sweep]\nsamples = 3\nseed = 7\n' + BASE
            + '[space]\n"learner.tau" = {loguniform = [0.001, 0.1]}\n'
            '"world.num_obstacles" = {randint = [1, 4]}\nalgo = ["ddpg", "td3"]\n')
    first = load_sweep(_write(tmp_path, body)).configurations
    again = load_sweep(_write(tmp_path, body)).configurations
    assert first == again and len(first) == 6
    assert [c.params["algo"] for c in first] == ["ddpg"] * 3 + ["td3"] * 3
    assert all(0.001 <= c.params["learner.tau"] <= 0.1 for c in first)
    assert len({c.params["learner.tau"] for c in first}) == 6
    assert {c.params["world.num_obstacles"] for c in first} <= {1, 2, 3, 4}


def test_nested_space_tables_are_dotted_paths(tmp_path: Path) -> None:
    from uavtrack.sweep import load_sweep

    run = load_sweep(_write(tmp_path, BASE + '[space.learner]\ntau = {grid = [0.01, 0.02]}\n'
                            '[space.world]\nnum_obstacles = [1]\n'))
    assert run.params == ("learner.tau", "world.num_obstacles")
    assert run.groups[1].payload["learners"][0]["tau"] == 0.02
    curriculum = load_sweep(_write(tmp_path, '[base]\ncurriculum = "quick"\n'
                                   '[space.stage.final]\nepisodes = [5]\n'
                                   '[space.stage.N1.world]\nnum_obstacles = [2]\n'))
    assert curriculum.params == ("stage.final.episodes", "stage.N1.world.num_obstacles")
    stages = curriculum.groups[0].payload["data"]["stage"]
    assert stages[2]["episodes"] == 5 and stages[0]["world"] == {"num_obstacles": 2}
    assert curriculum.pretrain_episodes == {"c000": {"final": 80}}  # quick: 40 + 40 first


def test_resume_keeps_its_sweep_file_and_directory(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from uavtrack.storage.files import read_toml
    from uavtrack.sweep import load_sweep
    from uavtrack.sweep.command import create

    path = _write(tmp_path, BASE + '[space]\n"learner.tau" = [0.01]\n')
    out = tmp_path / "out"
    create(out, load_sweep(path), read_toml(path))
    other = _write(tmp_path, BASE + '[space]\n"learner.tau" = [0.02]\n', "other.toml")
    assert main(["sweep", str(other), "--resume", str(out)]) == 2
    assert "differs from the sweep file" in capsys.readouterr().err
    assert main(["sweep", "--resume", str(out), "--out", str(tmp_path / "x")]) == 2
    assert "--out cannot be used with --resume" in capsys.readouterr().err
    assert main(["sweep", str(path), "--out", str(out)]) == 2  # a new sweep: not over it
    assert f"{out} already holds files" in capsys.readouterr().err
    assert main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "is not a sweep directory" in capsys.readouterr().err


# --------------------------------------------------------------------- a local sweep
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.Popen,
                                                                     str, str]:
    """Three configurations on a local Ray of 2 CPUs; the third's critic learning rate makes
    its losses non-finite (a TrainingError)."""
    root = tmp_path_factory.mktemp("sweep")
    path = _write(root, '[sweep]\nseeds = [0, 1]\nthreshold = -50.0\nmetrics = ["return", '
                  '"tracking_ratio"]\n' + BASE + '[base.train]\nepisodes = 6\n'
                  '[space]\n"learner.critic_lr" = [1e-3, 2e-3, 1e12]\n')
    out = root / "out"
    proc = _cli("sweep", str(path), "--out", str(out), "--cpus", "2")
    stdout, stderr = proc.communicate(timeout=300)
    return out, proc, stdout, stderr


def test_local_sweep_trains_every_trial_and_writes_the_results(local_sweep) -> None:
    out, proc, stdout, stderr = local_sweep
    assert proc.returncode == 1, stderr  # one trial failed
    # 2 CPUs: at most two trials run at once (a trial counts from its start; whether the
    # second starts before the first ends depends on the machine's speed).
    progress = [tuple(map(int, m)) for m in re.findall(
        r"sweep: (\d+)/3 trials done, (\d+) running, (\d+) pending", stdout)]
    assert progress[0] == (0, 1, 2) and all(sum(p) == 3 and p[1] <= 2 for p in progress)
    assert "sweep: 3/3 trials done, 0 running, 0 pending, 1 failed" in stdout
    rows = {r["config"]: r for r in _rows(out / "results.csv")}
    assert set(rows) == {"c000", "c001", "c002"}
    for name, lr in (("c000", "0.001"), ("c001", "0.002")):
        row = rows[name]
        assert (row["status"], row["seeds"], row["learner.critic_lr"]) == ("done", "2", lr)
        final = json.loads((out / "runs" / name / "final_eval.json").read_text())
        returns = [a["return"] for a in final["agents"]]
        assert float(row["return_mean"]) == pytest.approx(sum(returns) / 2, rel=1e-5)
        assert float(row["return_ci_low"]) <= float(row["return_mean"]) \
            <= float(row["return_ci_high"])
        assert row["threshold_reached"].endswith("/2")
    md = (out / "results.md").read_text()
    assert "| c000 | 0.001 | 2 |" in md
    assert (out / "fig_return.png").stat().st_size > 1000
    assert (out / "fig_tracking_ratio.png").stat().st_size > 1000


def test_a_failing_trial_is_reported_and_the_others_go_on(local_sweep) -> None:
    out, _, stdout, _ = local_sweep
    record = _record(out, "c002")
    assert record["status"] == "failed"
    assert record["error"].startswith("training stopped: non-finite")
    assert len(record["attempts"]) == 1  # a TrainingError is not retried: it would recur
    assert f"trial c002 failed: {record['error']}" in stdout
    assert "sweep sweep: 2/3 trials done, 1 failed" in stdout
    row = {r["config"]: r for r in _rows(out / "results.csv")}["c002"]
    assert (row["status"], row["error"]) == ("failed", record["error"])
    assert _record(out, "c000")["status"] == _record(out, "c001")["status"] == "done"


def test_a_trials_run_directory_is_an_ordinary_run(
        local_sweep, capsys: pytest.CaptureFixture[str]) -> None:
    out = local_sweep[0]
    run = out / "runs" / "c000"
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["agents"] == ["mn-ddpg", "mn-ddpg"]
    assert main(["plot", str(run)]) == 0
    assert (run / "learning_curve.png").is_file()
    config = json.loads((run / "config.json").read_text())
    assert config["learners"][0]["critic_lr"] == 1e-3 and config["train"]["seeds"] == [0, 1]


# ----------------------------------------------------------------- SIGKILL and --resume
def _wait(what: str, ready, proc: subprocess.Popen, limit: float = 240.0) -> None:
    deadline = time.monotonic() + limit
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before {what}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} in {limit:.0f} s")
        time.sleep(0.2)


def test_sigkilled_driver_resumes_without_redoing_finished_trials(tmp_path: Path) -> None:
    from uavtrack.sweep.ray_session import SESSION, pids_with_files_in

    path = _write(tmp_path, '[sweep]\nseeds = [0, 1]\nmetrics = ["return"]\n' + BASE
                  + '[space]\n"train.episodes" = [3, 200]\n')  # long enough to outlive the kill
    out = tmp_path / "out"
    short, long = out / "runs" / "c000", out / "runs" / "c001"
    proc = _cli("sweep", str(path), "--out", str(out), "--cpus", "2")
    _wait("finished short trial and checkpoint of the long one",
          lambda: (short / "final_eval.json").is_file()
          and any((long / "checkpoints").glob("ckpt-*.json")), proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert not (long / "final_eval.json").exists(), "the long trial finished before the kill"
    session = json.loads((out / "ray" / SESSION).read_text())
    short_metrics = (short / "metrics.csv").read_bytes()
    attempts = len(_record(out, "c001")["attempts"])

    resumed = _cli("sweep", "--resume", str(out))
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    assert "sweep: 2/2 trials done" in stdout
    assert (short / "metrics.csv").read_bytes() == short_metrics  # not trained again
    assert all(a.get("action") != "trained" for a in _record(out, "c000")["attempts"][1:])
    after = _record(out, "c001")["attempts"][attempts:]
    assert [a["action"] for a in after] == ["resumed"]
    assert after[0]["resumed_from"].startswith("ckpt-")
    episodes = [int(r["episode"]) for r in _rows(long / "metrics.csv")]
    assert sorted(episodes) == sorted(list(range(200)) * 2)  # every episode once per seed
    assert {r["status"] for r in _rows(out / "results.csv")} == {"done"}
    # What the killed driver's Ray left running was ended, and nothing of it is left.
    assert pids_with_files_in(session["temp_dir"]) == []
    assert not Path(session["temp_dir"]).exists()


# ------------------------------------------------------------------ a real two-node cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_node(temp_dir: str, label: str, port: int, head: bool) -> subprocess.Popen:
    """`ray start --block`: a node in the foreground; ending this process ends the node.
    Every port of its own is a free one: two nodes share this machine."""
    args = [RAY, "start", "--block", "--num-cpus=1", "--node-ip-address=127.0.0.1",
            f"--temp-dir={temp_dir}", f"--resources={json.dumps({label: 1})}",
            "--disable-usage-stats", f"--dashboard-agent-listen-port={_free_port()}",
            f"--dashboard-agent-grpc-port={_free_port()}",
            f"--runtime-env-agent-port={_free_port()}", f"--metrics-export-port={_free_port()}",
            f"--object-store-memory={100 * 2**20}"]
    args += (["--head", f"--port={port}", "--include-dashboard=false",
              f"--ray-client-server-port={_free_port()}"] if head
             else [f"--address=127.0.0.1:{port}"])
    return subprocess.Popen(args, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _stop(node: subprocess.Popen) -> None:
    """End one `ray start --block` and its node (SIGTERM: it stops its own processes)."""
    if node.poll() is None:
        node.send_signal(signal.SIGTERM)
        try:
            node.wait(timeout=60)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait(timeout=30)


def _wait_for_nodes(address: str, count: int, nodes: dict[str, subprocess.Popen]) -> None:
    """Until the cluster lists ``count`` live nodes (`ray status` asks its GCS)."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for name, node in nodes.items():
            if node.poll() is not None:
                pytest.fail(f"ray {name} node exited: {node.stderr.read()}")
        status = subprocess.run([RAY, "status", f"--address={address}"], env=ENV,
                                capture_output=True, text=True, timeout=60)
        if status.returncode == 0 and status.stdout.count("node_") >= count:
            return
        time.sleep(1.0)
    pytest.fail(f"the cluster at {address} did not reach {count} nodes")


@pytest.fixture(scope="module")
def cluster():
    """A head (resource label head_node) and a worker node (worker_node) of 1 CPU each, as
    two separate `ray start` processes with their own temp dirs; only they are stopped."""
    import shutil

    from uavtrack.sweep.ray_session import pids_with_files_in

    temp = tempfile.mkdtemp(prefix="ut-ray-", dir="/tmp")  # short: Unix socket paths
    dirs = {"head": f"{temp}/h", "worker": f"{temp}/w"}
    port = _free_port()
    address = f"127.0.0.1:{port}"
    nodes: dict[str, subprocess.Popen] = {}
    try:
        nodes["head"] = _ray_node(dirs["head"], "head_node", port, head=True)
        _wait_for_nodes(address, 1, nodes)
        nodes["worker"] = _ray_node(dirs["worker"], "worker_node", port, head=False)
        _wait_for_nodes(address, 2, nodes)
        yield address, nodes, dirs
    finally:
        for name in ("worker", "head"):
            if name in nodes:
                _stop(nodes[name])
        leftover = {name: pids_with_files_in(d) for name, d in dirs.items()}
        shutil.rmtree(temp, ignore_errors=True)
    assert leftover == {"head": [], "worker": []}, "processes outlived their node"


def test_a_sweep_on_a_two_node_cluster_runs_trials_on_both_nodes(cluster, tmp_path: Path
                                                                ) -> None:
    address = cluster[0]
    path = _write(tmp_path, '[sweep]\nseeds = [0]\nmetrics = ["return"]\n' + BASE
                  + '[base.train]\nepisodes = 10\n'
                  '[space]\n"learner.actor_lr" = [1e-4, 2e-4, 3e-4, 4e-4]\n')
    out = tmp_path / "out"
    proc = _cli("sweep", str(path), "--out", str(out), "--address", address)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert f"on {address}" in stdout and "sweep: 4/4 trials done" in stdout
    attempts = [_record(out, f"c00{i}")["attempts"] for i in range(4)]
    assert all(len(a) == 1 and a[0]["action"] == "trained" for a in attempts)
    labels = {tuple(a[0]["node_resources"]) for a in attempts}
    assert labels == {("head_node",), ("worker_node",)}  # both nodes trained trials
    assert len({a[0]["node_id"] for a in attempts}) == 2


def test_a_lost_worker_node_costs_only_its_running_trial_which_is_retried(
        cluster, tmp_path: Path) -> None:
    """Runs last: it ends the cluster's worker node, as a machine that dies would (SIGKILL of
    every process of that node: its raylet, its agents, the trial's worker)."""
    from uavtrack.sweep.ray_session import pids_with_files_in

    address, nodes, dirs = cluster
    path = _write(tmp_path, '[sweep]\nseeds = [0]\nmetrics = ["return"]\n' + BASE
                  + '[space]\n"train.episodes" = [60, 61]\n')
    out = tmp_path / "out"
    proc = _cli("sweep", str(path), "--out", str(out), "--address", address)

    def on_worker() -> str | None:  # the trial training on the worker node, once it has a
        for name in ("c000", "c001"):  # checkpoint to lose work after
            try:
                attempt = _record(out, name)["attempts"][-1]
            except (OSError, ValueError):
                continue
            if attempt["node_resources"] == ["worker_node"] and any(
                    (out / "runs" / name / "checkpoints").glob("ckpt-*.json")):
                return name
        return None

    _wait("a checkpoint of a trial on the worker node", lambda: on_worker() is not None, proc)
    lost = on_worker()
    for pid in pids_with_files_in(dirs["worker"]):
        os.kill(pid, signal.SIGKILL)
    _stop(nodes["worker"])  # `ray start --block` of that node, which sees its node gone
    stdout, stderr = proc.communicate(timeout=400)
    assert proc.returncode == 0, stderr
    assert f"sweep: trial {lost} failed" in stdout and "retried" in stdout
    record = _record(out, lost)
    assert [a["node_resources"] for a in record["attempts"]] == [["worker_node"],
                                                                 ["head_node"]]
    assert record["attempts"][1]["action"] == "resumed"  # from its checkpoint, not again
    other = _record(out, "c001" if lost == "c000" else "c000")
    assert len(other["attempts"]) == 1  # the trial on the head was not touched
    assert {r["status"] for r in _rows(out / "results.csv")} == {"done"}


# ------------------------------------------------------------------- reproduce --ray
def test_reproduce_ray_groups_train_exactly_the_experiments_runs(tmp_path: Path) -> None:
    """Each group of `reproduce --ray` builds the run the experiment would train itself, in
    the directory where the experiment looks for it."""
    from uavtrack.config import world_config
    from uavtrack.experiments.runs import trainings
    from uavtrack.sweep.reproduce import groups
    from uavtrack.sweep.spec import build_curriculum, build_run
    from uavtrack.sweep.trial import run_dir

    runs = trainings("all", tmp_path, 3, 0.1, ("mn-ddpg", "td3"), ("sac", "ppo"))
    made = groups("all", tmp_path, 3, 0.1, ("mn-ddpg", "td3"), ("sac", "ppo"))
    # Longest first (few CPUs: the last run started decides the wall time).
    assert [g["name"] for g in made] == ["curriculum-mn-ddpg", "curriculum-td3", "e4-scratch",
                                         "e4-scratch-sac", "e4-scratch-ppo", "e2-run"]
    for group in made:
        directory = run_dir(tmp_path / "sweep", group)
        expected = runs[directory]
        if group["payload"]["kind"] == "curriculum":
            assert build_curriculum(group["payload"]) == expected
        else:
            world, learners, built = build_run(group["payload"])
            assert (group["payload"]["task"], learners) == (expected.task, expected.learners)
            assert built == expected.settings
            assert world == world_config(expected.task)
