"""What an ensemble of training seeds could buy: each seed's personalised query rollouts of
one fold, then their spacing averaged over seeds and scored (a diagnostic, not a model: the
average of closed-loop trajectories is no closed loop of its own), and the closed-loop
ensemble that is one: each step's acceleration the mean of the seeds' personalised networks
(each with its own LSTM state), on torch.

    python -m bench.ensemble train --fold 0 --seed 1 --out runs/ensemble/f0-s1.npz
    python -m bench.ensemble score runs/ensemble/*.npz

Every seed trains on the same partition (`--partition-seed`, default 0: the ablation's folds),
so the seeds differ in their training draws only.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from bench.fingerprint import train_fold
from metafollower.adapt import Params
from metafollower.backend import to_numpy
from metafollower.events import group_by_driver, read_events
from metafollower.model import CarFollower, TorchNet
from metafollower.simulate import Batch, closed_loop_mask, rollout
from trainer.report import code_version
from trainer.training import split_support_query


def train(args: argparse.Namespace) -> None:
    """One seed of one fold: the personalised and the start's query spacing per driver."""
    torch.set_num_threads(1)
    split, trained = train_fold(
        args.events, args.fold, partition_seed=args.partition_seed, seed=args.seed
    )
    adapter = trained.adapter()
    arrays: dict[str, np.ndarray] = {}
    personal_params: dict[str, dict[str, torch.Tensor]] = {}
    for driver, evs in split.test.items():
        support, query = split_support_query(evs)
        q = Batch.from_events(query).numpy()
        personal = adapter.personalize(support).params
        personal_params[driver] = {n: p.detach() for n, p in personal.items()}
        for row, params in (("personalised", personal), ("start", adapter.start)):
            result = adapter.model.compiled_net(to_numpy(params)).rollout(q)
            arrays[f"{row}/{driver}"] = np.asarray(result.spacing)
        arrays[f"observed/{driver}"] = np.asarray(q.spacing)
        arrays[f"mask/{driver}"] = np.asarray(closed_loop_mask(q, result.warmup))
    meta = {"fold": args.fold, "seed": args.seed, "partition_seed": args.partition_seed,
            "best_iteration": trained.info["meta_best_iteration"], **code_version()}  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(args.out, **arrays)  # type: ignore[arg-type]
    torch.save({"model": adapter.model, "params": personal_params}, _networks(args.out))


def _networks(npz: str | Path) -> Path:
    return Path(npz).with_suffix(".pt")


class Ensemble:
    """Policy: the mean acceleration of several networks, each carrying its own state."""

    stateful = True

    def __init__(self, members: list[TorchNet]):
        self.members = members
        self.handover = members[0].handover  # the same recipe: one handover

    def initial_carry(self, shape: tuple[int, ...]) -> list:
        return [m.initial_carry(shape) for m in self.members]

    def step(
        self, spacing: torch.Tensor, speed: torch.Tensor, leader: torch.Tensor, carry: list
    ) -> tuple[torch.Tensor, list, None]:
        out = [m.step(spacing, speed, leader, c) for m, c in zip(self.members, carry, strict=True)]
        return torch.stack([a for a, _, _ in out]).mean(0), [c for _, c, _ in out], None


def _members(runs: list[Path]) -> list[tuple[CarFollower, dict[str, Params]]]:
    """Each seed's network and its personalised weights per driver (read once per fold)."""
    saved = [torch.load(_networks(f), weights_only=False) for f in runs]
    return [(x["model"], x["params"]) for x in saved]


def _closed_loop(
    members: list[tuple[CarFollower, dict[str, Params]]], driver: str, query: Batch
) -> np.ndarray:
    """The closed-loop ensemble's spacing on one driver's query events (torch, float32)."""
    nets = [model.torch_net(params[driver]) for model, params in members]
    with torch.no_grad():
        result = rollout(Ensemble(nets), query, warmup=nets[0].config.history)
    return result.spacing.numpy()


def _mse(spacing: np.ndarray, observed: np.ndarray, mask: np.ndarray) -> float:
    """Mean over events of each event's closed-loop spacing MSE (m²)."""
    per_event = ((spacing - observed) ** 2 * mask).sum(-1) / np.maximum(mask.sum(-1), 1)
    return float(per_event.mean())


def score(args: argparse.Namespace) -> None:
    """Per fold and driver: each seed's error, the mean member's, and the seed average's."""
    by_fold: dict[int, list[np.lib.npyio.NpzFile]] = defaultdict(list)
    paths: dict[int, list[Path]] = defaultdict(list)
    for f in args.files:
        z = np.load(f)
        fold = json.loads(str(z["meta"]))["fold"]
        by_fold[fold].append(z)
        paths[fold].append(Path(f))
    events_of = group_by_driver(read_events(args.events)) if args.closed_loop else {}
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for fold, runs in sorted(by_fold.items()):
        members_of_fold = _members(paths[fold]) if args.closed_loop else []
        drivers = sorted(k.split("/", 1)[1] for k in runs[0].files if k.startswith("observed/"))
        for row in ("personalised", "start"):
            for d in drivers:
                obs, mask = runs[0][f"observed/{d}"], runs[0][f"mask/{d}"]
                members = [_mse(z[f"{row}/{d}"], obs, mask) for z in runs]
                mean_traj = np.mean([z[f"{row}/{d}"] for z in runs], axis=0)
                out[row]["first_seed"].append(members[0])
                out[row]["mean_member"].append(float(np.mean(members)))
                out[row]["ensemble"].append(_mse(mean_traj, obs, mask))
                if row == "personalised" and args.closed_loop:
                    _, query = split_support_query(events_of[d])
                    q = Batch.from_events(query)
                    out[row]["closed_loop_ensemble"].append(
                        _mse(_closed_loop(members_of_fold, d, q), obs, mask)
                    )
                out[row]["driver"].append(f"{fold}:{d}")  # type: ignore[arg-type]
    seeds = sorted({json.loads(str(z["meta"]))["seed"] for runs in by_fold.values() for z in runs})
    summary = {
        "folds": sorted(by_fold),
        "seeds": seeds,
        **{
            row: {
                k: {"mean": float(np.mean(v)), "median": float(np.median(v))}
                for k, v in cols.items()
                if k != "driver"
            }
            for row, cols in out.items()
        },
        "per_driver": {row: dict(cols) for row, cols in out.items()},
    }
    print(json.dumps(summary))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="one seed of one fold")
    t.add_argument("--events", default="data/zalazone.csv")
    t.add_argument("--fold", type=int, default=0)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--partition-seed", type=int, default=0)
    t.add_argument("--out", required=True)
    s = sub.add_parser("score", help="the seeds' files of one or more folds")
    s.add_argument("files", nargs="+")
    s.add_argument("--events", default="data/zalazone.csv")
    s.add_argument("--closed-loop", action="store_true", help="also the closed-loop ensemble")
    args = p.parse_args()
    train(args) if args.command == "train" else score(args)


if __name__ == "__main__":
    main()
