"""Evaluation reports: PREFIX.json (everything) and PREFIX.md (the table), written atomically."""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trainer.breakdown import SLOW, band_order
from trainer.evaluate import MODEL_LABELS


def machine() -> dict[str, Any]:
    """The CPU, its widest vector extension and the numeric libraries: trained weights differ
    between machines that differ in these (reports/ablation.md, round 11)."""
    import os
    from importlib.metadata import version

    cpu, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    simd = next((f for f in ("avx512f", "avx2", "sse4_2") if f in flags), "unknown")
    return {
        "cpu": cpu,
        "simd": simd,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        **{lib: version(lib) for lib in ("numpy", "numba", "scipy")},
        "platform": platform.platform(),
    }


def code_version(root: Path | None = None) -> dict[str, Any]:
    """The checkout's commit and whether tracked files differ from it (None: not a git tree)."""
    root = root or Path(__file__).resolve().parents[1]

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=30, check=True
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def code_line(report: dict[str, Any]) -> str:
    code = report.get("code") or report  # older reports nest commit and dirty under "code"
    if not code.get("commit"):
        return "Code: not a git checkout (commit unknown)."
    dirty = " with uncommitted changes to tracked files" if code.get("dirty") else ", clean"
    return f"Code: commit `{code['commit']}`{dirty}."


