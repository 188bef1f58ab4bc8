import numpy as np
import pytest
import torch

from metafollower.events import Event
from metafollower.idm import IDMParams, equilibrium_gap
from metafollower.model import FixedLaw
from metafollower.simulate import Batch, rollout, spacing_mse

P = IDMParams(v0=30.0, T=1.2, s0=2.0, a=1.5, b=2.0)


def _event(leader: np.ndarray, s0: float, v0: float, dt: float = 0.1) -> Event:
    n = len(leader)
    return Event("d", "e", dt, np.full(n, s0), np.full(n, v0), leader, np.zeros(n))


class Coasting:
    """A sluggish follower: never brakes."""

    stateful = False

    def initial_carry(self, shape):
        return None

    def step(self, spacing, speed, leader_speed, carry):
        return torch.zeros_like(spacing), None, None


def test_idm_follower_settles_at_equilibrium_gap() -> None:
    v = 15.0
    ev = _event(np.full(1200, v), s0=40.0, v0=10.0)  # 120 s behind a constant-speed leader
    result = rollout(
        FixedLaw("idm", P.as_tensor().double()),
        Batch.from_events([ev], dtype=torch.float64),
        warmup=1,
    )
    assert float(result.spacing[0, -1]) == pytest.approx(equilibrium_gap(v, P), abs=0.05)
    assert float(result.follower_speed[0, -1]) == pytest.approx(v, abs=1e-3)
    assert not bool(result.collided[0])


def test_braking_leader_and_sluggish_follower_is_a_counted_collision() -> None:
    leader = np.maximum(0.0, 20.0 - 6.0 * 0.1 * np.arange(100))  # hard stop within ~3.3 s
    ev = _event(leader, s0=10.0, v0=20.0)
    batch = Batch.from_events([ev, _event(np.full(100, 20.0), s0=10.0, v0=20.0)])
    result = rollout(Coasting(), batch, warmup=1)
    assert result.collided.tolist() == [True, False]
    step = int(result.collision_step[0])
    assert step > 0 and int(result.collision_step[1]) == -1
    # stopped there: spacing held at 0 afterwards, speed frozen
    assert (result.spacing[0, step:] == 0).all()
    assert (result.follower_speed[0, step:] == result.follower_speed[0, step]).all()
    assert (result.spacing[0, :step] > 0).all()


def test_idm_brakes_in_time_behind_the_same_leader() -> None:
    leader = np.maximum(0.0, 20.0 - 6.0 * 0.1 * np.arange(100))
    batch = Batch.from_events([_event(leader, s0=30.0, v0=20.0)])
    result = rollout(FixedLaw("idm", P.as_tensor()), batch, warmup=1)
    assert not bool(result.collided[0])
    assert float(result.follower_speed.min()) >= 0.0


def test_speed_never_negative_and_stop_is_exact() -> None:
    # a follower braking at 5 m/s² from 0.2 m/s stops within one 0.1 s step after 4 mm
    from metafollower.backend import ballistic_step

    v_next, dx = ballistic_step(torch.tensor([0.2, 3.0]), torch.tensor([-5.0, -5.0]), 0.1)
    assert v_next.tolist() == pytest.approx([0.0, 2.5], abs=1e-6)
    assert dx.tolist() == pytest.approx([0.2**2 / 10.0, 3.0 * 0.1 - 0.5 * 5.0 * 0.01])


def test_replaying_the_observation_reproduces_it() -> None:
    """Feeding the exact accelerations back reproduces a consistent trajectory (zero error)."""
    dt, n = 0.1, 80
    a = 0.5 * np.sin(np.arange(n) * 0.2)
    v = 10.0 + np.concatenate([[0.0], np.cumsum(a[:-1]) * dt])
    leader = np.full(n, 10.0)
    dx = v[:-1] * dt + 0.5 * a[:-1] * dt * dt
    s = 20.0 + np.concatenate([[0.0], np.cumsum(leader[:-1] * dt - dx)])
    ev = Event("d", "e", dt, s, v, leader, a)
    batch = Batch.from_events([ev], dtype=torch.float64)

    class Replay:
        stateful = True

        def initial_carry(self, shape):
            return 0

        def step(self, spacing, speed, leader_speed, t):
            return batch.follower_accel[:, t], t + 1, None

    result = rollout(Replay(), batch, warmup=5)
    assert float(spacing_mse(result, batch)[0]) == pytest.approx(0.0, abs=1e-18)


def test_padded_events_score_only_their_own_samples() -> None:
    long = _event(np.full(60, 12.0), s0=25.0, v0=12.0)
    short = _event(np.full(30, 12.0), s0=25.0, v0=12.0)
    law = FixedLaw("idm", P.as_tensor())
    both = spacing_mse(
        rollout(law, Batch.from_events([long, short]), warmup=5), Batch.from_events([long, short])
    )
    alone = spacing_mse(
        rollout(law, Batch.from_events([short]), warmup=5), Batch.from_events([short])
    )
    assert float(both[1]) == pytest.approx(float(alone[0]), rel=1e-5)


def test_limits_pass_gradients_straight_through() -> None:
    """At standstill with braking commanded, and beyond the limits, the gradient survives."""
    from metafollower.backend import ballistic

    v = torch.tensor([0.0, 10.0, 10.0], requires_grad=True)
    a = torch.tensor([-3.0, -20.0, 0.5], requires_grad=True)
    v_next, dx = ballistic(v, a, 0.1, -9.0, 5.0)
    assert v_next.tolist() == pytest.approx([0.0, 9.1, 10.05])  # exact values: stop, limit
    (v_next.sum() + dx.sum()).backward()
    assert a.grad.tolist() == pytest.approx([0.1 + 0.005] * 3)
    assert v.grad.tolist() == pytest.approx([1.1] * 3)


def test_a_stopped_follower_moves_off_when_told_to_accelerate() -> None:
    """At v = 0 the time to standstill is 0: it must not stop the step of an accelerating car."""
    from metafollower.backend import ballistic_step

    v_next, dx = ballistic_step(torch.tensor([0.0, 0.0]), torch.tensor([2.0, -3.0]), 0.1)
    assert v_next.tolist() == pytest.approx([0.2, 0.0])
    assert dx.tolist() == pytest.approx([0.5 * 2.0 * 0.01, 0.0])


def test_idm_follower_departs_behind_a_departing_leader() -> None:
    # both stopped 5 m apart; the leader drives off: IDM and the compiled loop both follow
    n = 120
    leader = np.r_[np.zeros(20), np.minimum(np.arange(n - 20) * 0.15, 10.0)]
    ev = Event("d@x", "e", 0.1, np.full(n, 5.0), np.zeros(n), leader, np.zeros(n))
    batch = Batch.from_events([ev])
    result = rollout(FixedLaw("idm", P.as_tensor()), batch, warmup=1)
    assert float(result.follower_speed[0, -1]) > 3.0
