"""The NumPy serving path runs the same model and simulator code as torch: same numbers."""

import numpy as np
import torch

from metafollower.backend import to_numpy
from metafollower.inference import NUMPY_MAX_BATCH, History, Weights, predict, rollout
from metafollower.model import CarFollower
from metafollower.simulate import Batch

# float32 on both sides; differences come from operation order only
SPACING_ATOL_M = 1e-3
ACCEL_ATOL = 1e-4


def test_numpy_rollout_matches_torch(small_model: CarFollower, synthetic_events) -> None:
    params = {n: p.detach() for n, p in small_model.named_parameters()}
    batch = Batch.from_events(synthetic_events[:6])
    with torch.no_grad():
        ref = small_model.bind(params).run(batch)
    out = small_model.bind(to_numpy(params)).run(batch.numpy())
    np.testing.assert_allclose(out.spacing, ref.spacing.numpy(), atol=SPACING_ATOL_M)
    np.testing.assert_allclose(out.follower_accel, ref.follower_accel.numpy(), atol=ACCEL_ATOL)
    np.testing.assert_allclose(out.params, ref.params.numpy(), rtol=1e-4, atol=1e-4)
    assert out.collided.tolist() == ref.collided.tolist()


def test_numpy_collision_handling_matches_torch(small_model: CarFollower, synthetic_events) -> None:
    ev = synthetic_events[0]
    ev_crash = type(ev)(
        **{
            **ev.__dict__,
            "leader_speed": np.r_[ev.leader_speed[:20], np.zeros(len(ev) - 20)],
            "spacing": np.full(len(ev), 3.0),
        }
    )
    batch = Batch.from_events([ev_crash, ev])
    params = {n: p.detach() for n, p in small_model.named_parameters()}
    with torch.no_grad():
        ref = small_model.bind(params).run(batch)
    out = small_model.bind(to_numpy(params)).run(batch.numpy())
    assert out.collided.tolist() == ref.collided.tolist()
    assert out.collision_step.tolist() == ref.collision_step.tolist()
    np.testing.assert_allclose(out.spacing, ref.spacing.numpy(), atol=SPACING_ATOL_M)


def test_predict_is_the_same_on_either_side_of_the_backend_switch(
    small_model: CarFollower, synthetic_events
) -> None:
    weights = Weights.of({n: p.detach() for n, p in small_model.named_parameters()})
    histories = [
        History(e.spacing[:10], e.follower_speed[:10], e.leader_speed[:10])
        for e in (synthetic_events * 10)[: NUMPY_MAX_BATCH + 8]
    ]
    small, _ = predict(small_model, weights, histories[:4], dt=0.1)  # NumPy
    large, _ = predict(small_model, weights, histories, dt=0.1)  # torch
    np.testing.assert_allclose(small, large[:4], atol=ACCEL_ATOL)


def test_rollout_starts_from_the_given_state(small_model: CarFollower) -> None:
    weights = Weights.of({n: p.detach() for n, p in small_model.named_parameters()})
    result, start = rollout(
        small_model,
        weights,
        leader_speed=[10.0] * 50,
        dt=0.1,
        initial_spacing=20.0,
        initial_speed=10.0,
    )
    assert start == small_model.config.history - 1
    assert result.spacing[0, start] == np.float32(20.0) and result.spacing.shape[-1] == start + 50