def _fmt(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "–"
    return f"{x:.{digits}f}" if abs(x) < 1e4 else f"{x:.3g}"


TABLE_HEADER = (
    "| model | spacing MSE | ± folds | vs IDM | driver median | speed RMSE (m/s) "
    "| collisions ‰ (n) | adapt s/driver |"
)


def table_row(r: dict[str, Any]) -> str:
    cells = [
        f"{MODEL_LABELS.get(r['model'], r['model'])} (`{r['model']}`)",
        _fmt(r["spacing_mse"]),
        _fmt(r["spacing_mse_fold_std"]),
        _fmt(r["vs_idm"]),
        _fmt(r["spacing_mse_driver_median"]),
        _fmt(r["speed_rmse"], 3),
        f"{_fmt(r['collision_rate_permille'], 1)} ({r['collisions']})",
        _fmt(r["adapt_seconds_per_driver"], 3),
    ]
    return "| " + " | ".join(cells) + " |"


def _summary(report: dict[str, Any]) -> str:
    data = report["data"]
    return (
        f"Data: `{data['source']}` ({data['drivers']} drivers, {data['events']} events, "
        f"events sha256 `{data['hash']}`). Split: {report['split_kind']}; per test driver "
        "support : query = 1 : 2, chronological (support = its earliest third). "
        f"Seeds: {', '.join(map(str, report['seeds']))}. Wall time: "
        f"{report['wall_seconds'] / 60:.1f} min on {report['machine']['cores']} cores "
        f"({report['workers']} worker processes); the jobs took "
        f"{report.get('job_seconds_total', report['wall_seconds']) / 60:.1f} min in all "
        "(with those resumed from checkpoints)."
    )


def _fold_table(report: dict[str, Any]) -> list[str]:
    keys = sorted({(r["seed"], r["fold"]) for r in report["fold_rows"]})
    lines = ["## Per fold (spacing MSE)", ""]
    lines.append("| model | " + " | ".join(f"s{seed}/f{fold}" for seed, fold in keys) + " |")
    lines.append("|---|" + "---:|" * len(keys))
    for name in [r["model"] for r in report["rows"]]:
        values = {
            (r["seed"], r["fold"]): r["spacing_mse"]
            for r in report["fold_rows"]
            if r["model"] == name
        }
        lines.append(f"| `{name}` | " + " | ".join(_fmt(values.get(k)) for k in keys) + " |")
    return [*lines, ""]


def _change(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:+.1f} %"


def _gain_lines(report: dict[str, Any]) -> list[str]:
    gains = report.get("gains") or []
    if not gains:
        return []
    lines = [
        "## What adaptation adds (each adapted row against its own start, no adaptation)",
        "",
        "| adapted row | its start | mean: start → adapted | driver median: start → adapted "
        "| per-driver ratio, median | drivers improved |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for g in gains:
        lines.append(
            f"| `{g['model']}` | `{g['start']}` | {_fmt(g['start_spacing_mse'])} → "
            f"{_fmt(g['spacing_mse'])} ({_change(g['change_mean'])}) | "
            f"{_fmt(g['start_spacing_mse_driver_median'])} → "
            f"{_fmt(g['spacing_mse_driver_median'])} ({_change(g['change_driver_median'])}) | "
            f"{_fmt(g['per_driver_ratio_median'], 3)} | {g['drivers_improved']} of {g['drivers']} |"
        )
    return [*lines, ""]


def _jobs(report: dict[str, Any], family: str) -> list[dict[str, Any]]:
    return [j for j in report.get("jobs", []) if j.get("family") == family]


def _guard_lines(report: dict[str, Any]) -> list[str]:
    """The guard's decisions scored against what the delta did on the query events."""
    lines: list[str] = []
    for family, row in (("lstm_idm", "metafollower"), ("lstm", "lstm_maml")):
        records = [g for j in _jobs(report, family) for g in j.get("guard", [])]
        if not records:
            continue
        cells = {(a, h): 0 for a in (True, False) for h in (True, False)}
        for g in records:
            cells[(g["activated"], g["adapted"] < g["start"])] += 1
        if not lines:
            lines = [
                "## The guard's decisions against the query outcome",
                "",
                "Per test driver and seed: was the new delta activated, and did the delta (applied "
                "or not) lower the driver's query spacing MSE below its start's?",
                "",
                "| row | accepted, helped | accepted, hurt | refused, would have helped "
                "| refused, would have hurt |",
                "|---|---:|---:|---:|---:|",
            ]
        lines.append(
            f"| `{row}` | {cells[(True, True)]} | {cells[(True, False)]} | "
            f"{cells[(False, True)]} | {cells[(False, False)]} |"
        )
    return [*lines, ""] if lines else []


def _meta_lines(report: dict[str, Any]) -> list[str]:
    """The outer loop: its validation curve and the step each run kept."""
    lines: list[str] = []
    for family in ("lstm_idm", "lstm"):
        jobs = _jobs(report, family)
        curves = [dict(map(tuple, c)) for j in jobs if (c := _selecting_curve(j))]
        if not curves:
            continue
        its = sorted({int(i) for c in curves for i in c})
        best = [j.get("meta_best_iteration") for j in jobs]
        if not lines:
            lines = [
                "## The outer loop (meta-validation: personalised query MSE of held-out "
                "meta-train drivers, m², median over runs)",
                "",
            ]
        med = [_fmt(float(np.median([c[i] for c in curves if i in c]))) for i in its]
        lines += [
            f"`{family}`: " + ", ".join(f"{i}: {m}" for i, m in zip(its, med, strict=True)),
            "",
            *_group_lines(jobs),
            *_soup_lines(jobs),
            *_refit_lines(jobs),
            f"Step kept per run: {', '.join(str(b) for b in best)} "
            f"({sum(1 for b in best if b == 0)} of {len(best)} kept the start).",
            "",
        ]
    return lines


def _selecting_curve(job: dict[str, Any]) -> list[Any]:
    """The validation curve that chose the kept step (with `refit`: the selecting run's)."""
    return job.get("meta_validation") or (job.get("refit") or {}).get("validation") or []


def _refit_lines(jobs: list[dict[str, Any]]) -> list[str]:
    """With `refit`: the curve above is the selecting runs'; the kept weights are not."""
    refits = [j["refit"] for j in jobs if j.get("refit")]
    if not refits:
        return []
    kept = any(r.get("pretraining") == "selecting" for r in refits)
    pretraining = (
        " It starts from the selecting run's pre-trained network (`refit_pretraining`): the "
        "held-out drivers enter MAML only."
        if kept
        else ""
    )
    return [
        "Refit (`refit`): the curve is that of each selecting run; a second run on every "
        f"meta-train driver, the held-out ones included, stopped at the step it kept.{pretraining}",
        "",
    ]


def _soup_lines(jobs: list[dict[str, Any]]) -> list[str]:
    """With several outer loops: the step each loop kept and what the mean of them scores."""
    runs = [j for j in jobs if j.get("outer_loops")]
    if not runs:
        return []
    kept = "; ".join(
        ", ".join(str(loop["best_iteration"]) for loop in j["outer_loops"]) for j in runs
    )
    pairs = [
        (dict(map(tuple, loop["validation"]))[loop["best_iteration"]], j["meta_validation_soup"])
        for j in runs
        if j.get("meta_validation_soup") is not None
        and (loop := j["outer_loops"][0])["best_iteration"] is not None
    ]
    lines = [
        f"{len(runs[0]['outer_loops'])} outer loops per run (`outer_loops`), their weights "
        f"averaged; steps kept per loop: {kept}.",
        "",
    ]
    if pairs:
        first, soup = (float(np.median(v)) for v in zip(*pairs, strict=True))
        better = sum(1 for a, b in pairs if b < a)
        lines += [
            f"Meta-validation, median over runs: the first loop's kept check {_fmt(first)}, "
            f"the mean of the loops {_fmt(soup)} (lower in {better} of {len(pairs)} runs).",
            "",
        ]
    return lines


def _group_lines(jobs: list[dict[str, Any]]) -> list[str]:
    """With meta-train drivers' events held back, the curve is a weighted score of two groups:
    each group's own median curve."""
    groups = [j["meta_validation_groups"] for j in jobs if j.get("meta_validation_groups")]
    if not groups:
        return []
    lines = []
    for label, k in (("held-out vehicles", 1), ("held-back later events of meta-train drivers", 2)):
        by_step: dict[int, list[float]] = {}
        for curve in groups:
            for row in curve:
                if row[k] is not None:
                    by_step.setdefault(int(row[0]), []).append(float(row[k]))
        cells = ", ".join(f"{i}: {_fmt(float(np.median(v)))}" for i, v in sorted(by_step.items()))
        lines.append(f"- {label}: {cells}")
    return ["Its two parts (`validation_events_share`), median over runs:", "", *lines, ""]


def _bound_lines(report: dict[str, Any]) -> list[str]:
    shares = [j["steps_at_bound"] for j in _jobs(report, "lstm_idm") if j.get("steps_at_bound")]
    if not shares:
        return []
    names = list(shares[0])
    return [
        "## Head parameters at a bound (MetaFollower, personalised, query rollouts)",
        "",
        "Share of closed-loop steps within 1 % of the span from a bound, mean over runs: "
        + ", ".join(f"{n} {100 * np.mean([s[n] for s in shares]):.1f} %" for n in names)
        + ".",
        "",
    ]


def _settled_lines(report: dict[str, Any]) -> list[str]:
    """Each test driver's settled gap behind a steady leader beside its observed time gap."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for j in _jobs(report, "lstm_idm"):
        for r in j.get("settled", []):
            rows.setdefault(r["driver"], []).append(r)
    if not rows:
        return []
    speeds = (10, 20, 25)

    def mean(recs: list[dict[str, Any]], key: str) -> float | None:
        vals = [r[key] for r in recs if r.get(key) is not None]
        return float(np.mean(vals)) if vals else None

    lines = [
        "## Settled gaps behind a steady leader (MetaFollower, personalised; mean over seeds)",
        "",
        "Gap in m after 120 s behind a leader at constant speed (started at the population's "
        "gap), as a time gap (gap / speed, s) beside the driver's observed median time gap near "
        "that speed in its support events (|Δv| < 0.5 m/s, ±2.5 m/s; – where it never drove "
        "there); the population model settles at one gap per speed for everybody.",
        "",
        "| driver | " + " | ".join(f"{v} m/s: gap (time gap) · observed" for v in speeds) + " |",
        "|---|" + "---:|" * len(speeds),
    ]
    for driver in sorted(rows):
        cells = []
        for v in speeds:
            gap, obs = mean(rows[driver], f"gap_{v}"), mean(rows[driver], f"observed_time_gap_{v}")
            cells.append(
                f"{_fmt(gap, 1)} ({_fmt(gap / v if gap is not None else None)}) · {_fmt(obs)}"
            )
        lines.append(f"| {driver} | " + " | ".join(cells) + " |")
    first = next(iter(rows.values()))
    lines += [
        "",
        "Population model: "
        + ", ".join(f"{v} m/s {_fmt(mean(first, f'population_gap_{v}'), 1)} m" for v in speeds)
        + " (first driver's runs).",
    ]
    vehicles: dict[str, dict[str, float]] = {}
    for driver, recs in rows.items():
        vehicle, _, condition = driver.partition("@")
        gap = mean(recs, "gap_20")
        if gap is not None:
            vehicles.setdefault(vehicle, {})[condition] = gap
    pairs = {v: c for v, c in vehicles.items() if "ACC-S" in c and "ACC-L" in c}
    if pairs:
        shorter = sum(1 for c in pairs.values() if c["ACC-S"] < c["ACC-L"])
        lines.append(
            f"At 20 m/s the adapted ACC-S driver settles closer than the same vehicle's ACC-L "
            f"driver for {shorter} of {len(pairs)} vehicles ("
            + ", ".join(
                f"{v} {c['ACC-S']:.1f} vs {c['ACC-L']:.1f} m" for v, c in sorted(pairs.items())
            )
            + ")."
        )
    return [*lines, ""]


def _group_table(part: dict[str, Any], order: list[str]) -> list[str]:
    """One breakdown table: a column per group (its distinct query events), a row per model,
    each cell its mean spacing MSE and, in brackets, that over pooled IDM's in the group."""
    groups = [g for g in order if g in part["events"]]
    idm = part["rows"].get("idm", {})
    lines = [
        "| model | " + " | ".join(f"{g} ({part['events'][g]})" for g in groups) + " |",
        "|---|" + "---:|" * len(groups),
    ]
    for name, means in part["rows"].items():
        cells = []
        for g in groups:
            ratio = means[g] / idm[g] if idm.get(g) else None
            cells.append(_fmt(means.get(g)) + ("" if ratio is None else f" ({ratio:.2f})"))
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _breakdown_lines(report: dict[str, Any]) -> list[str]:
    """Where each row's error lies (trainer.breakdown): groups fixed by the data alone."""
    parts = report.get("breakdown")
    if not parts:
        return []
    worst = parts["worst_shares"]
    lines = [
        "## Where the error lies (a diagnostic beside the table above)",
        "",
        "Mean spacing MSE (m²) over the query events of each group and the seeds; in brackets, "
        "over pooled IDM's on the same events. Column heads give the distinct query events.",
        "",
        *_group_table(parts["by_condition"], sorted(parts["by_condition"]["events"])),
        "By the query event's observed time gap (mean spacing / mean follower speed; events "
        f"slower than {SLOW:g} m/s on average apart):",
        "",
        *_group_table(parts["by_time_gap"], band_order()),
        "Share of each row's summed spacing MSE in its worst rollouts (all folds and seeds): "
        + "; ".join(
            f"`{name}` {100 * w['worst_1pct']:.0f} % / {100 * w['worst_5pct']:.0f} %"
            for name, w in worst.items()
        )
        + " (worst 1 % / worst 5 %).",
        "",
    ]
    return lines


def markdown(report: dict[str, Any]) -> str:
    first = report["rows"][0] if report["rows"] else {}
    query_events, seeds = first.get("query_events", 0), len(report["seeds"])
    lines = [
        f"# MetaFollower evaluation: {report['title']}",
        "",
        f"Command: `{report['command']}`",
        "",
        _summary(report),
        "",
        code_line(report),
        "",
        "Closed-loop simulation over each query event after a 1 s observed warm-up; spacing MSE "
        "in m², mean over query events and seeds (± std over folds × seeds), and the median over "
        "test drivers of each driver's mean (over its query events and the seeds).",
        "",
        TABLE_HEADER,
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        *(table_row(r) for r in report["rows"]),
        "",
        f"{query_events} distinct query events per model, each scored once per seed "
        f"({seeds} seed{'s' if seeds != 1 else ''}: {', '.join(map(str, report['seeds']))}).",
        "",
        *_gain_lines(report),
        *_guard_lines(report),
        *_meta_lines(report),
        *_bound_lines(report),
        *_settled_lines(report),
        *_breakdown_lines(report),
    ]
    if len(report["split"]) > 1 or len(report["seeds"]) > 1:
        lines += _fold_table(report)
    lines += ["## Split", ""]
    for s in report["split"]:
        seed = "every seed" if s.get("seed") is None else f"seed {s['seed']}"
        lines.append(
            f"- {seed}, fold {s['fold']}: test vehicles {', '.join(s['test_vehicles'])} "
            f"({len(s['test_drivers'])} drivers, {s['support_events']} support / "
            f"{s['query_events']} query events)"
        )
    lines.append("")
    return "\n".join(lines)


def write_report(prefix: str | Path, report: dict[str, Any]) -> tuple[Path, Path]:
    """Write PREFIX.json and PREFIX.md; each appears whole or not at all."""
    prefix = Path(prefix)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    paths = (prefix.with_name(prefix.name + ".json"), prefix.with_name(prefix.name + ".md"))
    texts = (json.dumps(report, indent=2, default=float), markdown(report))
    tmps = []
    for path, text in zip(paths, texts, strict=True):
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(text)
        tmps.append(tmp)
    for tmp, path in zip(tmps, paths, strict=True):
        tmp.replace(path)
    return paths
