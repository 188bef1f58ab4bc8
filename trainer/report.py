"""Evaluation reports: PREFIX.json (everything) and PREFIX.md (the table), written atomically."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import torch

from trainer.evaluate import MODEL_LABELS


def machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "platform": platform.platform(),
    }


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
        f"sha256 {data['hash'][:12]}…). Split: {report['split_kind']}; per test driver "
        "support : query = 1 : 2, chronological (support = its earliest third). "
        f"Seeds: {', '.join(map(str, report['seeds']))}. Wall time: "
        f"{report['wall_seconds'] / 60:.1f} min on {report['machine']['cores']} cores "
        f"({report['workers']} worker processes)."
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


def markdown(report: dict[str, Any]) -> str:
    query_events = report["rows"][0]["query_events"] if report["rows"] else 0
    lines = [
        f"# MetaFollower evaluation: {report['title']}",
        "",
        f"Command: `{report['command']}`",
        "",
        _summary(report),
        "",
        "Closed-loop simulation over each query event after a 1 s observed warm-up; spacing MSE "
        "in m², mean over query events (± std over folds × seeds), and the median over test "
        "drivers of each driver's mean.",
        "",
        TABLE_HEADER,
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        *(table_row(r) for r in report["rows"]),
        "",
        f"{query_events} query events per model (summed over seeds).",
        "",
    ]
    if len(report["split"]) > 1 or len(report["seeds"]) > 1:
        lines += _fold_table(report)
    lines += ["## Split", ""]
    for s in report["split"]:
        lines.append(
            f"- fold {s['fold']}: test vehicles {', '.join(s['test_vehicles'])} "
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
