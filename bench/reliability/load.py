"""Mixed load: clients that predict (70 %), upload events (20 %) and adapt (10 %) for a fixed
time against one or more servers; latency per operation, errors, and afterwards whether every
acknowledged upload is stored."""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np

from bench.reliability.common import cautious_events, event_json, history_json
from bench.reliability.server import KEY_A

A = {"X-API-Key": KEY_A}
MIX = (("predict", 0.7), ("upload", 0.2), ("adapt", 0.1))


def setup_drivers(url: str, n: int, *, seed: int, events: int = 16) -> None:
    with httpx.Client(base_url=url, headers=A, timeout=120) as c:
        for d in range(n):
            c.put(f"/v1/drivers/load{d}").raise_for_status()
            evs = cautious_events(events, seed=seed + d)
            body = {"events": [event_json(e, f"base-{i}") for i, e in enumerate(evs)]}
            r = c.post(f"/v1/drivers/load{d}/events", json=body)
            if r.status_code != 201:
                raise RuntimeError(r.text)


def loop_lag_buckets(url: str) -> dict[str, float]:
    """The server's event-loop lag histogram (cumulative counts by upper bound)."""
    text = httpx.get(f"{url}/metrics", timeout=30).text
    out = {}
    for line in text.splitlines():
        if line.startswith("metafollower_event_loop_lag_seconds_bucket{"):
            le = line.split('le="', 1)[1].split('"', 1)[0]
            out[le] = float(line.rsplit(" ", 1)[1])
    return out


def _lag(before: dict[str, float], after: dict[str, float]) -> dict[str, Any]:
    d = {le: after.get(le, 0.0) - before.get(le, 0.0) for le in after}
    total = d.get("+Inf", 0.0)
    if not total:
        return {"ticks": 0}
    return {
        "ticks": int(total),
        "late_over_10ms": round(1 - d.get("0.01", 0.0) / total, 4),
        "late_over_50ms": round(1 - d.get("0.05", 0.0) / total, 4),
        "late_over_250ms": round(1 - d.get("0.25", 0.0) / total, 4),
    }


def _pct(values: list[float]) -> dict[str, float | int]:
    if not values:
        return {"n": 0}
    a = np.asarray(values) * 1e3
    return {
        "n": int(a.size),
        "p50_ms": round(float(np.percentile(a, 50)), 2),
        "p99_ms": round(float(np.percentile(a, 99)), 2),
        "max_ms": round(float(a.max()), 2),
    }


def run(
    urls: list[str],
    *,
    clients: int,
    seconds: float,
    seed: int,
    drivers: int,
    mix: tuple[tuple[str, float], ...] = MIX,
    tag: str = "",
) -> dict[str, Any]:
    """`clients` keep-alive clients spread over `urls` for `seconds` (then they stop)."""
    rng = random.Random(seed)
    probe = history_json(cautious_events(1, seed=seed + 1000)[0])
    upload_ev = cautious_events(1, seed=seed + 2000)[0]
    latencies: dict[str, list[float]] = {name: [] for name, _ in mix}
    statuses: dict[str, dict[int, int]] = {name: {} for name, _ in mix}
    errors: list[str] = []
    acked: list[tuple[str, str]] = []
    names = [name for name, _ in mix]
    weights = [w for _, w in mix]

    async def client(i: int) -> None:
        url = urls[i % len(urls)]
        limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
        async with httpx.AsyncClient(base_url=url, headers=A, timeout=120, limits=limits) as c:
            n = 0
            while time.perf_counter() < deadline:
                op = rng.choices(names, weights)[0]
                driver = f"load{rng.randrange(drivers)}"
                if op == "predict":
                    path, body = f"/v1/drivers/{driver}/predict", probe
                elif op == "upload":
                    event_id = f"{tag}c{i}-{n}"
                    path = f"/v1/drivers/{driver}/events"
                    body = {"events": [event_json(upload_ev, event_id)]}
                else:
                    path, body = f"/v1/drivers/{driver}/adapt", {"wait": True}
                t0 = time.perf_counter()
                try:
                    r = await c.post(path, json=body)
                except httpx.HTTPError as e:
                    errors.append(f"{op}: {type(e).__name__}")
                    continue
                latencies[op].append(time.perf_counter() - t0)
                statuses[op][r.status_code] = statuses[op].get(r.status_code, 0) + 1
                if op == "upload" and r.status_code == 201:
                    acked.append((driver, event_id))
                n += 1

    lag_before = loop_lag_buckets(urls[0])
    started = time.perf_counter()
    deadline = started + seconds
    asyncio.run(_gather(client, clients))
    wall = time.perf_counter() - started
    lag = _lag(lag_before, loop_lag_buckets(urls[0]))
    total = sum(len(v) for v in latencies.values())
    fivexx = sum(n for s in statuses.values() for code, n in s.items() if code >= 500)
    return {
        "clients": clients,
        "seconds": round(wall, 1),
        "requests": total,
        "requests_per_s": round(total / wall, 1),
        "by_operation": {op: {**_pct(latencies[op]), "statuses": statuses[op]} for op in names},
        "server_errors": fivexx,
        "transport_errors": len(errors),
        "event_loop_lag": lag,  # of one worker of urls[0]: 100 ms ticks fired late by > x
        "acked_uploads": acked,
    }


async def _gather(client: Callable[[int], Any], n: int) -> None:
    await asyncio.gather(*(client(i) for i in range(n)))
