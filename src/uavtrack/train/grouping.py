"""How many agents one batched learner should hold on this machine (docs/model.md §4.7).

Seed batching trains K agents with stacked weights and batched products. On some CPUs the
aggregate rate stops growing, or falls, past some K (the products' working set leaves the
caches, the kernels change). :func:`group_size` measures it once per machine and learner shape
with a short synthetic update benchmark (K = 1, 2, 4, ..., 32, a few seconds of CPU), caches
the answer, and returns the largest K whose aggregate updates per CPU second are within
``TOLERANCE`` of the best measured. The trainer (so curricula and sweep trials too) then trains
a run of more agents than that as groups of at most that many (agents/grouped.py), one after
another inside every step: the worlds, the evaluations and every file of the run are those of
the ungrouped run, and every number is the same, bit for bit, because an agent's run does not
depend on which agents share its learner.

When it applies: off-policy learners (ddpg, mn-ddpg, td3, sac) on the CPU, every agent with
the same kind of exploration noise (the saved noise state is per kind), and more than
``AUTO_MIN`` agents; the automatic choice is never below ``AUTO_MIN`` (so runs of up to that
many agents never measure). PPO, CUDA / MPS runs and smaller runs are left as they are.

Override: ``UAVTRACK_GROUP_SIZE`` = ``auto`` (the default: measured), ``off`` (never split), or
a positive integer N (groups of at most N agents, whatever the run's size).

Cache: ``group_size.json`` in ``$UAVTRACK_CACHE_DIR``, else ``$XDG_CACHE_HOME/uavtrack``, else
``~/.cache/uavtrack``; one entry per machine and learner shape (CPU model and flags, torch
version and threads, algo, hidden sizes, batch size, observation size), written atomically.
Clear it with ``python -m uavtrack.train.grouping --clear`` (or delete the file);
``python -m uavtrack.train.grouping`` shows the measured table and the choice.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import ConfigError, UavtrackError

ENV_VAR = "UAVTRACK_GROUP_SIZE"
CACHE_ENV_VAR = "UAVTRACK_CACHE_DIR"
CACHE_FILE = "group_size.json"
CACHE_VERSION = 1
KS = (1, 2, 4, 8, 16, 32)
"""The group sizes measured."""
TOLERANCE = 0.05
"""The largest K within this fraction of the best aggregate rate is chosen."""
AUTO_MIN = 8
"""The automatic choice is at least this; runs of at most this many agents are not split."""
OBS_DIM, ACT_DIM = 12, 2
WINDOW_S, WINDOWS = 0.1, 6
"""Per K: the best of ``WINDOWS`` interleaved windows of about ``WINDOW_S`` CPU seconds."""


# ------------------------------------------------------------------------- the user's choice
def override() -> int | None:
    """``UAVTRACK_GROUP_SIZE``: None for ``auto`` (or unset), 0 for ``off``, else N >= 1."""
    raw = os.environ.get(ENV_VAR, "").strip().lower()
    if raw in ("", "auto"):
        return None
    if raw in ("off", "0", "none"):
        return 0
    try:
        value = int(raw)
    except ValueError:
        value = -1
    if value < 1:
        raise ConfigError(f"{ENV_VAR} must be 'auto', 'off' or a positive integer, got "
                          f"{os.environ[ENV_VAR]!r}")
    return value


def run_group_size(algos: Sequence[str], noises: Sequence[str], hidden: Sequence[int],
                   batch_size: int, obs_dim: int, device: str) -> int | None:
    """The group size a run of ``len(algos)`` agents trains with, or None: one learner of all
    of them (the run is too small, or not a kind that is grouped, or the user said ``off``)."""
    k = len(algos)
    forced = override()
    if forced == 0 or "ppo" in algos or len(set(noises)) > 1:
        return None
    if forced is not None:
        return forced if forced < k else None
    if k <= AUTO_MIN or not str(device).startswith("cpu"):
        return None
    size = group_size(algos[0], hidden, batch_size, device, obs_dim)
    return size if size < k else None


# ------------------------------------------------------------------------------- the cache
def cache_dir() -> Path:
    """``$UAVTRACK_CACHE_DIR``, else ``$XDG_CACHE_HOME/uavtrack``, else ``~/.cache/uavtrack``."""
    own = os.environ.get(CACHE_ENV_VAR)
    if own:
        return Path(own)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "uavtrack"


def cache_path() -> Path:
    return cache_dir() / CACHE_FILE


def clear_cache() -> bool:
    """Delete the cached measurements; whether there were any."""
    path = cache_path()
    existed = path.exists()
    path.unlink(missing_ok=True)
    return existed


def cpu_identity() -> tuple[str, str]:
    """(CPU model name, sha256 of its sorted flags, 12 hex digits) from /proc/cpuinfo, else
    from :mod:`platform`."""
    import platform

    model, flags = "", ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = " ".join(sorted(value.split()))
    except OSError:
        pass
    model = model or platform.processor() or platform.machine() or "unknown"
    return model, hashlib.sha256(flags.encode()).hexdigest()[:12]


def cache_key(algo: str, hidden: Sequence[int], batch_size: int, device: str,
              obs_dim: int = OBS_DIM) -> str:
    """What the measurement depends on: the machine, torch and the learner's shape."""
    import torch

    model, flags = cpu_identity()
    family = {"mn-ddpg": "ddpg"}.get(algo, algo)  # the same update as ddpg's
    return (f"{model} | flags {flags} | torch {torch.__version__} threads "
            f"{torch.get_num_threads()} | {device} | {family} hidden "
            f"{'x'.join(map(str, hidden))} batch {batch_size} obs {obs_dim}")


