import csv
import errno
import json
import os
import stat
import sys
import tempfile

import numpy as np
import pytest

from uavtrack.storage import files as uio


def _entries(directory):
    return sorted(p.name for p in directory.iterdir())


def test_atomic_write_bytes_creates_and_replaces(tmp_path):
    target = tmp_path / "f.bin"
    assert uio.atomic_write_bytes(target, b"one") == target
    assert target.read_bytes() == b"one"
    uio.atomic_write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    assert _entries(tmp_path) == ["f.bin"]


@pytest.mark.parametrize("failing", ["replace", "fsync", "write"])
def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path, monkeypatch, failing):
    target = tmp_path / "metrics.json"
    target.write_bytes(b"old content")

    def boom(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    if failing == "write":
        monkeypatch.setattr(tempfile, "NamedTemporaryFile", _failing_tempfile_factory(boom))
    else:
        monkeypatch.setattr(uio.os, failing, boom)
    with pytest.raises(OSError, match="metrics.json") as info:
        uio.atomic_write_bytes(target, b"new content that never lands")
    assert info.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert target.read_bytes() == b"old content"
    assert _entries(tmp_path) == ["metrics.json"]


def _failing_tempfile_factory(boom):
    """A NamedTemporaryFile whose write() fails after writing part of the data."""
    real = tempfile.NamedTemporaryFile

    def factory(*args, **kwargs):
        handle = real(*args, **kwargs)

        class Half:
            name = handle.name

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                handle.close()

            def write(self, data):
                handle.write(data[: len(data) // 2])
                handle.flush()
                boom()

            def __getattr__(self, attr):
                return getattr(handle, attr)

        return Half()

    return factory


def test_interrupt_mid_write_is_reraised_and_cleaned_up(tmp_path, monkeypatch):
    target = tmp_path / "f.txt"
    target.write_text("old")

    def interrupt(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(uio.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        uio.atomic_write_text(target, "new")
    monkeypatch.undo()
    assert target.read_text() == "old"
    assert _entries(tmp_path) == ["f.txt"]


def test_missing_directory_raises_file_not_found_naming_path(tmp_path):
    target = tmp_path / "no" / "such" / "dir.json"
    with pytest.raises(FileNotFoundError, match="dir.json"):
        uio.atomic_write_json(target, {"a": 1})


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX modes")
def test_file_mode_is_normal_not_tempfile_0600(tmp_path):
    target = tmp_path / "f.txt"
    uio.atomic_write_text(target, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    target.chmod(0o640)
    uio.atomic_write_text(target, "y")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_atomic_write_json_format_and_numpy(tmp_path):
    target = tmp_path / "m.json"
    obj = {
        "b": np.float32(0.5),
        "a": {"z": np.int64(3), "y": np.arange(3), "x": (1, 2.5)},
        "flag": np.bool_(True),
        "path": tmp_path,
        7: None,
    }
    uio.atomic_write_json(target, obj)
    text = target.read_text()
    assert text.endswith("\n")
    assert text == json.dumps(json.loads(text), sort_keys=True, indent=2) + "\n"
    assert json.loads(text) == {
        "7": None,
        "a": {"x": [1, 2.5], "y": [0, 1, 2], "z": 3},
        "b": 0.5,
        "flag": True,
        "path": str(tmp_path),
    }


@pytest.mark.parametrize(
    ("obj", "where"),
    [
        ({"train": {"lr": float("nan")}}, "train.lr"),
        ({"returns": [1.0, float("inf")]}, r"returns\[1\]"),
        ({"arr": np.array([[0.0, 1.0], [np.nan, 2.0]])}, r"arr\[1\]\[0\]"),
        ({"x": np.float64("-inf")}, "x"),
    ],
)
def test_json_non_finite_raises_naming_key_and_keeps_file(tmp_path, obj, where):
    target = tmp_path / "m.json"
    target.write_text("{}")
    with pytest.raises(ValueError, match=where):
        uio.atomic_write_json(target, obj)
    assert target.read_text() == "{}"
    assert _entries(tmp_path) == ["m.json"]


def test_json_unsupported_type_raises_type_error(tmp_path):
    with pytest.raises(TypeError, match="cfg.fn"):
        uio.atomic_write_json(tmp_path / "m.json", {"cfg": {"fn": print}})


HEADER = ["episode", "return", "success"]


def test_csv_writer_flush_rewrites_complete_file(tmp_path):
    target = tmp_path / "metrics.csv"
    with uio.AtomicCsvWriter(target, HEADER) as writer:
        writer.append([0, -12.5, False])
        writer.flush()
        assert uio.read_csv(target) == (HEADER, [["0", "-12.5", "0"]])
        writer.append({"success": np.bool_(True), "episode": np.int64(1), "return": 0.1})
        assert len(writer) == 2
    with open(target, newline="") as f:
        assert list(csv.reader(f)) == [HEADER, ["0", "-12.5", "0"], ["1", "0.1", "1"]]


def test_csv_writer_rejects_bad_rows(tmp_path):
    writer = uio.AtomicCsvWriter(tmp_path / "m.csv", HEADER)
    with pytest.raises(ValueError, match="3"):
        writer.append([1, 2])
    with pytest.raises(ValueError, match="missing"):
        writer.append({"episode": 1, "return": 2.0})
    with pytest.raises(ValueError, match="unique"):
        uio.AtomicCsvWriter(tmp_path / "m.csv", ["a", "a"])


def test_csv_failed_flush_leaves_previous_complete_file(tmp_path, monkeypatch):
    target = tmp_path / "metrics.csv"
    writer = uio.AtomicCsvWriter(target, HEADER)
    writer.append([0, 1.0, True])
    writer.flush()
    writer.append([1, 2.0, True])

    def boom(*args):
        raise OSError(errno.EIO, "I/O error")

    monkeypatch.setattr(uio.os, "replace", boom)
    with pytest.raises(OSError, match="metrics.csv"):
        writer.flush()
    monkeypatch.undo()
    assert uio.read_csv(target) == (HEADER, [["0", "1.0", "1"]])
    assert _entries(tmp_path) == ["metrics.csv"]
    writer.flush()  # the rows were kept: a later flush writes them
    assert len(uio.read_csv(target)[1]) == 2


def test_append_csv_rows_accumulates_and_checks_header(tmp_path):
    target = tmp_path / "metrics.csv"
    uio.append_csv_rows(target, HEADER, [[0, 1.0, True]])
    uio.append_csv_rows(target, HEADER, [[1, 2.0, False], [2, 3.0, True]])
    assert uio.read_csv(target) == (
        HEADER,
        [["0", "1.0", "1"], ["1", "2.0", "0"], ["2", "3.0", "1"]],
    )
    with pytest.raises(ValueError, match="header"):
        uio.append_csv_rows(target, ["episode", "return"], [[3, 4.0]])


def test_csv_writer_without_resume_starts_fresh(tmp_path):
    target = tmp_path / "metrics.csv"
    uio.append_csv_rows(target, HEADER, [[0, 1.0, True]])
    writer = uio.AtomicCsvWriter(target, ["a"])
    writer.flush()
    assert uio.read_csv(target) == (["a"], [])
