"""Animations of one test episode (uavtrack.animate, `uavtrack animate`): GIF frames, shape and
bytes; pursuit and a trained run; one-line errors (exit 2) for MP4 without an encoder, an
unknown extension and a missing imageio."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import sys

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import TINY_RUN_TOML

from uavtrack import animate
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.animate import animate_episode, frame_count, frame_steps, record_episode
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.errors import UsageError
from uavtrack.evaluation import TEST_SEED_OFFSET

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(autouse=True, scope="module")
def _torch_state():
    # `uavtrack train` (the tiny run) switches oneDNN off and flushes denormals, process-wide:
    # put both back for the test modules that follow (as tests/cli/test_cli.py does).
    import torch

    mkldnn = torch.backends.mkldnn.enabled
    yield
    torch.backends.mkldnn.enabled = mkldnn
    torch.set_flush_denormal(False)

SHORT = "[world]\nmax_steps = 30\n"
TINY = TINY_RUN_TOML.replace("final_eval_episodes = 3", "final_eval_episodes = 2").replace(
    "checkpoint_interval = 30", "checkpoint_interval = 1000")


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("uavtrack animate: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "short.toml"
    path.write_text(SHORT)
    return path


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A two-agent run trained for two 20-step episodes."""
    root = tmp_path_factory.mktemp("anim")
    (root / "tiny.toml").write_text(TINY)
    run_dir = root / "run"
    rc, _, err = _main(["train", "--task", "cv", "--episodes", "2", "--seeds", "0,1",
                        "--config", str(root / "tiny.toml"), "--out", str(run_dir),
                        "--no-progress"])
    assert rc == 0, err
    return run_dir


# --------------------------------------------------------------------------- frames, API
def test_frame_steps_cover_the_episode_and_end_on_its_last_step():
    assert frame_steps(10, 4) == [0, 4, 8, 10]
    assert frame_steps(8, 4) == [0, 4, 8]
    assert frame_steps(0, 3) == [0]
    for steps in range(0, 30):
        for every in (1, 2, 3, 7):
            assert len(frame_steps(steps, every)) == frame_count(steps, every)
            assert len(frame_steps(steps, every)) == math.ceil(steps / every) + 1
    with pytest.raises(UsageError):
        frame_steps(5, 0)


def test_pursuit_gif_frames_shape_and_deterministic_bytes(tmp_path):
    cfg = world_config("obstacles").replace(max_steps=40)
    policy = PursuitGuidance(cfg)
    trace = record_episode(policy, cfg, TEST_SEED_OFFSET)
    assert 1 <= trace.steps <= 40 and len(trace.distance) == trace.steps + 1
    first = animate_episode(policy, cfg, TEST_SEED_OFFSET, tmp_path / "a.gif", every=3)
    assert first == tmp_path / "a.gif"
    frames = iio.imread(first)
    assert frames.shape == (math.ceil(trace.steps / 3) + 1, 240, 480, 3)
    assert frames.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])  # the world moves
    again = animate_episode(policy, cfg, TEST_SEED_OFFSET, tmp_path / "b.gif", every=3)
    assert again.read_bytes() == first.read_bytes()  # same seed, same bytes
    other = animate_episode(policy, cfg, TEST_SEED_OFFSET + 1, tmp_path / "c.gif", every=3)
    assert other.read_bytes() != first.read_bytes()


def test_api_refuses_a_bad_agent_before_flying(tmp_path):
    cfg = world_config("cv").replace(max_steps=5)
    with pytest.raises(UsageError, match="agent must be in 0..0"):
        animate_episode(PursuitGuidance(cfg), cfg, path=tmp_path / "a.gif", agent=1)
    assert not (tmp_path / "a.gif").exists()


# ------------------------------------------------------------------------- command line
def test_cli_pursuit_writes_a_gif(tmp_path, short_toml):
    out = tmp_path / "sub" / "episode.gif"
    rc, stdout, err = _main(["animate", "pursuit", "--task", "obstacles", "--config",
                             str(short_toml), "--out", str(out), "--every", "4", "--fps", "10"])
    assert rc == 0, err
    assert f"wrote {out}" in stdout
    assert out.read_bytes()[:6] == b"GIF89a"
    frames = iio.imread(out)
    assert frames.shape[1:] == (240, 480, 3) and 2 <= len(frames) <= 30 // 4 + 2
    meta = iio.immeta(out, index=0)
    assert meta.get("duration") == 100  # ms per frame at 10 fps


def test_cli_trained_run_agent_1(tiny_run, tmp_path):
    rc, stdout, err = _main(["evaluate", str(tiny_run), "--episodes", "1", "--json"])
    assert rc == 0, err
    steps = int(json.loads(stdout)["per_agent"]["length"][1])
    out = tmp_path / "run.gif"
    rc, _, err = _main(["animate", str(tiny_run), "--agent", "1", "--every", "3",
                        "--out", str(out)])
    assert rc == 0, err
    assert len(iio.imread(out)) == math.ceil(steps / 3) + 1
    rc, _, err = _main(["animate", str(tiny_run), "--agent", "2", "--out", str(out)])
    assert rc == 2 and "--agent must be in 0..1" in _one_line_error(err)


def test_cli_mp4_without_an_encoder_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(animate, "_has_mp4_encoder", lambda: False)
    rc, stdout, err = _main(["animate", "pursuit", "--out", str(tmp_path / "e.mp4")])
    assert rc == 2 and stdout == ""
    assert "pip install imageio-ffmpeg" in _one_line_error(err)
    assert not (tmp_path / "e.mp4").exists()


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None,
                    reason="no MP4 encoder (imageio-ffmpeg) installed")
def test_cli_mp4_with_an_encoder(tmp_path, short_toml):
    out = tmp_path / "e.mp4"
    rc, _, err = _main(["animate", "pursuit", "--config", str(short_toml), "--every", "4",
                        "--out", str(out)])
    assert rc == 0, err
    assert out.stat().st_size > 0


@pytest.mark.parametrize("name", ["episode.avi", "episode", "episode.png"])
def test_cli_unknown_extension_is_a_one_line_error(tmp_path, name):
    rc, stdout, err = _main(["animate", "pursuit", "--out", str(tmp_path / name)])
    assert rc == 2 and stdout == ""
    assert "unknown animation format" in _one_line_error(err)
    assert not (tmp_path / name).exists()


def test_cli_without_imageio_names_pip_install_imageio(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)  # import imageio raises ImportError
    monkeypatch.setitem(sys.modules, "imageio.v3", None)
    rc, stdout, err = _main(["animate", "pursuit", "--out", str(tmp_path / "e.gif")])
    assert rc == 2 and stdout == ""
    assert "pip install imageio" in _one_line_error(err)
    assert not (tmp_path / "e.gif").exists()


def test_cli_negative_seed_is_refused(tmp_path):
    """An argument error, as for every seed option (the seed's range: uavtrack.limits)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
        main(["animate", "pursuit", "--seed", "-1", "--out", str(tmp_path / "e.gif")])
    assert exit_.value.code == 2
    assert "--seed: expected a non-negative seed, got '-1'" in _one_line_error(err.getvalue())
    assert not (tmp_path / "e.gif").exists()
