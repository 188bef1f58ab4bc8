"""Distributed meta-training speed: first-order outer steps per second with 1 and N ranks.

`python -m bench.distributed --events data/zalazone.csv --ranks 1 2 --steps 30` runs the outer
loop of the training recipe (12 drivers per step, the bundled artifact's inner loop) from the
bundled artifact's weights on the meta-train drivers (no pre-training, no validation: only
outer steps are timed), once per rank count: 1 rank is the plain process, N > 1 ranks are
`torchrun --standalone --nproc-per-node N` with gloo. Each run also checks that its weights
equal the 1-rank run's. `--repeat R` interleaves R rounds and reports the median. Writes
PREFIX.json and prints a table.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.common import ROOT
from trainer.report import code_version

DEFAULT_ARTIFACT = ROOT / "service" / "artifacts" / "default"


def rank_run(events: str, artifact: str, steps: int, warmup: int, out: str) -> None:
    """One rank (or the single process): time `steps` outer steps after `warmup` ones."""
    from dataclasses import replace

    import torch

    from metafollower.adapt import InnerRates
    from metafollower.artifact import load_artifact
    from metafollower.events import group_by_driver, read_events
    from trainer.distributed import DistributedShare, TaskShare, launched_by_torchrun
    from trainer.training import TrainConfig, make_tasks, meta_train_first_order
    from trainer.training import split_validation_drivers as split

    torch.set_num_threads(1)
    share = DistributedShare() if launched_by_torchrun() else TaskShare()
    art = load_artifact(artifact)
    drivers = group_by_driver(read_events(events))
    train_ids, _ = split(sorted(drivers), share=0.15, seed=0)
    config = replace(TrainConfig(), adapt=art.adapt_config)
    tasks = make_tasks({d: drivers[d] for d in train_ids}, art.config, config.adapt)
    model = art.model
    assert art.inner_lrs is not None
    rates = InnerRates.from_rates(model, config.adapt, art.inner_lrs)
    times = {}
    for name, n in (("warmup", warmup), ("timed", steps)):
        t0 = time.perf_counter()
        meta_train_first_order(
            model, tasks, replace(config, meta_iters=n), seed=0, rates=rates, share=share
        )
        times[name] = time.perf_counter() - t0
    share.check_same(model, rates)
    digest = hashlib.sha256()
    for p in [*model.parameters(), *rates.parameters()]:
        digest.update(p.detach().numpy().tobytes())
    if share.is_main:
        Path(out).write_text(
            json.dumps(
                {
                    "ranks": share.world,
                    "steps": steps,
                    "seconds": times["timed"],
                    "steps_per_s": steps / times["timed"],
                    "meta_train_drivers": len(tasks),
                    "meta_batch": config.meta_batch,
                    "weights_sha256": digest.hexdigest(),
                }
            )
        )
    share.close()


def measure(events: str, artifact: str, ranks: int, steps: int, warmup: int, work: Path) -> dict:
    out = work / f"distributed-{ranks}.json"
    args = ["--rank-run", "--events", events, "--artifact", artifact]
    args += ["--steps", str(steps), "--warmup", str(warmup), "--out", str(out)]
    if ranks == 1:
        cmd = [sys.executable, "-m", "bench.distributed", *args]
    else:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        cmd += [f"--nproc-per-node={ranks}", "-m", "bench.distributed", *args]
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    subprocess.run(cmd, cwd=ROOT, env=env, check=True)
    result: dict[str, Any] = json.loads(out.read_text())
    return result


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.distributed", description=__doc__)
    p.add_argument("--events", default=str(ROOT / "data" / "zalazone.csv"))
    p.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--steps", type=int, default=30, help="timed outer steps per run")
    p.add_argument("--warmup", type=int, default=2, help="outer steps before the timing")
    p.add_argument(
        "--repeat", type=int, default=1, help="rounds of all rank counts, interleaved (median)"
    )
    p.add_argument("--out", default=str(ROOT / "runs" / "distributed.json"))
    p.add_argument("--rank-run", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.rank_run:
        rank_run(args.events, args.artifact, args.steps, args.warmup, args.out)
        return 0
    work = Path(args.out).parent
    work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    runs: dict[int, list[dict[str, Any]]] = {r: [] for r in args.ranks}
    for _ in range(args.repeat):  # interleaved: a change in the machine's load hits all
        for r in args.ranks:
            runs[r].append(measure(args.events, args.artifact, r, args.steps, args.warmup, work))
    rows = []
    for r in args.ranks:
        rates = sorted(run["steps_per_s"] for run in runs[r])
        rows.append(
            {
                **runs[r][0],
                "steps_per_s": rates[len(rates) // 2],
                "steps_per_s_all": [run["steps_per_s"] for run in runs[r]],
                "weights_sha256_all": sorted({run["weights_sha256"] for run in runs[r]}),
            }
        )
    base = rows[0]["steps_per_s"]
    for row in rows:
        row["speed_up"] = row["steps_per_s"] / base
        row["equal_to_first"] = row["weights_sha256_all"] == rows[0]["weights_sha256_all"]
    report = {
        "command": "python -m bench.distributed "
        + " ".join(sys.argv[1:] if argv is None else argv),
        **code_version(),  # which code made the figures
        "load_average_before": load,
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
        "rows": rows,
    }
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"{'ranks':>5} {'steps/s':>8} {'speed-up':>8} {'same weights':>12}")
    for row in rows:
        print(
            f"{row['ranks']:>5} {row['steps_per_s']:>8.3f} {row['speed_up']:>8.2f} "
            f"{row['equal_to_first']!s:>12}"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
