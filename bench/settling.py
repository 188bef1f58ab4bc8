"""How an artifact settles and stops: the figures behind `tests/test_equilibrium.py`'s checks.

Behind a leader at 10, 20 and 25 m/s, started at half, once and twice its equilibrium gap, the
population model and two drivers adapted with the artifact's own inner loop (the tests'
synthetic drivers) drive 120 s; the drift is the gap's change over the last 10 s. Then the
leader brakes at 6 m/s² to a standstill right after the warm-up, with the follower at half its
gap accelerating, steady or braking at the handover: the smallest gap that follows.

    python -m bench.settling [--artifact service/artifacts/default]
"""

from __future__ import annotations

import argparse

import torch

from metafollower.adapt import apply_delta
from metafollower.artifact import load_artifact
from metafollower.events import group_by_driver
from metafollower.inference import Weights, emergency_stop, settle
from metafollower.model import CarFollower, equilibrium_gap_of
from metafollower.personalize import Adapter
from metafollower.synthetic import generate

SPEEDS = (10.0, 20.0, 25.0)  # m/s, the leader's for settling
STOP_SPEEDS = (10.0, 20.0, 30.0)  # m/s, the leader's before it brakes
HANDOVER_ACCELS = (1.5, 0.0, -1.0)  # m/s², the follower's at the handover


def settling_rows(model: CarFollower, params: dict[str, torch.Tensor], name: str) -> list[str]:
    rows = []
    for speed in SPEEDS:
        gap = equilibrium_gap_of(model, params, speed)
        runs = [
            settle(model, Weights.of(params), speed=speed, start_gap=f * gap) for f in (0.5, 1, 2)
        ]
        gaps = " / ".join(f"{r.gap:.2f}" for r in runs)
        drift = max(r.drift for r in runs)
        collided = any(r.collided for r in runs)
        rows.append(f"| {name} | {speed:.0f} | {gap:.2f} | {gaps} | {drift:.3f} | {collided} |")
    return rows


def stop_rows(model: CarFollower, params: dict[str, torch.Tensor]) -> list[str]:
    rows = []
    for speed in STOP_SPEEDS:
        gap = 0.5 * equilibrium_gap_of(model, params, min(speed, 25.0))
        for accel in HANDOVER_ACCELS:
            out = emergency_stop(
                model, Weights.of(params), speed=speed, start_gap=gap, handover_accel=accel
            )
            rows.append(f"| {speed:.0f} | {accel:+.1f} | {out.min_gap:.2f} | {out.collided} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.settling", description=__doc__)
    p.add_argument("--artifact", default="service/artifacts/default")
    args = p.parse_args(argv)
    artifact = load_artifact(args.artifact)
    model = artifact.model
    meta = {n: w.detach() for n, w in model.named_parameters()}
    drivers = {"population": meta}
    events = generate(drivers=6, events_per_driver=12, seed=3)  # the tests' synthetic drivers
    for i, evs in enumerate(list(group_by_driver(events).values())[:2]):
        drivers[f"adapted synthetic {i}"] = apply_delta(
            meta, Adapter.of(artifact).personalize(evs).delta
        )
    print(f"# {artifact.version}\n")
    print("| model | leader m/s | equilibrium gap m | from ½× / 1× / 2× | drift m | collided |")
    print("|---|---:|---:|---|---:|---|")
    for name, params in drivers.items():
        print("\n".join(settling_rows(model, params, name)))
    print("\n| leader m/s before braking | handover accel m/s² | smallest gap m | collided |")
    print("|---:|---:|---:|---|")
    print("\n".join(stop_rows(model, meta)))


if __name__ == "__main__":
    main()
