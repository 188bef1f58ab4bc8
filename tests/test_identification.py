"""Adaptation identifies a driver: synthetic IDM drivers' equilibrium gaps are recovered."""

from dataclasses import replace

from trainer.evaluate import QUICK
from trainer.identification import IdentificationConfig, markdown, run_identification

MEDIAN_ERROR = 0.15  # the bar: median relative error of the settled gap at 20 m/s
MAX_ERROR = 0.30  # and no driver beyond this


def test_adaptation_recovers_each_drivers_equilibrium_gap() -> None:
    config = IdentificationConfig(train_drivers=20, test_drivers=20, events_per_driver=20)
    train = replace(QUICK.train, pretrain_iters=300, meta_iters=10, eval_every=5)
    result = run_identification(config, train, seed=0)
    assert result["median_error"] <= MEDIAN_ERROR, result["median_error"]
    assert result["max_error"] <= MAX_ERROR, result["max_error"]
    # without adaptation the model gives (nearly) one gap for everybody
    assert result["population_gap_spread"] < 0.2 * result["true_gap_spread"]
    assert result["gap_correlation"] > 0.8


def test_synthetic_drivers_can_respond_through_a_lag() -> None:
    """A lagged driver's acceleration follows IDM's late: same leaders, same noise, a smoother
    and delayed response; one lag per driver."""
    from functools import partial

    import numpy as np
    import pytest

    from metafollower.synthetic import generate, identification_drivers

    events = partial(
        generate,
        params=identification_drivers(2, seed=3),
        events_per_driver=3,
        seed=3,
        process_noise=0.0,
    )
    direct, lagged = events(), events(lags=[0.0, 1.2])
    assert np.array_equal(direct[0].follower_accel, lagged[0].follower_accel)  # lag 0: none
    a, b = direct[3].follower_accel, lagged[3].follower_accel
    assert not np.allclose(a, b)
    assert np.abs(np.diff(b)).max() < np.abs(np.diff(a)).max()  # the lag smooths the response
    with pytest.raises(ValueError, match="lags for"):
        events(lags=[0.5])


def test_identification_scores_the_adapted_lags_of_lagged_drivers() -> None:
    config = IdentificationConfig(
        train_drivers=4, test_drivers=3, events_per_driver=6, support_events=4, lags=(0.3, 1.2)
    )
    train = replace(QUICK.train, pretrain_iters=5, meta_iters=2, eval_every=1, learned_lag=True)
    result = run_identification(config, train, seed=0)
    true = [d["true_lag"] for d in result["drivers"]]
    assert all(0.3 <= t <= 1.2 for t in true) and len(set(true)) == 3
    assert all(0.05 < d["adapted_lag"] < 3.0 for d in result["drivers"])
    assert result["lag"]["true_spread"] == max(true) - min(true)
    assert "adapted lag" in markdown(result, "identify")
    no_lag = replace(train, learned_lag=False)
    assert run_identification(config, no_lag, seed=0)["lag"] is None  # nothing to score
