"""Finding a driver's worker processes in ``/proc`` (Linux), for tests that kill them."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path


def children(pid: int) -> list[int]:
    """``pid``'s child processes (none once it is gone)."""
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
        return [int(k) for t in tasks for k in (t / "children").read_text().split()]
    except OSError:
        return []


def descendants(pid: int) -> list[int]:
    """Every process under ``pid``: the local backend's workers are its fork server's
    children, the driver's grandchildren."""
    found, pending = [], children(pid)
    while pending:
        found.append(pending.pop())
        pending += children(found[-1])
    return found


def workers(pid: int) -> list[int]:
    """The worker processes of driver ``pid``: its fork server's children (or, where the
    OS has no fork server, its spawned children), not the server or resource tracker."""
    found = []
    for child in children(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"multiprocessing.forkserver" in cmdline:
            found += children(child)
        elif b"spawn_main" in cmdline:
            found.append(child)
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def kill_driver(proc: subprocess.Popen, within: float) -> None:
    """SIGKILL the driver ``proc``; every process under it (its workers, their fork
    server, the resource tracker) must end within ``within`` seconds."""
    tree = descendants(proc.pid)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    deadline = time.monotonic() + within
    while any(alive(k) for k in tree):
        assert time.monotonic() < deadline, f"processes outlived their driver by {within:g} s"
        time.sleep(0.1)
