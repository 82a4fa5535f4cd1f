"""Top-down pictures of a tracking world with matplotlib: tracks, heading, obstacles, beams."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg", force=False)  # no display needed; 'human' mode switches to a GUI backend
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402


def draw_world(
    ax: Axes,
    uav_track: np.ndarray,
    target_track: np.ndarray,
    obstacles: np.ndarray,
    sensor_angles: Sequence[float] | np.ndarray = (),
    readings: Sequence[float] | np.ndarray | None = None,
    eligible_distance: float | None = None,
) -> None:
    """Draw tracks (K, >=3 columns x, y, heading), obstacles (M, 3) and, optionally, the beams."""
    for cx, cy, r in obstacles:
        ax.add_patch(Circle((cx, cy), r, color="tab:red", alpha=0.35, lw=0))
        ax.add_patch(Circle((cx, cy), r, fill=False, color="tab:red", lw=1))
    ax.plot(target_track[:, 0], target_track[:, 1], "-", color="tab:orange", lw=1.5, label="target")
    ax.plot(uav_track[:, 0], uav_track[:, 1], "-", color="tab:blue", lw=1.5, label="UAV")
    ax.plot(uav_track[0, 0], uav_track[0, 1], "o", color="tab:blue", ms=4)
    ax.plot(target_track[0, 0], target_track[0, 1], "o", color="tab:orange", ms=4)
    x, y, heading = uav_track[-1, :3]
    if readings is not None:
        for angle, d in zip(sensor_angles, readings, strict=True):
            ax.plot([x, x + d * np.cos(heading + angle)], [y, y + d * np.sin(heading + angle)],
                    color="tab:green", lw=0.6, alpha=0.7)
    ax.annotate("", xy=(x + 15 * np.cos(heading), y + 15 * np.sin(heading)), xytext=(x, y),
                arrowprops={"arrowstyle": "->", "color": "tab:blue"})
    tx, ty = target_track[-1, :2]
    ax.plot(tx, ty, "*", color="tab:orange", ms=10)
    if eligible_distance is not None:
        ax.add_patch(Circle((tx, ty), eligible_distance, fill=False, ls=":", color="tab:orange"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)


def figure_to_rgb(fig: Figure) -> np.ndarray:
    """(H, W, 3) uint8 picture of a figure drawn by Agg (as :func:`new_figure` makes them)."""
    canvas = fig.canvas
    if not isinstance(canvas, FigureCanvasAgg):
        raise TypeError(f"figure_to_rgb needs an Agg canvas, got {type(canvas).__name__}")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def new_figure(size: tuple[float, float] = (6.0, 6.0), dpi: int = 80) -> tuple[Figure, Axes]:
    """A figure that is not tracked by pyplot (so many of them never leak), with one axes."""
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def show_human(fig: Figure, state: dict) -> None:
    """Show ``fig`` in a window, reusing it across frames (``state`` keeps the window)."""
    if "window" not in state:
        plt.ion()
        state["window"] = plt.figure(figsize=fig.get_size_inches())
    win = state["window"]
    win.clf()
    win.figimage(figure_to_rgb(fig), resize=True)
    win.canvas.draw_idle()
    plt.pause(0.001)
