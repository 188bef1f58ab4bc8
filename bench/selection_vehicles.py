"""Which held-out vehicles make meta-validation keep the pre-trained start.

Reads evaluation reports (their `jobs`), and for every MetaFollower training run that selected
among single checks (not the checkpoint mean) asks: did outer step 0 validate at least as
well as every later check? It then counts, per meta-validation vehicle and per set of
vehicles, the runs and those whose start validated best, with the median of (best later check
/ start − 1): how much the outer loop moved the held-out vehicles' error.

    python -m bench.selection_vehicles reports/*5fold*.json reports/*/*5fold*.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def start_best_runs(report: dict[str, Any]) -> list[tuple[tuple[str, ...], bool, float]]:
    """(validation vehicles, start validated best, best later / start − 1) per selecting run."""
    runs = []
    for job in report.get("jobs", []):
        curve = dict(map(tuple, job.get("meta_validation") or []))
        if job.get("family") != "lstm_idm" or len(curve) < 2 or 0 not in curve:
            continue
        if job.get("meta_best_iteration") == "average":
            continue  # the checkpoint mean: no single check was chosen
        vehicles = tuple(sorted({d.split("@", 1)[0] for d in job["meta_validation_drivers"]}))
        later = min(v for k, v in curve.items() if k > 0)
        runs.append((vehicles, later >= curve[0], later / curve[0] - 1))
    return runs


def tabulate(runs: list[tuple[tuple[str, ...], bool, float]]) -> list[str]:
    """Markdown tables: per vehicle, then per set of validation vehicles."""
    lines = [
        "| validation vehicle | runs | start validated best | best later check vs start, median |",
        "|---|---:|---:|---:|",
    ]
    by_vehicle: dict[str, list[tuple[bool, float]]] = defaultdict(list)
    by_set: dict[tuple[str, ...], list[bool]] = defaultdict(list)
    for vehicles, start_best, change in runs:
        by_set[vehicles].append(start_best)
        for v in vehicles:
            by_vehicle[v].append((start_best, change))

    def share(rows: list[tuple[bool, float]]) -> float:
        return sum(b for b, _ in rows) / len(rows)

    for v, rows in sorted(by_vehicle.items(), key=lambda kv: (-share(kv[1]), kv[0])):
        median = 100 * float(np.median([c for _, c in rows]))
        lines.append(f"| {v} | {len(rows)} | {sum(b for b, _ in rows)} | {median:+.1f} % |")
    lines += ["", "| validation vehicles | runs | start validated best |", "|---|---:|---:|"]
    for s, flags in sorted(by_set.items(), key=lambda kv: (-sum(kv[1]) / len(kv[1]), kv[0])):
        lines.append(f"| {' + '.join(s)} | {len(flags)} | {sum(flags)} |")
    return lines


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.selection_vehicles", description=__doc__)
    p.add_argument("reports", nargs="+", type=Path, help="evaluation report JSON files")
    args = p.parse_args(argv)
    runs = [r for path in args.reports for r in start_best_runs(json.loads(path.read_text()))]
    print(f"{len(runs)} selecting runs from {len(args.reports)} reports\n")
    print("\n".join(tabulate(runs)))


if __name__ == "__main__":
    main()
