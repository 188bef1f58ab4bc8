"""The adaptation worker processes end with the server: stopped at once after start-up (its
workers still starting) or killed outright, none is left running under init."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from service.config import DEFAULT_ARTIFACT
from service.devserver import running_server, stop


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == pid:
            found.append(int(entry.name))
    return found


def _running(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _left_after(pids: list[int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while (left := [p for p in pids if _running(p)]) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def _env(tmp_path: Path) -> dict[str, str]:
    return {
        "METAFOLLOWER_DATABASE_URL": f"sqlite:///{tmp_path / 'service.db'}",
        "METAFOLLOWER_ARTIFACT": str(DEFAULT_ARTIFACT),
        "METAFOLLOWER_LOG_LEVEL": "WARNING",
        "METAFOLLOWER_ADAPT_PROCESSES": "1",
    }


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_end_when_the_server_stops_right_after_start(tmp_path: Path) -> None:
    with running_server(_env(tmp_path), kill_after_grace=False) as (_url, pid):
        workers = _children(pid)  # the pool's worker (and multiprocessing's resource tracker)
    assert workers, "the server started no worker process"
    assert _left_after(workers, 15.0) == []


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_end_when_the_server_is_killed(tmp_path: Path) -> None:
    with running_server(_env(tmp_path)) as (_url, pid):
        deadline = time.monotonic() + 30
        while not (workers := _children(pid)) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(8.0)  # let the worker finish starting (its watchdog starts with it)
        os.kill(pid, signal.SIGKILL)
        assert _left_after(workers, 15.0) == []


def _ignoring_sigterm() -> subprocess.Popen[bytes]:
    code = "import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    code += "print('up', flush=True); time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stdout.readline() == b"up\n"  # the handler is set
    return proc


def test_a_server_that_ignores_sigterm_is_killed_with_a_warning() -> None:
    proc = _ignoring_sigterm()
    with pytest.warns(UserWarning, match="after SIGTERM; killed"):
        stop(proc, grace_s=0.5)
    assert proc.returncode == -signal.SIGKILL


def test_a_server_that_must_stop_gracefully_fails_the_test_but_is_killed() -> None:
    proc = _ignoring_sigterm()
    with pytest.raises(subprocess.TimeoutExpired):
        stop(proc, grace_s=0.5, kill_after_grace=False)
    assert proc.returncode == -signal.SIGKILL
