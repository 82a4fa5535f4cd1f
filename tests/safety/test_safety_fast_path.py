"""The safety filter's one-world fast path (SafetyFilter._step_one, and the same step compiled:
kernel "numba") against its batched reference (SafetyFilter._step at N = 1): the same commands,
the same outputs and the same state, bit for bit, at every step of recorded flights, under
wind, actuator lag and dead time, with the target estimate in the observation; what the fast
path's shortcuts rely on; and how a kernel is chosen."""

from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
from gymnasium.utils import seeding

import uavtrack.safety
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import world_config
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import CheckpointError, ConfigError
from uavtrack.onboard import NumpyActor, ShieldedActor
from uavtrack.policies.export import export_actor
from uavtrack.policies.load import load_policy
from uavtrack.safety import SafetyConfig, SafetyFilter
from uavtrack.safety.model import relevant_boxes

needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                                 reason="the numba kernel: pip install 'uavtrack[fast]'")
# Every test of the fast path runs with each kernel of the one-world step.
KERNELS = ["numpy", pytest.param("numba", marks=needs_numba)]

SEEDS = (1_000_000, 1_000_001, 1_000_003)  # test episodes of the final task that meet obstacles


def bits(x: np.ndarray) -> tuple[str, tuple[int, ...], bytes]:
    """What must be equal: the dtype, the shape and every byte (-0.0 is not 0.0 here)."""
    x = np.asarray(x)
    return x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes()


def pair(cfg, config=None, refuse=True, kernel="numpy") -> tuple[SafetyFilter, SafetyFilter]:
    """A filter on the fast path (of ``kernel``) and one on the batched path, both for
    ``cfg``; with ``refuse``, each refuses the other's path, so neither can pass by taking the
    same one (and the numba kernel's refuses the NumPy kernel's)."""
    fast = SafetyFilter.for_world(cfg, config, kernel=kernel)
    slow = SafetyFilter.for_world(cfg, config)
    slow.fast_path = False

    def other_path(*args):
        raise AssertionError("took the other path")

    if refuse:
        fast._step, slow._step_one = other_path, other_path
        if kernel != "numpy":
            fast._step_one = fast._load_one = other_path
    return fast, slow


def assert_same(fast: SafetyFilter, slow: SafetyFilter, where: str) -> None:
    for name in ("active", "change", "clearance"):
        assert bits(getattr(fast, name)) == bits(getattr(slow, name)), f"{where}: {name}"
    got, want = fast.state_arrays(), slow.state_arrays()
    for name in SafetyFilter.STATE:
        assert bits(got[name]) == bits(want[name]), f"{where}: state {name}"


def fly(cfg, config=None, policy=None, noise=0.0, seeds=SEEDS, steps=250,
        compare_state=True, kernel="numpy") -> dict[str, int]:
    """Pursuit guidance (or ``policy``) flies ``cfg`` through the fast filter; the batched
    filter gets the same observations and proposals. Every step: the same command, outputs
    and (``compare_state``) state; else the state at the end of each episode only, so that the
    fast path's own copy of it runs untouched. Returns what the filter did, in steps."""
    fast, slow = pair(cfg, config, kernel=kernel)
    policy = policy or PursuitGuidance(cfg)
    rng = np.random.default_rng(0)
    done = {"steps": 0, "seen": 0, "searched": 0, "active": 0}
    for seed in seeds:
        world = TrackingWorld(cfg, 1)
        world.reset_world(0, seeding.np_random(seed)[0])
        fast.reset(n=1)
        slow.reset(n=1)
        for t in range(steps):
            obs = world.observation()
            proposal = policy(obs)
            if noise:
                proposal = proposal + rng.normal(0.0, noise, proposal.shape)
            sent = fast(obs[0], proposal[0])  # one world: (obs_dim,), (2,)
            assert bits(sent) == bits(slow(obs[0], proposal[0])), f"seed {seed} step {t}"
            if compare_state:
                assert_same(fast, slow, f"seed {seed} step {t}")
            else:
                assert bits(fast.active) == bits(slow.active)
            done["steps"] += 1
            done["seen"] += bool(slow.seen.any())
            done["searched"] += bool(slow.clearance[0] < slow.config.margin)
            done["active"] += bool(slow.active[0])
            world.step(sent[None])
            if world.collided[0] or world.lost[0]:
                break
        assert_same(fast, slow, f"seed {seed} end")
    return done


# One lagged airframe for every test here: its backup table (9 yaw-rate states) is slow to build.
LAGGED = world_config("obstacles", actuator_lag=0.2, actuator_delay=0.2)

