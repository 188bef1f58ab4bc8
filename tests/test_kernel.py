"""The compiled serving loop (`kernel`) computes what torch's generic code computes."""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numba
import numpy as np
import pytest
import torch
from conftest import with_learned_lag

from metafollower import kernel
from metafollower.adapt import AdaptConfig, adapt, compiled_loss_and_grads, support_loss
from metafollower.backend import to_numpy
from metafollower.idm import HEAD_BOUNDS, STATIC_PARAM_NAMES
from metafollower.inference import History, Weights, predict, rollout
from metafollower.model import LAG_BOUNDS, LEARNED_LAG, CarFollower, ModelConfig
from metafollower.simulate import Batch
from trainer.training import TrainConfig, build_model

# float32 on both sides; differences come from operation order only
SPACING_ATOL_M = 1e-3
ACCEL_ATOL = 1e-4
LOSS_RTOL = 1e-5
GRAD_RTOL = 1e-4  # of the largest gradient entry of each tensor
IDM_HEAD = {n: b for n, b in HEAD_BOUNDS.items() if n != "k_dv"}  # P = 5: no relative-speed gain


def _config(kind: str, handover: float, lag: float, head: str) -> ModelConfig:
    """head: "idm" (P = 5), "idm+k_dv" (the default head), "+lag" adds each driver's lag."""
    bounds = dict(IDM_HEAD if head.startswith("idm") and "k_dv" not in head else HEAD_BOUNDS)
    static = STATIC_PARAM_NAMES
    if head.endswith("+lag"):
        bounds[LEARNED_LAG], static = LAG_BOUNDS, (*static, LEARNED_LAG)
    return ModelConfig(
        kind=kind,  # type: ignore[arg-type]
        hidden=8,
        handover=handover,
        lag=lag,
        bounds=bounds,
        static_params=static,
    )


def _weights(model: CarFollower) -> dict[str, torch.Tensor]:
    return {n: p.detach() for n, p in model.named_parameters()}


def _both(model: CarFollower, batch: Batch):
    """The closed loop on torch and on the compiled loop."""
    params = _weights(model)
    with torch.no_grad():
        ref = model.torch_net(params).rollout(batch)
    return ref, model.compiled_net(to_numpy(params)).rollout(batch.numpy())


@pytest.mark.parametrize(
    ("kind", "handover", "lag", "head"),
    [
        ("lstm_idm", 0.0, 0.0, "idm+k_dv"),
        ("lstm_idm", 2.0, 0.0, "idm+k_dv"),
        ("lstm_idm", 1.0, 1.5, "idm+k_dv"),
        ("lstm_idm", 1.0, 1.5, "idm"),
        ("lstm_idm", 1.0, 0.0, "idm+k_dv+lag"),
        ("lstm_idm", 0.0, 0.0, "idm+lag"),
        ("lstm", 0.0, 0.0, "idm+k_dv"),
    ],
)
def test_compiled_rollout_matches_torch(
    kind: str, handover: float, lag: float, head: str, synthetic_events
) -> None:
    torch.manual_seed(1)
    model = CarFollower(_config(kind, handover, lag, head))
    ref, out = _both(model, Batch.from_events(synthetic_events[:6]))
    np.testing.assert_allclose(out.spacing, ref.spacing.numpy(), atol=SPACING_ATOL_M)
    np.testing.assert_allclose(out.follower_speed, ref.follower_speed.numpy(), atol=1e-4)
    np.testing.assert_allclose(out.follower_accel, ref.follower_accel.numpy(), atol=ACCEL_ATOL)
    if kind == "lstm_idm":
        np.testing.assert_allclose(out.params, ref.params.numpy(), rtol=1e-4, atol=1e-4)
    else:
        assert out.params is None and ref.params is None
    assert out.collided.tolist() == ref.collided.tolist()


