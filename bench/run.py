"""`python -m bench`: every benchmark, one command; writes PREFIX.json and PREFIX.md."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench import api_personalization, personalization, serving, storage, training
from bench.common import ROOT, dispatch_overhead_us
from trainer.report import code_version, machine

SECTIONS = ("personalization", "api", "serving", "training", "storage")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    p.add_argument(
        "--events", default=str(ROOT / "data" / "zalazone.csv"), help="imported ZalaZone events"
    )
    p.add_argument(
        "--report",
        default=str(ROOT / "reports" / "zalazone-5fold.json"),
        help="an evaluate report, for the per-fold meta-training times",
    )
    p.add_argument(
        "--out", default=str(ROOT / "reports" / "bench"), help="PREFIX for PREFIX.json/.md"
    )
    p.add_argument("--work", default=str(ROOT / "runs" / "bench"), help="scratch directory")
    p.add_argument("--only", nargs="+", choices=SECTIONS)
    p.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    p.add_argument(
        "--drivers", type=int, help="test drivers in the personalisation benchmark (all)"
    )
    p.add_argument("--seed", type=int, default=0)
    argv = list(sys.argv[1:] if argv is None else argv)
    if "reliability" in argv:  # its own harness and report (reports/reliability.*)
        from bench.reliability.cli import main as reliability

        rest = [a for a in argv if a not in ("--only", "reliability")]
        return reliability(rest)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    events = Path(args.events)
    if not events.exists():
        print(
            f"error: {events}: no events; run `python -m trainer import ...` first (see README)",
            file=sys.stderr,
        )
        return 2
    result: dict[str, Any] = {
        "command": " ".join(
            ["python -m bench", shlex.join(sys.argv[1:] if argv is None else list(argv))]
        ).strip(),
        "machine": machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **code_version(),  # which code made the figures (each section keeps its own)
        "dispatch_overhead_before": dispatch_overhead_us(),
    }
    sections = args.only or SECTIONS
    previous = Path(args.out + ".json")
    if args.only and previous.exists():  # keep the sections not re-run
        result = {**json.loads(previous.read_text()), **result}
    for name in sections:
        t0 = time.perf_counter()
        print(f"[bench] {name} …", flush=True)
        if name == "personalization":
            result[name] = personalization.run(
                events, work=work, seed=args.seed, quick=args.quick, max_drivers=args.drivers
            )
        elif name == "api":
            artifact = personalization.fold_artifact_path(work)
            result[name] = api_personalization.run(
                events, artifact=artifact, work=work, seed=args.seed
            )
        elif name == "serving":
            result[name] = {
                "in_process": serving.in_process(quick=args.quick),
                "http": serving.over_http(work=work, quick=args.quick),
            }
        elif name == "training":
            result[name] = training.run(events, report=Path(args.report), quick=args.quick)
        elif name == "storage":
            result[name] = storage.run(work=work, drivers=10_000, quick=args.quick)
        result.setdefault("seconds", {})[name] = time.perf_counter() - t0
        result.setdefault("sections", {})[name] = {
            "command": result["command"],
            "started": result["started"],
            "commit": result["commit"],
            "dirty": result["dirty"],
        }
    result["dispatch_overhead_after"] = dispatch_overhead_us()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".json").write_text(json.dumps(result, indent=2))
    Path(args.out + ".md").write_text(markdown(result))
    print(markdown(result))
    return 0


def _f(x: float, digits: int = 2) -> str:
    return f"{x:,.{digits}f}"


def _ok(met: bool | None) -> str:
    return "" if met is None else ("met" if met else "**missed**")


Row = tuple[str, str, str, bool | None]


def _personalization_rows(p: dict[str, Any]) -> list[Row]:
    n = len(p["per_driver"])
    return [
        (
            "adapt one driver (inner loop + guard)",
            f"{_f(p['adapt_seconds_median'], 3)} s",
            "",
            None,
        ),
        *_threaded_rows(p),
        (
            "per-driver IDM by DE (popsize 15, maxiter 60, polish)",
            f"{_f(p['de_seconds_median'], 1)} s (whole population per call: "
            f"{_f(p['de_vectorized_seconds_median'], 1)} s)",
            "",
            None,
        ),
        (
            "time ratio DE / adapt",
            f"{_f(p['time_ratio_median'], 1)}×",
            "≥ 75×",
            p["time_ratio_median"] >= 75,
        ),
        (
            "query spacing MSE, MetaFollower / per-driver IDM",
            f"{_f(p['mse_ratio_median'])} (median of {n} drivers; "
            f"lower on {p['drivers_better_than_de']})",
            "< 1",
            p["mse_ratio_median"] < 1,
        ),
    ]


def _threaded_rows(p: dict[str, Any]) -> list[Row]:
    if "adapt_threaded_seconds_median" not in p:  # a report from before threaded adaptation
        return []
    same = "the same delta to the bit" if p["adapt_threaded_same_delta"] else "**other deltas**"
    return [
        (
            f"the same on {p['adapt_threads']} threads (`METAFOLLOWER_ADAPT_THREADS`)",
            f"{_f(p['adapt_threaded_seconds_median'], 3)} s ({same})",
            "",
            p["adapt_threaded_same_delta"],
        )
    ]


def _api_rows(a: dict[str, Any]) -> list[Row]:
    n = len(a["per_driver"])
    return [
        (
            f"via the API, {n} held-out real drivers: query spacing MSE, population → personal",
            f"{_f(a['population_mse'])} → {_f(a['personalized_mse'])} m² "
            f"(improved {a['drivers_improved']} of {n}; activated {a['drivers_activated']})",
            "",
            None,
        )
    ]


def _serving_rows(s: dict[str, Any]) -> list[Row]:
    ip, rows = s["in_process"], []
    one = ip["predict"]["batch_1"]["latency_ms"]
    rows.append(
        (
            "predict in-process, 1 history",
            f"{_f(one['median'], 3)} ms (p99 {_f(one['p99'], 3)})",
            "≤ 0.5 ms",
            one["median"] <= 0.5,
        )
    )
    for b in (64, 1024):
        d = ip["predict"][f"batch_{b}"]
        figure = f"{_f(d['latency_ms']['median'])} ms ({_f(d['histories_per_s'], 0)} histories/s)"
        rows.append((f"predict in-process, batch {b}", figure, "", None))
    for h in s["http"]["predict"]:
        lat = h["latency_ms"]
        figure = (
            f"p50 {_f(lat['median'])} ms, p99 {_f(lat['p99'])} ms, "
            f"{_f(h['requests_per_s'], 0)} req/s, "
            f"{h['errors']} errors of {h['requests']:,}"
        )
        target, met = {
            1: ("p50 ≤ 3 ms", lat["median"] <= 3),
            8: ("≥ 500 req/s, no errors", h["requests_per_s"] >= 500 and h["errors"] == 0),
        }.get(h["clients"], ("", None))
        rows.append(
            (f"HTTP predict, personalised driver, {h['clients']} clients", figure, target, met)
        )
    for b in (1, 64, 1024):
        d = ip["rollout"][f"batch_{b}"]
        lat, sps = d["latency_ms"]["median"], d["follower_steps_per_s"]
        target, met = {1: ("≤ 5 ms", lat <= 5), 1024: ("≥ 2,000,000 steps/s", sps >= 2e6)}.get(
            b, ("", None)
        )
        rows.append(
            (
                f"rollout in-process, {b} × 150 steps",
                f"{_f(lat)} ms, {_f(sps, 0)} follower-steps/s",
                target,
                met,
            )
        )
    if torch_eager := ip["rollout"].get("batch_1024_torch"):  # the training path, for scale
        lat, sps = torch_eager["latency_ms"]["median"], torch_eager["follower_steps_per_s"]
        rows.append(
            (
                "rollout 1024 × 150 on torch's eager loop (training path)",
                f"{_f(lat)} ms, {_f(sps, 0)} follower-steps/s",
                "",
                None,
            )
        )
    h = s["http"]["rollout"]["latency_ms"]
    rows.append(("HTTP rollout, 150 steps", f"{_f(h['median'])} ms (p99 {_f(h['p99'])})", "", None))
    return rows


def _training_rows(t: dict[str, Any]) -> list[Row]:
    rows: list[Row] = [
        (
            f"MAML outer step ({t['config']['meta_batch']} drivers, "
            f"{t['config']['query_events']} query events each), second-order (torch)",
            f"{_f(t['second_order'])} s",
            "",
            None,
        ),
        (
            "MAML outer step, first-order (compiled loop, shipped)",
            f"{_f(t['first_order'])} s",
            "",
            None,
        ),
        ("pre-training step (128 events)", f"{_f(t['pretrain_seconds_per_iter'], 3)} s", "", None),
        ("peak memory of meta-training", f"{_f(t['peak_rss_bytes'] / 2**20, 0)} MiB", "", None),
    ]
    if folds := t.get("fold_meta_training_seconds"):
        minutes = np.array([f["total"] for f in folds]) / 60
        rows.append(
            (
                f"meta-training one ZalaZone fold (pre-train + MAML; the {len(folds)} runs of "
                "the evaluation, two at a time)",
                f"{_f(float(np.median(minutes)), 1)} min "
                f"(min {_f(minutes.min(), 1)}, max {_f(minutes.max(), 1)})",
                "≤ 10 min",
                bool(minutes.max() <= 10),
            )
        )
    return rows


def _storage_rows(st: dict[str, Any]) -> list[Row]:
    mib = 2**20
    return [
        (
            "stored delta",
            f"{st['delta_bytes']:,} B "
            f"({_f(st['delta_db_bytes_per_driver'], 0)} B/driver in SQLite)",
            "",
            None,
        ),
        (
            f"stored event ({st['event_samples']} samples)",
            f"{st['event_payload_bytes']:,} B payload, {_f(st['event_db_bytes'], 0)} B in SQLite",
            "",
            None,
        ),
        (
            f"service RSS, {st['drivers_with_deltas']:,} drivers with deltas",
            f"{_f(st['service_rss_idle_bytes'] / mib, 0)} MiB idle, "
            f"{_f(st['service_rss_after_bytes'] / mib, 0)} "
            f"MiB after serving {st['drivers_served']:,} of them",
            "",
            None,
        ),
    ]


def _overhead_line(r: dict[str, Any]) -> str:
    """This virtual machine's speed drifts; most figures scale with the cost of one tiny op."""
    before, after = r.get("dispatch_overhead_before"), r.get("dispatch_overhead_after")
    if not before or not after:
        return ""
    return (
        f"Machine state: one tiny torch op took {_f(before['torch_add_us'])} µs before and "
        f"{_f(after['torch_add_us'])} µs after (NumPy {_f(before['numpy_add_us'])} / "
        f"{_f(after['numpy_add_us'])} µs); on a shared VM this drifts, and the figures bound "
        "by per-operation overhead move with it."
    )


def markdown(r: dict[str, Any]) -> str:
    m = r["machine"]
    runs = sorted(
        {
            (s["command"], s["started"], str(s.get("commit"))[:7])
            for s in r.get("sections", {}).values()
        },
        key=lambda x: x[1],
    )
    commands = "; ".join(f"`{c}` ({t}, commit {k})" for c, t, k in runs) or (
        f"`{r['command']}` ({r['started']}, commit {str(r.get('commit'))[:7]})"
    )
    lines = [
        "# MetaFollower benchmarks",
        "",
        f"Command: {commands}. Machine: {m['cpu']}, {m['cores']} cores, "
        f"Python {m['python']}, torch {m['torch']}, one torch thread. Figures are medians over "
        "repeats (p99 where given).",
        "",
        _overhead_line(r),
        "",
        "| benchmark | figure | target | |",
        "|---|---|---|---|",
    ]
    builders = {
        "personalization": _personalization_rows,
        "api": _api_rows,
        "serving": _serving_rows,
        "training": _training_rows,
        "storage": _storage_rows,
    }
    for name, build in builders.items():
        if name in r:
            lines += [f"| {a} | {b} | {c} | {_ok(d)} |" for a, b, c, d in build(r[name])]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
