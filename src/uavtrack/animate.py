"""An animation of one deterministic test episode: the world as ``render`` draws it, beside the
UAV-target distance.

The episode comes from :func:`uavtrack.evaluation.evaluate` (``record=True``), the project's
one evaluation loop; the frames are drawn with :func:`uavtrack.env.render.draw_world` on one
reused Agg figure (the object-oriented matplotlib API only: no backend is chosen or changed).
GIF needs ``imageio`` (the ``anim`` extra); MP4 also needs an encoder, ``imageio-ffmpeg``.
The same policy, world and seed give the same bytes.

    from uavtrack.animate import animate_episode
    animate_episode(policy, cfg, seed=1_000_000, path="episode.gif", every=4)
"""

from __future__ import annotations

import importlib.util
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from uavtrack.config import WorldConfig
from uavtrack.env.render import draw_world, new_figure
from uavtrack.env.sensors import range_readings
from uavtrack.errors import UsageError
from uavtrack.evaluation import TEST_SEED_OFFSET, Policy, evaluate
from uavtrack.storage.files import atomic_write_bytes

if TYPE_CHECKING:
    from uavtrack.safety import SafetyFilter

__all__ = ["FORMATS", "EpisodeTrace", "animate_episode", "check_output", "frame_count",
           "frame_steps", "record_episode", "render_frames"]

FORMATS = (".gif", ".mp4")
"""File extensions :func:`animate_episode` writes."""

_SIZE = (6.0, 3.0)  # inches; at 80 dpi a 480 x 240 frame (both multiples of 16, as H.264 wants)
_DPI = 80
_GIF_COLORS = 128


@dataclass(frozen=True)
class EpisodeTrace:
    """One recorded episode of one agent: ``uav`` and ``target`` (T+1, 4) rows [x, y, heading,
    speed] from the start state on, ``distance`` (T+1,), ``obstacles`` (M, 3)."""

    uav: np.ndarray
    target: np.ndarray
    distance: np.ndarray
    obstacles: np.ndarray
    seed: int
    agent: int
    episode_return: float
    shield_active: np.ndarray | None = None
    """(T+1,) bool, flown through a safety filter: it changed the command that led to each
    state."""

    @property
    def steps(self) -> int:
        """T, the episode's number of steps."""
        return len(self.uav) - 1


