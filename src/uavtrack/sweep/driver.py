"""The sweep driver on Ray Tune: one Tune trial per packed group, resumable, fault tolerant.

Why Tune drives a grid of groups rather than sampling the space itself: every configuration is
expanded and validated before Ray starts (uavtrack.sweep.spec), and configurations are packed
into seed-batched groups, which Tune's searchers know nothing of. Tune then does what a
distributed engine is for: placing trials on the cluster's nodes by their declared resources,
retrying a trial lost to a crash or a lost node (``FailureConfig(max_failures)``), and
restoring an interrupted experiment (``Tuner.restore``). Trials keep their own checkpoints
in their run directories (train/checkpoint.py), so a retried or restored trial continues from
its last checkpoint instead of starting again.

Sweep directory::

    sweep.json           the plan: the sweep file's content, every configuration and group
    runs/NAME/           one ordinary run (or curriculum) directory per group
    trials/NAME.json     each trial's record: status, attempts (node, pid, resumed from), error
    ray/                 Tune's experiment state (what --resume restores)
    results.csv, results.md, fig_*.png   the results (uavtrack.sweep.results)
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError
from uavtrack.sweep.spec import SweepPlan
from uavtrack.sweep.trial import read_record, run_group

PROBE_TIMEOUT_S = 5.0
"""How long ``--address`` may take to accept a connection before the sweep gives up."""
LOCAL_OBJECT_STORE_BYTES = 100 * 2**20
"""A local Ray's object store: trials pass only small dicts, so the minimum-ish size."""
EXPERIMENT = "tune"
_STANDARD_RESOURCES = ("CPU", "GPU", "memory", "object_store_memory", "accelerator_type")

Log = Callable[[str], None]


@dataclass
class SweepOutcome:
    records: dict[str, dict[str, Any]]
    """Each group's trial record (status "done", "failed", "error" or "missing"; under a
    scheduler also "early-stopped", which is no failure)."""

    def failed(self) -> dict[str, str]:
        return {name: str(r.get("error") or r["status"]) for name, r in self.records.items()
                if r["status"] not in ("done", "early-stopped")}


def import_ray() -> Any:
    """Ray, or a one-line UsageError saying how to install it."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network calls of its own
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")  # results are ours
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    try:
        import ray
        import ray.tune  # noqa: F401
    except ImportError as e:
        raise UsageError(f"uavtrack sweep needs Ray Tune ({e}); install it with "
                         "pip install 'uavtrack[sweep]'") from None
    return ray


def require_searcher(plan: SweepPlan) -> None:
    """A one-line UsageError unless the package of the plan's searcher imports."""
    search = plan.adaptive.search if plan.adaptive is not None else "grid"
    if search == "grid":
        return
    import importlib

    try:
        importlib.import_module(search)
    except ImportError as e:
        raise UsageError(f"[sweep] search = {search!r} needs the {search} package ({e}); "
                         "install it with pip install 'uavtrack[tune]'") from None