# name: (world, filter config, blind pursuit (no obstacle avoidance of its own), proposal
# noise, the least number of steps in which the filter searched for another command)
CONDITIONS = {
    "final task": (world_config("obstacles"), None, False, 0.0, 1),
    "blind pursuit": (world_config("obstacles"), None, True, 0.0, 30),
    "noisy proposals": (world_config("obstacles"), None, False, 0.6, 3),
    "wind 6 m/s": (world_config("obstacles", wind_speed=6.0), None, True, 0.0, 30),
    "actuator lag and dead time": (LAGGED, None, True, 0.0, 30),
    "filter assumes dead time": (world_config("obstacles"), SafetyConfig(actuator_delay=0.3),
                                 False, 0.6, 10),
    "estimated-imu observation": (world_config("obstacles", observation="estimated-imu"), None,
                                  True, 0.0, 30),
    "speed governor, large discs": (world_config("obstacles", target_speed=28.0),
                                    SafetyConfig(max_speed=25.0, assumed_radius=20.0,
                                                 margin=6.0), True, 0.0, 10),
}


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("name", list(CONDITIONS))
def test_recorded_flights_are_the_same_through_both_paths(name, kernel):
    cfg, config, blind, noise, searches = CONDITIONS[name]
    policy = PursuitGuidance(cfg, avoid_gain=0.0) if blind else None
    done = fly(cfg, config, policy=policy, noise=noise, kernel=kernel)
    # The flights exercise the filter: points to check, searches, changed commands.
    assert done["seen"] >= 100 and done["searched"] >= searches, done
    assert done["active"] >= min(searches, 3), done


@pytest.mark.parametrize("kernel", KERNELS)
def test_the_fast_path_keeps_its_own_state_between_reads(kernel):
    # No state read in an episode: the fast path's lazily kept state (its memory slots
    # without returns) must come out the same at its end.
    cfg = LAGGED.replace(wind_speed=4.0)
    done = fly(cfg, policy=PursuitGuidance(cfg, avoid_gain=0.0), compare_state=False,
               kernel=kernel)
    assert done["searched"] >= 30, done


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(("cfg", "config"), [
    (world_config("obstacles"), SafetyConfig()),
    (world_config("obstacles"), SafetyConfig(wind_window=0.0, blends=2, backup_turns=(1.0,))),
    (world_config("obstacles"), SafetyConfig(actuator_delay=0.3, margin=6.0, memory=4,
                                             backup_turns=(1.0, 0.25, 0.0), drift=0.0)),
    (LAGGED, None),
    (world_config("obstacles"), SafetyConfig(max_speed=20.0)),
    (world_config("obstacles"), SafetyConfig(resolution=0.75)),  # the numba kernel divides
], ids=["defaults", "no wind fit, one turn", "dead time, three turns", "lag", "governor",
        "cells of 0.75 m"])
def test_random_observations_and_commands_are_the_same_through_both_paths(cfg, config, kernel):
    # Beams that see something in half the readings, anywhere, and commands past [-1, 1]
    # (clipped), from positions that jump: every branch, not only what a flight meets.
    rng = np.random.default_rng(7)
    fast, slow = pair(cfg, config, kernel=kernel)
    b = len(cfg.sensor_angles_deg)
    searched = 0
    for t in range(400):
        obs = rng.uniform(-1, 1, cfg.obs_dim).astype(np.float32)
        obs[5:5 + b] = np.where(rng.random(b) < 0.5, 1.0, rng.uniform(0.02, 0.9, b))
        action = rng.uniform(-1.5, 1.5, 2)
        if t % 7 == 0:
            action = action.astype(np.float32)
        assert bits(fast(obs, action)) == bits(slow(obs, action)), f"step {t}"
        assert_same(fast, slow, f"step {t}")
        searched += bool(slow.clearance[0] < slow.config.margin)
    assert searched >= 20


@pytest.mark.parametrize("kernel", KERNELS)
def test_resets_loads_and_arrays_changed_in_place_reach_the_fast_path(kernel):
    cfg = LAGGED
    fast, slow = pair(cfg, refuse=False, kernel=kernel)  # three worlds: the batched path
    world = TrackingWorld(cfg, 1)
    world.reset_world(0, seeding.np_random(SEEDS[1])[0])
    blind = PursuitGuidance(cfg, avoid_gain=0.0)
    for t in range(160):
        obs = world.observation()
        proposal = blind(obs)
        if t == 40:  # a new episode in world 0 (the wrappers' reset(worlds))
            fast.reset(np.array([0]))
            slow.reset(np.array([0]))
        if t == 60:  # an array changed in place: forget what was seen, turn the side
            for f in (fast, slow):
                f.seen[0, :3] = False
                f.side[0] = -1.0
        if t == 80:  # a checkpoint restored into the fast filter, mid-flight
            fast.load_state_arrays(slow.state_arrays())
        if t == 100:  # three worlds for a step, then one again (all fresh each time)
            three, turns = np.repeat(obs, 3, axis=0), np.tile(proposal, (3, 1))
            assert bits(fast(three, turns)) == bits(slow(three, turns))
            assert fast._one is None and fast.n == 3
        sent = fast(obs, proposal)  # (1, obs_dim), (1, 2)
        assert sent.shape == (1, 2) and fast._one is not None
        assert bits(sent) == bits(slow(obs, proposal)), f"step {t}"
        assert_same(fast, slow, f"step {t}")
        world.step(sent)
        if world.collided[0] or world.lost[0]:
            break
    assert t >= 100


