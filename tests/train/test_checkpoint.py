import json
import pickle
import warnings

import numpy as np
import pytest
import torch

from uavtrack.storage import files as uio
from uavtrack.train import checkpoint as ck
from uavtrack.train.checkpoint import CheckpointError


def _tensors():
    g = torch.Generator().manual_seed(0)
    return {
        "actor.0.weight": torch.randn(64, 12, generator=g),
        "actor.0.bias": torch.randn(64, generator=g, dtype=torch.float64),
        "critic.steps": torch.tensor(123456789012, dtype=torch.int64),
        "mask": torch.tensor([True, False, True]),
        "half": torch.randn(5, generator=g).to(torch.bfloat16),
        "transposed": torch.randn(3, 4, generator=g).t(),  # non-contiguous view
        "rng": torch.Generator().manual_seed(1).get_state(),
    }


def _arrays():
    return {
        "obs": np.arange(12.0).reshape(3, 4),
        "n": np.array(3),  # 0-d
        "act_t": np.arange(6, dtype=np.float32).reshape(2, 3).T,  # non-contiguous
        "big_endian": np.arange(4, dtype=">i4"),
        "done": np.array([True, False]),
    }


META = {"algo": "mn-ddpg", "obs_dim": 12, "act_dim": 2, "hidden": [64, 64], "episode": 100}


def _save(stem, **kwargs):
    arrays = kwargs.pop("arrays", _arrays())
    return ck.save_checkpoint(stem, _tensors(), META, arrays=arrays, **kwargs)


def test_round_trip_is_bit_exact(tmp_path):
    manifest = _save(tmp_path / "ckpt-000100")
    assert manifest == tmp_path / "ckpt-000100.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ckpt-000100.json",
        "ckpt-000100.safetensors",
        "ckpt-000100.state.safetensors",
    ]
    loaded = ck.load_checkpoint(manifest)
    original = _tensors()
    assert loaded.tensors.keys() == original.keys()
    for key, tensor in original.items():
        got = loaded.tensors[key]
        assert got.dtype == tensor.dtype and got.shape == tensor.shape, key
        bits = tensor.contiguous().reshape(-1).view(torch.uint8)
        assert torch.equal(got.reshape(-1).view(torch.uint8), bits), key
    assert loaded.meta == META
    assert loaded.arrays is not None and loaded.arrays.keys() == _arrays().keys()
    for key, array in _arrays().items():
        got = loaded.arrays[key]
        assert got.shape == array.shape and got.dtype == array.dtype.newbyteorder("="), key
        np.testing.assert_array_equal(got, array)
    assert loaded.path == manifest


def test_manifest_contents(tmp_path):
    manifest_path = _save(tmp_path / "c")
    manifest = json.loads(manifest_path.read_text())
    assert manifest["format"] == "uavtrack-checkpoint"
    assert manifest["format_version"] == ck.FORMAT_VERSION
    assert set(manifest["versions"]) >= {"uavtrack", "torch", "numpy", "python"}
    assert manifest["weights"]["file"] == "c.safetensors"
    import hashlib

    data = (tmp_path / "c.safetensors").read_bytes()
    assert manifest["weights"]["sha256"] == hashlib.sha256(data).hexdigest()
    assert manifest["state"]["file"] == "c.state.safetensors"
    assert manifest["meta"] == META
    assert manifest["created"].endswith("+00:00")


@pytest.mark.parametrize("name", ["c", "c.json", "c.safetensors", "c.state.safetensors"])
def test_load_accepts_stem_or_any_file(tmp_path, name):
    _save(tmp_path / "c")
    assert ck.load_checkpoint(tmp_path / name).meta == META


def test_save_into_directory_and_without_arrays(tmp_path):
    manifest = ck.save_checkpoint(tmp_path, {"w": torch.ones(2)}, {"k": 1})
    assert manifest == tmp_path / "checkpoint.json"
    loaded = ck.load_checkpoint(tmp_path / "checkpoint")
    assert loaded.arrays is None
    assert not (tmp_path / "checkpoint.state.safetensors").exists()


def test_resave_without_arrays_removes_stale_state(tmp_path):
    _save(tmp_path / "c")
    ck.save_checkpoint(tmp_path / "c", {"w": torch.ones(2)}, {})
    assert ck.load_checkpoint(tmp_path / "c").arrays is None
    assert not (tmp_path / "c.state.safetensors").exists()


