"""Top-down pictures of a tracking world with matplotlib: tracks, heading, obstacles, beams."""

from __future__ import annotations

from collections.abc import Sequence

# The object-oriented API only (Figure + its own Agg canvas): importing this module neither
# picks nor changes the user's matplotlib backend; pyplot is imported for render_mode="human"
# alone, where it opens a window with whatever backend the user has.
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle


def draw_world(
    ax: Axes,
    uav_track: np.ndarray,
    target_track: np.ndarray,
    obstacles: np.ndarray,
    sensor_angles: Sequence[float] | np.ndarray = (),
    readings: Sequence[float] | np.ndarray | None = None,
    eligible_distance: float | None = None,
) -> None:
    """Draw tracks (K, >=3 columns x, y, heading), obstacles (M, 3) and, optionally, the beams.

    Every kind of mark has a legend label (``ax.legend()`` lists them); nothing else changes.
    """
    for i, (cx, cy, r) in enumerate(obstacles):
        ax.add_patch(Circle((cx, cy), r, color="tab:red", alpha=0.35, lw=0,
                            label="obstacle" if i == 0 else None))
        ax.add_patch(Circle((cx, cy), r, fill=False, color="tab:red", lw=1))
    ax.plot(target_track[:, 0], target_track[:, 1], "-", color="tab:orange", lw=1.5, label="target")
    ax.plot(uav_track[:, 0], uav_track[:, 1], "-", color="tab:blue", lw=1.5, label="UAV")
    ax.plot(uav_track[0, 0], uav_track[0, 1], "o", color="tab:blue", ms=4, label="start")
    ax.plot(target_track[0, 0], target_track[0, 1], "o", color="tab:orange", ms=4)
    x, y, heading = uav_track[-1, :3]
    if readings is not None:
        for angle, d in zip(sensor_angles, readings, strict=True):
            ax.plot([x, x + d * np.cos(heading + angle)], [y, y + d * np.sin(heading + angle)],
                    color="tab:green", lw=0.6, alpha=0.7)
    ax.annotate("", xy=(x + 15 * np.cos(heading), y + 15 * np.sin(heading)), xytext=(x, y),
                arrowprops={"arrowstyle": "->", "color": "tab:blue"})
    tx, ty = target_track[-1, :2]
    ax.plot(tx, ty, "*", color="tab:orange", ms=10, label="target at the end")
    if eligible_distance is not None:
        ax.add_patch(Circle((tx, ty), eligible_distance, fill=False, ls=":", color="tab:orange",
                            label=f"D_e = {eligible_distance:g} m"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)


UAV_COLOURS = ("tab:blue", "tab:purple", "tab:cyan", "tab:olive", "tab:brown", "tab:pink")
TARGET_COLOURS = ("tab:orange", "tab:red", "tab:gray", "goldenrod")


def draw_team(
    ax: Axes,
    uav_tracks: np.ndarray,
    target_tracks: np.ndarray,
    obstacles: np.ndarray,
    out: Sequence[bool] | np.ndarray = (),
    eligible_distance: float | None = None,
) -> None:
    """Draw a team world: UAV tracks (M, T, >=3), target tracks (N, T, >=2), obstacles (O, 3);
    a UAV that is ``out`` ends in a cross. Every kind of mark has a legend label."""
    for i, (cx, cy, r) in enumerate(obstacles):
        ax.add_patch(Circle((cx, cy), r, color="tab:red", alpha=0.35, lw=0,
                            label="obstacle" if i == 0 else None))
    for j, track in enumerate(target_tracks):
        colour = TARGET_COLOURS[j % len(TARGET_COLOURS)]
        ax.plot(track[:, 0], track[:, 1], "--", color=colour, lw=1.5, label=f"target {j}")
        ax.plot(track[-1, 0], track[-1, 1], "*", color=colour, ms=10)
        if eligible_distance is not None:
            ax.add_patch(Circle((track[-1, 0], track[-1, 1]), eligible_distance, fill=False,
                                ls=":", color=colour))
    for j, track in enumerate(uav_tracks):
        colour = UAV_COLOURS[j % len(UAV_COLOURS)]
        ax.plot(track[:, 0], track[:, 1], "-", color=colour, lw=1.5, label=f"UAV {j}")
        x, y, heading = track[-1, :3]
        if len(out) and out[j]:
            ax.plot(x, y, "x", color=colour, ms=9, mew=2)
        else:
            ax.annotate("", xy=(x + 15 * np.cos(heading), y + 15 * np.sin(heading)),
                        xytext=(x, y), arrowprops={"arrowstyle": "->", "color": colour})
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
    import matplotlib.pyplot as plt

    if "window" not in state:
        plt.ion()
        state["window"] = plt.figure(figsize=fig.get_size_inches())
    win = state["window"]
    win.clf()
    win.figimage(figure_to_rgb(fig), resize=True)
    win.canvas.draw_idle()
    plt.pause(0.001)
