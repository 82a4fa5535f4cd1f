"""A team test episode as a GIF (or MP4): every UAV, every target, the obstacles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uavtrack.animate import _encode, check_output, frame_steps
from uavtrack.config import WorldConfig
from uavtrack.env.render import draw_team, figure_to_rgb, new_figure
from uavtrack.errors import UsageError
from uavtrack.multi.evaluation import TeamPolicy, evaluate_team
from uavtrack.multi.separation import TeamFilter


def animate_team(policy: TeamPolicy, cfg: WorldConfig, seed: int, path: str | Path,
                 agent: int = 0, num_agents: int = 1, every: int = 2, fps: int = 15,
                 label: str = "", command_filter: TeamFilter | None = None) -> Path:
    """Fly team test episode ``seed`` with agent ``agent``'s actor on every UAV and write it
    to ``path``: a frame every ``every`` steps and the last; ``command_filter``: the filters
    between the team and its UAVs (multi/separation.py)."""
    path = Path(path)
    suffix = check_output(path)
    if fps < 1:
        raise UsageError(f"fps must be a positive integer, got {fps}")
    frame_steps(0, every)
    result = evaluate_team(policy, cfg, num_agents, [seed], record=True,
                           command_filter=command_filter)
    assert result.trajectories is not None
    traj = {k: v[agent, 0] for k, v in result.trajectories.items()}
    steps = int(traj["length"])
    tracking = float(result.metrics["team_tracking_ratio"][agent, 0])
    everything = np.concatenate([traj["uav"][..., :2].reshape(-1, 2),
                                 traj["targets"][..., :2].reshape(-1, 2)])
    centre = (everything.min(axis=0) + everything.max(axis=0)) / 2
    half = (everything.max(axis=0) - everything.min(axis=0)).max() / 2 + 30
    low, high = centre - half, centre + half  # a square view: the aspect stays equal
    frames = []
    fig, ax = new_figure((6.0, 6.0), 80)  # one figure, cleared for every frame
    for t in frame_steps(steps, every):
        ax.cla()
        draw_team(ax, traj["uav"][: t + 1].transpose(1, 0, 2),
                  traj["targets"][: t + 1].transpose(1, 0, 2), traj["obstacles"], traj["out"][t],
                  cfg.eligible_distance)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
        ax.set_title((f"{label}, " if label else "") + f"{cfg.num_uavs} UAVs x "
                     f"{cfg.num_targets} targets, seed {seed}, step {t}: team tracking "
                     f"{tracking:.2f}", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
        frames.append(figure_to_rgb(fig))
    path.parent.mkdir(parents=True, exist_ok=True)
    _encode(frames, path, suffix, fps)
    return path
