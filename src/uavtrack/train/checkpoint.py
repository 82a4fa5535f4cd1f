"""Checkpoints as safetensors (weights, optional numpy state) plus a JSON manifest. No pickle.

A checkpoint with stem ``runs/x/ckpt-000100`` is up to three files:

- ``ckpt-000100.safetensors``: the torch tensors (network weights, torch RNG state, ...);
- ``ckpt-000100.state.safetensors``: optional numpy arrays (replay buffer, ...);
- ``ckpt-000100.json``: the manifest: user ``meta``, ``format_version``, sha256 and size of
  each safetensors file, package versions, creation time.

The manifest is written last and is the commit marker: weights without a manifest are an
interrupted save. Loading verifies the manifest, sizes and checksums before parsing anything,
and every problem is a ``CheckpointError`` with a one-line message naming the file.
Overwriting a stem in place is not atomic across the files, but a half-done overwrite fails
its checksum instead of loading mixed data.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import platform
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import safetensors
import safetensors.numpy
import safetensors.torch
import torch

from uavtrack.errors import CheckpointError
from uavtrack.storage.files import atomic_write_bytes, atomic_write_json, to_jsonable

__all__ = [
    "FORMAT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "CheckpointWarning",
    "check_compatible",
    "checkpoint_stem",
    "latest_good_checkpoint",
    "load_checkpoint",
    "numpy_rng_state",
    "restore_numpy_rng",
    "restore_torch_rng",
    "save_checkpoint",
    "torch_rng_state",
]

FORMAT = "uavtrack-checkpoint"
FORMAT_VERSION = 1
WEIGHTS_SUFFIX = ".safetensors"
STATE_SUFFIX = ".state.safetensors"
MANIFEST_SUFFIX = ".json"
DEFAULT_NAME = "checkpoint"


class CheckpointWarning(UserWarning):
    """A damaged checkpoint was skipped."""


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint; ``path`` is its manifest, ``manifest`` the whole parsed JSON."""

    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray] | None
    path: Path
    manifest: dict[str, Any]


def checkpoint_stem(path: str | os.PathLike[str]) -> Path:
    """The stem of a checkpoint given its stem, manifest or either safetensors file."""
    path = Path(path)
    for suffix in (STATE_SUFFIX, WEIGHTS_SUFFIX, MANIFEST_SUFFIX):
        if path.name.endswith(suffix) and len(path.name) > len(suffix):
            return path.with_name(path.name[: -len(suffix)])
    return path


def _with_suffix(stem: Path, suffix: str) -> Path:
    return stem.with_name(stem.name + suffix)


def _versions() -> dict[str, str]:
    try:
        uavtrack_version = importlib.metadata.version("uavtrack")
    except importlib.metadata.PackageNotFoundError:
        uavtrack_version = "dev"
    return {
        "uavtrack": uavtrack_version,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "safetensors": safetensors.__version__,
        "python": platform.python_version(),
    }


