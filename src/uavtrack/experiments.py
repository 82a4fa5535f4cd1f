"""The paper's experiments (docs/model.md §6) and the curriculum report.

| id | paper      | what                                                                  |
|----|------------|-----------------------------------------------------------------------|
| E1 | Fig. 6-8   | trajectory, distance and speed of the N1, N2 and final policies       |
| E2 | Fig. 9, 10 | DDPG vs MN-DDPG on sub-task 1: training return; 50 test episodes      |
| E3 | Fig. 11    | N1 on sub-task 2 without fine-tuning, against N2                      |
| E4 | Fig. 12    | final task: DDPG, MN-DDPG (optionally SAC, PPO) from scratch vs       |
|    |            | MN-DDPG/TD3 + transfer                                                |

Every experiment writes PNG figures and a markdown + CSV table into its folder. Runs are
resumable like the curriculum: a finished training run is not repeated, so ``reproduce all``
after ``reproduce e4`` only adds what is missing. E1, E3 and E4 share one curriculum run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from uavtrack import robustness
from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.agents.ppo import PPO_PARTS
from uavtrack.config import WorldConfig, world_config
from uavtrack.errors import DataError
from uavtrack.evaluation import METRICS, evaluate, test_seeds
from uavtrack.io import atomic_write_text, read_csv, read_json
from uavtrack.plots import plot_curves
from uavtrack.policy import load_policy
from uavtrack.report import (
    bad_csv_row,
    csv_columns,
    curves_by_label,
    episode_figure,
    format_table,
    metrics_table,
)
from uavtrack.stats import first_sustained_episode, summarize
from uavtrack.train.curriculum import (
    Curriculum,
    load_curriculum,
    preset_path,
    run_curriculum,
    stage_done,
    stage_settings,
)
from uavtrack.train.settings import TrainSettings
from uavtrack.train.trainer import train

# Evaluation return that counts as "solved" for E4's episodes-to-threshold column [R]: on the
# final task N2 scores about 140 before fine-tuning, the classical pursuit guidance about 280,
# and the fine-tuned policies level off near 290 (single evaluations dip when an episode ends
# in a collision), so 200 lies clearly between the start and the plateau.
E4_THRESHOLD = 200.0
E2_TEST_EPISODES = 50  # [P]
E2_EPISODES = 300  # training episodes of E2's runs and of E4's runs from scratch [R]
E4_EPISODES = 800
FINAL_TEST_EPISODES = 200


def scaled_curriculum(num_seeds: int, scale: float, algo: str = "mn-ddpg") -> Curriculum:
    """The shipped curriculum with ``num_seeds`` seeds and every stage's episodes scaled; for
    PPO the transfer stages carry its parts (its networks, log-std and observation statistics)."""
    base = load_curriculum(preset_path("curriculum"), list(range(num_seeds)))
    stages = tuple(dataclasses.replace(
        s, episodes=max(1, round(s.episodes * scale)), algo=algo,
        transfer=PPO_PARTS if algo == "ppo" and s.transfer else s.transfer) for s in base.stages)
    return dataclasses.replace(base, stages=stages)


def _agent_rows(run_dir: Path, key: str = "agents") -> list[dict[str, Any]]:
    """Per-agent test metrics from a run's final_eval.json ("last_weights": those of the
    last weights where the run kept its best snapshot; [] otherwise)."""
    path = run_dir / "final_eval.json"
    results = read_json(path)
    rows = results.get(key, []) if isinstance(results, dict) else None
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise DataError(f"{path}: {key!r} is not a list of per-agent results")
    return rows


def _per_label(rows: list[dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        d = out.setdefault(row["label"], {m: [] for m in METRICS})
        for m in METRICS:
            d[m].append(row[m])
    return {label: {m: np.array(v) for m, v in d.items()} for label, d in out.items()}


def _summary_table(groups: dict[str, dict[str, np.ndarray]], metrics: Sequence[str],
                   extra: dict[str, dict[str, str]] | None = None) -> tuple[str, str]:
    """Markdown and CSV tables: one row per group, mean [95% CI] per metric."""
    extra = extra or {}
    extra_cols = sorted({c for v in extra.values() for c in v})
    head = ["learner", "seeds"] + list(metrics) + extra_cols
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    csv = [",".join(["learner", "seeds"] + [f"{m}_{s}" for m in metrics
                                           for s in ("mean", "ci_low", "ci_high")] + extra_cols)]
    for label, per_agent in groups.items():
        cells, csv_cells = [label, str(len(per_agent["return"]))], [label,
                                                                    str(len(per_agent["return"]))]
        for m in metrics:
            s = summarize(per_agent[m])
            cells.append(f"{s['mean']:.3f} [{s['ci_low']:.3f}, {s['ci_high']:.3f}]")
            csv_cells += [f"{s['mean']:.6g}", f"{s['ci_low']:.6g}", f"{s['ci_high']:.6g}"]
        for c in extra_cols:
            cells.append(extra.get(label, {}).get(c, ""))
            csv_cells.append(extra.get(label, {}).get(c, ""))
        md.append("| " + " | ".join(cells) + " |")
        csv.append(",".join(csv_cells))
    return "\n".join(md), "\n".join(csv) + "\n"


# --------------------------------------------------------------------------- curriculum
def curriculum_report(curriculum: Curriculum, out: str | Path) -> Path:
    """report.md with a learning curve per stage, the final policy's flight and metrics."""
    out = Path(out)
    last = curriculum.stages[-1]
    def means(rows: list[dict[str, Any]]) -> dict[str, float]:
        return {m: float(np.mean([r[m] for r in rows])) for m in METRICS}

    final_means = means(_agent_rows(out / last.name))
    last_rows = _agent_rows(out / last.name, "last_weights")
    cfg = last.world_config()
    baseline = evaluate(PursuitGuidance(cfg), cfg, 1,
                        test_seeds(curriculum.eval_episodes)).agent_means()
    lines = ["# Curriculum report", "",
             f"Seeds: {list(curriculum.seeds)}. Stages: "
             + " -> ".join(f"{s.name} ({s.task}, {s.algo}, {s.episodes} episodes)"
                           for s in curriculum.stages), "",
             f"## Final policy on task `{last.task}`", "",
             f"Mean over {len(curriculum.seeds)} seeds x {curriculum.eval_episodes} test episodes"
             " (deterministic policy, test seeds disjoint from training), next to the classical "
             "pursuit guidance on the same episodes and the project's quality targets:", ""]
    if last_rows:
        kept = stage_settings(curriculum, last, progress=False)
        lines += [f"The final policy is each seed's best snapshot on {kept.validation_episodes} "
                  "validation episodes (seeds disjoint from the test seeds), checked at every "
                  "evaluation: the one that tracks best among those that collide in at most "
                  f"{kept.max_validation_collisions:.1%} of them. 'Last weights' are the "
                  "networks at the end of training.", ""]
    columns = ["final policy", *(["last weights"] if last_rows else []), "pursuit guidance",
               "target"]
    lines += ["| metric | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    targets = {"success": ">= 0.95", "tracking_ratio": ">= 0.85", "collided": "<= 0.02"}
    last_means = means(last_rows) if last_rows else {}
    for m in ("return", "success", "tracking_ratio", "collided", "lost", "mean_distance"):
        cells = [final_means[m], *([last_means[m]] if last_rows else []), float(baseline[m][0])]
        lines.append(f"| {m} | " + " | ".join(f"{c:.3f}" for c in cells)
                     + f" | {targets.get(m, '')} |")
    lines += ["", *_targets_note(curriculum),
              "Learning curves: the mean across seeds of each seed's moving average over 20 "
              "episodes; the band is mean ± 1.96 sd/√n, a normal-approximation 95% interval "
              "of that mean, which with few seeds is wide and only a rough guide.", ""]
    offset = 0
    for stage in curriculum.stages:
        stage_dir = out / stage.name
        curves = curves_by_label(stage_dir / "metrics.csv", "return")
        png = plot_curves(
            {f"{stage.name}: {k}": v for k, v in curves.items()}, out / f"curve_{stage.name}.png",
            title=f"stage {stage.name}: task '{stage.task}' (episodes {offset}..."
                  f"{offset + stage.episodes - 1} of the curriculum)")
        offset += stage.episodes
        policy = load_policy(stage_dir)
        cfg = stage.world_config()
        fig, _ = episode_figure(policy, cfg, policy.num_agents, out / f"episode_{stage.name}.png",
                                title=f"{stage.name} policy on '{stage.task}'")
        groups = _per_label(_agent_rows(stage_dir))
        table = "\n".join(format_table(metrics_table(g)) for g in groups.values())
        lines += [f"## Stage {stage.name}: task `{stage.task}`", "",
                  f"![learning curve]({png.name})", "", f"![episode]({fig.name})", "",
                  *(_animation_lines(policy, cfg, out / f"episode_{stage.name}.gif",
                                     stage.algo) if stage is last else []),
                  f"Final policy of the stage on {curriculum.eval_episodes} test episodes, "
                  "across seeds (mean, 95% bootstrap CI, IQM):", "", table, ""]
    return atomic_write_text(out / "report.md", "\n".join(lines))


def _animation_lines(policy: Any, cfg: WorldConfig, path: Path, label: str) -> list[str]:
    """Markdown of an animation (GIF) of agent 0 on the first test episode, written to
    ``path``; without imageio (the ``anim`` extra) a line saying how to get one instead."""
    from uavtrack.animate import animate_episode, check_output
    from uavtrack.errors import UsageError

    try:
        check_output(path)
    except UsageError as e:
        return [f"(No animation: {e}.)", ""]
    seed = test_seeds(1)[0]
    animate_episode(policy, cfg, seed, path, agent=0, every=4,
                    num_agents=policy.num_agents, label=label)
    return [f"![animation of agent 0 on test episode {seed}]({path.name})", "",
            f"Agent 0 on the first test episode (seed {seed}), a frame every 4 steps: the "
            "world as above, beside the UAV-target distance and D_e.", ""]


def _targets_note(curriculum: Curriculum) -> list[str]:
    """A paragraph for a curriculum shorter than the full one: not what the targets measure."""
    full = load_curriculum(preset_path("curriculum"))
    if sum(s.episodes for s in curriculum.stages) >= sum(s.episodes for s in full.stages):
        return []
    return [f"The targets are what the full curriculum (`presets/curriculum.toml`: "
            f"{len(full.seeds)} seeds, "
            + " + ".join(str(s.episodes) for s in full.stages) + " episodes) is meant to reach. "
            "This one trains " + " + ".join(str(s.episodes) for s in curriculum.stages)
            + f" episodes with {len(curriculum.seeds)} seed(s): a first look (as `--preset "
            "quick`), not the measurement the targets are for.", ""]


# --------------------------------------------------------------------------------- E1-E4
def _ensure_curriculum(out: Path, num_seeds: int, scale: float, progress: bool,
                       algo: str = "mn-ddpg") -> tuple[Curriculum, Path]:
    curriculum = scaled_curriculum(num_seeds, scale, algo)
    directory = out / f"curriculum-{algo}"
    run_curriculum(curriculum, directory, progress=progress)
    curriculum_report(curriculum, directory)
    return curriculum, directory


SCRATCH_EXTRA = {"experiment": "ddpg-vs-mn-ddpg"}


class ScratchRun(NamedTuple):
    """A training run from scratch of the experiments: its task, learners and settings, and
    what its config.json records besides."""

    task: str
    learners: list[LearnerConfig]
    settings: TrainSettings
    extra: dict[str, str]


def scratch_pair(task: str, episodes: int, num_seeds: int, final_eval: int,
                 keep_best: bool = False, progress: bool = False) -> ScratchRun:
    """DDPG and MN-DDPG from scratch side by side in one batch (shapes agree)."""
    seeds = list(range(num_seeds))
    configs = [LearnerConfig(algo="ddpg")] * num_seeds + [LearnerConfig(algo="mn-ddpg")] * num_seeds
    # Agent seeds must be distinct; DDPG agent i and MN-DDPG agent i use seeds i and 1000 + i.
    settings = TrainSettings(episodes=episodes, seeds=tuple(seeds + [1000 + s for s in seeds]),
                             labels=("ddpg",) * num_seeds + ("mn-ddpg",) * num_seeds,
                             final_eval_episodes=final_eval, keep_best=keep_best,
                             progress=progress)
    return ScratchRun(task, configs, settings, SCRATCH_EXTRA)


def scratch_single(algo: str, task: str, episodes: int, num_seeds: int, final_eval: int,
                   keep_best: bool, progress: bool = False) -> ScratchRun:
    """One more learner from scratch (E4's SAC and PPO rows), agents 0..num_seeds-1, in a
    run of its own: its networks or its loop differ from the DDPG pair's."""
    settings = TrainSettings(episodes=episodes, seeds=tuple(range(num_seeds)),
                             labels=(algo,) * num_seeds, final_eval_episodes=final_eval,
                             keep_best=keep_best, progress=progress)
    return ScratchRun(task, [LearnerConfig(algo=algo)] * num_seeds, settings,
                      {"experiment": f"e4-{algo}-from-scratch"})


def train_scratch(run_dir: Path, run: ScratchRun) -> Path:
    """Train ``run`` into ``run_dir`` unless it is finished (resumed from its checkpoint)."""
    if stage_done(run_dir):
        return run_dir
    resume = any((run_dir / "checkpoints").glob("ckpt-*.json"))
    train(run_dir, world_config(run.task), run.learners, run.settings, resume=resume,
          extra_config={"task": run.task, **run.extra})
    return run_dir


def e4_scratch_runs(num_seeds: int, scale: float, scratch_algos: Sequence[str],
                    progress: bool = False) -> dict[str, ScratchRun]:
    """E4's runs from scratch by directory name: the DDPG/MN-DDPG pair, then one run per
    learner of ``scratch_algos``; they choose their policies as the curriculum's final stage
    does, with the same episode budget."""
    episodes = max(1, round(E4_EPISODES * scale))
    base = scaled_curriculum(num_seeds, scale)
    keep_best = stage_settings(base, base.stages[-1], False).keep_best
    runs = {"scratch": scratch_pair("obstacles", episodes, num_seeds, FINAL_TEST_EPISODES,
                                    keep_best, progress)}
    for algo in scratch_algos:
        runs[f"scratch-{algo}"] = scratch_single(algo, "obstacles", episodes, num_seeds,
                                                 FINAL_TEST_EPISODES, keep_best, progress)
    return runs


def trainings(which: str, out: str | Path, num_seeds: int, scale: float,
              transfer_algos: Sequence[str] = ("mn-ddpg", "td3"),
              scratch_algos: Sequence[str] = ()) -> dict[Path, Curriculum | ScratchRun]:
    """Every training run of the experiments ``which`` ("e1" ... "e4", "all"), by directory:
    a Curriculum or a ScratchRun. They are independent of each other, so they may run side
    by side (``uavtrack reproduce --ray``: the sweep engine); the experiments then find them
    finished and only evaluate and draw."""
    out = Path(out)
    names = PAPER_EXPERIMENTS if which == "all" else [which]
    runs: dict[Path, Curriculum | ScratchRun] = {}
    if {"e1", "e3", "e4"} & set(names):
        runs[out / "curriculum-mn-ddpg"] = scaled_curriculum(num_seeds, scale)
    if "e2" in names:
        runs[out / "e2" / "run"] = scratch_pair(
            "cv", max(1, round(E2_EPISODES * scale)), num_seeds, E2_TEST_EPISODES)
    if "e4" in names:
        for name, run in e4_scratch_runs(num_seeds, scale, scratch_algos).items():
            runs[out / "e4" / name] = run
        for algo in transfer_algos:
            runs[out / f"curriculum-{algo}"] = scaled_curriculum(num_seeds, scale, algo)
    if "e5" in names:  # E5's rows for E4's extra learners (its curricula train in E5 itself)
        for name, run in e4_scratch_runs(num_seeds, scale, scratch_algos).items():
            if name != "scratch":
                runs[out / "e4" / name] = run
    return runs


def e1(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    curriculum, cdir = _ensure_curriculum(out.parent, num_seeds, scale, progress)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stage in curriculum.stages:
        policy = load_policy(cdir / stage.name)
        path, _ = episode_figure(policy, stage.world_config(), policy.num_agents,
                                 out / f"fig6-8_{stage.name}.png",
                                 title=f"E1: {stage.name} policy on '{stage.task}'")
        written.append(path)
    return written


def e2(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    run_dir = train_scratch(out / "run", scratch_pair(
        "cv", max(1, round(E2_EPISODES * scale)), num_seeds, E2_TEST_EPISODES,
        progress=progress))
    curves = curves_by_label(run_dir / "metrics.csv", "return")
    fig = plot_curves(curves, out / "fig9_training_return.png",
                      title=f"E2: sub-task 1 (CV target), {num_seeds} seeds each")
    groups = _per_label(_agent_rows(run_dir))
    converged = {label: {"converged training return (last 10%)": _tail_mean(c)}
                 for label, c in curves.items()}
    md, csv = _summary_table(groups, ("return", "success", "tracking_ratio", "lost"), converged)
    atomic_write_text(out / "table.csv", csv)
    table = atomic_write_text(out / "table.md", (
        f"# E2: DDPG vs MN-DDPG on sub-task 1\n\n{E2_TEST_EPISODES} deterministic test episodes "
        f"per seed; mean and 95% bootstrap CI across seeds.\n\n{md}\n"))
    return [fig, table]


def _tail_mean(curve: np.ndarray) -> str:
    n = max(1, curve.shape[1] // 10)
    per_seed = curve[:, -n:].mean(axis=1)
    s = summarize(per_seed)
    return f"{s['mean']:.1f} [{s['ci_low']:.1f}, {s['ci_high']:.1f}]"


def e3(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    curriculum, cdir = _ensure_curriculum(out.parent, num_seeds, scale, progress)
    out.mkdir(parents=True, exist_ok=True)
    n1, n2 = curriculum.stages[0], curriculum.stages[1]
    cfg = n2.world_config()
    seeds = test_seeds(FINAL_TEST_EPISODES)
    groups, results, written = {}, {}, []
    for stage, label in ((n1, "N1, no fine-tuning"), (n2, "N2 (fine-tuned)")):
        policy = load_policy(cdir / stage.name)
        results[stage.name] = evaluate(policy, cfg, policy.num_agents, seeds)
        groups[label] = results[stage.name].agent_means()
    # Draw the test episode on which N1 does worst: it shows what N1 misses.
    worst = int(np.argmin(results[n1.name].metrics["return"].mean(axis=0)))
    for stage, label in ((n1, "N1"), (n2, "N2")):
        policy = load_policy(cdir / stage.name)
        path, _ = episode_figure(policy, cfg, policy.num_agents, out / f"fig11_{label}.png",
                                 title=f"E3: {label} on sub-task 2", seed=seeds[worst])
        written.append(path)
    md, csv = _summary_table(groups, ("return", "success", "tracking_ratio", "lost"))
    atomic_write_text(out / "table.csv", csv)
    written.append(atomic_write_text(out / "table.md", (
        f"# E3: N1 on sub-task 2 without fine-tuning\n\n{FINAL_TEST_EPISODES} test episodes of "
        f"sub-task 2 (random CV/CT target) per seed.\n\n{md}\n")))
    return written


def e4(out: Path, num_seeds: int, scale: float, progress: bool,
       transfer_algos: Sequence[str] = ("mn-ddpg", "td3"),
       scratch_algos: Sequence[str] = ()) -> list[Path]:
    episodes = max(1, round(E4_EPISODES * scale))
    runs = e4_scratch_runs(num_seeds, scale, scratch_algos, progress)
    keep_best = runs["scratch"].settings.keep_best
    scratch_runs = {name: train_scratch(out / name, run) for name, run in runs.items()}
    scratch = scratch_runs.pop("scratch")
    transfer_runs = {}
    pretrain = {}
    for algo in transfer_algos:
        curriculum, cdir = _ensure_curriculum(out.parent, num_seeds, scale, progress, algo)
        final = curriculum.stages[-1]
        transfer_runs[f"{algo} + transfer"] = cdir / final.name
        pretrain[f"{algo} + transfer"] = sum(s.episodes for s in curriculum.stages[:-1])
    out.mkdir(parents=True, exist_ok=True)
    curves = curves_by_label(scratch / "metrics.csv", "return")
    groups = _per_label(_agent_rows(scratch))
    evals = {label: _eval_curve(scratch / "eval.csv", label) for label in curves}
    for run_dir in scratch_runs.values():  # one learner each, labelled with its name
        for label, curve in curves_by_label(run_dir / "metrics.csv", "return").items():
            curves[label] = curve
            evals[label] = _eval_curve(run_dir / "eval.csv", label)
        groups.update(_per_label(_agent_rows(run_dir)))
    offsets = {label: 0 for label in curves}
    for label, run_dir in transfer_runs.items():
        curves[label] = next(iter(curves_by_label(run_dir / "metrics.csv", "return").values()))
        groups[label] = next(iter(_per_label(_agent_rows(run_dir)).values()))
        evals[label] = _eval_curve(run_dir / "eval.csv", None)
        offsets[label] = pretrain[label]
    fig = plot_curves(curves, out / "fig12_training_return.png",
                      title=f"E4: final task, {episodes} episodes ({num_seeds} seeds each; "
                            "transfer curves start after pre-training)")
    extra = {}
    for label, (episode_idx, returns) in evals.items():
        firsts = [first_sustained_episode(r, E4_THRESHOLD, episodes=e)
                  for e, r in zip(episode_idx, returns, strict=True)]
        reached = [f + offsets[label] for f in firsts if f is not None]
        extra[label] = {
            f"episodes to eval return >= {E4_THRESHOLD:g} (incl. pre-training)": (
                f"{np.median(reached):.0f} (median; {len(reached)}/{len(firsts)} seeds reached)"
                if reached else f"never (0/{len(firsts)})"),
            "pre-training episodes": str(offsets[label]),
        }
    md, csv = _summary_table(groups, ("success", "tracking_ratio", "collided", "return"), extra)
    chosen = ("each seed's best snapshot on the validation episodes, as the curriculum's final "
              "stage keeps it" if keep_best else "the last weights")
    atomic_write_text(out / "table.csv", csv)
    table = atomic_write_text(out / "table.md", (
        f"# E4: the final task\n\nFinal policies ({chosen}) on {FINAL_TEST_EPISODES} test "
        f"episodes per seed; mean and 95% bootstrap CI across seeds. 'Episodes to threshold': "
        f"the first training episode from which the periodic evaluation return (20 test "
        f"episodes) stays >= {E4_THRESHOLD:g} to the end, counting the pre-training episodes of "
        f"the transfer runs.\n\n{md}\n"))
    return [fig, table]


def _eval_curve(path: Path, label: str | None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per agent: (episode index at each evaluation, evaluation return)."""
    header, rows = read_csv(path)
    col = csv_columns(path, header, ("agent", "algo", "episode", "eval_return"))
    agents: dict[int, list[tuple[float, float]]] = {}
    for line, row in enumerate(rows, start=2):
        try:
            if label is None or row[col["algo"]] == label:
                agents.setdefault(int(row[col["agent"]]), []).append(
                    (float(row[col["episode"]]), float(row[col["eval_return"]])))
        except (IndexError, ValueError):
            raise bad_csv_row(path, line, row) from None
    episodes = [np.array([e for e, _ in v]) for v in agents.values()]
    returns = [np.array([r for _, r in v]) for v in agents.values()]
    return episodes, returns


def e7(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    """E7, sim-to-sim transfer (uavtrack.sim_to_sim; needs the flight extra)."""
    from uavtrack.sim_to_sim import e7 as run

    return run(out, num_seeds, scale, progress)


PAPER_EXPERIMENTS = ["e1", "e2", "e3", "e4"]  # "all": the paper's; E5, E7 (ours) on their own
EXPERIMENTS = {"e1": e1, "e2": e2, "e3": e3, "e4": e4, "e5": robustness.e5, "e7": e7}


def run_experiments(which: str, out: str | Path, num_seeds: int = 5, scale: float = 1.0,
                    progress: bool = True,
                    transfer_algos: Sequence[str] = ("mn-ddpg", "td3"),
                    scratch_algos: Sequence[str] = ()) -> list[Path]:
    """Run E1-E5 (``which`` = "e1" ... "e5", or "all": E1-E4) into ``out``; returns the files
    written.

    ``transfer_algos``: the learners E4 runs through the whole curriculum; ``scratch_algos``:
    those it trains from scratch besides DDPG and MN-DDPG (e.g. SAC, PPO), which E5 flies over
    its grid too.
    """
    out = Path(out)
    names = PAPER_EXPERIMENTS if which == "all" else [which]
    written: list[Path] = []
    for name in names:
        extra: dict[str, Any] = ({"transfer_algos": tuple(transfer_algos)} if name == "e4"
                                 else {})
        if name in ("e4", "e5"):
            extra["scratch_algos"] = tuple(scratch_algos)
        written += EXPERIMENTS[name](out / name, num_seeds, scale, progress, **extra)
    return written

