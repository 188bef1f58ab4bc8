"""Shared fixtures: small synthetic data sets and a tiny model, built once per session."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from metafollower.events import Event, write_events
from metafollower.idm import unsquash
from metafollower.model import LAG_BOUNDS, LEARNED_LAG, CarFollower, ModelConfig
from metafollower.synthetic import generate

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data" / "openacc-zalazone"


def requires_shared_data() -> pytest.MarkDecorator:
    return pytest.mark.skipif(
        not SHARED_DATA.is_dir(),
        reason=f"real OpenACC data not found at {SHARED_DATA} (only beside the project checkout)",
    )


def with_learned_lag(model: CarFollower, lag: float) -> CarFollower:
    """`model` with a head lag parameter set to `lag` for every driver (its weights copied)."""
    cfg = model.config
    learned = CarFollower(
        replace(
            cfg,
            bounds={**cfg.bounds, LEARNED_LAG: LAG_BOUNDS},
            static_params=(*cfg.static_params, LEARNED_LAG),
            lag=0.0,
        )
    )
    raw = unsquash(torch.tensor([lag]), {LEARNED_LAG: LAG_BOUNDS})
    with torch.no_grad():
        for name, p in model.named_parameters():
            target = learned.get_parameter(name)
            if name == "b_head":
                target.copy_(torch.cat([p, raw]))
            elif name == "w_head":
                target.copy_(torch.cat([p, torch.zeros(p.shape[0], 1)], -1))
            else:
                target.copy_(p)
    return learned


@pytest.fixture(autouse=True)
def _deterministic() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def synthetic_events() -> list[Event]:
    return generate(drivers=6, events_per_driver=12, seed=3)


@pytest.fixture(scope="session")
def synthetic_csv(tmp_path_factory: pytest.TempPathFactory, synthetic_events: list[Event]) -> Path:
    path = tmp_path_factory.mktemp("data") / "synthetic.csv"
    write_events(synthetic_events, path)
    return path


@pytest.fixture
def small_model() -> CarFollower:
    return CarFollower(
        ModelConfig(hidden=8, feature_mean=(20.0, 12.0, 0.0), feature_std=(10.0, 6.0, 1.0))
    )


pytest_plugins = ["service_fixtures"]
