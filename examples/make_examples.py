"""Writes the JSON bodies of the README's curl walk-through (a synthetic cautious driver)."""

from __future__ import annotations

import json
from pathlib import Path

from metafollower.idm import IDMParams
from metafollower.synthetic import generate

HERE = Path(__file__).resolve().parent
CAUTIOUS = IDMParams(v0=26.0, T=2.4, s0=5.0, a=0.7, b=1.2)
# events uploaded; one more is the held-out history. 16 give the guard 4 held-out events: with
# 12 (3 held out) the bundled artifact's delta was refused although it cut the support error
# from 284 to 45 m², the 3 newest events being ones the population model already fits
UPLOADED = 16


def _round(values) -> list[float]:
    return [round(float(v), 3) for v in values]


def main() -> None:
    events = generate(drivers=1, events_per_driver=UPLOADED + 1, seed=21, driver=CAUTIOUS)
    upload = {
        "events": [
            {
                "event_id": f"trip-{i:02d}",
                "dt": e.dt,
                "spacing": _round(e.spacing),
                "follower_speed": _round(e.follower_speed),
                "leader_speed": _round(e.leader_speed),
            }
            for i, e in enumerate(events[:UPLOADED])
        ]
    }
    held_out = events[UPLOADED]
    history = {
        "dt": held_out.dt,
        "spacing": _round(held_out.spacing[:10]),
        "follower_speed": _round(held_out.follower_speed[:10]),
        "leader_speed": _round(held_out.leader_speed[:10]),
    }
    rollout = {
        "dt": held_out.dt,
        "leader_speed": _round(held_out.leader_speed[9:]),
        "warmup": history,
    }
    for name, body in (
        ("events.json", upload),
        ("history.json", history),
        ("rollout.json", rollout),
    ):
        (HERE / name).write_text(json.dumps(body, separators=(",", ":")) + "\n")
    truth = {"spacing": _round(held_out.spacing[9:])}
    (HERE / "rollout_observed.json").write_text(json.dumps(truth) + "\n")


if __name__ == "__main__":
    main()
