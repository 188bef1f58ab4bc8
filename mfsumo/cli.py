"""`metafollower-sumo`: run SUMO with personalised drivers, write vTypes, the ring, the report."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from metafollower.artifact import ArtifactError, load_artifact

DEFAULT_ARTIFACT = "service/artifacts/default"


def _db_url(args: argparse.Namespace) -> str:
    return args.db or os.environ.get("METAFOLLOWER_DATABASE_URL", "sqlite:///./metafollower.db")


def _add_model_source(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the model runs (in-process by default)")
    g.add_argument(
        "--artifact", default=DEFAULT_ARTIFACT, help=f"artifact directory ({DEFAULT_ARTIFACT})"
    )
    g.add_argument(
        "--db", help="service database URL for the drivers' deltas (METAFOLLOWER_DATABASE_URL)"
    )
    g.add_argument("--service", help="URL of a running service: ask it over HTTP instead")
    g.add_argument(
        "--api-key", default=os.environ.get("METAFOLLOWER_API_KEY"), help="X-API-Key for --service"
    )
    g.add_argument(
        "--memory", choices=["state", "window"], default="state",
        help="in-process: keep each vehicle's LSTM state (state), or re-read its last --history "
        "samples every step as the service does (window); over HTTP always window",
    )  # fmt: skip
    g.add_argument("--history", type=int, default=150, help="samples re-read per step (150)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="metafollower-sumo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a SUMO scenario with mapped vehicles driven by the model")
    p.add_argument("--net", required=True, help="SUMO network (.net.xml)")
    p.add_argument(
        "--routes", required=True, nargs="+", help="route/additional files (vTypes included)"
    )
    p.add_argument(
        "--driver", required=True, action="append", dest="drivers",
        help="FLEET/DRIVER=VEHICLE or population=VEHICLE (VEHICLE: an fnmatch pattern); repeatable",
    )  # fmt: skip
    p.add_argument("--end", type=float, default=3600.0, help="simulated seconds (3600)")
    p.add_argument(
        "--control", choices=["speed", "idm-params"], default="speed",
        help="set the vehicle's speed from the model's acceleration, or write the model's per-step "
        "IDM parameters to the vehicle and let SUMO's IDM drive (time-varying mode)",
    )  # fmt: skip
    p.add_argument("--backend", choices=["libsumo", "traci"], default="libsumo")
    p.add_argument("--out", default="runs/sumo/trajectories.csv", help=".csv or .parquet")
    _add_model_source(p)

    p = sub.add_parser("vtypes", help="SUMO vTypes (IDM fitted to each driver's profile)")
    p.add_argument(
        "--driver", required=True, action="append", dest="drivers", help="FLEET/DRIVER; repeatable"
    )
    p.add_argument("--artifact", default=DEFAULT_ARTIFACT)
    p.add_argument("--db", help="service database URL (METAFOLLOWER_DATABASE_URL)")
    p.add_argument(
        "--events", help="instead of the database: adapt each driver on this events file"
    )
    p.add_argument("--length", type=float, default=5.0, help="vehicle length, m (5)")
    p.add_argument("--out", required=True, help="additional file to write (.add.xml)")

    p = sub.add_parser(
        "ring", help="the 230 m ring of Sugiyama et al. (22 vehicles) with mapped drivers"
    )
    p.add_argument(
        "--driver", action="append", dest="drivers", default=[],
        help="FLEET/DRIVER=ring.NN (pattern, e.g. 'ring.0[0-4]'); the rest are --others",
    )  # fmt: skip
    p.add_argument(
        "--others", choices=["idm", "population"], default="idm", help="unmapped vehicles"
    )
    p.add_argument("--end", type=float, default=300.0)
    p.add_argument("--backend", choices=["libsumo", "traci"], default="libsumo")
    p.add_argument(
        "--out", default="runs/ring", help="directory (network, routes, trajectories, figure)"
    )
    _add_model_source(p)

    p = sub.add_parser("report", help="reports/sumo: ring runs, platoon, string stability, speed")
    p.add_argument("--events", default="data/zalazone.csv", help="imported OpenACC events")
    p.add_argument("--artifact", default=DEFAULT_ARTIFACT)
    p.add_argument("--out", default="reports/sumo")
    p.add_argument("--ring-seconds", type=float, default=300.0)
    p.add_argument("--http-steps", type=int, default=300, help="ring steps timed over HTTP")
    return parser


def _controller(args: argparse.Namespace, artifact: Any, maps: list) -> Any:
    from mfsumo.controllers import HttpController, StatefulController, WindowController
    from mfsumo.drivers import weights_from_db

    if args.service:
        return HttpController(
            args.service, api_key=args.api_key, history=args.history, dt=artifact.config.dt
        )
    weights = weights_from_db(artifact, _db_url(args), maps)
    if args.memory == "window":
        return WindowController(artifact.model, weights, args.history)
    return StatefulController(artifact.model, weights)


def _summary(result: Any, out: str) -> dict[str, Any]:
    return {
        "trajectories": out,
        "simulated_s": round(result.sim_seconds, 3),
        "model_vehicle_steps": result.mapped_steps,
        "vehicle_steps_per_s": round(result.vehicle_steps_per_s, 1),
        "sumo_collisions": result.collisions,
        "sumo_emergency_braking": result.emergency_braking,
        "sumo_emergency_stops": result.emergency_stops,
        "collision_events": result.collision_events[:20],
    }


def cmd_run(args: argparse.Namespace) -> None:
    from mfsumo import bridge
    from mfsumo.drivers import DriverMap

    maps = [DriverMap.parse(d) for d in args.drivers]
    artifact = load_artifact(args.artifact)
    controller = _controller(args, artifact, maps)
    result = bridge.run(
        net=args.net, routes=args.routes, maps=maps, controller=controller, dt=artifact.config.dt,
        end=args.end, control=args.control, backend=args.backend,
    )  # fmt: skip
    bridge.write_trajectories(result.trajectories, args.out)
    summary = {
        **_summary(result, args.out),
        "mode": f"http {args.service}" if args.service else f"in-process, memory={args.memory}",
        "control": args.control,
        "backend": args.backend,
    }
    text = json.dumps(summary, indent=1)
    Path(f"{args.out}.summary.json").write_text(text)
    print(text)


def cmd_vtypes(args: argparse.Namespace) -> None:
    from metafollower.profile import model_profile
    from metafollower.vtype import VTypeSpec, fit_idm, vtype_xml
    from mfsumo.drivers import DriverMap, weights_from_db

    artifact = load_artifact(args.artifact)
    specs = []
    if args.events:
        from metafollower.events import group_by_driver, read_events
        from mfsumo.drivers import adapted_weights

        by_driver = group_by_driver(read_events(args.events))
        for d in args.drivers:
            if d not in by_driver:
                raise ValueError(f"{args.events}: no events of driver {d!r}")
            w, reason = adapted_weights(artifact, by_driver[d])
            personal = w is not None
            if w is None:
                from mfsumo.drivers import population_weights

                w = population_weights(artifact)
            fit = fit_idm(model_profile(artifact.model, w))
            specs.append(VTypeSpec(d, d, fit, artifact.version, personal))
            print(f"{d}: {reason}; fit RMS spacing {fit.rms_spacing:.2f} m")
    else:
        maps = [DriverMap.parse(f"{d}=*") for d in args.drivers]
        weights = weights_from_db(artifact, _db_url(args), maps)
        for m in maps:
            fit = fit_idm(model_profile(artifact.model, weights[m.key]))
            specs.append(VTypeSpec(m.key.replace("/", "."), m.key, fit, artifact.version, True))
            print(f"{m.key}: fit RMS spacing {fit.rms_spacing:.2f} m")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(vtype_xml(specs, length=args.length, dt=artifact.config.dt))
    print(f"wrote {out} ({len(specs)} vTypes)")


def cmd_ring(args: argparse.Namespace) -> None:
    from mfsumo import ring
    from mfsumo.drivers import POPULATION, DriverMap

    maps = [DriverMap.parse(d) for d in args.drivers]
    if args.others == "population":
        maps.append(DriverMap(None, POPULATION, "ring.*"))
    artifact = load_artifact(args.artifact)
    controller = _controller(args, artifact, maps)
    out = Path(args.out)
    run = ring.run_ring(
        out, maps, controller, dt=artifact.config.dt, end=args.end, backend=args.backend
    )
    print(json.dumps({**_summary(run.result, str(run.trajectories)), "speed_std": run.speed_std,
                      "figure": str(run.figure)}, indent=1))  # fmt: skip


def cmd_report(args: argparse.Namespace) -> None:
    from mfsumo import report

    path = report.build(
        events=args.events, artifact=args.artifact, out=Path(args.out),
        ring_seconds=args.ring_seconds, http_steps=args.http_steps,
    )  # fmt: skip
    print(f"wrote {path}")


COMMANDS = {"run": cmd_run, "vtypes": cmd_vtypes, "ring": cmd_ring, "report": cmd_report}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    torch.set_num_threads(1)
    try:
        COMMANDS[args.command](args)
    except (ArtifactError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
