"""Experiment E6's assembly: the shipped sweeps at a tiny budget, trained in this process (the
Ray path is tests/sweep/test_sweep.py's), then every cell, comparison, table and figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uavtrack.errors import UsageError


@pytest.fixture(scope="module")
def e6_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    from uavtrack.experiments.e6_curricula import SWEEPS, e6_plan
    from uavtrack.storage.run_directory import release
    from uavtrack.sweep.trial import run_group

    out = tmp_path_factory.mktemp("e6")
    plans = {}
    for name in SWEEPS:
        plan, resumed = e6_plan(name, out / name, 1, 0.02)
        assert not resumed
        for group in plan.groups:
            assert run_group(group.to_dict(), out / name)["status"] == "done"
        release(out / name)
        plans[name] = plan
    return out, plans


def test_shipped_e6_sweeps_cover_the_grid_with_ten_seeds() -> None:
    from uavtrack.experiments.e6_curricula import SWEEPS, sweep_data
    from uavtrack.sweep.spec import parse_sweep

    plans = {n: parse_sweep(sweep_data(n, None, 1.0), n) for n in SWEEPS}
    assert all(p.seeds == tuple(range(10)) for p in plans.values())
    scratch = plans["e6-scratch"]
    assert len(scratch.configurations) == 8 and len(scratch.groups) == 4  # DDPG + MN-DDPG pack
    assert plans["e6-curriculum"].pretrain_episodes == {
        "c000": {"final": 300, "final6": 300}, "c001": {"final": 300, "final6": 300}}
    halved = parse_sweep(sweep_data("e6-curriculum", 3, 0.5), "half")
    assert halved.seeds == (0, 1, 2)
    assert halved.pretrain_episodes["c000"] == {"final": 150, "final6": 150}


def test_branching_curriculum_counts_each_final_stage_own_chain() -> None:
    from uavtrack.train.curriculum import parse_curriculum

    c = parse_curriculum({"stage": [
        {"name": "a", "task": "cv", "episodes": 7},
        {"name": "b", "task": "maneuver", "episodes": 5, "init_from": "a"},
        {"name": "x", "task": "obstacles", "episodes": 3, "init_from": "b"},
        {"name": "y", "task": "obstacles", "episodes": 2, "init_from": "a"}]})
    assert [s.name for s in c.final_stages()] == ["x", "y"]
    assert c.pretraining_episodes("x") == 12 and c.pretraining_episodes("y") == 7
    assert c.pretraining_episodes("a") == 0


def test_e6_cells_tables_and_figure(e6_runs: tuple[Path, dict]) -> None:
    from uavtrack.experiments.common import agent_rows
    from uavtrack.experiments.e6_curricula import collect, comparisons, heatmap, write_tables
    from uavtrack.storage.files import read_csv
    from uavtrack.sweep.results import write_results
    from uavtrack.sweep.trial import read_record

    out, plans = e6_runs
    cells = collect(plans, out)
    conditions = ["turns <= 0.3 rad/s, 3 obstacles", "turns <= 0.3 rad/s, 6 obstacles",
                  "turns <= 1 rad/s, 3 obstacles", "turns <= 1 rad/s, 6 obstacles",
                  "turns <= 0.3 rad/s, 3 obstacles, target 30 m/s"]
    methods = ["DDPG from scratch", "MN-DDPG from scratch", "MN-DDPG + curriculum"]
    assert [(c.condition, c.method) for c in cells] == [(k, m) for k in conditions
                                                         for m in methods]
    by = {(c.condition, c.method): c for c in cells}
    # The curriculum's 6-obstacle cell is its branch "final6", pre-trained 3 + 3 episodes.
    branch = by[conditions[3], methods[2]]
    assert branch.runs[0].endswith("final6") and branch.pretraining == 6
    assert branch.world == {"target_omega_max": 1.0, "num_obstacles": 6, "target_speed": 20.0}
    # A packed cell's seeds are its own agents' rows of the shared run.
    mn = by[conditions[0], methods[1]]
    rows = [r for r in agent_rows(Path(mn.runs[0])) if r["label"] == "c004"]
    assert mn.metrics["tracking_ratio"].tolist() == [r["tracking_ratio"] for r in rows]
    comps = comparisons(cells)
    assert len(comps) == 2 * len(conditions)
    first = comps[0]
    a, b = by[conditions[0], first["first"]], by[conditions[0], first["second"]]
    d = first["differences"]["collided"]
    assert d["diff"] == pytest.approx(a.metrics["collided"].mean() - b.metrics["collided"].mean())
    assert d["ci_low"] <= d["diff"] <= d["ci_high"]
    md, csv = write_tables(out, cells, comps)
    header, body = read_csv(csv)
    assert len(body) == len(cells) and header[:3] == ["condition", "learner", "seeds"]
    assert md.read_text().count("| turns <= ") == len(cells) + len(comps)
    assert heatmap(out / "heatmap.png", cells).stat().st_size > 10_000
    # The curriculum sweep's own table: one row per final stage.
    plan = plans["e6-curriculum"]
    records = {g.name: read_record(out / "e6-curriculum", g.name) or {} for g in plan.groups}
    results = write_results(plan, out / "e6-curriculum", records)
    header, body = read_csv(results[0])
    stage = header.index("stage")
    assert [r[stage] for r in body] == ["final", "final6", "final", "final6"]
    assert all(not math.isnan(float(r[header.index("tracking_ratio_mean")])) for r in body)
    assert np.isfinite(branch.metrics["return"]).all()


def test_e6_refuses_a_directory_started_with_other_seeds(e6_runs: tuple[Path, dict]) -> None:
    from uavtrack.experiments.e6_curricula import e6_plan
    from uavtrack.storage.run_directory import release

    out, _ = e6_runs
    plan, resumed = e6_plan("e6-fast-scratch", out / "e6-fast-scratch", 1, 0.02)
    release(out / "e6-fast-scratch")
    assert resumed and len(plan.groups) == 1
    with pytest.raises(UsageError, match="other seeds or budgets"):
        e6_plan("e6-fast-scratch", out / "e6-fast-scratch", 2, 0.02)