def test_cells_off_a_backups_box_read_as_off_the_table():
    # The fast path skips a point off the box of cells that matter of a backup's slice: there
    # the time is 0 and the distance the cap, as off the table. Every cell off each box, and
    # no cell that matters outside it.
    shield = SafetyFilter.for_world(LAGGED)
    boxes = relevant_boxes(shield.airframe, shield.config)
    res, low = shield.config.resolution, shield.low
    nx, ny = shield.shape
    centres_x = low[0] + (np.arange(nx) + 0.5) * res
    centres_y = low[1] + (np.arange(ny) + 0.5) * res
    cap32 = np.float32(shield.cap)
    checked = 0
    for b in range(shield.table.shape[0]):
        for v in range(0, shield.table.shape[1], 5):
            for w in range(shield.table.shape[2]):
                x_low, x_high, y_low, y_high = boxes[b, v, w]
                off = ~(((centres_x >= x_low) & (centres_x <= x_high))[:, None]
                        & ((centres_y >= y_low) & (centres_y <= y_high))[None, :])
                assert off.any() and not off.all()
                assert (shield.table[b, v, w][off] == cap32).all()
                assert (shield.when[b, v, w][off] == 0).all()
                checked += 1
    assert checked > 50


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_shielded_actor_flies_one_world_through_the_fast_path(tmp_path, kernel):
    policy = load_policy("pretrained:final")
    card = export_actor(policy, 0, tmp_path / "actor", shield=SafetyFilter.for_world(
        world_config("obstacles")))
    onboard = ShieldedActor.load(card, kernel=kernel)
    assert onboard.shield.kernel == kernel
    reference = SafetyFilter.from_card(onboard.shield.to_card(), kernel="numpy")
    reference.fast_path = False
    actor = NumpyActor.load(card)
    cfg = world_config("obstacles")
    world = TrackingWorld(cfg, 1)
    world.reset_world(0, seeding.np_random(SEEDS[0])[0])
    for t in range(200):
        obs = world.observation()
        sent = onboard(obs[0])
        assert onboard.shield._one is not None  # the fast path's copy of the state
        assert bits(sent) == bits(reference(obs[0], actor(obs[0]))), f"step {t}"
        world.step(sent[None])
        if world.collided[0] or world.lost[0]:
            break
    assert_same(onboard.shield, reference, "end")


def test_a_kernel_is_checked_and_travels_in_a_card_only_when_asked_for(tmp_path):
    cfg = world_config("obstacles")
    shield = SafetyFilter.for_world(cfg)
    assert shield.kernel == "numpy" and "kernel" not in shield.to_card()  # cards as before
    with pytest.raises(ConfigError, match=r"^kernel must be one of 'numpy', 'numba', got 'c'$"):
        SafetyFilter.for_world(cfg, kernel="c")
    entry = {**shield.to_card(), "kernel": "fortran"}
    with pytest.raises(ConfigError, match="safety filter entry: kernel .*'fortran'"):
        SafetyFilter.from_card(entry)
    card = export_actor(load_policy("pretrained:final"), 0, tmp_path / "actor", shield=shield)
    data = json.loads(card.read_text())
    data["safety"]["kernel"] = "cuda"
    card.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="kernel .*'cuda'"):
        ShieldedActor.load(card)
    assert ShieldedActor.load(card, kernel="numpy").shield.kernel == "numpy"  # it overrides


@needs_numba
def test_a_numba_kernel_travels_in_the_card():
    shield = SafetyFilter.for_world(world_config("obstacles"), kernel="numba")
    assert shield.to_card()["kernel"] == "numba"
    assert SafetyFilter.from_card(shield.to_card()).kernel == "numba"
    assert SafetyFilter.from_card(shield.to_card(), kernel="numpy").kernel == "numpy"


def test_the_numba_kernel_without_numba_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba: ImportError
    monkeypatch.delitem(sys.modules, "uavtrack.safety.kernel_numba", raising=False)
    monkeypatch.delattr(uavtrack.safety, "kernel_numba", raising=False)
    with pytest.raises(ConfigError, match=r"needs numba: pip install 'uavtrack\[fast\]'"):
        SafetyFilter.for_world(world_config("obstacles"), kernel="numba")


@needs_numba
def test_a_numba_filter_pickles_and_copies_mid_flight():
    import copy
    import pickle

    cfg = world_config("obstacles", wind_speed=4.0)
    fast, slow = pair(cfg, kernel="numba", refuse=False)
    world = TrackingWorld(cfg, 1)
    world.reset_world(0, seeding.np_random(SEEDS[0])[0])
    blind = PursuitGuidance(cfg, avoid_gain=0.0)
    for t in range(120):
        obs = world.observation()
        proposal = blind(obs)
        if t in (30, 60):  # the copy flies on in the filter's place, state and all
            fast = copy.deepcopy(fast) if t == 30 else pickle.loads(pickle.dumps(fast))
        sent = fast(obs, proposal)
        assert bits(sent) == bits(slow(obs, proposal)), f"step {t}"
        assert_same(fast, slow, f"step {t}")
        world.step(sent)
    assert fast.kernel == "numba" and type(fast.__dict__["_one"]).__name__ == "_Packed"
