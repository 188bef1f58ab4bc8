"""Security over a real server: the matrix, key rotation, the rate limit, and no key or event
payload in any log line (the start-up error of a bad key list included)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from bench.reliability.security import matrix
from bench.reliability.server import ADMIN_KEY, KEY_A, KEY_A2, KEY_B, Server, base_env
from service.devserver import ROOT

SECRETS = (KEY_A, KEY_A2, KEY_B, ADMIN_KEY)
PAYLOAD_MARKERS = ("12.3456", "10.5432")  # values the harness's uploads carry


def run(work: Path, *, seed: int) -> dict[str, Any]:
    db = work / "security.db"
    out: dict[str, Any] = {}
    server = Server(base_env(f"sqlite:///{db}", work), work / "security.log")
    with server as s, httpx.Client(base_url=s.url, timeout=120) as c:
        m = matrix(c, key_a=KEY_A, key_b=KEY_B)
        out["matrix"] = {k: v for k, v in m.items() if k != "cells"}
        a, a2 = {"X-API-Key": KEY_A}, {"X-API-Key": KEY_A2}
        c.put("/v1/drivers/rotated", headers=a).raise_for_status()
        out["rotation"] = {
            "old_key": c.get("/v1/drivers/rotated", headers=a).status_code,
            "new_key": c.get("/v1/drivers/rotated", headers=a2).status_code,
        }
    limited = Server(
        base_env(f"sqlite:///{db}", work, METAFOLLOWER_RATE_LIMIT="20/minute"),
        work / "security-ratelimit.log",
    )
    with limited as s, httpx.Client(base_url=s.url, timeout=60) as c:
        codes = [c.get("/v1/models", headers={"X-API-Key": KEY_A}).status_code for _ in range(25)]
        last = c.get("/v1/models", headers={"X-API-Key": KEY_A})
        other = c.get("/v1/models", headers={"X-API-Key": KEY_B}).status_code
        out["rate_limit"] = {
            "limit": "20/minute",
            "ok_before_429": codes.index(429) if 429 in codes else None,
            "status": last.status_code,
            "problem_json": last.headers.get("content-type", "").startswith(
                "application/problem+json"
            ),
            "retry_after": last.headers.get("retry-after"),
            "other_key_status": other,
        }
    bad = f"fleetA:{KEY_A},fleetB:short"
    proc = subprocess.run(
        [sys.executable, "-c", "import service.main"],
        env={
            **os.environ,
            "METAFOLLOWER_API_KEYS": bad,
            "METAFOLLOWER_DATABASE_URL": f"sqlite:///{db}",
        },
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    (work / "security-startup-error.log").write_text(proc.stdout + proc.stderr)
    out["startup_error"] = {
        "exit_code": proc.returncode,
        "names_the_variable": "METAFOLLOWER_API_KEYS" in proc.stderr,
        "key_printed": KEY_A in proc.stdout + proc.stderr,
    }
    return out


def scan_logs(work: Path) -> dict[str, Any]:
    """Every log line the harness's servers wrote: any key or upload payload in them?"""
    lines = keys = payload = 0
    files = sorted(work.glob("*.log"))
    for f in files:
        for line in f.read_text(errors="replace").splitlines():
            lines += 1
            keys += any(s in line for s in SECRETS)
            payload += any(p in line for p in PAYLOAD_MARKERS)
    return {
        "files": len(files),
        "lines": lines,
        "lines_with_a_key": keys,
        "lines_with_payload": payload,
    }


def shared_rate_limit(work: Path, url: str, *, label: str, n: int = 60) -> dict[str, Any]:
    """The per-key limit with 2 instances x 2 workers on one database: requests alternate
    between the instances, each on a new connection (any worker may take it). With storage
    "database" the key gets its limit in all; with "memory://" (per process) up to 4 times
    it. And what the shared check costs one client (sequential requests under a high limit)."""
    out: dict[str, Any] = {"setup": label, "limit": "20/minute", "requests": n}
    for storage in ("database", "memory://"):
        for spec, key in (("20/minute", "count"), ("100000/minute", "cost")):
            env = base_env(
                url,
                work,
                METAFOLLOWER_RATE_LIMIT=spec,
                METAFOLLOWER_RATE_LIMIT_STORAGE=storage,
                METAFOLLOWER_LOG_LEVEL="WARNING",
            )
            servers = [
                Server(env, work / f"security-shared-limit-{i}.log", workers=2) for i in range(2)
            ]
            try:
                for sv in servers:
                    sv.start()
                if key == "count":
                    codes = []
                    refusal = None  # the last 429: its headers are what a client acts on
                    t0 = time.perf_counter()
                    for i in range(n):
                        with httpx.Client(base_url=servers[i % 2].url, timeout=30) as c:
                            r = c.get("/v1/models", headers=A)
                        codes.append(r.status_code)
                        refusal = r if r.status_code == 429 else refusal
                    took = time.perf_counter() - t0
                    out[storage] = {
                        "seconds": round(took, 1),
                        # what a token bucket of 20 refilling 20/minute allows in that time
                        "bucket_allows": 20 + int(took * 20 / 60),
                        "answered": codes.count(200),
                        "refused_429": codes.count(429),
                        "other": len(codes) - codes.count(200) - codes.count(429),
                        "retry_after": refusal.headers.get("retry-after") if refusal else None,
                        "problem_json": refusal is not None
                        and refusal.headers.get("content-type", "").startswith(
                            "application/problem+json"
                        ),
                    }
                else:
                    out[storage]["one_client_ms"] = _sequential_ms(servers[0].url, 300)
            finally:
                for sv in servers:
                    sv.stop()
    return out


def _sequential_ms(url: str, n: int) -> dict[str, float]:
    import numpy as np

    with httpx.Client(base_url=url, headers=A, timeout=30) as c:
        for _ in range(20):
            c.get("/v1/models")
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            c.get("/v1/models").raise_for_status()
            times.append(time.perf_counter() - t0)
    a = np.asarray(times) * 1e3
    return {"p50": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3)}


A = {"X-API-Key": KEY_A}
