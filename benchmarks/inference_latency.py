"""Batch-1 inference latency of an exported actor: NumpyActor, onnxruntime and torch.

One observation (1, obs_dim) in, one action out, NumPy arrays on both sides, one thread each:

- ``NumpyActor``: ``uavtrack.onboard.NumpyActor.load(card)(obs)`` (no torch);
- ``onnxruntime``: ``InferenceSession.run`` of the ``--format onnx`` export, one intra-op and
  one inter-op thread, sequential execution, all graph optimisations (and, for comparison, the
  same session through an ``io_binding`` made once);
- ``NumpyActor + SafetyFilter``: ``uavtrack.onboard.ShieldedActor`` (the actor through the
  safety filter of docs/model.md §10, defaults, the final task's world): stateful, so it is fed
  observations recorded in order from pursuit guidance flying test episodes of the final task
  (beams that see obstacles in a share of the steps, as in flight). One world takes the
  filter's fast path (``SafetyFilter._step_one``); ``... (batched N=1)`` is the same with the
  filter's batched reference path (``fast_path = False``), and ``... (numba)`` the fast path
  compiled (``ShieldedActor.load(card, kernel="numba")``, when numba is installed: the
  ``fast`` extra); the lines under the table give the speed-ups. Before timing, each flies
  the recorded observations from a fresh start and they must send the same commands and end
  in the same state, bit for bit; the header says in what share of those steps the filter
  had seen points to check and in what share it searched for another command (the slow
  steps, which set the p99 of the NumPy kernel);
- baseline, ``torch nn.Sequential``: the same actor as ``torch.nn.Sequential`` under
  ``torch.no_grad()`` with ``torch.set_num_threads(1)``, ``torch.from_numpy`` in and
  ``.numpy()`` out. The ratio column is each row's median and p99 over the baseline's.

Each backend is called ``--warmup`` times, then ``--calls`` times in ``--rounds`` interleaved
rounds (so a burst of load elsewhere on the machine hits every backend alike), each call timed
on its own with ``time.perf_counter_ns`` while the garbage collector is off. The observations
cycle through 1,024 random ones. The actor has the default sizes (12, 64, 64, 2) with torch's
initialisation (latency does not depend on the weights), or is agent ``--agent`` of ``--run``.
The header prints the load average: a p99 also counts the interruptions by other processes, so
compare on an otherwise idle machine.

Targets: NumpyActor and onnxruntime p99 <= 15 us; NumpyActor + SafetyFilter p99 <= 25 us, with
the best kernel installed (numba where it is, the line says which). The process exits with
status 1 when one misses it. Besides the table: each shielded row's p90, the figure between
the median and the p99 that a busy machine moves least.

    python benchmarks/inference_latency.py [--calls 20000] [--warmup 2000] [--rounds 10]
                                           [--run RUN --agent 0]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy/torch: one BLAS/OpenMP thread

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
import torch  # noqa: E402

from uavtrack.agents.config import LearnerConfig  # noqa: E402
from uavtrack.agents.guidance import PursuitGuidance  # noqa: E402
from uavtrack.agents.networks import EnsembleMLP, actor_sizes  # noqa: E402
from uavtrack.config import world_config  # noqa: E402
from uavtrack.env.world import TrackingWorld  # noqa: E402
from uavtrack.onboard import NumpyActor, ShieldedActor  # noqa: E402
from uavtrack.policies.export import actor_sequential, export_actor  # noqa: E402
from uavtrack.policies.load import LoadedPolicy, load_policy  # noqa: E402
from uavtrack.safety import SafetyFilter  # noqa: E402

TARGET_P99_US = 15.0
TARGETS = ("NumpyActor", "onnxruntime")
SHIELDED = "NumpyActor + SafetyFilter"
SHIELDED_BATCHED = "NumpyActor + SafetyFilter (batched N=1)"  # shown, not a target
SHIELDED_NUMBA = "NumpyActor + SafetyFilter (numba)"  # the target's row where numba is installed
SHIELDED_P99_US = 25.0
BASELINE = "torch nn.Sequential"
BOUND = "onnxruntime IOBinding"  # shown, not a target: the plain InferenceSession.run is


def default_policy(seed: int = 0) -> LoadedPolicy:
    """An untrained actor of the default sizes (12, 64, 64, 2), torch's nn.Linear init."""
    sizes = actor_sizes(world_config("cv").obs_dim, 2, LearnerConfig().hidden)
    actor = EnsembleMLP.init(sizes, [torch.Generator().manual_seed(seed)], output="tanh")
    return LoadedPolicy(actor, {}, Path("untrained-default-actor"))


