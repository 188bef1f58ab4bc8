"""The real server in a child process (uvicorn, one worker), for end-to-end tests and benchmarks."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def running_server(
    env: dict[str, str], *, ready_s: float = 60.0, kill_after_grace: bool = True
) -> Iterator[tuple[str, int]]:
    """`uvicorn service.main:app` on a free loopback port, as the README starts it.

    Yields (base URL, pid) once /readyz answers 200; stops the server afterwards. With
    `kill_after_grace` False, a server still running 30 s after SIGTERM is an error.
    """
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "uvicorn",
        "service.main:app",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
    ]
    proc = subprocess.Popen(cmd, env={**os.environ, **env}, cwd=ROOT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + ready_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"server exited with {proc.returncode}")
            try:
                if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server not ready after {ready_s:.0f} s")
            time.sleep(0.1)
        yield url, proc.pid
    finally:
        stop(proc, kill_after_grace=kill_after_grace)


def stop(
    proc: subprocess.Popen[bytes], *, grace_s: float = 30.0, kill_after_grace: bool = True
) -> None:
    """SIGTERM, then SIGKILL if the server is still draining after `grace_s` (a loaded CI
    machine once took longer than 30 s; cleanup must not fail the test it serves)."""
    proc.terminate()
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=grace_s)
        if not kill_after_grace:
            raise
        message = f"server {proc.pid} still up {grace_s:.0f} s after SIGTERM; killed"
        warnings.warn(message, stacklevel=2)
