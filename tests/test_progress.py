"""The training progress bar: tqdm decides where to draw (a terminal only), TQDM_DISABLE holds."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

if sys.platform == "win32":
    pytest.skip("needs a pseudo-terminal", allow_module_level=True)

import fcntl  # noqa: E402
import pty  # noqa: E402
import struct  # noqa: E402
import termios  # noqa: E402

# The trainers' bar, driven for 5 episodes; prints whether tqdm turned it off.
DRIVE = """
import sys
from uavtrack.train.run import _progress
bar = _progress(5, 0, sys.argv[1] == "on")
for _ in range(5):
    bar.update(1)
off = bar.disable  # before close(), which sets it
bar.close()
print(off)
"""


def _drive(progress: str, tty: bool, code: str = DRIVE, argv: tuple[str, ...] = (),
           **env: str) -> tuple[str, str]:
    """(stdout, stderr) of DRIVE (or ``code`` with ``argv``), its stderr a pseudo-terminal or
    a pipe."""
    environ = {k: v for k, v in os.environ.items() if not k.startswith("TQDM_")}
    environ.update(env)
    if not tty:
        done = subprocess.run([sys.executable, "-c", code, progress, *argv], capture_output=True,
                              text=True, env=environ, timeout=120, check=True)
        return done.stdout, done.stderr
    leader, follower = pty.openpty()
    # a terminal of 100 columns (a new one has 0, where tqdm draws an empty bar)
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        proc = subprocess.Popen([sys.executable, "-c", code, progress, *argv],
                                stdout=subprocess.PIPE, stderr=follower, env=environ, text=True)
        os.close(follower)
        chunks = []
        while True:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            chunks.append(chunk)
        out, _ = proc.communicate(timeout=120)
    finally:
        os.close(leader)
    assert proc.returncode == 0
    return out, b"".join(chunks).decode(errors="replace")


def test_the_bar_draws_on_a_terminal_only_and_honours_tqdm_disable():
    out, err = _drive("on", tty=True)
    assert out.strip() == "False" and "5/5" in err and "\r" in err  # drawn, redrawn
    out, err = _drive("on", tty=False)  # piped: no carriage-return redraws
    assert out.strip() == "True" and err == ""
    out, err = _drive("on", tty=True, TQDM_DISABLE="1")
    assert out.strip() == "True" and "5/5" not in err
    out, err = _drive("off", tty=True)  # --no-progress
    assert out.strip() == "True" and "5/5" not in err


# uavtrack evaluate; argv[1] "on" or "off" (--no-progress)
EVALUATE = """
import sys
from uavtrack.cli import main
extra = [] if sys.argv[1] == "on" else ["--no-progress"]
sys.exit(main([*sys.argv[2:], *extra]))
"""


def test_evaluate_grid_shows_its_conditions_on_a_terminal_only():
    from uavtrack.experiments.e5_robustness import condition_grid

    done = f"{len(condition_grid())}/{len(condition_grid())}"
    argv = ("evaluate", "pursuit", "--grid", "--episodes", "1", "--json")
    out, err = _drive("on", tty=True, code=EVALUATE, argv=argv)
    assert "evaluate --grid" in err and done in err and "\r" in err
    assert '"grid"' in out  # the JSON on stdout, the bar on stderr
    out, err = _drive("on", tty=False, code=EVALUATE, argv=argv)
    assert err == "" and '"grid"' in out
    _, err = _drive("off", tty=True, code=EVALUATE, argv=argv)
    assert done not in err
    _, err = _drive("on", tty=True, code=EVALUATE, argv=argv, TQDM_DISABLE="1")
    assert done not in err


# the same, the bar's delay made 0 s: every evaluation counts as a long one (timing-free)
EVALUATE_LONG = EVALUATE.replace("from uavtrack.cli import main", (
    "from uavtrack.cli import main\nimport uavtrack.cli.evaluate\n"
    "uavtrack.cli.evaluate.BAR_DELAY = 0.0"))


def test_a_long_evaluation_shows_its_steps_on_a_terminal():
    argv = ("evaluate", "pursuit", "--episodes", "20")
    _, err = _drive("on", tty=True, code=EVALUATE_LONG, argv=argv)
    assert "evaluate" in err and "400/400" in err  # drawn, and full at the end
    _, err = _drive("on", tty=False, code=EVALUATE_LONG, argv=argv)
    assert err == ""
