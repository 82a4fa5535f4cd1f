"""The Ray a sweep runs on: importing it, checking a cluster's ``--address`` before
``ray.init`` (which would wait far longer), starting a local one, checking that a trial fits
a node, and ending what a killed driver's local Ray left running.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError

PROBE_TIMEOUT_S = 5.0
"""How long ``--address`` may take to accept a connection before the sweep gives up."""
LOCAL_OBJECT_STORE_BYTES = 100 * 2**20
"""A local Ray's object store: trials pass only small dicts, so the minimum-ish size."""


def import_ray() -> Any:
    """Ray, or a one-line UsageError saying how to install it."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network calls of its own
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")  # results are ours
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    try:
        import ray
        import ray.tune  # noqa: F401
    except ImportError as e:
        raise UsageError(f"uavtrack sweep needs Ray Tune ({e}); install it with "
                         "pip install 'uavtrack[sweep]'") from None
    return ray


def probe_address(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """A UsageError within ``timeout`` seconds unless ``HOST:PORT`` accepts a connection:
    ``ray.init`` itself would wait far longer for an unreachable cluster."""
    host, sep, port_text = address.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise UsageError(f"--address must be HOST:PORT of a Ray head (its GCS port, 6379 "
                         f"unless `ray start --head --port` chose another), got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout) as s:
            answer = _http2_answer(s)
    except OSError as e:
        why = "timed out" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise UsageError(f"cannot reach a Ray cluster at {address}: {why}; start one with "
                         f"`ray start --head --port {port_text}` there, or leave out "
                         "--address to run on this machine") from None
    if not _settings_frame(answer):
        raise UsageError(f"{address} accepts connections but is not a Ray head (its GCS speaks "
                         f"gRPC; this answered {answer[:16]!r}); give the port `ray start "
                         "--head --port` chose (6379 by default)")


_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
_HTTP2_SETTINGS = 0x04
"""Frame type of the SETTINGS frame an HTTP/2 (gRPC) server opens its side with."""


def _settings_frame(header: bytes) -> bool:
    """Whether 9 bytes are the header of an HTTP/2 server's opening SETTINGS frame: type 4,
    flags 0 (an ACK is not an opening), stream 0, a payload of 6-byte settings (a server
    that answers garbage rarely passes all four)."""
    if len(header) < 9:
        return False
    length = int.from_bytes(header[:3], "big")
    return (header[3] == _HTTP2_SETTINGS and header[4] == 0 and header[5:9] == b"\0" * 4
            and length % 6 == 0 and length <= 16384)


def _http2_answer(sock: socket.socket) -> bytes:
    """The first bytes a server sends after the HTTP/2 client preface ([] if it closes or stays
    silent until the socket's timeout: not a gRPC server, which Ray's GCS is)."""
    sock.sendall(_HTTP2_PREFACE)
    data = b""
    try:
        while len(data) < 9:  # a frame header: length (3), type (1), flags (1), stream (4)
            chunk = sock.recv(9 - len(data))
            if not chunk:
                break
            data += chunk
    except TimeoutError:
        pass
    return data


def check_fits(ray: Any, cpus_per_trial: float, where: str) -> None:
    """A one-line UsageError when no node of the Ray cluster has ``cpus_per_trial`` CPUs:
    Tune would keep such a trial pending for ever."""
    most = max((float(n.get("Resources", {}).get("CPU", 0.0)) for n in ray.nodes()
                if n.get("Alive")), default=0.0)
    if cpus_per_trial > most:
        raise UsageError(f"[sweep] cpus_per_trial = {cpus_per_trial:g} but the largest node of "
                         f"{where} has {most:g} CPUs, so no trial could start; lower "
                         "cpus_per_trial" + (" or raise --cpus" if where == "the local Ray"
                                             else " or add a larger node"))


def init_ray(ray: Any, address: str | None, cpus: int | None, temp_dir: str | None) -> None:
    debug = bool(os.environ.get("UAVTRACK_DEBUG"))
    if not debug:  # each failure is one line of the progress log, not Tune's traceback
        logging.getLogger("ray.tune").setLevel(logging.CRITICAL)
    common = {"logging_level": logging.DEBUG if debug else logging.ERROR,
              "log_to_driver": debug, "include_dashboard": False}
    if address is not None:
        ray.init(address=address, **{k: v for k, v in common.items()
                                     if k != "include_dashboard"})
    else:
        ray.init(num_cpus=cpus or os.cpu_count() or 1,
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES, _temp_dir=temp_dir, **common)


SESSION = "local-ray.json"
"""In the sweep's ray/ folder while a local Ray runs: its temp dir and the driver's pid."""


def end_orphans(out: Path) -> list[int]:
    """End what a killed driver's local Ray left running: a driver killed with SIGKILL takes
    its Ray down with it, except two idle agent processes (DashboardAgent, RuntimeEnvAgent)
    that Ray 2.61 leaves behind. They are this sweep's by their open files in the session's
    temp dir, which no other process has open; they hold no work. Returns the pids ended
    (Linux /proc; none elsewhere)."""
    import json
    import signal

    path = out / "ray" / SESSION
    try:
        session = json.loads(path.read_text())
        temp_dir, driver = str(session["temp_dir"]), int(session["driver_pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if driver != os.getpid() and _alive(driver):
        raise UsageError(f"the sweep's driver (pid {driver}) is still running")
    ended = []
    for pid in pids_with_files_in(temp_dir):
        with _suppress_os_error():
            os.kill(pid, signal.SIGKILL)  # SIGTERM makes them wait for a raylet that is gone
            ended.append(pid)
    shutil.rmtree(temp_dir, ignore_errors=True)
    path.unlink(missing_ok=True)
    return ended


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _suppress_os_error() -> Any:
    import contextlib

    return contextlib.suppress(OSError)


def pids_with_files_in(directory: str) -> list[int]:
    """The processes (this one left out) with a file open in ``directory`` (Linux /proc)."""
    prefix = directory.rstrip("/") + "/"
    pids = []
    proc = Path("/proc")
    for entry in proc.iterdir() if proc.is_dir() else []:
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        with _suppress_os_error():
            if any(os.readlink(fd).startswith(prefix) for fd in (entry / "fd").iterdir()):
                pids.append(int(entry.name))
    return pids
