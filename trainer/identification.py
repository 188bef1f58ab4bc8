"""Does adaptation identify a driver? Synthetic IDM drivers whose equilibrium gap is known.

Meta-train on one synthetic population, then give each of a set of new drivers only a few
support events, personalise as the service does, and drive the result behind a leader at a
constant speed: the settled gap is compared with the driver's true IDM equilibrium gap, and
with the one gap the un-adapted model settles at for everybody.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from metafollower.events import group_by_driver
from metafollower.idm import equilibrium_gap
from metafollower.inference import Weights, settle
from metafollower.model import static_params
from metafollower.synthetic import draw_lags, generate, identification_drivers
from trainer.training import TrainConfig, train_network


@dataclass(frozen=True)
class IdentificationConfig:
    train_drivers: int = 60
    test_drivers: int = 24
    events_per_driver: int = 30  # meta-train drivers
    support_events: int = 12  # what a test driver gives the adaptation
    speed: float = 20.0  # m/s, the leader's constant speed
    seconds: float = 120.0  # of the settling rollout
    # each synthetic driver's acceleration lag (s) drawn from this range (None: no lag); a
    # model with each driver's own lag (TrainConfig.learned_lag) is then scored on it too
    lags: tuple[float, float] | None = None


@dataclass
class DriverIdentification:
    driver_id: str
    true_params: dict[str, float]
    true_gap: float
    population_gap: float
    adapted_gap: float
    error: float  # |adapted − true| / true
    population_error: float
    activated: bool
    drift: float
    true_lag: float | None = None
    population_lag: float | None = None  # the model's, where it has each driver's own
    adapted_lag: float | None = None


def run_identification(
    config: IdentificationConfig, train: TrainConfig, *, seed: int, progress: bool = False
) -> dict[str, Any]:
    started = time.perf_counter()
    population = identification_drivers(config.train_drivers, seed=seed)
    train_lags = _lags(config, config.train_drivers, seed=seed)
    events = generate(
        params=population, lags=train_lags, events_per_driver=config.events_per_driver, seed=seed
    )
    trained = train_network(
        "lstm_idm", group_by_driver(events), train, seed=seed, progress=progress
    )
    model, adapter = trained.model, trained.adapter()
    meta_init = adapter.start
    test_params = identification_drivers(config.test_drivers, seed=seed + 1000)
    test_lags = _lags(config, config.test_drivers, seed=seed + 1000)
    learned_lag = "lag" in model.config.static_params
    population_lag = static_params(model, meta_init)["lag"] if learned_lag else None
    test_events = group_by_driver(
        generate(
            params=test_params,
            lags=test_lags,
            events_per_driver=config.support_events,
            seed=seed + 1000,
            prefix="new",
        )
    )
    population_weights = Weights.of(meta_init)
    rows = []
    lags: list[float | None] = list(test_lags) if test_lags else [None] * len(test_params)
    for (driver, evs), truth, lag in zip(
        sorted(test_events.items()), test_params, lags, strict=True
    ):
        true_gap = equilibrium_gap(config.speed, truth)
        outcome = adapter.personalize(evs)
        kw = {"speed": config.speed, "start_gap": true_gap, "seconds": config.seconds}
        pop = settle(model, population_weights, **kw)
        own = settle(model, Weights.of(outcome.params), **kw)
        rows.append(
            DriverIdentification(
                driver_id=driver,
                true_params=truth.as_dict(),
                true_gap=true_gap,
                population_gap=pop.gap,
                adapted_gap=own.gap,
                error=abs(own.gap - true_gap) / true_gap,
                population_error=abs(pop.gap - true_gap) / true_gap,
                activated=outcome.activated,
                drift=own.drift,
                true_lag=lag,
                population_lag=population_lag,
                adapted_lag=static_params(model, outcome.params)["lag"] if learned_lag else None,
            )
        )
    errors = np.array([r.error for r in rows])
    return {
        "config": asdict(config),
        "train": train.to_dict(),
        "seed": seed,
        "meta_best_iteration": trained.info["meta_best_iteration"],
        "meta_validation": trained.info["meta_validation"],
        "median_error": float(np.median(errors)),
        "max_error": float(errors.max()),
        "within_15": int((errors <= 0.15).sum()),
        "beyond_30": int((errors > 0.30).sum()),
        "population_median_error": float(np.median([r.population_error for r in rows])),
        "population_gap_spread": float(np.ptp([r.population_gap for r in rows])),
        "true_gap_spread": float(np.ptp([r.true_gap for r in rows])),
        "gap_correlation": float(
            np.corrcoef([r.true_gap for r in rows], [r.adapted_gap for r in rows])[0, 1]
        ),
        "lag": _lag_summary(rows),
        "drivers": [asdict(r) for r in rows],
        "seconds": time.perf_counter() - started,
    }


def _lags(config: IdentificationConfig, n: int, *, seed: int) -> list[float] | None:
    """n lags drawn uniformly from config.lags (seeded apart from the IDM parameters)."""
    return None if config.lags is None else draw_lags(n, config.lags, seed=[seed, 7])


def _lag_summary(rows: list[DriverIdentification]) -> dict[str, float] | None:
    """How well the adapted lags find the true ones (None: no lag to find, or none learned)."""
    pairs = [(r.true_lag, r.adapted_lag) for r in rows]
    if any(t is None or a is None for t, a in pairs):
        return None
    true, adapted = (np.array(x, dtype=float) for x in zip(*pairs, strict=True))
    population = rows[0].population_lag
    assert population is not None
    return {
        "median_abs_error": float(np.median(np.abs(adapted - true))),
        "population_median_abs_error": float(np.median(np.abs(population - true))),
        "correlation": float(np.corrcoef(true, adapted)[0, 1]),
        "adapted_spread": float(np.ptp(adapted)),
        "true_spread": float(np.ptp(true)),
        "population": float(population),
    }


def markdown(result: dict[str, Any], command: str) -> str:
    c = result["config"]
    lag = result.get("lag") is not None
    lines = [
        "# Identification: does adaptation find a driver's equilibrium gap?",
        "",
        f"`{command}` (seed {result['seed']}, {result['seconds']:.0f} s).",
        "",
        f"Code: commit `{result.get('commit')}`"
        + (" (uncommitted changes)." if result.get("dirty") else "."),
        "",
        f"Meta-trained on {c['train_drivers']} synthetic IDM drivers ({c['events_per_driver']} "
        f"events of 15 s each; T 0.8–2.5 s, s0, a, b, v0 varied, parameters drifting ±10 % "
        f"within an event, process and sensor noise); best outer step "
        f"{result['meta_best_iteration']}. Each of {c['test_drivers']} new drivers gives "
        f"{c['support_events']} support events; the personalised model (the service's "
        f"recipe, guard included) follows a leader at a constant {c['speed']:.0f} m/s for "
        f"{c['seconds']:.0f} s from the true gap.",
        "",
        f"- adapted: median error {100 * result['median_error']:.1f} %, largest "
        f"{100 * result['max_error']:.1f} %; {result['within_15']} of {c['test_drivers']} "
        f"within 15 %, {result['beyond_30']} beyond 30 %",
        f"- un-adapted (population) model: median error "
        f"{100 * result['population_median_error']:.1f} %; its settled gaps span "
        f"{result['population_gap_spread']:.2f} m where the true ones span "
        f"{result['true_gap_spread']:.1f} m",
        f"- correlation of adapted and true gaps: {result['gap_correlation']:.3f}",
        *_lag_lines(result, c),
        "",
        "| driver | T (s) | s0 (m) | a | b | v0 | true gap (m) | population | adapted | error | "
        "activated |" + (" lag (s) | adapted lag |" if lag else ""),
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|" + ("---:|---:|" if lag else ""),
    ]
    for r in result["drivers"]:
        p = r["true_params"]
        lines.append(
            f"| {r['driver_id']} | {p['T']:.2f} | {p['s0']:.2f} | {p['a']:.2f} | {p['b']:.2f} | "
            f"{p['v0']:.1f} | {r['true_gap']:.1f} | {r['population_gap']:.1f} | "
            f"{r['adapted_gap']:.1f} | {100 * r['error']:.1f} % | "
            f"{'yes' if r['activated'] else 'no'} |"
            + (f" {r['true_lag']:.2f} | {r['adapted_lag']:.2f} |" if lag else "")
        )
    return "\n".join(lines) + "\n"


def _lag_lines(result: dict[str, Any], c: dict[str, Any]) -> list[str]:
    if c.get("lags") is None:
        return []
    lo, hi = c["lags"]
    lag = result.get("lag")
    if lag is None:
        return [f"- the drivers' acceleration lags: {lo:.2f}–{hi:.2f} s (the model has none)"]
    return [
        f"- the drivers' acceleration lags ({lo:.2f}–{hi:.2f} s): adapted median error "
        f"{lag['median_abs_error']:.3f} s against the un-adapted model's one lag "
        f"({lag['population']:.2f} s) {lag['population_median_abs_error']:.3f} s; adapted "
        f"lags span {lag['adapted_spread']:.2f} s where the true ones span "
        f"{lag['true_spread']:.2f} s; correlation {lag['correlation']:.3f}",
    ]