def test_non_finite_meta_raises_before_writing(tmp_path):
    with pytest.raises(ValueError, match="meta.lr"):
        ck.save_checkpoint(tmp_path / "c", {"w": torch.ones(1)}, {"lr": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_truncated_weights(tmp_path):
    _save(tmp_path / "c")
    weights = tmp_path / "c.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"c\.safetensors is truncated"):
        ck.load_checkpoint(tmp_path / "c")


def test_flipped_byte_is_checksum_error(tmp_path):
    _save(tmp_path / "c")
    weights = tmp_path / "c.safetensors"
    data = bytearray(weights.read_bytes())
    data[-3] ^= 0x01
    weights.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"c\.safetensors.*checksum mismatch"):
        ck.load_checkpoint(tmp_path / "c")


def test_corrupted_state_file(tmp_path):
    _save(tmp_path / "c")
    state = tmp_path / "c.state.safetensors"
    data = bytearray(state.read_bytes())
    data[10] ^= 0xFF
    state.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"c\.state\.safetensors.*checksum"):
        ck.load_checkpoint(tmp_path / "c")


def test_manifest_sha_mismatch(tmp_path):
    manifest_path = _save(tmp_path / "c")
    manifest = json.loads(manifest_path.read_text())
    manifest["weights"]["sha256"] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        ck.load_checkpoint(manifest_path)


def test_missing_manifest(tmp_path):
    _save(tmp_path / "c")
    (tmp_path / "c.json").unlink()
    with pytest.raises(CheckpointError, match=r"c\.json.*missing.*interrupted save"):
        ck.load_checkpoint(tmp_path / "c.safetensors")
    with pytest.raises(CheckpointError, match=r"nothing\.json.*missing"):
        ck.load_checkpoint(tmp_path / "nothing")


def test_missing_weights(tmp_path):
    _save(tmp_path / "c")
    (tmp_path / "c.safetensors").unlink()
    with pytest.raises(CheckpointError, match=r"c\.safetensors.*missing"):
        ck.load_checkpoint(tmp_path / "c")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: m.pop("format"), "not a uavtrack checkpoint"),
        (lambda m: m.update(format_version=ck.FORMAT_VERSION + 1), "newer"),
        (lambda m: m.update(format_version="1"), "invalid format_version"),
        (lambda m: m.pop("meta"), "required keys"),
        (lambda m: m["weights"].update(file="../c.safetensors"), "plain file name"),
        (lambda m: m["weights"].pop("size"), "weights entry"),
    ],
)
def test_bad_manifest(tmp_path, edit, message):
    manifest_path = _save(tmp_path / "c")
    manifest = json.loads(manifest_path.read_text())
    edit(manifest)
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match=message) as info:
        ck.load_checkpoint(manifest_path)
    assert "c.json" in str(info.value) and "\n" not in str(info.value)


