"""``uavtrack sweep``: validate, run (or resume) on Ray, write the results."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError
from uavtrack.sweep.plan_record import PLAN
from uavtrack.sweep.spec import SweepPlan, load_sweep, parse_sweep


def _resumed_plan(args: argparse.Namespace) -> tuple[SweepPlan, Path]:
    from uavtrack.errors import ConfigError
    from uavtrack.storage.files import read_json, read_toml

    out = Path(args.resume)
    saved = out / PLAN
    if not saved.is_file():
        raise UsageError(f"{out} is not a sweep directory (no {PLAN})")
    if args.out is not None:
        raise UsageError("--out cannot be used with --resume: a resumed sweep stays in its "
                         "directory")
    record = read_json(saved, ConfigError)
    if not isinstance(record, dict) or not isinstance(record.get("file"), dict):
        raise ConfigError(f"{saved}: not a sweep plan (no 'file' table)")
    if args.sweep is not None and read_toml(sweep_file(args.sweep)) != record["file"]:
        raise UsageError(f"{args.sweep} differs from the sweep file {out} started with; a "
                         "resumed sweep keeps its file (start a new sweep to change it)")
    # The saved source holds the base as resolved then (its --config file read in).
    plan = parse_sweep(record["source"], str(record.get("where", saved)))
    return plan, out


SHIPPED = ("quick", "tune-final", "e6-scratch", "e6-curriculum", "e6-fast-scratch",
           "e6-fast-curriculum")
"""Sweep files in presets/sweeps/, by name."""


def sweep_file(text: str) -> Path:
    """A sweep file, or the name of a shipped one."""
    from importlib import resources

    path = Path(text)
    if not path.is_file() and text in SHIPPED:
        return Path(str(resources.files("uavtrack") / "presets" / "sweeps" / f"{text}.toml"))
    if not path.is_file():
        raise UsageError(f"sweep file {text!r} does not exist (shipped: {', '.join(SHIPPED)})")
    return path


def _new_plan(args: argparse.Namespace) -> tuple[SweepPlan, Path]:
    if args.sweep is None:
        raise UsageError("give a sweep file (SWEEP.toml), or --resume DIR")
    args.sweep = sweep_file(args.sweep)
    plan = load_sweep(args.sweep)
    return plan, args.out or Path("runs") / f"sweep-{plan.name}"


def create(out: Path, plan: SweepPlan, data: dict[str, Any]) -> None:
    """Lock a new sweep directory and write its plan (``data``: the sweep file's content)."""
    from uavtrack.limits import check_output_dir
    from uavtrack.storage import run_directory as rundir
    from uavtrack.storage.files import atomic_write_json

    check_output_dir(out)
    rundir.acquire(out)  # one driver per sweep directory
    if rundir.visible_entries(out):
        raise UsageError(f"{out} already holds files; choose another --out, or continue that "
                         "sweep with --resume")
    atomic_write_json(out / PLAN, {"file": data, **plan.to_dict()})


def settle_done(plan: SweepPlan, out: Path, records: dict[str, dict[str, Any]],
                log: Any = print) -> None:
    """Check every trial recorded as done against its run directory before its results are
    read: a missing or unfinished run is trained again here (without Ray), another run's is
    recorded as failed, naming the first differing field; ``records`` is updated."""
    from uavtrack.errors import UavtrackError
    from uavtrack.sweep.trial import MissingRun, check_done, run_dir, run_group

    for group in plan.groups:
        record = records.get(group.name)
        if record is None or record.get("status") != "done":
            continue
        g = group.to_dict()
        directory = run_dir(Path(out), g)
        try:
            check_done(g["payload"], directory)
        except MissingRun as e:
            log(f"trial {group.name}: {e}; training it again")
            records[group.name] = run_group(g, out)
        except UavtrackError as e:
            record.update(status="failed", error=str(e).splitlines()[0])


def run_command(args: argparse.Namespace, log: Any = print) -> int:
    from uavtrack.storage import run_directory as rundir
    from uavtrack.sweep.driver import run_sweep
    from uavtrack.sweep.ray_session import import_ray, probe_address
    from uavtrack.sweep.results import write_results
    from uavtrack.sweep.tune_search import require_searcher

    if args.cpus is not None and args.address is not None:
        raise UsageError("--cpus sizes a local Ray; a cluster (--address) has its own")
    # Everything is checked before anything is written: the file, the cluster, Ray itself.
    plan, out = _resumed_plan(args) if args.resume is not None else _new_plan(args)
    if args.address is not None:
        probe_address(args.address)  # seconds, before Ray's own long wait
    import_ray()
    require_searcher(plan)
    if plan.cpus_per_trial > (args.cpus or os.cpu_count() or 1) and args.address is None:
        raise UsageError(f"[sweep] cpus_per_trial = {plan.cpus_per_trial:g} but the local Ray "
                         f"has {args.cpus or os.cpu_count() or 1} CPUs, so no trial could "
                         "start; lower cpus_per_trial or raise --cpus")
    if args.resume is not None:
        rundir.acquire(out)
    else:
        from uavtrack.storage.files import read_toml

        create(out, plan, read_toml(args.sweep))
    packed = "seeds" if all(len(g.configs) == 1 for g in plan.groups) else "network shapes"
    a = plan.adaptive
    what = (f"{len(plan.configurations)} configurations x {len(plan.seeds)} seeds in "
            f"{len(plan.groups) or len(plan.configurations)} trials (packed by {packed})"
            if a is None or a.search == "grid"
            else f"{a.samples} configurations sampled by {a.search} (seed {a.seed}) x "
            f"{len(plan.seeds)} seeds")
    if a is not None:
        what += (f", reporting {a.objective} ({a.mode}) every evaluation"
                 + (f" to {a.scheduler}" if a.scheduler else ""))
    log(f"sweep {plan.name}: {what}, {plan.cpus_per_trial:g} CPU "
        f"each, on {args.address or 'a local Ray'} -> {out}"
        + (" (resuming)" if args.resume is not None else ""))
    outcome = run_sweep(plan, out, address=args.address, cpus=args.cpus,
                        resume=args.resume is not None, log=log)
    settle_done(plan, out, outcome.records, log)
    for path in write_results(plan, out, outcome.records):
        log(f"wrote {path}")
    failed = outcome.failed()
    unfinished = [n for n, r in outcome.records.items() if r["status"] in ("running", "missing")]
    for name, error in failed.items():
        if name not in unfinished:
            log(f"trial {name} failed: {error}")
    trials = len(outcome.records)
    stopped = sum(r["status"] == "early-stopped" for r in outcome.records.values())
    done = trials - len(failed) - stopped
    log(f"sweep {plan.name}: {done}/{trials} trials done"
        + (f", {stopped} early-stopped by the scheduler" if stopped else "")
        + (f", {len(failed) - len(unfinished)} failed (see {out / 'trials'})"
           if len(failed) > len(unfinished) else "")
        + (f", {len(unfinished)} not finished (continue with uavtrack sweep --resume {out})"
           if unfinished else ""))
    return 130 if unfinished else 1 if failed else 0
