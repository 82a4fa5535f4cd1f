"""The demo: the classical pursuit policy flies the final task; a picture of one episode."""

from __future__ import annotations

from pathlib import Path

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import world_config
from uavtrack.evaluation import evaluate, test_seeds
from uavtrack.limits import check_evaluation, check_output_dir
from uavtrack.plots import plot_episode
from uavtrack.storage.files import atomic_write_json


def run_demo(out: str | Path, task: str = "obstacles", seed: int = 0, episodes: int = 50) -> dict:
    """Evaluate :class:`PursuitGuidance` on ``episodes`` test seeds; draw the first episode."""
    out = Path(out)
    cfg = world_config(task)
    check_output_dir(out)
    check_evaluation(cfg, 1, episodes, "--episodes")
    out.mkdir(parents=True, exist_ok=True)
    seeds = test_seeds(episodes, offset=seed)
    result = evaluate(PursuitGuidance(cfg), cfg, 1, seeds, record=True)
    traj = result.trajectories
    assert traj is not None  # evaluate(record=True) records them
    n = int(traj["length"][0, 0]) + 1
    png = plot_episode(traj["uav"][0, 0, :n], traj["target"][0, 0, :n], traj["obstacles"][0, 0],
                       cfg, out / "trajectory.png",
                       title=f"pursuit guidance, task '{task}', episode seed {seeds[0]}")
    summary = {name: float(v.mean()) for name, v in result.metrics.items()}
    atomic_write_json(out / "summary.json", {"task": task, "policy": "pursuit-guidance",
                                             "episode_seeds": seeds, "metrics": summary,
                                             "world": cfg.to_dict()})
    return {"png": str(png), **summary}