def _file_record(path: Path, data: bytes) -> dict[str, Any]:
    return {"file": path.name, "sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}


def _tensor_bytes(tensors: Mapping[str, torch.Tensor]) -> bytes:
    prepared = {}
    for key, value in tensors.items():
        if not isinstance(key, str) or not isinstance(value, torch.Tensor):
            raise TypeError(f"tensors[{key!r}] must be a torch.Tensor under a str key")
        # A private contiguous CPU copy: safetensors refuses views and tensors sharing storage.
        prepared[key] = value.detach().to("cpu").clone(memory_format=torch.contiguous_format)
    return safetensors.torch.save(prepared)


def _array_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    prepared = {}
    for key, value in arrays.items():
        array = np.asarray(value)
        if not isinstance(key, str) or array.dtype.kind not in "biuf":
            raise TypeError(f"arrays[{key!r}] must be a numeric or bool array under a str key")
        # safetensors.numpy copies raw memory from the data pointer: it must be contiguous.
        # (Not np.ascontiguousarray: that turns 0-d arrays into shape (1,).)
        prepared[key] = array if array.flags.c_contiguous else array.copy(order="C")
    try:
        return safetensors.numpy.save(prepared)
    except Exception as exc:  # SafetensorError: a dtype safetensors lacks (e.g. float128)
        raise TypeError(f"arrays cannot be saved as safetensors: {exc}") from exc


def save_checkpoint(
    path: str | os.PathLike[str],
    tensors: Mapping[str, torch.Tensor],
    meta: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Save a checkpoint and return the path of its manifest (``<stem>.json``).

    ``path`` is the stem (``runs/x/ckpt-000100``), one of the checkpoint's file names, or an
    existing directory (stem ``<dir>/checkpoint``). Missing parent directories are created.
    ``meta`` must be JSON-able (numpy values are converted; NaN raises ``ValueError`` before
    anything is written). Files are written atomically, weights first, manifest last.
    """
    path = Path(path)
    stem = path / DEFAULT_NAME if path.is_dir() else checkpoint_stem(path)
    meta_json = to_jsonable(dict(meta), "meta")
    weights_data = _tensor_bytes(tensors)
    state_data = _array_bytes(arrays) if arrays is not None else None

    stem.parent.mkdir(parents=True, exist_ok=True)
    weights_path = _with_suffix(stem, WEIGHTS_SUFFIX)
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": _versions(),
        "weights": _file_record(weights_path, weights_data),
        "state": None,
        "meta": meta_json,
    }
    atomic_write_bytes(weights_path, weights_data)
    state_path = _with_suffix(stem, STATE_SUFFIX)
    if state_data is not None:
        manifest["state"] = _file_record(state_path, state_data)
        atomic_write_bytes(state_path, state_data)
    elif state_path.exists():
        state_path.unlink()  # a stale state file from an earlier save under this stem
    return atomic_write_json(_with_suffix(stem, MANIFEST_SUFFIX), manifest)


def _read_manifest(manifest_path: Path) -> dict[str, Any]:
    where = f"checkpoint {manifest_path}"
    if not manifest_path.is_file():
        weights = _with_suffix(checkpoint_stem(manifest_path), WEIGHTS_SUFFIX)
        hint = " (weights exist: interrupted save?)" if weights.exists() else ""
        raise CheckpointError(f"{where}: manifest file is missing{hint}")
    try:
        manifest = json.loads(manifest_path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(
            f"{where}: manifest is not readable JSON (truncated?): {exc}"
        ) from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise CheckpointError(f"{where}: not a uavtrack checkpoint (no format {FORMAT!r})")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise CheckpointError(f"{where}: invalid format_version {version!r}")
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"{where}: format_version {version} is newer than supported {FORMAT_VERSION}; "
            "upgrade uavtrack"
        )
    missing = [k for k in ("created", "versions", "weights", "state", "meta") if k not in manifest]
    if missing:
        raise CheckpointError(f"{where}: manifest lacks required keys {missing}")
    if not isinstance(manifest["meta"], dict):
        raise CheckpointError(f"{where}: 'meta' is not a JSON object")
    return manifest


def _read_verified(manifest_path: Path, record: Any, role: str) -> tuple[Path, bytes]:
    """Read the file a manifest record names and check its size and sha256."""
    where = f"checkpoint {manifest_path}"
    if not isinstance(record, dict) or not all(k in record for k in ("file", "sha256", "size")):
        raise CheckpointError(f"{where}: {role} entry needs 'file', 'sha256' and 'size'")
    name = record["file"]
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise CheckpointError(f"{where}: {role} file name {name!r} is not a plain file name")
    path = manifest_path.with_name(name)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{role} file {path} of {where} is missing") from None
    except OSError as exc:
        raise CheckpointError(f"{role} file {path}: cannot read: {exc}") from exc
    if len(data) != record["size"]:
        state = "truncated" if len(data) < record["size"] else "too long"
        raise CheckpointError(
            f"{role} file {path} is {state}: {len(data)} bytes, manifest says {record['size']}"
        )
    if hashlib.sha256(data).hexdigest() != record["sha256"]:
        raise CheckpointError(f"{role} file {path}: sha256 checksum mismatch (corrupted)")
    return path, data


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Load and verify a checkpoint given its stem, manifest or a safetensors file.

    Raises ``CheckpointError`` (one line, naming the file) for a missing file, unreadable or
    foreign manifest, newer ``format_version``, truncated file, checksum mismatch or
    unparsable safetensors data. Uses no pickle.
    """
    manifest_path = _with_suffix(checkpoint_stem(path), MANIFEST_SUFFIX)
    manifest = _read_manifest(manifest_path)

    weights_path, data = _read_verified(manifest_path, manifest["weights"], "weights")
    try:
        tensors = safetensors.torch.load(data)
    except Exception as exc:  # SafetensorError derives from Exception only
        raise CheckpointError(f"weights file {weights_path}: not valid safetensors: {exc}") from exc

    arrays = None
    if manifest["state"] is not None:
        state_path, data = _read_verified(manifest_path, manifest["state"], "state")
        try:
            arrays = safetensors.numpy.load(data)
        except Exception as exc:
            raise CheckpointError(f"state file {state_path}: not valid safetensors: {exc}") from exc
    return Checkpoint(tensors, manifest["meta"], arrays, manifest_path, manifest)


def check_compatible(
    meta: Mapping[str, Any] | Checkpoint,
    expected: Mapping[str, Any],
    *,
    checkpoint: str | None = None,
    against: str = "the environment",
) -> None:
    """Raise ``CheckpointError`` unless ``meta`` has every key of ``expected`` with an equal value.

    Values are compared as JSON (tuples equal lists, numpy ints equal ints). ``checkpoint`` and
    ``against`` name the two sides in the message, e.g. ``against="environment uavtrack/CV-v0"``
    gives "checkpoint ckpt.json has obs_dim 14 but environment uavtrack/CV-v0 has 12".
    """
    if isinstance(meta, Checkpoint):
        checkpoint = checkpoint or str(meta.path)
        meta = meta.meta
    name = f"checkpoint {checkpoint}" if checkpoint else "checkpoint"
    problems = []
    for key, want in expected.items():
        want = to_jsonable(want, key)
        if key not in meta:
            problems.append(f"{name} has no {key} but {against} has {want!r}")
        elif (have := to_jsonable(meta[key], key)) != want:
            problems.append(f"{name} has {key} {have!r} but {against} has {want!r}")
    if problems:
        raise CheckpointError("; ".join(problems))


def _natural_key(name: str) -> list[tuple[int, int | str]]:
    return [(1, int(p)) if p.isdigit() else (0, p) for p in re.split(r"(\d+)", name) if p]


def latest_good_checkpoint(
    directory: str | os.PathLike[str], pattern: str = "ckpt-*"
) -> Checkpoint | None:
    """The newest checkpoint in ``directory`` whose stem matches the glob ``pattern`` and that
    loads cleanly, or None (also for a directory that does not exist).

    "Newest" is by name in natural order (``ckpt-99`` < ``ckpt-100``), not by mtime, which
    copies and coarse clocks make unreliable. Damaged or incomplete checkpoints are skipped
    with a ``CheckpointWarning`` naming the file.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return None
    stems = set()
    for suffix in (MANIFEST_SUFFIX, WEIGHTS_SUFFIX):
        for file in directory.glob(pattern + suffix):
            if file.is_file() and not file.name.startswith("."):  # skip atomic-write temps
                stems.add(checkpoint_stem(file))
    for stem in sorted(stems, key=lambda s: _natural_key(s.name), reverse=True):
        try:
            return load_checkpoint(stem)
        except CheckpointError as exc:
            warnings.warn(f"skipping damaged checkpoint: {exc}", CheckpointWarning, stacklevel=2)
    return None


# --- RNG state -------------------------------------------------------------------------------

_BIT_GENERATORS = {"PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"}
_ARRAY_TAG = "__ndarray__"


def _encode_state(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return {_ARRAY_TAG: value.tolist(), "dtype": value.dtype.str}
    if isinstance(value, dict):
        return {k: _encode_state(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _decode_state(value: Any) -> Any:
    if isinstance(value, dict):
        if _ARRAY_TAG in value:
            return np.asarray(value[_ARRAY_TAG], dtype=np.dtype(value["dtype"]))
        return {k: _decode_state(v) for k, v in value.items()}
    return value


_SEED_SEQ = "seed_seq"


def numpy_rng_state(gen: np.random.Generator) -> dict[str, Any]:
    """The exact state of ``gen`` as JSON-able data (big ints stay Python ints, which JSON
    stores exactly; arrays are tagged with their dtype), with its seed sequence: what
    ``gen.spawn`` draws children from (the 3D worlds' simulator noise), which the bit
    generator's state does not hold."""
    state = _encode_state(gen.bit_generator.state)
    seq = gen.bit_generator.seed_seq
    if isinstance(seq, np.random.SeedSequence):
        state[_SEED_SEQ] = {"entropy": seq.entropy, "spawn_key": list(seq.spawn_key),
                            "pool_size": seq.pool_size,
                            "n_children_spawned": seq.n_children_spawned}
    return state


def restore_numpy_rng(state: Mapping[str, Any]) -> np.random.Generator:
    """A new Generator in exactly the state ``numpy_rng_state`` recorded."""
    name = state.get("bit_generator") if isinstance(state, Mapping) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(f"unsupported numpy bit generator state: {name!r}")
    state = dict(state)
    seq = state.pop(_SEED_SEQ, None)  # absent in checkpoints from before it was kept
    try:
        bit_generator = getattr(np.random, name)(
            None if seq is None else np.random.SeedSequence(
                seq["entropy"], spawn_key=tuple(seq["spawn_key"]), pool_size=seq["pool_size"],
                n_children_spawned=seq["n_children_spawned"]))
        bit_generator.state = _decode_state(state)
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"invalid {name} state: {exc}") from exc
    return np.random.Generator(bit_generator)


def torch_rng_state(gen: torch.Generator | None = None) -> torch.Tensor:
    """The CPU generator's state (default: the global one) as a uint8 tensor, to be saved
    among a checkpoint's tensors."""
    return (gen.get_state() if gen is not None else torch.get_rng_state()).clone()


def restore_torch_rng(state: torch.Tensor, gen: torch.Generator | None = None) -> None:
    """Put ``state`` (from ``torch_rng_state``) back into ``gen`` or the global CPU generator."""
    if not isinstance(state, torch.Tensor) or state.dtype != torch.uint8 or state.dim() != 1:
        raise ValueError("torch RNG state must be a 1-D uint8 tensor")
    state = state.to("cpu").contiguous()
    if gen is not None:
        gen.set_state(state)
    else:
        torch.set_rng_state(state)
