import numpy as np
import pytest

from metafollower.events import Event
from trainer.composition import composition, describe, markdown


def _event(driver: str, event_id: str, speed: float) -> Event:
    n = 20
    v = np.full(n, speed)
    return Event(driver, event_id, 0.1, np.full(n, 20.0), v, v.copy(), np.zeros(n))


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
    assert "| A@ACC-S | 2 | 100 / 0 / 0 | 8.0 (8.0–8.0) | 4 | 25 / 50 / 25 |" in text
    assert "differs by more than 50 points between support and query: 1 of 2" in text


def test_describe_refuses_an_empty_side() -> None:
    with pytest.raises(ValueError):
        describe([])
