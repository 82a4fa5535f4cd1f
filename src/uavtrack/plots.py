"""Figures: an episode in the paper's Fig. 6-8 layout, and learning curves across seeds."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavtrack.config import WorldConfig
from uavtrack.env.render import draw_world
from uavtrack.storage.files import atomic_write_bytes


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG atomically."""
    import io

    buffer = io.BytesIO()
    FigureCanvasAgg(fig).print_png(buffer)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


def plot_episode(
    uav: np.ndarray, target: np.ndarray, obstacles: np.ndarray, cfg: WorldConfig,
    path: str | Path, title: str = "",
) -> Path:
    """Trajectory with obstacles, distance vs step and speed vs step (Fig. 6-8 of the paper).

    ``uav`` and ``target`` are (T+1, 4) rows [x, y, heading, speed] from the start state on.
    """
    fig = Figure(figsize=(14, 4.5), dpi=100)
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.3, 1, 1]})
    draw_world(axes[0], uav, target, obstacles, eligible_distance=cfg.eligible_distance)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title("trajectories")
    steps = np.arange(len(uav))
    distance = np.hypot(target[:, 0] - uav[:, 0], target[:, 1] - uav[:, 1])
    axes[1].plot(steps, distance, color="tab:blue")
    axes[1].axhline(cfg.eligible_distance, ls="--", color="gray",
                    label=f"D_e = {cfg.eligible_distance:g} m")
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("UAV-target distance [m]")
    axes[1].legend(fontsize=8)
    axes[1].set_title("distance")
    axes[2].plot(steps, uav[:, 3], color="tab:blue", label="UAV")
    axes[2].plot(steps, target[:, 3], color="tab:orange", label="target")
    axes[2].set_ylim(cfg.v_min - 2, cfg.v_max + 2)
    axes[2].set_xlabel("step")
    axes[2].set_ylabel("speed [m/s]")
    axes[2].legend(fontsize=8)
    axes[2].set_title("speed")
    for ax in axes[1:]:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis (shorter window at the start)."""
    if window <= 1:
        return values
    csum = np.cumsum(values, axis=-1)
    out = np.empty_like(csum, dtype=float)
    out[..., :window] = csum[..., :window] / np.arange(1, min(window, values.shape[-1]) + 1)
    out[..., window:] = (csum[..., window:] - csum[..., :-window]) / window
    return out


def plot_curves(
    curves: Mapping[str, np.ndarray], path: str | Path, ylabel: str = "episode return",
    xlabel: str = "episode", title: str = "", window: int = 20,
    x: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Mean across seeds and a 95% band (normal approximation of the mean) for each curve.

    ``curves[label]`` is (seeds, points). The legend says what the band is: with few seeds it
    is wide and only a rough guide.
    """
    fig = Figure(figsize=(8, 4.5), dpi=100)
    ax = fig.subplots()
    banded = False
    for label, values in curves.items():
        values = np.atleast_2d(np.asarray(values, dtype=float))
        values = smooth(values, window)
        n = np.maximum(np.sum(np.isfinite(values), axis=0), 1)
        mean = np.nanmean(values, axis=0)
        half = 1.96 * np.nanstd(values, axis=0, ddof=0) / np.sqrt(n)
        xs = np.arange(values.shape[1]) if x is None else np.asarray(x[label])
        (line,) = ax.plot(xs, mean, label=f"{label} (n={values.shape[0]})")
        if values.shape[0] > 1:
            ax.fill_between(xs, mean - half, mean + half, color=line.get_color(), alpha=0.2)
            banded = True
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel + (f" (moving avg {window})" if window > 1 else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title_fontsize=8, title=(
        "line: mean across seeds; band: mean ± 1.96 sd/√n\n(95%, normal approximation; "
        "rough with few seeds)"
        if banded else None))
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
