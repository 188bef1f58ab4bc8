"""Timing statistics, a real server started as the README starts it, and a load generator."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from service.devserver import running_server

ROOT = Path(__file__).resolve().parents[1]


def stats(seconds: list[float] | np.ndarray, scale: float = 1e3) -> dict[str, float]:
    """Median, p99, min and max of a list of durations, in ms by default."""
    a = np.asarray(seconds, dtype=np.float64) * scale
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "min": float(a.min()),
        "max": float(a.max()),
        "n": int(a.size),
    }


def repeat(fn: Callable[[], Any], *, n: int, warmup: int = 2) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def fresh_sqlite(path: Path) -> None:
    """Remove a database file and its WAL and shared-memory siblings: a run killed midway
    leaves them behind, and SQLite pairs a new file with a stale -shm as a disk I/O error."""
    for suffix in ("", "-wal", "-shm"):
        Path(f"{path}{suffix}").unlink(missing_ok=True)


@contextmanager
def server(db_path: Path, *, env: dict[str, str] | None = None) -> Iterator[tuple[str, int]]:
    """The service on SQLite at db_path (one uvicorn worker, as the README starts it)."""
    settings = {
        "METAFOLLOWER_DATABASE_URL": f"sqlite:///{db_path}",
        "METAFOLLOWER_LOG_LEVEL": "WARNING",
        "METAFOLLOWER_RATE_LIMIT": "",  # throughput is measured here, not the limit
    }
    with running_server({**settings, **(env or {})}) as running:
        yield running


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def load(
    url: str, path: str, body: dict[str, Any], *, clients: int, requests: int, seconds: float
) -> dict[str, Any]:
    """`clients` concurrent keep-alive clients POST the same body; bounded in count and time."""

    async def run() -> tuple[list[float], int, float]:
        latencies: list[float] = []
        errors = 0
        sent = 0
        deadline = time.perf_counter() + seconds
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=url, limits=limits, timeout=30) as client:

            async def worker() -> None:
                nonlocal sent, errors
                while sent < requests and time.perf_counter() < deadline:
                    sent += 1
                    t0 = time.perf_counter()
                    r = await client.post(path, json=body)
                    latencies.append(time.perf_counter() - t0)
                    errors += r.status_code != 200

            started = time.perf_counter()
            await asyncio.gather(*(worker() for _ in range(clients)))
            return latencies, errors, time.perf_counter() - started

    latencies, errors, wall = asyncio.run(run())
    return {
        "clients": clients,
        "requests": len(latencies),
        "errors": errors,
        "requests_per_s": len(latencies) / wall,
        "latency_ms": stats(latencies),
    }


def dispatch_overhead_us() -> dict[str, float]:
    """The cost of one tiny torch and NumPy operation now: how fast this (shared, virtual)
    machine runs at the time of measurement. Most figures here scale with it."""
    import timeit

    import torch

    a, b = torch.randn(64), torch.randn(64)
    x, y = np.random.randn(64), np.random.randn(64)
    n = 20000
    return {
        "torch_add_us": min(timeit.repeat(lambda: a + b, number=n, repeat=3)) / n * 1e6,
        "numpy_add_us": min(timeit.repeat(lambda: x + y, number=n, repeat=3)) / n * 1e6,
    }
