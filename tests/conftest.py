"""Shared test helpers: an independent scalar re-implementation of the world (docs/model.md §1-3).

Everything in :class:`Ref` is written from docs/model.md with plain Python floats and ``math``, one
world and one beam at a time, without importing any of ``uavtrack.env``: the tests compare the
vectorised NumPy code against it. Reach it through the ``ref`` fixture.
"""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import settings

# CI explores the same examples every run (a failure there is reproducible, never flaky);
# local runs draw new examples each time.
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Before torch is imported: idle OpenMP threads sleep rather than spin, so a loaded machine does
# not stall every tiny tensor op (the CLI sets the same).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


@pytest.fixture(scope="session", autouse=True)
def _own_cache_dir(tmp_path_factory):
    """The measured seed-group sizes (train/grouping.py) of this session, not the user's: a run
    of many seeds measures into a temporary cache (subprocesses inherit it)."""
    before = os.environ.get("UAVTRACK_CACHE_DIR")
    os.environ["UAVTRACK_CACHE_DIR"] = str(tmp_path_factory.mktemp("uavtrack-cache"))
    yield
    if before is None:
        os.environ.pop("UAVTRACK_CACHE_DIR", None)
    else:
        os.environ["UAVTRACK_CACHE_DIR"] = before

TWO_PI = 2.0 * math.pi


class Ref:
    """Scalar reference implementation of the formulas of docs/model.md §1-3."""

    @staticmethod
    def wrap(angle: float) -> float:
        """Wrap to [-pi, pi) by whole turns."""
        a = math.fmod(angle + math.pi, TWO_PI)
        if a < 0.0:
            a += TWO_PI
        a -= math.pi
        if a >= math.pi:
            a -= TWO_PI
        return a

    @staticmethod
    def uav_step(state, u, cfg):
        """docs/model.md §1.1 and 3.2: clip the action, then v, then heading, then position."""
        u0 = min(1.0, max(-1.0, float(u[0])))
        u1 = min(1.0, max(-1.0, float(u[1])))
        accel, omega = u0 * cfg.a_max, u1 * cfg.omega_max
        x, y, phi, v = (float(s) for s in state)
        v = min(cfg.v_max, max(cfg.v_min, v + accel * cfg.dt))
        phi = Ref.wrap(phi + omega * cfg.dt)
        x += v * math.cos(phi) * cfg.dt
        y += v * math.sin(phi) * cfg.dt
        return (x, y, phi, v), accel

    @staticmethod
    def relative(uav, target):
        """(distance, phi_rel) from the UAV to the target."""
        dx, dy = target[0] - uav[0], target[1] - uav[1]
        return math.hypot(dx, dy), Ref.wrap(math.atan2(dy, dx) - uav[2])

    @staticmethod
    def beam(px, py, theta, circles, sensor_range):
        """One beam from (px, py) in direction theta: solve |p + t e - c|^2 = r^2 for t >= 0."""
        ex, ey = math.cos(theta), math.sin(theta)
        best = sensor_range
        for cx, cy, r in circles:
            ox, oy = px - cx, py - cy
            if ox * ox + oy * oy < r * r:
                return 0.0  # inside a circle: every beam reads 0
            b = ox * ex + oy * ey  # t^2 + 2 b t + c = 0
            c = ox * ox + oy * oy - r * r
            disc = b * b - c
            if disc < 0.0:
                continue
            t = -b - math.sqrt(disc)  # the nearer root (the entry point)
            if t >= 0.0:
                best = min(best, t)
        return best

    @staticmethod
    def readings(uav, circles, cfg):
        x, y, phi = float(uav[0]), float(uav[1]), float(uav[2])
        circles = [tuple(map(float, c)) for c in circles]
        if any((x - cx) ** 2 + (y - cy) ** 2 < r * r for cx, cy, r in circles):
            return [0.0] * len(cfg.sensor_angles_deg)
        return [Ref.beam(x, y, phi + math.radians(a), circles, cfg.sensor_range)
                for a in cfg.sensor_angles_deg]

    @staticmethod
    def collided(uav, circles):
        return any(math.hypot(uav[0] - cx, uav[1] - cy) < r for cx, cy, r in circles)

    @staticmethod
    def terms(distance, prev_distance, phi_rel, accel, readings, collided, cfg):
        """docs/model.md §3.3, the four unweighted terms."""
        if distance > cfg.detection_range:
            track = cfg.lost_penalty
        elif distance <= cfg.eligible_distance:
            track = 1.0
        else:
            track = (cfg.xi1 * (prev_distance - distance) / (cfg.v_max * cfg.dt)
                     - cfg.xi2 * (distance - cfg.eligible_distance)
                     / (cfg.detection_range - cfg.eligible_distance))
        if collided:
            safety = cfg.collision_penalty
        else:
            safety = -max(1.0 - d / cfg.sensor_range for d in readings)
        return {"track": track, "course": -abs(phi_rel) / math.pi,
                "steady": -abs(accel) / cfg.a_max, "safety": safety}

    @staticmethod
    def total(terms, weights=(1.0, 0.3, 0.1, 0.3)):  # our tuned lambda_4 [R]
        return (weights[0] * terms["track"] + weights[1] * terms["course"]
                + weights[2] * terms["steady"] + weights[3] * terms["safety"])


@pytest.fixture(scope="session")
def ref() -> type[Ref]:
    return Ref


@pytest.fixture(scope="module")
def one_torch_thread():
    """Tiny networks: a second OpenMP thread on a shared machine only stalls every op."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def cli_torch_state():
    """One thread; and put back what ``uavtrack train`` changes process-wide (oneDNN off,
    denormals flushed) for the test modules that follow."""
    import torch

    threads, mkldnn = torch.get_num_threads(), torch.backends.mkldnn.enabled
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
    torch.backends.mkldnn.enabled = mkldnn
    torch.set_flush_denormal(False)


# A training run of a few seconds, as a --config file for CLI tests.
TINY_RUN_TOML = """\
[world]
max_steps = 20

[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10

[train]
eval_interval = 25
eval_episodes = 2
final_eval_episodes = 3
checkpoint_interval = 30
"""