def test_truncated_or_foreign_json(tmp_path):
    manifest_path = _save(tmp_path / "c")
    text = manifest_path.read_text()
    manifest_path.write_text(text[: len(text) // 2])
    with pytest.raises(CheckpointError, match=r"c\.json.*not readable JSON"):
        ck.load_checkpoint(manifest_path)
    manifest_path.write_text("[1, 2]")
    with pytest.raises(CheckpointError, match="not a uavtrack checkpoint"):
        ck.load_checkpoint(manifest_path)


def test_load_never_unpickles(tmp_path, monkeypatch):
    _save(tmp_path / "c")

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle used")

    for module, name in [(pickle, "load"), (pickle, "loads"), (torch, "load")]:
        monkeypatch.setattr(module, name, forbidden)
    monkeypatch.setattr(pickle, "Unpickler", forbidden)
    assert ck.load_checkpoint(tmp_path / "c").meta == META


def test_check_compatible(tmp_path):
    loaded = ck.load_checkpoint(_save(tmp_path / "ckpt"))
    ck.check_compatible(loaded, {"obs_dim": np.int64(12), "hidden": (64, 64)})
    with pytest.raises(CheckpointError) as info:
        ck.check_compatible(
            {"obs_dim": 14, "act_dim": 2},
            {"obs_dim": 12, "act_dim": 2},
            checkpoint="ckpt-000100",
            against="environment uavtrack/CV-v0",
        )
    assert str(info.value) == (
        "checkpoint ckpt-000100 has obs_dim 14 but environment uavtrack/CV-v0 has 12"
    )
    with pytest.raises(CheckpointError, match=r"ckpt\.json has no layout.*; .*hidden \[64, 64\]"):
        ck.check_compatible(loaded, {"layout": "rich", "hidden": [256, 256]})


def _write_ckpts(directory, episodes):
    for episode in episodes:
        ck.save_checkpoint(directory / f"ckpt-{episode}", {"w": torch.ones(1)}, {"ep": episode})


def test_latest_good_checkpoint_skips_corrupted_newest(tmp_path):
    _write_ckpts(tmp_path, ["000100", "000200", "000300"])
    weights = tmp_path / "ckpt-000300.safetensors"
    weights.write_bytes(weights.read_bytes()[:-4])
    with pytest.warns(ck.CheckpointWarning, match=r"ckpt-000300\.safetensors"):
        best = ck.latest_good_checkpoint(tmp_path, "ckpt-*")
    assert best is not None and best.meta == {"ep": "000200"}


def test_latest_good_checkpoint_natural_order_and_incomplete_save(tmp_path):
    _write_ckpts(tmp_path, ["99", "100"])
    # An interrupted save: weights written, manifest (the commit marker) not yet.
    ck.save_checkpoint(tmp_path / "ckpt-101", {"w": torch.ones(1)}, {})
    (tmp_path / "ckpt-101.json").unlink()
    (tmp_path / "other.json").write_text("{}")  # does not match the pattern: ignored
    with pytest.warns(ck.CheckpointWarning, match="ckpt-101"):
        best = ck.latest_good_checkpoint(tmp_path)
    assert best is not None and best.meta == {"ep": "100"}


def test_latest_good_checkpoint_none(tmp_path):
    assert ck.latest_good_checkpoint(tmp_path) is None
    assert ck.latest_good_checkpoint(tmp_path / "missing") is None
    _write_ckpts(tmp_path, ["1"])
    (tmp_path / "ckpt-1.safetensors").write_bytes(b"")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert ck.latest_good_checkpoint(tmp_path) is None
    assert len(caught) == 1


@pytest.mark.parametrize("bit_generator", ["PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"])
def test_numpy_rng_round_trip_through_json(tmp_path, bit_generator):
    gen = np.random.Generator(getattr(np.random, bit_generator)(12345))
    gen.normal(size=3)
    gen.integers(0, 2**32, size=3, dtype=np.uint32)  # leaves a buffered 32-bit half
    uio.atomic_write_json(tmp_path / "rng.json", {"rng": ck.numpy_rng_state(gen)})
    restored = ck.restore_numpy_rng(json.loads((tmp_path / "rng.json").read_text())["rng"])
    for draw in (
        lambda g: g.integers(0, 2**32, size=5, dtype=np.uint32),
        lambda g: g.random(7),
        lambda g: g.normal(size=7),
        lambda g: g.integers(0, 10**18, size=4),
        lambda g: g.spawn(2)[1].random(3),  # children come from the seed sequence
    ):
        np.testing.assert_array_equal(draw(restored), draw(gen))


def test_numpy_rng_state_from_before_seed_sequences_still_loads():
    gen = np.random.default_rng(3)
    old = {k: v for k, v in ck.numpy_rng_state(gen).items() if k != "seed_seq"}
    np.testing.assert_array_equal(ck.restore_numpy_rng(old).random(4), gen.random(4))


def test_numpy_rng_state_keeps_128_bit_ints_exact():
    gen = np.random.default_rng(2**127 + 12345)
    state = json.loads(json.dumps(ck.numpy_rng_state(gen)))
    assert state["state"]["state"] == gen.bit_generator.state["state"]["state"]
    assert state["state"]["state"] > 2**64


def test_restore_numpy_rng_rejects_unknown():
    with pytest.raises(ValueError, match="unsupported"):
        ck.restore_numpy_rng({"bit_generator": "os.system"})
    with pytest.raises(ValueError, match="invalid PCG64"):
        ck.restore_numpy_rng({"bit_generator": "PCG64", "state": {}})


def test_torch_rng_round_trip_through_checkpoint(tmp_path):
    gen = torch.Generator().manual_seed(7)
    torch.rand(3, generator=gen)
    ck.save_checkpoint(tmp_path / "c", {"torch_rng": ck.torch_rng_state(gen)}, {})
    expected = torch.rand(5, generator=gen)
    other = torch.Generator().manual_seed(0)
    ck.restore_torch_rng(ck.load_checkpoint(tmp_path / "c").tensors["torch_rng"], other)
    assert torch.equal(torch.rand(5, generator=other), expected)


def test_torch_global_rng_round_trip():
    state = ck.torch_rng_state()
    expected = torch.rand(4)
    ck.restore_torch_rng(state)
    assert torch.equal(torch.rand(4), expected)
    with pytest.raises(ValueError, match="uint8"):
        ck.restore_torch_rng(state.float())
