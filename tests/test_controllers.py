"""The SUMO bridge's in-process controllers without SUMO: the model's lag carried per vehicle."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from metafollower.inference import Weights
from metafollower.model import CarFollower
from mfsumo.controllers import StatefulController


def _controller(model: CarFollower) -> StatefulController:
    params = {n: p.detach().clone() for n, p in model.named_parameters()}
    return StatefulController(model, {"d": Weights.of(params)})


def test_stateful_controller_carries_the_lag_per_vehicle(small_model: CarFollower) -> None:
    torch.manual_seed(5)
    lagged = CarFollower(replace(small_model.config, lag=0.5))
    lagged.load_state_dict(small_model.state_dict())
    plain, slow = _controller(small_model), _controller(lagged)
    gain = 1.0 - np.exp(-small_model.config.dt / 0.5)
    vehicles, drivers = ["a", "b"], ["d", "d"]
    states = [
        (np.array([30.0, 12.0]), np.array([15.0, 8.0]), np.array([17.0, 5.0])),
        (np.array([12.0, 30.0]), np.array([15.0, 8.0]), np.array([10.0, 9.0])),
        (np.array([20.0, 20.0]), np.array([14.0, 9.0]), np.array([14.0, 9.0])),
    ]
    applied = None
    for s, v, vl in states:
        law = plain.step(vehicles, drivers, s, v, vl).accel
        got = slow.step(vehicles, drivers, s, v, vl).accel
        expected = law if applied is None else applied + gain * (law - applied)
        np.testing.assert_allclose(got, expected, atol=1e-6)
        applied = got
    assert np.abs(applied - law).max() > 1e-3  # the lag held the acceleration back
    slow.forget("a")  # a vehicle that left and came back starts at the law's again
    again = slow.step(["a"], ["d"], *(x[:1] for x in states[0])).accel
    fresh = _controller(small_model).step(["a"], ["d"], *(x[:1] for x in states[0])).accel
    assert again[0] == pytest.approx(fresh[0], abs=1e-6)