def flown_observations(count: int, first_seed: int = 1_000_000) -> np.ndarray:
    """``count`` observations (count, 1, 12) in flight order: pursuit guidance flying test
    episodes of the final task, one after another."""
    from gymnasium.utils import seeding

    cfg = world_config("obstacles")
    policy, seen, seed = PursuitGuidance(cfg), [], first_seed
    while len(seen) < count:
        world = TrackingWorld(cfg, 1)
        world.reset_world(0, seeding.np_random(seed)[0])
        for _ in range(cfg.max_steps):
            obs = world.observation()
            seen.append(obs.copy())
            world.step(policy(obs))
            if world.collided[0] or world.lost[0]:
                break
        seed += 1
    return np.stack(seen[:count])


def onnx_session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def backends(policy: LoadedPolicy, agent: int, tmp: Path) -> dict[str, Callable[[np.ndarray],
                                                                              np.ndarray]]:
    numpy_actor = NumpyActor.load(export_actor(policy, agent, tmp / "actor"))
    export_actor(policy, agent, tmp / "model", format="onnx")
    session = onnx_session(tmp / "model.onnx")
    net = actor_sequential(policy, agent)
    outputs = ["action"]

    def run_onnx(obs: np.ndarray) -> np.ndarray:
        return session.run(outputs, {"obs": obs})[0]

    # The same session through a binding made once: the input copied into a bound OrtValue,
    # the output written into a bound array (what a control loop can do to save the dict).
    x_bound = np.zeros((1, int(policy.actor.sizes[0])), dtype=np.float32)
    y_bound = np.zeros((1, int(policy.actor.sizes[-1])), dtype=np.float32)
    x_value = ort.OrtValue.ortvalue_from_numpy(x_bound)
    binding = session.io_binding()
    binding.bind_ortvalue_input("obs", x_value)
    binding.bind_ortvalue_output("action", ort.OrtValue.ortvalue_from_numpy(y_bound))

    def run_bound(obs: np.ndarray) -> np.ndarray:
        x_value.update_inplace(obs)
        session.run_with_iobinding(binding)
        return y_bound.copy()

    def run_torch(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.from_numpy(obs)).numpy()

    shielded: dict[str, Callable[[np.ndarray], np.ndarray]] = {}
    if int(policy.actor.sizes[0]) == world_config("obstacles").obs_dim:
        card = export_actor(policy, agent, tmp / "shielded",
                            shield=SafetyFilter.for_world(world_config("obstacles")))
        shielded = {SHIELDED: ShieldedActor.load(card), SHIELDED_BATCHED: batched(card)}
        if has_numba():
            shielded[SHIELDED_NUMBA] = ShieldedActor.load(card, kernel="numba")
    return {"NumpyActor": numpy_actor, "onnxruntime": run_onnx, BOUND: run_bound,
            BASELINE: run_torch, **shielded}


