"""Adaptation identifies a driver: synthetic IDM drivers' equilibrium gaps are recovered."""

from dataclasses import replace

from trainer.evaluate import QUICK
from trainer.identification import IdentificationConfig, run_identification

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