def _read_cache() -> dict[str, Any]:
    from uavtrack.storage.files import read_json

    try:
        data = read_json(cache_path())
    except (OSError, UavtrackError):  # missing or damaged: measured again
        return {}
    if not isinstance(data, dict) or data.get("version") != CACHE_VERSION:
        return {}
    entries = data.get("entries")
    return entries if isinstance(entries, dict) else {}


@contextlib.contextmanager
def _locked() -> Iterator[None]:
    """An exclusive flock on the cache's lock file: processes starting together (a sweep's
    trials) measure one after another, and the later ones read the first one's answer."""
    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock (a second measurement is only a waste)
        yield
        return
    fd = os.open(path / (CACHE_FILE + ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def group_size(algo: str, hidden: Sequence[int], batch_size: int, device: str = "cpu",
               obs_dim: int = OBS_DIM) -> int:
    """The group size for this learner shape on this machine: cached, else measured once (a
    few seconds) and cached. At least ``AUTO_MIN``."""
    key = cache_key(algo, hidden, batch_size, device, obs_dim)
    entry = _read_cache().get(key)
    if isinstance(entry, dict) and isinstance(entry.get("group_size"), int):
        return max(AUTO_MIN, int(entry["group_size"]))
    try:
        with _locked():
            entries = _read_cache()
            entry = entries.get(key)
            if not (isinstance(entry, dict) and isinstance(entry.get("group_size"), int)):
                print(f"uavtrack: measuring how many agents one learner should train on this "
                      f"machine (once, a few seconds; cached in {cache_path()})",
                      file=sys.stderr)
                rates = measure(algo, hidden, batch_size, device, obs_dim)
                entry = {"group_size": choose(rates), "rates": {str(k): round(r, 1)
                                                                for k, r in rates.items()},
                         "measured": time.strftime("%Y-%m-%dT%H:%M:%S")}
                entries[key] = entry
                from uavtrack.storage.files import atomic_write_json

                atomic_write_json(cache_path(), {"version": CACHE_VERSION, "entries": entries})
    except OSError:  # an unwritable cache: the answer of this process still holds
        if not isinstance(entry, dict):
            entry = {"group_size": choose(measure(algo, hidden, batch_size, device, obs_dim))}
    return max(AUTO_MIN, int(entry["group_size"]))


# ------------------------------------------------------------------------- the measurement
def choose(rates: dict[int, float], tolerance: float = TOLERANCE) -> int:
    """The largest K whose aggregate rate is within ``tolerance`` of the best."""
    best = max(rates.values())
    return max(k for k, r in rates.items() if r >= (1.0 - tolerance) * best)


def measure(algo: str, hidden: Sequence[int], batch_size: int, device: str = "cpu",
            obs_dim: int = OBS_DIM, ks: Sequence[int] = KS, window_s: float = WINDOW_S,
            windows: int = WINDOWS) -> dict[int, float]:
    """Aggregate agent-updates per CPU second of one learner of K agents, for every K of
    ``ks``: synthetic transitions (no worlds); ``windows`` interleaved rounds, in each a window
    of about ``window_s`` CPU seconds per K (time.process_time: other processes on the cores
    count less, and load that comes and goes falls on every K alike); a K's rate is its best
    window."""
    import torch

    from uavtrack.agents.config import ReplayConfig
    from uavtrack.agents.learners import make_learner

    cfg = ReplayConfig(algo=algo, hidden=tuple(hidden), batch_size=batch_size,
                       buffer_size=4 * batch_size, learning_starts=batch_size)
    rng = np.random.default_rng(0)
    rates = dict.fromkeys(ks, 0.0)
    with torch.random.fork_rng(devices=[]):  # no global stream is touched
        learners = {k: make_learner(obs_dim, ACT_DIM, cfg, list(range(k)), device=device)
                    for k in ks}
        for k, learner in learners.items():
            for _ in range(2 * batch_size):
                obs = rng.standard_normal((k, obs_dim)).astype(np.float32)
                learner.observe(obs, rng.uniform(-1, 1, (k, ACT_DIM)).astype(np.float32),
                                rng.standard_normal(k).astype(np.float32), obs,
                                np.zeros(k, dtype=np.float32))
            for _ in range(5):  # warm-up: allocator, caches
                learner.update()
        for _ in range(windows):
            for k, learner in learners.items():
                n, start = 0, time.process_time()
                while True:
                    learner.update()
                    n += 1
                    spent = time.process_time() - start
                    if spent >= window_s:
                        break
                rates[k] = max(rates[k], n * k / spent)
    return rates


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m uavtrack.train.grouping",
        description="The measured group size of seed batching on this machine (cached).")
    parser.add_argument("--clear", action="store_true", help="delete the cache and exit")
    parser.add_argument("--measure", action="store_true",
                        help="measure again (and cache it) even if cached")
    parser.add_argument("--algo", default="ddpg", choices=("ddpg", "mn-ddpg", "td3", "sac"))
    parser.add_argument("--hidden", default="64,64")
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    if args.clear:
        print(f"{'removed' if clear_cache() else 'no cache at'} {cache_path()}")
        return 0
    import torch

    torch.set_num_threads(args.threads)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    key = cache_key(args.algo, hidden, args.batch_size, "cpu")
    if args.measure:
        with _locked():
            entries = _read_cache()
            entries.pop(key, None)
            from uavtrack.storage.files import atomic_write_json

            atomic_write_json(cache_path(), {"version": CACHE_VERSION, "entries": entries})
    size = group_size(args.algo, hidden, args.batch_size, "cpu")
    entry = _read_cache().get(key, {})
    print(f"# {key}")
    print(f"# cache {cache_path()}, measured {entry.get('measured', '?')}")
    rates = {int(k): float(r) for k, r in (entry.get("rates") or {}).items()}
    if rates:
        k1 = rates.get(1)
        print(f"| {'K':>3} | {'agent-updates / CPU s':>21} | {'x K=1':>6} |")
        print(f"|{'-' * 5}|{'-' * 23}|{'-' * 8}|")
        for k, r in sorted(rates.items()):
            print(f"| {k:>3} | {r:>21,.0f} | {r / k1 if k1 else float('nan'):>6.2f} |")
    print(f"group size: {size} (largest K within {TOLERANCE:.0%} of the best, at least "
          f"{AUTO_MIN}); {ENV_VAR} = {os.environ.get(ENV_VAR, 'auto')}")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