def check_output(path: str | Path) -> str:
    """The format of ``path`` ('.gif' or '.mp4') once everything to write it is installed;
    otherwise a one-line :class:`UsageError` saying what to install (or which extensions
    work). Call it before flying an episode, so that nothing is wasted on a bad ``path``."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise UsageError(f"{path}: unknown animation format {suffix or '(no extension)'!r}; "
                         f"use one of {', '.join(FORMATS)}")
    _imageio()
    if suffix == ".mp4" and not _has_mp4_encoder():
        raise UsageError(f"{path}: writing MP4 needs an encoder: pip install imageio-ffmpeg "
                         "(or write a .gif)")
    return suffix


def _imageio() -> ModuleType:
    try:
        import imageio.v3 as iio
    except ImportError:
        raise UsageError("animations need imageio: pip install imageio "
                         "(or pip install 'uavtrack[anim]')") from None
    return iio


def _has_mp4_encoder() -> bool:
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def record_episode(policy: Policy, cfg: WorldConfig, seed: int = TEST_SEED_OFFSET,
                   agent: int = 0, num_agents: int | None = None,
                   shield: SafetyFilter | None = None) -> EpisodeTrace:
    """Fly test episode ``seed`` with every agent of ``policy`` (deterministic, as
    :func:`~uavtrack.evaluation.evaluate` does) and keep agent ``agent``'s trajectory.

    ``num_agents``: how many agents ``policy`` holds (default: its ``num_agents``, else 1);
    ``shield``: a safety filter the commands go through (the trace says where it acted).
    """
    k = num_agents if num_agents is not None else int(getattr(policy, "num_agents", 1))
    if not 0 <= agent < k:
        raise UsageError(f"agent must be in 0..{k - 1} (the policy holds {k}), got {agent}")
    result = evaluate(policy, cfg, k, [seed], record=True, shield=shield)
    traj = result.trajectories
    assert traj is not None  # evaluate(record=True) records them
    n = int(traj["length"][agent, 0]) + 1
    active = traj.get("shield_active")
    return EpisodeTrace(traj["uav"][agent, 0, :n], traj["target"][agent, 0, :n],
                        traj["distance"][agent, 0, :n], traj["obstacles"][agent, 0], seed, agent,
                        float(result.metrics["return"][agent, 0]),
                        None if active is None else active[agent, 0, :n])


def frame_steps(steps: int, every: int) -> list[int]:
    """The steps drawn: 0, every, 2 * every, ... and always the last, ``steps``; that is
    ``ceil(steps / every) + 1`` frames."""
    if every < 1:
        raise UsageError(f"every must be a positive integer, got {every}")
    return [*range(0, steps, every), steps]


def _limits(trace: EpisodeTrace, cfg: WorldConfig) -> tuple[tuple[float, float],
                                                              tuple[float, float]]:
    """Axis limits that hold the whole episode (tracks, obstacles, D_e circle) in every frame."""
    xy = np.concatenate([trace.uav[:, :2], trace.target[:, :2]])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if len(trace.obstacles):
        centre, radius = trace.obstacles[:, :2], trace.obstacles[:, 2:3]
        lo = np.minimum(lo, (centre - radius).min(axis=0))
        hi = np.maximum(hi, (centre + radius).max(axis=0))
    margin = max(cfg.eligible_distance, 0.05 * float((hi - lo).max())) + 5.0
    return (float(lo[0] - margin), float(hi[0] + margin)), (float(lo[1] - margin),
                                                             float(hi[1] + margin))


def render_frames(trace: EpisodeTrace, cfg: WorldConfig, every: int = 2,
                  title: str = "") -> list[np.ndarray]:
    """(H, W, 3) uint8 frames of ``trace``, one per :func:`frame_steps`: the world so far on
    the left (tracks, heading, obstacles, sensor beams, the D_e circle), the distance trace
    with the D_e line on the right.

    One figure serves every frame: its fixed parts (axes, ticks, labels, the D_e line) are
    drawn once and restored, and only what :func:`~uavtrack.env.render.draw_world` draws for
    the step, the distance so far and the step counter are drawn on top (blitting)."""
    fig, world_ax = new_figure(_SIZE, _DPI)
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)  # new_figure gives every figure one
    world_ax.set_position((0.08, 0.13, 0.46, 0.77))
    world_ax.set_aspect("equal", adjustable="box")  # fixed limits: the box fits them
    xlim, ylim = _limits(trace, cfg)
    world_ax.set_xlim(*xlim)
    world_ax.set_ylim(*ylim)
    world_ax.set_xlabel("x [m]", fontsize=7)
    world_ax.set_ylabel("y [m]", fontsize=7)
    world_ax.grid(alpha=0.3)
    dist_ax = fig.add_axes((0.65, 0.13, 0.32, 0.70))
    dist_ax.axhline(cfg.eligible_distance, ls="--", color="gray", lw=0.8,
                    label=f"D_e = {cfg.eligible_distance:g} m")
    dist_ax.set_xlim(0, max(trace.steps, 1))
    dist_ax.set_ylim(0, 1.05 * max(float(trace.distance.max()), cfg.eligible_distance))
    dist_ax.set_xlabel("step", fontsize=7)
    dist_ax.set_ylabel("UAV-target distance [m]", fontsize=7)
    dist_ax.grid(alpha=0.3)
    dist_ax.legend(fontsize=6, loc="upper right")
    for ax in (world_ax, dist_ax):
        ax.tick_params(labelsize=6)
    fig.suptitle(title + ("; " if title else "") + "UAV blue, target orange", fontsize=8)
    (line,) = dist_ax.plot([], [], color="tab:blue", lw=1.2)
    (dot,) = dist_ax.plot([], [], "o", color="tab:blue", ms=3)
    counter = dist_ax.text(0.0, 1.03, "", transform=dist_ax.transAxes, fontsize=7)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    angles = np.asarray(cfg.sensor_angles)
    readings = range_readings(trace.uav[:, :2], trace.uav[:, 2], np.broadcast_to(
        trace.obstacles, (len(trace.uav), *trace.obstacles.shape)), angles, cfg.sensor_range)
    frames = []
    for i in frame_steps(trace.steps, every):
        canvas.restore_region(background)
        before = set(world_ax.get_children())
        draw_world(world_ax, trace.uav[: i + 1], trace.target[: i + 1], trace.obstacles,
                   angles, readings[i], cfg.eligible_distance)
        if trace.shield_active is not None:  # where the safety filter changed the command
            acted = trace.uav[: i + 1][trace.shield_active[: i + 1]]
            world_ax.plot(acted[:, 0], acted[:, 1], "x", color="tab:red", ms=3, zorder=5)
            if trace.shield_active[i]:
                world_ax.text(0.02, 0.95, "safety filter acting", color="tab:red",
                              fontsize=7, transform=world_ax.transAxes, va="top")
        world_ax.set_aspect("equal", adjustable="box")  # draw_world asks for datalim
        drawn = sorted((a for a in world_ax.get_children() if a not in before),
                       key=lambda a: a.get_zorder())  # stable: draw_world's order within
        for artist in drawn:
            world_ax.draw_artist(artist)
        line.set_data(np.arange(i + 1), trace.distance[: i + 1])
        dot.set_data([i], [trace.distance[i]])
        counter.set_text(f"step {i}/{trace.steps}, t = {i * cfg.dt:.1f} s")
        for artist in (line, dot, counter):
            dist_ax.draw_artist(artist)
        frames.append(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
        for artist in drawn:
            artist.remove()
    return frames


def _shared_palette(frames: list[np.ndarray], colors: int = _GIF_COLORS) -> np.ndarray:
    """The frames (F, H, W, 3) in one palette of at most ``colors`` colours, taken from a
    sample of them: a GIF then changes only where the picture does (each frame quantized on
    its own flickers, and the file grows about 2.5 times). Deterministic."""
    from PIL import Image  # a dependency of matplotlib

    sample = np.concatenate([*frames[:: max(1, len(frames) // 8)], frames[-1]])
    palette = Image.fromarray(sample).quantize(colors=colors, method=Image.Quantize.FASTOCTREE,
                                               dither=Image.Dither.NONE)
    return np.stack([np.asarray(Image.fromarray(f).quantize(palette=palette,
                                                             dither=Image.Dither.NONE)
                                .convert("RGB")) for f in frames])


def _encode(frames: list[np.ndarray], path: Path, suffix: str, fps: int) -> None:
    iio = _imageio()
    if suffix == ".gif":
        # Pillow's GIF writer: duration per frame in ms, loop forever; deterministic bytes.
        data = iio.imwrite("<bytes>", _shared_palette(frames), extension=".gif",
                           duration=round(1000 / fps), loop=0)
        atomic_write_bytes(path, data)
        return
    # ffmpeg writes to a file: a scratch one, then the project's atomic write of its bytes.
    with tempfile.TemporaryDirectory(prefix="uavtrack-animate-") as scratch:
        tmp = Path(scratch) / f"episode{suffix}"
        iio.imwrite(tmp, np.stack(frames), plugin="FFMPEG", fps=fps, codec="libx264",
                    macro_block_size=16)
        atomic_write_bytes(path, tmp.read_bytes())


def animate_episode(policy: Policy, cfg: WorldConfig, seed: int = TEST_SEED_OFFSET,
                    path: str | Path = "episode.gif", agent: int = 0, every: int = 2,
                    fps: int = 15, num_agents: int | None = None, label: str = "",
                    shield: SafetyFilter | None = None) -> Path:
    """Fly test episode ``seed`` deterministically and write agent ``agent``'s flight to
    ``path`` (.gif, or .mp4 with imageio-ffmpeg): a frame every ``every`` steps
    (``ceil(T / every) + 1`` frames for an episode of T steps, the last step always among them),
    ``fps`` frames a second. Returns ``path``.

    ``policy`` is any :data:`~uavtrack.evaluation.Policy` (a loaded run, the pursuit
    guidance); ``num_agents`` defaults to its ``num_agents`` (else 1); ``label`` (e.g. the
    learner) starts the title, which names the agent, the seed and the return; ``shield``: a
    safety filter the commands go through, its interventions marked with red crosses. Raises
    :class:`UsageError` (one line) for an unknown extension, a missing imageio or MP4 encoder,
    or a bad ``agent``, ``every`` or ``fps``, before flying.
    """
    path = Path(path)
    suffix = check_output(path)
    if fps < 1:
        raise UsageError(f"fps must be a positive integer, got {fps}")
    frame_steps(0, every)  # checks every
    path.parent.mkdir(parents=True, exist_ok=True)
    trace = record_episode(policy, cfg, seed, agent, num_agents, shield)
    title = (f"{label}, " if label else "") + (f"agent {agent}, seed {seed}: return "
                                               f"{trace.episode_return:.1f}")
    _encode(render_frames(trace, cfg, every, title), path, suffix, fps)
    return path


def frame_count(steps: int, every: int) -> int:
    """How many frames :func:`animate_episode` draws for an episode of ``steps`` steps."""
    return math.ceil(steps / every) + 1