def test_compiled_collision_handling_matches_torch(
    small_model: CarFollower, synthetic_events
) -> None:
    ev = synthetic_events[0]
    ev_crash = type(ev)(
        **{
            **ev.__dict__,
            "leader_speed": np.r_[ev.leader_speed[:20], np.zeros(len(ev) - 20)],
            "spacing": np.full(len(ev), 3.0),
        }
    )
    ref, out = _both(small_model, Batch.from_events([ev_crash, ev]))
    assert out.collided.tolist() == ref.collided.tolist() == [True, False]
    assert out.collision_step.tolist() == ref.collision_step.tolist()
    np.testing.assert_allclose(out.spacing, ref.spacing.numpy(), atol=SPACING_ATOL_M)
    np.testing.assert_allclose(out.follower_speed, ref.follower_speed.numpy(), atol=1e-4)


def test_compiled_observed_pass_and_batch_shapes_match_torch(
    small_model: CarFollower, synthetic_events
) -> None:
    batch = Batch.from_events(synthetic_events[:6])
    params = _weights(small_model)
    with torch.no_grad():
        ref = small_model.torch_net(params).observe(batch)
    out = small_model.compiled_net(to_numpy(params)).observe(batch.numpy())
    np.testing.assert_allclose(out.accel, ref.accel.numpy(), atol=ACCEL_ATOL)
    np.testing.assert_allclose(out.params, ref.params.numpy(), rtol=1e-4, atol=1e-4)
    stacked = Batch.stack([batch, batch])  # [2, 6, T]: any leading shape
    ref2, out2 = _both(small_model, stacked)
    assert out2.spacing.shape == tuple(ref2.spacing.shape)
    np.testing.assert_allclose(out2.spacing, ref2.spacing.numpy(), atol=SPACING_ATOL_M)


def test_parallel_kernel_equals_serial_and_is_safe_from_threads(
    small_model: CarFollower, synthetic_events
) -> None:
    events = (synthetic_events * 2)[: kernel.PARALLEL_MIN_BATCH + 4]
    big = Batch.from_events(events).numpy()
    net = small_model.compiled_net(to_numpy(_weights(small_model)))
    serial = np.concatenate(
        [net.rollout(big.index(slice(i, i + 8))).spacing for i in range(0, 68, 8)]
    )

    def run(_: int) -> np.ndarray:
        return net.rollout(big).spacing

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(run, range(8)))
    for r in results:
        np.testing.assert_array_equal(r, results[0])
    np.testing.assert_allclose(results[0], serial, atol=1e-5)


def test_predict_does_not_depend_on_the_other_histories(
    small_model: CarFollower, synthetic_events
) -> None:
    weights = Weights.of(_weights(small_model))
    histories = [
        History(e.spacing[:n], e.follower_speed[:n], e.leader_speed[:n])
        for e, n in zip(synthetic_events * 3, [10, 12, 30] * 72, strict=True)
    ]
    alone = [predict(small_model, weights, [h], dt=0.1)[0][0] for h in histories[:6]]
    together, idm = predict(small_model, weights, histories, dt=0.1)
    np.testing.assert_allclose(together[:6], alone, atol=ACCEL_ATOL)
    assert idm is not None and idm.shape == (len(histories), small_model.config.head_size)
    # the last step of the observed pass in torch gives the same answer
    h = histories[0]
    b = Batch.from_events([synthetic_events[0]], length=10)
    with torch.no_grad():
        a_ref = small_model.torch_net(_weights(small_model)).observe(b).accel
    assert len(h) == 10
    assert together[0] == pytest.approx(float(a_ref[0, -1]), abs=ACCEL_ATOL)


