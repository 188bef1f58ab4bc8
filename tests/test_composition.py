import numpy as np
import pytest

from metafollower.events import Event
from trainer.composition import accel_rank_correlation, composition, describe, markdown


def _event(driver: str, event_id: str, speed: float, accel: float = 0.0) -> Event:
    n = 20
    v = np.full(n, speed)
    return Event(driver, event_id, 0.1, np.full(n, 20.0), v, v.copy(), np.full(n, accel))


def test_support_and_query_shares_and_speeds_per_driver() -> None:
    # 6 events: the first third (2) is support, both from dynamic files at 8 m/s
    events = [
        _event("A@ACC-S", "short.dynamic_part1.ivs1.t0.0", 8.0),
        _event("A@ACC-S", "short.dynamic_part1.ivs1.t15.0", 8.0),
        _event("A@ACC-S", "short.dynamic_part2.ivs1.t0.0", 12.0),
        _event("A@ACC-S", "short.handling_part1.ivs1.t0.0", 14.0),
        _event("A@ACC-S", "short.handling_part1.ivs1.t15.0", 14.0),
        _event("A@ACC-S", "synthetic.e5", 16.0),
        _event("B@human", "no_ACC.handling_part2.ivs1.t0.0", 5.0),
        _event("B@human", "no_ACC.handling_part2.ivs1.t15.0", 5.0),
        _event("B@human", "no_ACC.handling_part2.ivs1.t30.0", 6.0),
    ]
    table = composition(events)
    assert list(table) == ["A@ACC-S", "B@human"]
    support, query = table["A@ACC-S"]
    assert support.events == 2 and query.events == 4
    assert support.shares == {"dynamic": 1.0, "handling": 0.0, "other": 0.0}
    assert query.shares == {"dynamic": 0.25, "handling": 0.5, "other": 0.25}
    assert support.speed_median == 8.0
    # over samples: 20 each at 12, 14, 14 and 16 m/s
    assert (query.speed_p10, query.speed_median, query.speed_p90) == (12.0, 14.0, 16.0)
    b_support, b_query = table["B@human"]
    assert b_support.events == 1 and b_query.shares["handling"] == 1.0
    text = markdown(events, source="x.csv", command="python -m trainer composition")
    assert "| A@ACC-S | 2 | 100 / 0 / 0 | 8.0 (8.0–8.0) | 0.00 / 0.00 | 4 | 25 / 50 / 25 |" in text
    assert "differs by more than 50 points between support and query: 1 of 2" in text
    assert "Code:" not in text
    coded = markdown(events, source="x.csv", command="composition", code="Code: commit `abc`.")
    assert "\nCode: commit `abc`.\n" in coded


def test_describe_refuses_an_empty_side() -> None:
    with pytest.raises(ValueError):
        describe([])


def test_strongest_accelerations_per_side_and_their_rank_correlation() -> None:
    """Three drivers whose query accelerates in the reverse order of their support: ρ = −1."""
    events = []
    for driver, support, query in (("A", 1.0, 3.0), ("B", 2.0, 2.0), ("C", 3.0, 1.0)):
        events += [_event(driver, f"e{i}", 10.0, support if i == 0 else query) for i in range(3)]
    events[0].follower_accel[5] = 1.5  # one sample above the rest: the maximum, not the p99
    table = composition(events)
    support, query = table["A"]
    assert support.accel_max == 1.5 and 1.0 < support.accel_p99 < 1.5 and query.accel_max == 3.0
    assert accel_rank_correlation(table) == pytest.approx((-1.0, -1.0))
    assert all(np.isnan(accel_rank_correlation({"A": table["A"]})))
    assert "-1.00 for the 99th percentiles, -1.00 for the maxima" in markdown(
        events, source="x.csv", command="composition"
    )
