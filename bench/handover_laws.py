"""What the handover alone buys a classical law: the evaluation's own pooled GHR and IDM re-scored.

Reads an evaluation report (`trainer evaluate … --out PREFIX`: its splits and the pooled laws'
parameters of every fold and seed), rolls the same laws over the same test drivers' query
events with and without MetaFollower's handover, and prints the pooled mean and the driver
median as the report computes them; the rows without it reproduce the report's. (The
evaluation's own `ghr_handover` and `idm_handover` rows calibrate the laws with the handover;
this re-scores the parameters calibrated without it.)

    python -m bench.handover_laws reports/zalazone-5fold.json --events data/zalazone.csv
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from metafollower.events import group_by_driver, read_events
from metafollower.idm import GHR_PARAM_NAMES, IDM_PARAM_NAMES
from metafollower.model import FixedLaw
from metafollower.simulate import Batch, rollout, spacing_mse
from trainer.training import TrainConfig, split_support_query

LAWS: dict[Literal["ghr", "idm"], tuple[str, ...]] = {
    "ghr": GHR_PARAM_NAMES,
    "idm": IDM_PARAM_NAMES,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("report", help="an evaluation's PREFIX.json")
    p.add_argument("--events", default="data/zalazone.csv")
    p.add_argument("--handover", type=float, nargs="*", default=[0.0, TrainConfig().handover])
    args = p.parse_args()
    report = json.loads(Path(args.report).read_text())
    drivers = group_by_driver(read_events(args.events))
    warmup = TrainConfig().history
    splits = {(s["seed"], s["fold"]): s["test_drivers"] for s in report["split"]}
    # (law, handover) -> driver -> per-event MSEs over seeds
    scores: dict[tuple[str, float], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for job in report["jobs"]:
        if job["family"] != "classical":
            continue
        for driver in splits[(job["seed"], job["fold"])]:
            query = Batch.from_events(split_support_query(drivers[driver])[1])
            for law, names in LAWS.items():
                params = torch.tensor([job[f"{law}_params"][n] for n in names])
                for tau in args.handover:
                    with torch.no_grad():
                        out = rollout(FixedLaw(law, params, handover=tau), query, warmup=warmup)
                    scores[(law, tau)][driver] += spacing_mse(out, query).tolist()
    rows = []
    for (name, tau), per_driver in scores.items():
        pooled = float(np.mean([x for xs in per_driver.values() for x in xs]))
        median = float(np.median([np.mean(xs) for xs in per_driver.values()]))
        rows.append({"law": name, "handover": tau, "spacing_mse": pooled, "driver_median": median})
        print(f"{name} handover {tau:g} s: pooled {pooled:.2f} m², driver median {median:.2f} m²")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