def test_predict_with_a_lag_is_the_closed_loops_first_step(synthetic_events) -> None:
    """With a lag, the predicted acceleration is the one the rollout applies first: from the
    history's last speed change towards the law's, not the law's own."""
    torch.manual_seed(4)
    lagged = CarFollower(ModelConfig(hidden=8, lag=1.5))
    plain = CarFollower(ModelConfig(hidden=8))
    plain.load_state_dict(lagged.state_dict())
    weights = Weights.of(_weights(lagged))
    ev = synthetic_events[1]
    history = History(ev.spacing[:10], ev.follower_speed[:10], ev.leader_speed[:10])
    got = predict(lagged, weights, [history], dt=ev.dt)[0][0]
    law = predict(plain, weights, [history], dt=ev.dt)[0][0]
    last = (ev.follower_speed[9] - ev.follower_speed[8]) / ev.dt
    assert got == pytest.approx(last + (1 - np.exp(-ev.dt / 1.5)) * (law - last), abs=1e-5)
    first = lagged.compiled_net(weights.arrays).rollout(Batch.from_events([ev]).numpy())
    assert got == pytest.approx(float(first.follower_accel[0, 9]), abs=ACCEL_ATOL)
    assert abs(got - law) > 1e-3  # the lag made a difference here


def test_a_learned_lag_runs_as_the_same_fixed_lag(synthetic_events) -> None:
    """A head whose lag parameter says 0.8 s rolls out and predicts as a fixed 0.8 s lag, on
    both engines: one lag law, wherever its time constant comes from."""
    torch.manual_seed(6)
    fixed = CarFollower(ModelConfig(hidden=8, handover=1.0, lag=0.8))
    learned = with_learned_lag(fixed, 0.8)
    batch = Batch.from_events(synthetic_events[:6])
    (ref_fixed, out_fixed), (ref_learned, out_learned) = _both(fixed, batch), _both(learned, batch)
    assert learned.config.lag == 0.0 and learned.config.lag_index == 6
    assert float(ref_learned.params[0, -1, 6]) == pytest.approx(0.8, rel=1e-4)
    for a, b in ((ref_fixed, ref_learned), (out_fixed, out_learned)):
        np.testing.assert_allclose(np.asarray(a.spacing), np.asarray(b.spacing), atol=1e-3)
        np.testing.assert_allclose(
            np.asarray(a.follower_accel), np.asarray(b.follower_accel), atol=1e-4
        )
    histories = [History(e.spacing[:12], e.follower_speed[:12], e.leader_speed[:12])
                 for e in synthetic_events[:4]]  # fmt: skip
    got = predict(learned, Weights.of(_weights(learned)), histories, dt=0.1)[0]
    want = predict(fixed, Weights.of(_weights(fixed)), histories, dt=0.1)[0]
    np.testing.assert_allclose(got, want, atol=ACCEL_ATOL)


def test_rollout_starts_from_the_given_state(small_model: CarFollower) -> None:
    weights = Weights.of(_weights(small_model))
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


def _gradients_match(model: CarFollower, batch: Batch, loss: str, speed_weight: float):
    """The compiled loss and gradient against autograd's; returns (names, compiled, autograd)."""
    params = {n: p.detach().clone().requires_grad_() for n, p in model.named_parameters()}
    ref_loss = support_loss(model, params, batch, loss, speed_weight)
    ref = torch.autograd.grad(ref_loss, list(params.values()))
    names = list(params)
    value, grads = compiled_loss_and_grads(
        model, params, batch.numpy(), loss, names, speed_weight=speed_weight
    )
    assert value == pytest.approx(float(ref_loss.detach()), rel=LOSS_RTOL)
    for name, got, g in zip(names, grads, ref, strict=True):
        scale = float(g.abs().max()) + 1e-12
        np.testing.assert_allclose(got.numpy(), g.numpy(), atol=GRAD_RTOL * scale, err_msg=name)
    return names, grads, ref