def has_numba() -> bool:
    """Whether the numba kernel can run here (the ``fast`` extra)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def batched(card: Path) -> ShieldedActor:
    """The shielded actor of ``card`` with its filter on the batched path at N = 1 too."""
    actor = ShieldedActor.load(card)
    actor.shield.fast_path = False
    return actor


def check_shielded(card: Path, obs: np.ndarray) -> tuple[float, float]:
    """Fly ``obs`` in order through fresh fast (each kernel) and batched shielded actors of
    ``card``: they must send the same commands and end in the same state, bit for bit.
    Returns the shares of the steps in which the filter had seen points to check and in
    which it searched."""
    slow = batched(card)
    fast = {"numpy": ShieldedActor.load(card)}
    if has_numba():
        fast["numba"] = ShieldedActor.load(card, kernel="numba")
    looked = searched = 0
    for i, o in enumerate(obs):
        sent = slow(o).tobytes()
        for kernel, actor in fast.items():  # raised, not asserted: python -O too
            if actor(o).tobytes() != sent:
                raise AssertionError(f"the filter's fast path ({kernel}) and its batched path "
                                     f"differ at step {i}")
        looked += bool(slow.shield.seen.any())
        searched += bool(slow.shield.clearance[0] < slow.shield.config.margin)
    for kernel, actor in fast.items():
        for name, value in slow.shield.state_arrays().items():
            if value.tobytes() != actor.shield.state_arrays()[name].tobytes():
                raise AssertionError(f"the filter's fast path ({kernel}) and its batched path "
                                     f"end in another {name}")
    return looked / len(obs), searched / len(obs)


def measure(fns: dict[str, Callable[[np.ndarray], np.ndarray]], obs: np.ndarray, calls: int,
            warmup: int, rounds: int) -> dict[str, np.ndarray]:
    """Per-call latencies in microseconds, ``calls`` per backend."""
    n = len(obs)
    for fn in fns.values():
        for i in range(warmup):
            fn(obs[i % n])
    per_round = -(-calls // rounds)
    samples: dict[str, list[np.ndarray]] = {name: [] for name in fns}
    clock = time.perf_counter_ns
    for r in range(rounds):
        for name, fn in fns.items():
            times = np.empty(per_round, dtype=np.int64)
            gc.disable()
            try:
                for i in range(per_round):
                    x = obs[(r * per_round + i) % n]
                    t0 = clock()
                    fn(x)
                    times[i] = clock() - t0
            finally:
                gc.enable()
            samples[name].append(times)
    return {name: np.concatenate(s)[:calls] / 1000.0 for name, s in samples.items()}


def _load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20_000, help="timed calls per backend")
    parser.add_argument("--warmup", type=int, default=2_000, help="untimed calls first")
    parser.add_argument("--rounds", type=int, default=10, help="interleaved rounds")
    parser.add_argument("--run", type=Path, default=None,
                        help="a finished run to take the actor from (default: untrained)")
    parser.add_argument("--agent", type=int, default=0, help="agent of --run (default: 0)")
    return parser.parse_args(argv)


def report(lat: dict[str, np.ndarray]) -> int:
    """The table, the fast path's speed-up and each target's PASS/FAIL; 1 if one failed."""
    base_med, base_p99 = np.median(lat[BASELINE]), np.percentile(lat[BASELINE], 99)
    print("| backend | median us | p99 us | median / baseline | p99 / baseline |")
    print("|---|---:|---:|---:|---:|")
    ok = True
    results = {}
    for name, t in lat.items():
        med, p99 = float(np.median(t)), float(np.percentile(t, 99))
        results[name] = p99
        tag = " (baseline)" if name == BASELINE else ""
        print(f"| {name}{tag} | {med:.2f} | {p99:.2f} | {med / base_med:.3f} | "
              f"{p99 / base_p99:.3f} |")
    if SHIELDED in lat:
        speed_up(lat, SHIELDED, SHIELDED_BATCHED, "fast path over batched N=1")
    if SHIELDED_NUMBA in lat:
        speed_up(lat, SHIELDED_NUMBA, SHIELDED, "numba kernel over the NumPy kernel")
    targets = {name: TARGET_P99_US for name in TARGETS}
    if SHIELDED in results:  # the best kernel installed
        targets[SHIELDED_NUMBA if SHIELDED_NUMBA in results else SHIELDED] = SHIELDED_P99_US
    for name, target in targets.items():
        passed = results[name] <= target
        ok &= passed
        print(f"{'PASS' if passed else 'FAIL'}: {name} p99 {results[name]:.2f} us "
              f"(target <= {target:g} us)")
    if not ok and os.getloadavg()[0] > 1.0:
        print("NOTE: other processes keep the machine busy (load > 1): a p99 measures their "
              "interruptions too; rerun on an otherwise idle machine")
    return 0 if ok else 1


def speed_up(lat: dict[str, np.ndarray], fast: str, slow: str, what: str) -> None:
    """The line of ``fast``'s speed-up over ``slow`` (median, p99) and both p90s."""
    f, s = lat[fast], lat[slow]
    print(f"{SHIELDED}: {what}: median {np.median(s) / np.median(f):.1f}x, p99 "
          f"{np.percentile(s, 99) / np.percentile(f, 99):.1f}x faster; p90 "
          f"{np.percentile(f, 90):.2f} us vs {np.percentile(s, 90):.2f} us")


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # already set once in this process
        torch.set_num_interop_threads(1)
    policy = load_policy(args.run) if args.run is not None else default_policy()
    obs_dim = int(policy.actor.sizes[0])
    obs = np.random.default_rng(0).uniform(-1, 1, (1024, 1, obs_dim)).astype(np.float32)
    if obs_dim == world_config("obstacles").obs_dim:  # the filter needs a flight's order
        obs = flown_observations(1024)
    load_before = _load()
    with tempfile.TemporaryDirectory() as tmp:
        fns = backends(policy, args.agent, Path(tmp))
        shares = None
        if SHIELDED in fns:
            shares = check_shielded(Path(tmp) / "shielded.json", obs)
        reference = fns[BASELINE](obs[:, 0])
        for name, fn in fns.items():  # all three compute the same actor
            if name in (SHIELDED, SHIELDED_BATCHED, SHIELDED_NUMBA):
                continue
            got = np.concatenate([fn(o) for o in obs[:64]])
            np.testing.assert_allclose(got, reference[:64], rtol=0, atol=1e-5, err_msg=name)
        lat = measure(fns, obs, args.calls, args.warmup, args.rounds)

    print(f"batch-1 latency, actor sizes {tuple(policy.actor.sizes)}, {args.calls} calls each "
          f"after {args.warmup} warm-up, 1 thread; numpy {np.__version__}, onnxruntime "
          f"{ort.__version__}, torch {torch.__version__}; load average {load_before} before, "
          f"{_load()} after, {os.cpu_count()} cores")
    if shares is not None:
        print(f"safety filter on the recorded flight: seen points to check in {shares[0]:.1%} "
              f"of the steps, a search for another command in {shares[1]:.1%}")
    return report(lat)


if __name__ == "__main__":
    sys.exit(main())
