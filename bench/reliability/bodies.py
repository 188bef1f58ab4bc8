"""Large bodies: how long the server takes to answer one, how /healthz fares meanwhile, and
the server's memory; an oversized body by Content-Length and chunked (413 while streaming)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx

from bench.common import rss_bytes
from bench.reliability.server import KEY_A

A = {"X-API-Key": KEY_A}


def big_events_body(target_bytes: int) -> bytes:
    """An upload of ~target_bytes: events of 36,000 samples (the per-event cap)."""
    n = 36_000
    ev = {
        "dt": 0.1,
        "spacing": [12.3456] * n,
        "follower_speed": [10.5432] * n,
        "leader_speed": [10.2345] * n,
    }
    one = len(json.dumps({**ev, "event_id": "e0000"}))
    count = max(1, target_bytes // one)
    return json.dumps({"events": [{**ev, "event_id": f"e{i:04d}"} for i in range(count)]}).encode()


def one_large_body(url: str, pid: int, size: int) -> dict[str, Any]:
    body = big_events_body(size)
    with httpx.Client(base_url=url, headers=A, timeout=120) as c:
        c.put("/v1/drivers/big")
    gaps: list[float] = []
    rss = [rss_bytes(pid)]
    stop = threading.Event()

    def poll() -> None:
        with httpx.Client(base_url=url, timeout=60) as c:
            while not stop.is_set():
                t0 = time.perf_counter()
                c.get("/healthz")
                gaps.append(time.perf_counter() - t0)
                rss.append(rss_bytes(pid))
                time.sleep(0.01)

    t = threading.Thread(target=poll, daemon=True)
    t.start()
    time.sleep(0.3)
    t0 = time.perf_counter()
    with httpx.Client(base_url=url, headers=A, timeout=120) as c:
        r = c.post(
            "/v1/drivers/big/events", content=body, headers={"content-type": "application/json"}
        )
    answered = time.perf_counter() - t0
    time.sleep(0.3)
    stop.set()
    t.join(timeout=30)
    return {
        "body_mb": round(len(body) / 1e6, 1),
        "status": r.status_code,
        "answer_s": round(answered, 3),
        "healthz_max_ms": round(max(gaps) * 1e3, 1) if gaps else None,
        "healthz_polls": len(gaps),
        "rss_before_mb": round(rss[0] / 2**20),
        "rss_peak_mb": round(max(rss) / 2**20),
    }


def oversized(url: str, limit: int) -> dict[str, Any]:
    size = limit + 1024 * 1024
    with httpx.Client(base_url=url, headers=A, timeout=120) as c:
        c.put("/v1/drivers/big")
        by_length = c.post(
            "/v1/drivers/big/events",
            content=b" " * size,
            headers={"content-type": "application/json"},
        )

        def chunks() -> Iterator[bytes]:
            step = 64 * 1024
            for _ in range(size // step + 1):
                yield b" " * step

        t0 = time.perf_counter()
        chunked = c.post(
            "/v1/drivers/big/events", content=chunks(), headers={"content-type": "application/json"}
        )
        chunked_s = time.perf_counter() - t0
    return {
        "limit_bytes": limit,
        "sent_bytes": size,
        "content_length_status": by_length.status_code,
        "chunked_status": chunked.status_code,
        "chunked_problem_json": chunked.headers.get("content-type", "").startswith(
            "application/problem+json"
        ),
        "chunked_answer_s": round(chunked_s, 3),
    }