@pytest.mark.parametrize(
    ("kind", "loss", "handover", "lag", "head", "speed_weight"),
    [
        ("lstm_idm", "spacing_mse", 0.0, 0.0, "idm+k_dv", 0.0),
        ("lstm_idm", "spacing_mse", 1.0, 0.0, "idm+k_dv", 0.0),
        ("lstm_idm", "spacing_mse", 0.0, 1.5, "idm+k_dv", 0.0),
        ("lstm_idm", "spacing_mse", 0.0, 1.5, "idm", 0.0),  # the lag's gain is not the k_dv flag
        ("lstm_idm", "spacing_mse", 1.0, 0.0, "idm+k_dv+lag", 0.0),  # each driver's lag, adapted
        ("lstm_idm", "spacing_mse", 0.0, 0.0, "idm+lag", 0.0),
        ("lstm", "spacing_rmse", 0.0, 0.0, "idm+k_dv", 0.0),
        # the speed term, the collided event's frozen speed included
        ("lstm_idm", "spacing_mse", 1.0, 0.0, "idm+k_dv+lag", 4.0),
        ("lstm", "spacing_rmse", 0.0, 0.0, "idm+k_dv", 2.0),
    ],
)
def test_compiled_gradient_matches_autograd(
    kind: str,
    loss: str,
    handover: float,
    lag: float,
    head: str,
    speed_weight: float,
    synthetic_events,
) -> None:
    torch.manual_seed(2)
    model = CarFollower(_config(kind, handover, lag, head))
    ev = synthetic_events[0]
    stop = np.r_[ev.leader_speed[:12], np.zeros(len(ev) - 12)]
    crash = type(ev)(**{**ev.__dict__, "leader_speed": stop, "spacing": np.full(len(ev), 2.0)})
    batch = Batch.from_events([*synthetic_events[:5], crash])
    with torch.no_grad():
        assert model.torch_net(_weights(model)).rollout(batch).collided[-1]  # the collision's rule
    names, grads, ref = _gradients_match(model, batch, loss, speed_weight)
    if model.config.lag_index >= 0:  # the lag's own entry, held to its own size
        k, i = model.config.lag_index, names.index("b_head")
        assert float(ref[i][k]) != 0.0
        assert float(grads[i][k]) == pytest.approx(float(ref[i][k]), rel=GRAD_RTOL)


def test_another_idm_exponent_compiles_as_torch_computes_it(synthetic_events) -> None:
    """TrainConfig.idm_delta (ablation round 28): the loop and its gradient off δ = 4's path."""
    torch.manual_seed(4)
    model = CarFollower(replace(_config("lstm_idm", 1.0, 0.0, "idm+k_dv"), delta=2.0))
    ref, out = _both(model, Batch.from_events(synthetic_events[:6]))
    np.testing.assert_allclose(out.spacing, ref.spacing.numpy(), atol=SPACING_ATOL_M)
    _gradients_match(model, Batch.from_events(synthetic_events[:5]), "spacing_mse", 0.0)
    config = replace(TrainConfig(), idm_delta=2.0)
    built = build_model("lstm_idm", synthetic_events, config, init_idm=None, seed=0)
    assert built.config.delta == 2.0


def test_plain_adaptation_takes_the_same_steps_as_autograd(
    small_model: CarFollower, synthetic_events
) -> None:
    config = AdaptConfig(steps=3, lr=1e-2)
    meta = _weights(small_model)
    support = Batch.from_events(synthetic_events[:8])
    compiled, losses = adapt(small_model, meta, support, config)  # the compiled gradient
    # differentiable=True runs autograd; its values are the same plain SGD steps
    with_grad = {n: p.clone().requires_grad_() for n, p in meta.items()}
    reference, ref_losses = adapt(small_model, with_grad, support, config, differentiable=True)
    np.testing.assert_allclose(losses, ref_losses, rtol=LOSS_RTOL)
    for name, p in reference.items():
        np.testing.assert_allclose(compiled[name], p.detach().numpy(), atol=1e-5)
    assert losses[-1] < losses[0]


