"""Prediction and rollout: in-process latency/throughput and over HTTP against the real server."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import torch

from bench.common import ROOT, fresh_sqlite, load, repeat, server, stats
from metafollower import inference
from metafollower.artifact import load_artifact
from metafollower.model import CompiledNet, TorchNet
from metafollower.simulate import Batch
from service.config import DEFAULT_ARTIFACT

EXAMPLES = ROOT / "examples"


def _histories(n: int, length: int = 10) -> list[inference.History]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        v = rng.uniform(5, 25)
        out.append(
            inference.History(
                [rng.uniform(10, 40)] * length, [v] * length, [v + rng.normal()] * length
            )
        )
    return out


def in_process(*, quick: bool) -> dict[str, Any]:
    art = load_artifact(DEFAULT_ARTIFACT)
    params = {n: p.detach() for n, p in art.model.named_parameters()}
    weights = inference.Weights.of(params)
    out: dict[str, Any] = {"artifact": art.version, "predict": {}, "rollout": {}}
    for batch in (1, 64, 1024):
        hs = _histories(batch)

        def once(hs: list[inference.History] = hs) -> None:
            inference.predict(art.model, weights, hs, dt=0.1)

        times = repeat(once, n=50 if quick else 300)
        out["predict"][f"batch_{batch}"] = {
            "latency_ms": stats(times),
            "histories_per_s": batch / float(np.median(times)),
        }
    events = [_event(i) for i in range(1024)]
    # Serving runs the compiled loop (NumPy weights); torch's eager loop, what training
    # runs, is timed beside it at the largest batch.
    cases = [(n, "compiled") for n in (1, 64, 1024)] + [(1024, "torch")]
    for batch, path in cases:
        b = Batch.from_events(events[:batch])
        net: TorchNet | CompiledNet = art.model.torch_net(weights.tensors)
        if path == "compiled":
            net, b = art.model.compiled_net(weights.arrays), b.numpy()
            net.rollout(b)  # compiled on first use (cached on disk afterwards)

        def run(b: Batch = b, net: TorchNet | CompiledNet = net) -> None:
            with torch.no_grad():
                net.rollout(b)

        times = repeat(run, n=10 if quick or batch == 1024 else 50)
        steps = batch * (b.steps - art.config.history + 1)
        key = f"batch_{batch}" if path == "compiled" else f"batch_{batch}_torch"
        out["rollout"][key] = {
            "latency_ms": stats(times),
            "follower_steps_per_s": steps / float(np.median(times)),
            "steps": b.steps,
        }
    return out


def _event(i: int):
    from metafollower.synthetic import generate

    return generate(drivers=1, events_per_driver=1, seed=1000 + i % 16)[0]


def _wrk(url: str, path: str, body_file: Path, *, clients: int, seconds: int) -> dict[str, Any]:
    script = Path(tempfile.mkdtemp()) / "post.lua"
    script.write_text(
        f'wrk.method = "POST"\nwrk.headers["Content-Type"] = "application/json"\n'
        f'wrk.body = io.open("{body_file}"):read("*a")\n'
    )
    cmd = [
        "wrk",
        "-t",
        str(min(clients, 2)),
        "-c",
        str(clients),
        "-d",
        f"{seconds}s",
        "--latency",
        "-s",
        str(script),
        url + path,
    ]
    text = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout

    def ms(label: str) -> float:
        m = re.search(rf"^\s*{label}%\s+([\d.]+)(us|ms|s)\s*$", text, re.M)
        assert m, text
        return float(m.group(1)) * {"us": 1e-3, "ms": 1.0, "s": 1e3}[m.group(2)]

    non2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
    sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    total = int(re.search(r"(\d+) requests in", text).group(1))  # type: ignore[union-attr]
    return {
        "tool": "wrk",
        "clients": clients,
        "requests": total,
        "errors": (int(non2xx.group(1)) if non2xx else 0)
        + (sum(map(int, sock.groups())) if sock else 0),
        "requests_per_s": float(re.search(r"Requests/sec:\s+([\d.]+)", text).group(1)),  # type: ignore[union-attr]
        "latency_ms": {"median": ms("50"), "p99": ms("99")},
    }


def over_http(*, work: Path, quick: bool) -> dict[str, Any]:
    db = work / "bench-http.db"
    fresh_sqlite(db)
    events = json.loads((EXAMPLES / "events.json").read_text())
    history = json.loads((EXAMPLES / "history.json").read_text())
    rollout_body = json.loads((EXAMPLES / "rollout.json").read_text())
    rollout_body["leader_speed"] = (rollout_body["leader_speed"] * 2)[:150]  # 150 steps
    out: dict[str, Any] = {"predict": [], "rollout": {}}
    with server(db) as (url, _pid), httpx.Client(base_url=url, timeout=60) as c:
        c.put("/v1/drivers/dana")
        c.post("/v1/drivers/dana/events", json=events).raise_for_status()
        adapt = c.post("/v1/drivers/dana/adapt", json={"wait": True}).json()
        out["adapt"] = {k: adapt[k] for k in ("activated", "duration_s", "events_used")}
        assert c.post("/v1/drivers/dana/predict", json=history).json()["personalized"], (
            "driver not personalised"
        )
        body_file = work / "history.json"
        body_file.write_text(json.dumps(history))
        for clients in (1, 8, 32):
            if shutil.which("wrk"):
                out["predict"].append(
                    _wrk(
                        url,
                        "/v1/drivers/dana/predict",
                        body_file,
                        clients=clients,
                        seconds=5 if quick else 10,
                    )
                )
            else:
                out["predict"].append(
                    load(
                        url,
                        "/v1/drivers/dana/predict",
                        history,
                        clients=clients,
                        requests=2000 if quick else 20000,
                        seconds=5 if quick else 10,
                    )
                )
        times = []
        for _ in range(20 if quick else 100):
            t0 = time.perf_counter()
            c.post("/v1/drivers/dana/rollout", json=rollout_body).raise_for_status()
            times.append(time.perf_counter() - t0)
        out["rollout"] = {"steps": 150, "latency_ms": stats(times)}
    return out
