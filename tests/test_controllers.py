"""The SUMO bridge's in-process controllers without SUMO: the model's lag carried per vehicle."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import with_learned_lag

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


def test_a_learned_lag_is_carried_as_the_same_fixed_lag(small_model: CarFollower) -> None:
    """Each driver's lag from its head (a static parameter) steps as a fixed lag of that value."""
    fixed = CarFollower(replace(small_model.config, lag=0.5))
    fixed.load_state_dict(small_model.state_dict())
    by_head, by_config = _controller(with_learned_lag(fixed, 0.5)), _controller(fixed)
    for s, v, vl in [([30.0], [15.0], [17.0]), ([12.0], [15.0], [10.0]), ([20.0], [14.0], [14.0])]:
        got = by_head.step(["a"], ["d"], np.array(s), np.array(v), np.array(vl))
        want = by_config.step(["a"], ["d"], np.array(s), np.array(v), np.array(vl))
        np.testing.assert_allclose(got.accel, want.accel, atol=1e-5)
        assert got.params is not None and got.params[0, -1] == pytest.approx(0.5, rel=1e-4)