def test_parallel_kernel_leaves_torch_alone(small_model: CarFollower, synthetic_events) -> None:
    """Numba's OpenMP layer slowed torch's matrix products 18x once it had run: never that."""
    events = (synthetic_events * 2)[: kernel.PARALLEL_MIN_BATCH]
    net = small_model.compiled_net(to_numpy(_weights(small_model)))
    net.rollout(Batch.from_events(events).numpy())
    assert numba.threading_layer() == "workqueue"


@pytest.mark.parametrize("kind", ["lstm_idm", "lstm"])
def test_a_gradient_without_the_gate_weights_is_the_same_to_the_bit(
    kind: str, synthetic_events
) -> None:
    """Adapting biases only skips the gate weights' gradient; nothing else may move a bit,
    or every network meta-trained through it would come out other than before."""
    torch.manual_seed(3)
    # the shipped width: how the compiler vectorises a loop depends on its length
    model = CarFollower(replace(_config(kind, 1.0, 1.5, "idm+k_dv"), hidden=32))
    batch = Batch.from_events(synthetic_events[:12]).numpy()
    net = model.compiled_net(to_numpy(_weights(model))).kernel_net()
    lim = kernel.Limits(float(batch.dt), -9.0, 5.0)
    arrays = (batch.spacing, batch.follower_speed, batch.leader_speed, batch.mask)
    loss = {"warmup": model.config.history, "rmse": True, "speed_weight": 0.5}
    every, grads = kernel.loss_and_grad(net, lim, *arrays, **loss)
    fewer, some = kernel.loss_and_grad(net, lim, *arrays, **loss, gate_weights=False)
    assert fewer == every
    assert set(some) == set(grads) - {"w_gates"}
    assert np.abs(grads["w_gates"]).max() > 0
    for name, g in some.items():
        assert np.array_equal(g, grads[name]), name
        assert np.abs(g).max() > 0, name


@pytest.mark.parametrize(
    ("kind", "lag", "head"),
    [("lstm_idm", 0.0, "idm+k_dv"), ("lstm_idm", 0.0, "idm+k_dv+lag"), ("lstm_idm", 0.4, "idm"),
     ("lstm", 0.0, "idm")],
)  # fmt: skip
def test_the_gradient_on_several_threads_is_the_serial_ones_to_the_bit(
    kind: str, lag: float, head: str, synthetic_events, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The events' backward shared between threads, their steps added up on one: the sums
    come out in the serial kernel's order, so every adaptation serves the same delta either
    way."""
    torch.manual_seed(5)
    model = CarFollower(replace(_config(kind, 1.0, lag, head), hidden=32))
    batch = Batch.from_events(synthetic_events[:9]).numpy()
    net = model.compiled_net(to_numpy(_weights(model))).kernel_net()
    lim = kernel.Limits(float(batch.dt), -9.0, 5.0)
    arrays = (batch.spacing, batch.follower_speed, batch.leader_speed, batch.mask)
    calls = {"parallel": 0}
    parallel = kernel._loss_and_grad_parallel

    def counted(*args):
        calls["parallel"] += 1
        return parallel(*args)

    monkeypatch.setattr(kernel, "_loss_and_grad_parallel", counted)
    for loss in ({"rmse": False}, {"rmse": True, "speed_weight": 0.5}):
        one, serial = kernel.loss_and_grad(
            net, lim, *arrays, warmup=model.config.history, gate_weights=False, **loss
        )
        with kernel.use_threads(2):
            many, threaded = kernel.loss_and_grad(
                net, lim, *arrays, warmup=model.config.history, gate_weights=False, **loss
            )
            threads = numba.get_num_threads()
        assert many == one
        assert set(threaded) == set(serial) == {"b_gates", "w_head", "b_head"}
        for name, g in threaded.items():
            assert np.abs(g).max() > 0, name
            assert g.tobytes() == serial[name].tobytes(), name
    assert calls["parallel"] == (2 if threads > 1 else 0)
    assert not kernel._parallel(9, gradient=True)
