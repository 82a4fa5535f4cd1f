"""A saved policy's files read without torch (``pretrained:NAME``, a run or curriculum
directory, a checkpoint's stem or files): the manifest, the size and SHA-256 checks of
:func:`uavtrack.train.checkpoint.load_checkpoint`, the weights as NumPy arrays."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import CheckpointError
from uavtrack.policies.saved import resolve_policy_path

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "is_saved_policy", "read_policy_checkpoint"]

CHECKPOINT_FORMAT = "uavtrack-checkpoint"
CHECKPOINT_VERSION = 1
"""The checkpoint format and the newest version read here: those of
:mod:`uavtrack.train.checkpoint` (tests/test_torchfree.py keeps them equal)."""



def is_saved_policy(path: str | Path) -> bool:
    """``pretrained:NAME`` or a directory (a run, a curriculum): what NumpyPolicy reads."""
    return str(path).startswith("pretrained:") or Path(path).is_dir()


def _verified_weights(manifest_path: Path, record: Any) -> bytes:
    """The weights file a checkpoint manifest names, after its size and SHA-256 checks."""
    where = f"checkpoint {manifest_path}"
    if not isinstance(record, dict) or not all(k in record for k in ("file", "sha256", "size")):
        raise CheckpointError(f"{where}: weights entry needs 'file', 'sha256' and 'size'")
    name = record["file"]
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise CheckpointError(f"{where}: weights file name {name!r} is not a plain file name")
    path = manifest_path.with_name(name)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"weights file {path} of {where} is missing") from None
    if len(data) != record["size"]:
        state = "truncated" if len(data) < record["size"] else "too long"
        raise CheckpointError(f"weights file {path} is {state}: {len(data)} bytes, manifest "
                              f"says {record['size']}")
    if hashlib.sha256(data).hexdigest() != record["sha256"]:
        raise CheckpointError(f"weights file {path}: sha256 checksum mismatch (corrupted)")
    return data


def read_policy_checkpoint(path: str | Path) -> tuple[Path, dict[str, Any],
                                                      dict[str, np.ndarray]]:
    """(manifest path, meta, tensors as float32 NumPy arrays) of a saved policy
    (``pretrained:NAME``, a run or curriculum directory, a checkpoint's stem or files), with
    the checks of :func:`uavtrack.train.checkpoint.load_checkpoint` and without torch."""
    from safetensors.numpy import load as load_bytes

    stem = resolve_policy_path(path)
    for suffix in (".state.safetensors", ".safetensors", ".json"):
        if stem.name.endswith(suffix) and len(stem.name) > len(suffix):
            stem = stem.with_name(stem.name[:-len(suffix)])
            break
    manifest_path = stem.with_name(stem.name + ".json")
    where = f"checkpoint {manifest_path}"
    if not manifest_path.is_file():
        raise CheckpointError(f"{where}: manifest file is missing")
    try:
        manifest = json.loads(manifest_path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{where}: manifest is not readable JSON (truncated?): {e}"
                              ) from None
    if not isinstance(manifest, dict) or manifest.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{where}: not a uavtrack checkpoint (no format "
                              f"{CHECKPOINT_FORMAT!r})")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise CheckpointError(f"{where}: invalid format_version {version!r}")
    if version > CHECKPOINT_VERSION:
        raise CheckpointError(f"{where}: format_version {version} is newer than supported "
                              f"{CHECKPOINT_VERSION}; upgrade uavtrack")
    if not isinstance(manifest.get("meta"), dict):
        raise CheckpointError(f"{where}: manifest lacks its 'meta' object")
    data = _verified_weights(manifest_path, manifest.get("weights"))
    try:
        tensors = load_bytes(data)
    except Exception as e:  # SafetensorError derives from Exception only
        raise CheckpointError(f"weights of {where}: not valid safetensors: {e}") from None
    return manifest_path, manifest["meta"], tensors
