"""Train one fold with the shipped recipe and print a fingerprint of the result (JSON).

Two runs that print the same `weights_sha256` trained the same network to the bit:

    python -m bench.fingerprint --fold 1 --seed 0

The record names the events' hash and the machine, because both move the bits: the import and
the compiled kernels (numba builds for the host CPU) round differently under AVX2 and AVX-512
(reports/ablation.md, round 16).
"""

from __future__ import annotations

import argparse
import hashlib
import json

import torch

from metafollower.events import events_hash, group_by_driver, read_events
from trainer.evaluate import EvalConfig, Split, vehicle_folds
from trainer.report import code_version, machine
from trainer.training import TrainConfig, TrainedNetwork, train_network


def train_fold(
    events: str, fold: int, *, partition_seed: int, seed: int
) -> tuple[Split, TrainedNetwork]:
    """The shipped recipe (MetaFollower) on one vehicle-held-out fold of 5."""
    drivers = group_by_driver(read_events(events))
    split = vehicle_folds(drivers, 5, seed=partition_seed)[fold]
    pooled_de = EvalConfig().pooled_de
    return split, train_network("lstm_idm", split.train, TrainConfig(), seed=seed,
                                pooled_de=pooled_de)  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", default="data/zalazone.csv")
    p.add_argument("--fold", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    version = code_version()
    torch.set_num_threads(1)
    _, trained = train_fold(args.events, args.fold, partition_seed=args.seed, seed=args.seed)
    digest = hashlib.sha256()
    for name, p_ in sorted(trained.adapter().model.named_parameters()):
        digest.update(name.encode() + p_.detach().numpy().tobytes())
    info = trained.info
    print(json.dumps({
        "fold": args.fold, "seed": args.seed, **version,
        "weights_sha256": digest.hexdigest(),
        "pooled_idm_spacing_mse": info.get("pooled_idm_spacing_mse"),
        "best_iteration": info["meta_best_iteration"], "meta_validation": info["meta_validation"],
        "events_sha256": events_hash(read_events(args.events)), "machine": machine(),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