def probe_address(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """A UsageError within ``timeout`` seconds unless ``HOST:PORT`` accepts a connection:
    ``ray.init`` itself would wait far longer for an unreachable cluster."""
    host, sep, port_text = address.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise UsageError(f"--address must be HOST:PORT of a Ray head (its GCS port, 6379 "
                         f"unless `ray start --head --port` chose another), got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout) as s:
            answer = _http2_answer(s)
    except OSError as e:
        why = "timed out" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise UsageError(f"cannot reach a Ray cluster at {address}: {why}; start one with "
                         f"`ray start --head --port {port_text}` there, or leave out "
                         "--address to run on this machine") from None
    if not _settings_frame(answer):
        raise UsageError(f"{address} accepts connections but is not a Ray head (its GCS speaks "
                         f"gRPC; this answered {answer[:16]!r}); give the port `ray start "
                         "--head --port` chose (6379 by default)")


_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
_HTTP2_SETTINGS = 0x04
"""Frame type of the SETTINGS frame an HTTP/2 (gRPC) server opens its side with."""


def _settings_frame(header: bytes) -> bool:
    """Whether 9 bytes are the header of an HTTP/2 server's opening SETTINGS frame: type 4,
    flags 0 (an ACK is not an opening), stream 0, a payload of 6-byte settings (a server
    that answers garbage rarely passes all four)."""
    if len(header) < 9:
        return False
    length = int.from_bytes(header[:3], "big")
    return (header[3] == _HTTP2_SETTINGS and header[4] == 0 and header[5:9] == b"\0" * 4
            and length % 6 == 0 and length <= 16384)


def _http2_answer(sock: socket.socket) -> bytes:
    """The first bytes a server sends after the HTTP/2 client preface ([] if it closes or stays
    silent until the socket's timeout: not a gRPC server, which Ray's GCS is)."""
    sock.sendall(_HTTP2_PREFACE)
    data = b""
    try:
        while len(data) < 9:  # a frame header: length (3), type (1), flags (1), stream (4)
            chunk = sock.recv(9 - len(data))
            if not chunk:
                break
            data += chunk
    except TimeoutError:
        pass
    return data


def _custom_resources(ray: Any, node_id: str) -> list[str]:
    """The node's resources other than Ray's own (labels such as {"node_b": 1})."""
    for node in ray.nodes():
        if node.get("NodeID") == node_id:
            return sorted(k for k in node.get("Resources", {})
                          if k not in _STANDARD_RESOURCES and not k.startswith("node:"))
    return []


def train_group(config: dict[str, Any]) -> dict[str, Any]:
    """What one Tune trial does: train its group (``config["group"]``), record the node."""
    import ray

    ctx = ray.get_runtime_context()
    node_id = ctx.get_node_id()
    node = {"node_id": node_id, "node_ip": ray.util.get_node_ip_address(),
            "node_resources": _custom_resources(ray, node_id)}
    record = run_group(config["group"], config["out"], node, threads=config["threads"])
    return {"status": record["status"], "error": record.get("error") or "", "node_id": node_id,
            "done": True}


def trainable_class() -> type:
    """Tune's class trainable around :func:`train_group`: a class, not a function trainable,
    because a class trainable's ``step`` runs in the actor's main thread, where training may
    install its Ctrl-C handler (a function trainable runs in a thread of its own)."""
    from ray import tune

    class SweepTrial(tune.Trainable):
        def setup(self, config: dict[str, Any]) -> None:
            self.group_config = config

        def step(self) -> dict[str, Any]:
            return train_group(self.group_config)

        # The run directory holds the trial's checkpoints (train/checkpoint.py): a restarted
        # trial continues from them, so Tune's own checkpoint of a trial is empty.
        def save_checkpoint(self, checkpoint_dir: str) -> dict[str, Any]:
            return {}

        def load_checkpoint(self, checkpoint: Any) -> None:
            pass

    return SweepTrial


def _node() -> dict[str, Any]:
    import ray

    node_id = ray.get_runtime_context().get_node_id()
    return {"node_id": node_id, "node_ip": ray.util.get_node_ip_address(),
            "node_resources": _custom_resources(ray, node_id)}


def reporting_trainable_class() -> type:
    """The trainable of a sweep under a scheduler or searcher: each ``step`` trains the group
    to its next evaluation and reports it (trial.ReportingRun), so the scheduler can stop it
    there; a searcher's trial first builds its sampled configuration (a value a trial refuses:
    a failed trial with the one-line reason). A class trainable for the reason above."""
    from ray import tune

    from uavtrack.sweep.trial import ReportingRun, failed_sample

    class ReportingTrial(tune.Trainable):
        def setup(self, config: dict[str, Any]) -> None:
            self.trial_config = config
            self.run: ReportingRun | None = None
            self.reports: Any = None
            self.checkpoints: str | None = None

        def step(self) -> dict[str, Any]:
            if self.reports is None:
                self.reports = self._reports()
            result = dict(next(self.reports))
            # The run's own checkpoint cadence: Tune records each new one as the trial's.
            latest = self._latest_checkpoint()
            if latest is not None and latest != self.checkpoints and not result.get("done"):
                self.checkpoints = latest
                result["should_checkpoint"] = True
            return result

        def _latest_checkpoint(self) -> str | None:
            return None if self.run is None else _newest_checkpoint(self.run.directory)

        def _group(self) -> dict[str, Any]:
            return trial_group(self.trial_config, self.trial_name)

        def _reports(self) -> Any:
            from uavtrack.errors import UavtrackError

            config, out = self.trial_config, Path(self.trial_config["out"])
            params = config.get("params")
            try:
                group = self._group()
            except UavtrackError as e:  # a searcher's sample: failed as a grid point would
                yield failed_sample(out, self.trial_name, params, str(e).splitlines()[0])
                return
            self.run = ReportingRun(group, out, _node(), config["threads"], params)
            yield from self.run.reports()

        def save_checkpoint(self, checkpoint_dir: str) -> None:
            # The run directory's checkpoint at this evaluation and its metric files, copied
            # into Tune's checkpoint: the run prunes its own (keep_checkpoints), and PBT may
            # hand this one to another trial later.
            if self.run is not None:
                export_checkpoint(self.run, Path(checkpoint_dir))

        def load_checkpoint(self, checkpoint: Any) -> None:
            _load_exported(self, checkpoint)

        def cleanup(self) -> None:
            if self.reports is not None:  # stopped between reports: recorded early-stopped
                self.reports.close()

    return ReportingTrial


EXPORT = "uavtrack-checkpoint.json"
"""In a Tune checkpoint of a sweep trial: the run directory and checkpoint it copies."""


def _newest_checkpoint(directory: Path) -> str | None:
    names = sorted((directory / "checkpoints").glob("ckpt-*.json"))
    return names[-1].name if names else None


def trial_group(config: dict[str, Any], name: str) -> dict[str, Any]:
    """A trial's group: the grid's, or built from its (sampled) values; a value a trial
    refuses raises the SweepError naming it."""
    from uavtrack.sweep.plan_record import saved_plan
    from uavtrack.sweep.spec import sampled_group

    if config.get("group") is not None:
        return dict(config["group"])
    return sampled_group(saved_plan(Path(config["out"])), name,
                         dict(config.get("params") or {})).to_dict()


def _load_exported(trial: Any, checkpoint: Any) -> None:
    """A sweep trial's Tune checkpoint restored: another trial's is PBT's exploit, and the
    trial continues that run with its own new values (adopted now, while Tune's copy is sure
    to exist); its own needs nothing: the trial resumes from its run's newest good one."""
    from uavtrack.io import read_json
    from uavtrack.sweep.trial import adopt_run, run_dir

    if not isinstance(checkpoint, str | os.PathLike):
        return
    where = Path(checkpoint) / EXPORT
    if not where.is_file():
        return
    export = read_json(where)
    group = trial._group()
    out = Path(trial.trial_config["out"])
    if Path(export["run_dir"]) != run_dir(out, group):
        adopt_run(Path(checkpoint), export["checkpoint"], group, out,
                  donor_name=export["run_dir"])


def export_checkpoint(run: Any, directory: Path) -> None:
    """The paused run's checkpoint (written now unless its cadence just did) and its metric
    files, laid out as in a run directory, into ``directory``; nothing when none is paused."""
    from uavtrack.io import atomic_write_json

    name = run.save_checkpoint()
    if name is None:
        return
    stem = name.removesuffix(".json")
    (directory / "checkpoints").mkdir(parents=True, exist_ok=True)
    for path in [*(run.directory / n for n in ("metrics.csv", "eval.csv", "validation.csv")),
                 *(run.directory / "checkpoints").glob(f"{stem}.*")]:
        if path.is_file():
            shutil.copyfile(path, directory / path.relative_to(run.directory))
    atomic_write_json(directory / EXPORT, {"run_dir": str(run.directory), "checkpoint": name})


def trial_name(trial: Any) -> str:
    """A trial's name and directory: its group's (Tune's default spells out the config)."""
    return str(trial.config["group"]["name"])


def sample_names(out: Path, experiment: str) -> Callable[[Any], str]:
    """A searcher's trial names: c000, c001, ... in the order Tune creates the trials (the
    same on every run of the same seeded search), after every name a trial of this sweep
    already has (a restored sweep's own trials keep theirs)."""
    taken = {p.stem for p in (out / "trials").glob("c*.json")}
    taken |= {p.name for p in (out / "ray" / experiment).glob("c*") if p.is_dir()}
    names: dict[str, str] = {}

    def name(trial: Any) -> str:
        if trial.trial_id not in names:  # Tune asks for the name and the directory alike
            n = 0
            while f"c{n:03d}" in taken:
                n += 1
            taken.add(f"c{n:03d}")
            names[trial.trial_id] = f"c{n:03d}"
        return names[trial.trial_id]

    return name


def _progress_callback(total: int, log: Log) -> Any:
    from ray.tune import Callback

    class Progress(Callback):
        """One line per change: trials done / running / pending (and failed)."""

        def __init__(self) -> None:
            self.last: tuple[int, ...] | None = None

        def _show(self, trials: list[Any], starting: Any = None) -> None:
            # Tune calls on_trial_start before it marks the trial RUNNING.
            status = ["RUNNING" if t is starting else t.status for t in trials]
            failed = sum(s == "ERROR" or (s == "TERMINATED" and (t.last_result or {}).get(
                "status") == "failed") for s, t in zip(status, trials, strict=True))
            done = status.count("TERMINATED") + status.count("ERROR")
            running = status.count("RUNNING")
            counts = (done, running, total - done - running, failed)
            if counts != self.last:
                self.last = counts
                log(f"sweep: {done}/{total} trials done, {running} running, "
                    f"{counts[2]} pending" + (f", {failed} failed" if failed else ""))

        def on_trial_start(self, iteration: int, trials: list[Any], trial: Any,
                           **info: Any) -> None:
            self._show(trials, starting=trial)

        def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any,
                              **info: Any) -> None:
            self._show(trials)

        def on_trial_error(self, iteration: int, trials: list[Any], trial: Any,
                           **info: Any) -> None:
            self._show(trials)

        def on_experiment_end(self, trials: list[Any], **info: Any) -> None:
            self._show(trials)

        def on_trial_recover(self, iteration: int, trials: list[Any], trial: Any,
                             **info: Any) -> None:
            log(f"sweep: trial {_shown_name(trial)} failed ({_error_line(trial)}); retried "
                f"({trial.num_failures} of at most {trial.max_failures} retries)")
            self._show(trials)

    return Progress()


def _shown_name(trial: Any) -> str:
    """The name a trial was given (a grid's group, or a searcher's c000, ...)."""
    return str(getattr(trial, "custom_trial_name", None) or trial)


def _error_line(trial: Any) -> str:
    """The last line of a trial's error (the exception), or what Tune says when it has none."""
    try:
        error = trial.get_error()
    except Exception:  # noqa: BLE001  # a report line must not stop the sweep
        error = None
    lines = str(error).strip().splitlines() if error is not None else []
    return lines[-1] if lines else "no error recorded"


def _init_ray(ray: Any, address: str | None, cpus: int | None, temp_dir: str | None) -> None:
    debug = bool(os.environ.get("UAVTRACK_DEBUG"))
    if not debug:  # each failure is one line of the progress log, not Tune's traceback
        logging.getLogger("ray.tune").setLevel(logging.CRITICAL)
    common = {"logging_level": logging.DEBUG if debug else logging.ERROR,
              "log_to_driver": debug, "include_dashboard": False}
    if address is not None:
        ray.init(address=address, **{k: v for k, v in common.items()
                                     if k != "include_dashboard"})
    else:
        ray.init(num_cpus=cpus or os.cpu_count() or 1,
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES, _temp_dir=temp_dir, **common)


SESSION = "local-ray.json"
"""In the sweep's ray/ folder while a local Ray runs: its temp dir and the driver's pid."""


def end_orphans(out: Path) -> list[int]:
    """End what a killed driver's local Ray left running: a driver killed with SIGKILL takes
    its Ray down with it, except two idle agent processes (DashboardAgent, RuntimeEnvAgent)
    that Ray 2.61 leaves behind. They are this sweep's by their open files in the session's
    temp dir, which no other process has open; they hold no work. Returns the pids ended
    (Linux /proc; none elsewhere)."""
    import json
    import signal

    path = out / "ray" / SESSION
    try:
        session = json.loads(path.read_text())
        temp_dir, driver = str(session["temp_dir"]), int(session["driver_pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if driver != os.getpid() and _alive(driver):
        raise UsageError(f"the sweep's driver (pid {driver}) is still running")
    ended = []
    for pid in _pids_with_files_in(temp_dir):
        with _suppress_os_error():
            os.kill(pid, signal.SIGKILL)  # SIGTERM makes them wait for a raylet that is gone
            ended.append(pid)
    shutil.rmtree(temp_dir, ignore_errors=True)
    path.unlink(missing_ok=True)
    return ended


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _suppress_os_error() -> Any:
    import contextlib

    return contextlib.suppress(OSError)


def _pids_with_files_in(directory: str) -> list[int]:
    prefix = directory.rstrip("/") + "/"
    pids = []
    proc = Path("/proc")
    for entry in proc.iterdir() if proc.is_dir() else []:
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        with _suppress_os_error():
            if any(os.readlink(fd).startswith(prefix) for fd in (entry / "fd").iterdir()):
                pids.append(int(entry.name))
    return pids


def run_sweep(plan: SweepPlan, out: str | Path, address: str | None = None,
              cpus: int | None = None, resume: bool = False, log: Log = print) -> SweepOutcome:
    """Run (``resume``: continue) ``plan`` in ``out`` on a local Ray with ``cpus`` CPUs, or
    on the cluster at ``address``. Finished groups are not trained again."""
    out = Path(out).resolve()
    errors = run_groups([g.to_dict() for g in plan.groups], out, address, cpus, resume,
                        plan.cpus_per_trial, plan.max_failures, log, plan=plan)
    if plan.adaptive is not None and plan.adaptive.sampled:
        return SweepOutcome(_sampled_records(out, errors))
    return SweepOutcome(_records(plan, out, errors))


def check_fits(ray: Any, cpus_per_trial: float, where: str) -> None:
    """A one-line UsageError when no node of the Ray cluster has ``cpus_per_trial`` CPUs:
    Tune would keep such a trial pending for ever."""
    most = max((float(n.get("Resources", {}).get("CPU", 0.0)) for n in ray.nodes()
                if n.get("Alive")), default=0.0)
    if cpus_per_trial > most:
        raise UsageError(f"[sweep] cpus_per_trial = {cpus_per_trial:g} but the largest node of "
                         f"{where} has {most:g} CPUs, so no trial could start; lower "
                         "cpus_per_trial" + (" or raise --cpus" if where == "the local Ray"
                                             else " or add a larger node"))


def _domain(tune: Any, d: Any) -> Any:
    """A [space] dimension as a searcher's domain (a grid's values: a choice among them)."""
    lo, hi = d.values[0], d.values[-1]
    if d.kind in ("grid", "choice"):
        return tune.choice(list(d.values))
    if d.kind == "randint":
        return tune.randint(lo, hi + 1)  # Tune's upper bound is exclusive; ours inclusive
    return (tune.loguniform if d.kind == "loguniform" else tune.uniform)(lo, hi)


def _adaptive_setup(plan: SweepPlan, tune: Any, groups: list[dict[str, Any]], out: Path,
                    threads: int) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The trainable, the param space and the TuneConfig arguments of a sweep under a
    scheduler or searcher."""
    a = plan.adaptive
    assert a is not None
    kwargs: dict[str, Any] = {"metric": a.objective, "mode": a.mode}
    space: dict[str, Any] = {"out": str(out), "threads": threads}
    if a.scheduler == "pbt":  # the grid's points as the first population, built as they start
        space["params"] = tune.grid_search([dict(c.params) for c in plan.configurations])
    elif a.search == "grid":
        space["group"] = tune.grid_search(groups)
    else:
        space["params"] = {d.path: _domain(tune, d) for d in plan.dimensions}
        kwargs["num_samples"] = a.samples
        if a.search == "optuna":
            import optuna
            from ray.tune.search.optuna import OptunaSearch

            optuna.logging.set_verbosity(optuna.logging.WARNING)  # a line per study otherwise

            kwargs["search_alg"] = OptunaSearch(seed=a.seed)
        else:
            from ray.tune.search.hyperopt import HyperOptSearch

            kwargs["search_alg"] = HyperOptSearch(random_state_seed=a.seed)
    if a.scheduler == "asha":
        from ray.tune.schedulers import ASHAScheduler

        kwargs["scheduler"] = ASHAScheduler(time_attr="training_iteration",
                                            max_t=a.max_evaluations,
                                            grace_period=a.grace_period,
                                            reduction_factor=a.reduction_factor)
    elif a.scheduler == "pbt":
        kwargs["scheduler"] = _pbt(plan, tune)
    return reporting_trainable_class(), space, kwargs


def run_groups(groups: list[dict[str, Any]], out: Path, address: str | None = None,
               cpus: int | None = None, resume: bool = False, cpus_per_trial: float = 1.0,
               max_failures: int = 2, log: Log = print,
               experiment: str = EXPERIMENT, plan: SweepPlan | None = None) -> dict[str, str]:
    """One Tune trial per group (a Group as a dict; ``run_dir`` in it places its run
    directory, else ``out/runs/NAME``), records under ``out/trials``, Tune's state under
    ``out/ray/EXPERIMENT``; the Ray errors of the trials that ended in one, by group. A
    ``plan`` with a scheduler or searcher (``plan.adaptive``) runs its trials reporting every
    evaluation (a searcher's: sampled, ``groups`` unused)."""
    if address is not None:
        probe_address(address)
    if address is None and cpus_per_trial > (cpus or os.cpu_count() or 1):
        raise UsageError(f"[sweep] cpus_per_trial = {cpus_per_trial:g} but the local Ray has "
                         f"{cpus or os.cpu_count() or 1} CPUs, so no trial could start; lower "
                         "cpus_per_trial or raise --cpus")
    for pid in end_orphans(out):
        log(f"sweep: ended pid {pid}, left running by the killed driver's local Ray")
    ray = import_ray()
    from ray import tune

    threads = max(1, int(cpus_per_trial))
    adaptive = plan is not None and plan.adaptive is not None
    if adaptive:
        assert plan is not None
        trainable, space, tune_kwargs = _adaptive_setup(plan, tune, groups, out, threads)
        searched = plan.adaptive is not None and plan.adaptive.sampled
        total = (plan.adaptive.samples if plan.adaptive and plan.adaptive.search != "grid"
                 else len(plan.configurations))
    else:
        trainable, tune_kwargs, searched, total = trainable_class(), {}, False, len(groups)
        space = {"group": tune.grid_search(groups), "out": str(out), "threads": threads}
    run = tune.with_resources(trainable, {"cpu": cpus_per_trial})
    storage = out / "ray"
    # A short temp dir: Ray's socket paths must fit the 107-byte limit of Unix sockets.
    temp_dir = None if address is not None else tempfile.mkdtemp(prefix="uavtrack-ray-",
                                                                 dir="/tmp")
    try:
        if temp_dir is not None:
            from uavtrack.io import atomic_write_json

            storage.mkdir(parents=True, exist_ok=True)
            atomic_write_json(storage / SESSION, {"temp_dir": temp_dir,
                                                  "driver_pid": os.getpid()})
        _init_ray(ray, address, cpus, temp_dir)
        check_fits(ray, cpus_per_trial, "the local Ray" if address is None else address)
        restore = resume and tune.Tuner.can_restore(str(storage / experiment))
        if resume:
            log("sweep: restoring Tune's experiment state" if restore else
                "sweep: Tune saved no state before the driver stopped; every trial starts "
                "again, finished runs are kept and interrupted ones resume from their "
                "checkpoints")
        tuner = None
        namer = sample_names(out, experiment) if searched else trial_name
        if restore:
            tuner = _restored(tune, storage / experiment, run, searched, log)
        if tuner is None:  # a fresh sweep, or one without (usable) Tune state: finished runs skip
            tuner = tune.Tuner(
                run,
                param_space=space,
                tune_config=tune.TuneConfig(trial_name_creator=namer,
                                            trial_dirname_creator=namer, **tune_kwargs),
                run_config=tune.RunConfig(
                    name=experiment, storage_path=str(storage), verbose=0,
                    failure_config=tune.FailureConfig(max_failures=max_failures),
                    # a sweep trial's Tune checkpoints copy its run's: the newest few suffice
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=4 if adaptive else None),
                    callbacks=[_progress_callback(total, log)]))
        grid = tuner.fit()
        errors = {}
        for i in range(len(grid)):
            result = grid[i]
            if result.error is not None and result.config:
                msg = str(result.error).strip().splitlines()
                name = (Path(result.path).name if searched
                        else result.config["group"]["name"])
                errors[name] = msg[-1] if msg else "trial error"
    finally:
        ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)
            (storage / SESSION).unlink(missing_ok=True)
    return errors


def _restored(tune: Any, path: Path, run: Any, searched: bool, log: Log) -> Any:
    """Tune's experiment restored from ``path``; None after moving a damaged state aside (the
    sweep then starts its unfinished trials again, as without state), or a one-line
    UsageError for a searcher's sweep, whose samples would not be drawn again."""
    why = state_damage(path)
    if why is None:
        try:
            return tune.Tuner.restore(str(path), run, resume_unfinished=True,
                                      resume_errored=True)
        except Exception as e:  # noqa: BLE001  # Tune raises many kinds for a damaged state
            why = (str(e).strip().splitlines() or [type(e).__name__])[-1][:200]
    if searched:
        raise UsageError(f"Tune's saved state in {path} is damaged ({why}); a searcher's sweep "
                         "cannot continue without it: start a new sweep (the finished runs "
                         f"stay in {path.parent.parent / 'runs'})")
    aside = path.with_name(f"{path.name}.damaged-{int(time.time())}")
    path.rename(aside)
    log(f"sweep: Tune's saved state is damaged ({why}); moved to {aside.name}, every "
        "unfinished trial starts again (finished runs are kept, interrupted ones resume from "
        "their checkpoints)")
    return None


def state_damage(path: Path) -> str | None:
    """What is wrong with the Tune state files in ``path``, or None: every file Tune restores
    from is read here first, because Tune reads some of them only once the restored sweep
    runs, and a damaged one then ends it in a traceback (or trials without their config)."""
    import json
    import pickle

    for f in sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith(".")):
        try:
            if f.name.startswith("experiment_state-"):
                data = json.loads(f.read_text())
                if not isinstance(data, dict) or not isinstance(data.get("trial_data"), list) \
                        or not isinstance(data.get("runner_data"), dict):
                    return f"{f.name} is not Tune's experiment state"
            elif f.suffix == ".pkl" or "-state-" in f.name:
                with f.open("rb") as fh:
                    pickle.load(fh)  # noqa: S301  # Tune's own files, as Tune reads them
        except Exception as e:  # noqa: BLE001  # any failure to read is damage
            return f"{f.name}: {(str(e).strip().splitlines() or [type(e).__name__])[0][:160]}"
    return None


def _sampled_records(out: Path, errors: dict[str, str]) -> dict[str, dict[str, Any]]:
    """A searcher's trials, by name, from their records (Tune's error where one ended in it)."""
    records = {}
    for path in sorted((out / "trials").glob("*.json")):
        record = read_record(out, path.stem)
        if record is None:
            continue
        if path.stem in errors and record.get("status") != "done":
            record = {**record, "status": "error", "error": errors[path.stem]}
        records[path.stem] = record
    return records


def _records(plan: SweepPlan, out: Path, errors: dict[str, str]) -> dict[str, dict[str, Any]]:
    records = {}
    for g in plan.groups:
        record = read_record(out, g.name) or {"group": g.name, "attempts": [],
                                              "status": "missing"}
        if g.name in errors and record.get("status") != "done":
            record = {**record, "status": "error", "error": errors[g.name]}
        records[g.name] = record
    return records


def _pbt(plan: SweepPlan, tune: Any) -> Any:
    """Population based training over the [space]'s learner fields: every
    ``perturbation_interval`` evaluations a trial in the bottom quarter takes over a top
    trial's run (its checkpoint and history) and perturbs the values (x0.8 / x1.2, or a new
    draw)."""
    import warnings

    from ray.tune.schedulers import PopulationBasedTraining

    # Tune suggests reuse_actors + reset_config: a trial's trainer is rebuilt from its run
    # directory on every exploit anyway, so a reused actor would save only its start-up.
    warnings.filterwarnings("ignore", message="Consider boosting PBT performance")
    a = plan.adaptive
    assert a is not None
    return PopulationBasedTraining(
        time_attr="training_iteration", perturbation_interval=a.perturbation_interval,
        hyperparam_mutations={"params": {d.path: _domain(tune, d) for d in plan.dimensions}},
        quantile_fraction=0.25, resample_probability=0.25, log_config=False,
        require_attrs=True)
