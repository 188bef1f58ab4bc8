"""Mixed load: clients that predict (70 %), upload events (20 %) and adapt (10 %) for a fixed
time against one or more servers; latency per operation, errors, and afterwards whether every
acknowledged upload is stored."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import random
import subprocess
import sys
import time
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


def server_cpu(url: str) -> float:
    """CPU seconds the serving process(es) behind `url` used so far (Prometheus' process
    collector; a worker of several answers), or -1 when unknown."""
    text = httpx.get(f"{url}/metrics", timeout=30).text
    for line in text.splitlines():
        if line.startswith("process_cpu_seconds_total "):
            return float(line.split()[1])
    return -1.0


PROBE = """
import json, sys, time
import numpy as np
end = time.perf_counter() + float(sys.argv[1])
late = []
while time.perf_counter() < end:
    t0 = time.perf_counter()
    time.sleep(0.01)
    late.append(time.perf_counter() - t0 - 0.01)
a = np.asarray(late) * 1e3
print(json.dumps({"n": int(a.size), "p99_ms": round(float(np.percentile(a, 99)), 1),
                  "over_50ms": int((a > 50).sum()), "max_ms": round(float(a.max()), 1)}))
"""

ROUTES = {"predict": "/predict", "upload": "/events", "adapt": "/adapt"}


def server_side(url: str, op: str) -> dict[str, Any]:
    """The share of `op`'s requests the server itself answered within 10/25/50/100 ms (its
    latency histogram, from the request's arrival in the app to its answer), for comparison
    with what the clients measured."""
    text = httpx.get(f"{url}/metrics", timeout=30).text
    buckets: dict[str, float] = {}
    for line in text.splitlines():
        if line.startswith("metafollower_http_request_seconds_bucket{") and (
            f'{ROUTES[op]}"' in line and 'method="POST"' in line
        ):
            le = line.split('le="', 1)[1].split('"', 1)[0]
            buckets[le] = buckets.get(le, 0.0) + float(line.rsplit(" ", 1)[1])
    total = buckets.get("+Inf", 0.0)
    if not total:
        return {"n": 0}
    return {
        "n": int(total),
        **{
            f"within_{int(float(le) * 1000)}ms": round(buckets[le] / total, 4)
            for le in ("0.01", "0.025", "0.05", "0.1")
            if le in buckets
        },
    }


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
    deadline = float("inf")  # set once the clients are open

    async def client(i: int, c: httpx.AsyncClient) -> None:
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

    client_lag: list[float] = []  # how late the load generator's own 100 ms timer fires

    async def watch() -> None:
        while time.perf_counter() < deadline:
            t0 = time.perf_counter()
            await asyncio.sleep(0.1)
            client_lag.append(time.perf_counter() - t0 - 0.1)

    async def everything() -> None:
        nonlocal deadline
        # Clients are opened before the clock starts: building an httpx client loads the CA
        # bundle (about 36 ms each here), and 32 of them built inside the timed window stalled
        # this process's loop for over a second, which the first requests counted as latency.
        tls = httpx.create_ssl_context()
        limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
        async with contextlib.AsyncExitStack() as stack:
            pool = [
                await stack.enter_async_context(
                    httpx.AsyncClient(
                        base_url=urls[i % len(urls)],
                        headers=A,
                        timeout=120,
                        limits=limits,
                        verify=tls,
                    )
                )
                for i in range(clients)
            ]
            deadline = time.perf_counter() + seconds
            await asyncio.gather(*(client(i, c) for i, c in enumerate(pool)), watch())

    # A bystander: a process of its own (its own session) that only sleeps 10 ms at a time
    # and notes how late it wakes: stalls of the whole machine show there too.
    bystander_proc = subprocess.Popen(
        [sys.executable, "-c", PROBE, str(seconds)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    lag_before = loop_lag_buckets(urls[0])
    cpu_before = {u: server_cpu(u) for u in urls}
    own_before = os.times()
    load_before = os.getloadavg()
    asyncio.run(everything())
    wall = time.perf_counter() - (deadline - seconds)  # the timed window only
    lag = _lag(lag_before, loop_lag_buckets(urls[0]))
    bystander = json.loads(bystander_proc.communicate(timeout=seconds + 60)[0] or "{}")
    own = os.times()
    cpu = {
        "server_processes_s": round(
            sum(server_cpu(u) - cpu_before[u] for u in urls if cpu_before[u] >= 0), 1
        ),
        "load_generator_s": round(own.user + own.system - own_before.user - own_before.system, 1),
    }
    late = np.asarray(client_lag) if client_lag else np.zeros(1)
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
        "client_loop_lag": {
            "ticks": int(late.size),
            "late_over_10ms": round(float(np.mean(late > 0.01)), 4),
            "late_over_50ms": round(float(np.mean(late > 0.05)), 4),
            "max_ms": round(float(late.max()) * 1e3, 1),
        },
        "bystander_wakeups": bystander,
        "cpu": cpu,  # CPU seconds used during the run (server: the serving processes only)
        # the machine's 1-minute load average before and after (2 cores, shared with others)
        "load_average": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
        "server_side": {op: server_side(urls[0], op) for op in names},
        "acked_uploads": acked,
    }
