"""Shared fixtures: small synthetic data sets and a tiny model, built once per session."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from metafollower.events import Event, write_events
from metafollower.model import CarFollower, ModelConfig
from metafollower.synthetic import generate

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data" / "openacc-zalazone"


def requires_shared_data() -> pytest.MarkDecorator:
    return pytest.mark.skipif(
        not SHARED_DATA.is_dir(),
        reason=f"real OpenACC data not found at {SHARED_DATA} (only beside the project checkout)",
    )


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
