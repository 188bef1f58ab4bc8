"""Driving-style analysis: mode discretisation, profiles, distances, fitted thresholds, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from metafollower.events import Event, group_by_driver, read_events
from metafollower.style import (
    INNER_QUANTILE,
    OUTER_QUANTILE,
    PAPER,
    SPACING_QUANTILES,
    Thresholds,
    alike_pairs,
    classify,
    fit_thresholds,
    mode_counts,
    style_distance,
    style_profile,
)
from trainer.cli import main
from trainer.style_report import safe_filename


def make_event(spacing, accel, relative_speed, driver_id: str = "d@test") -> Event:
    """An event with the given samples; one vehicle stands still so that Δv is exact."""
    spacing, accel, rel = (
        np.asarray(x, dtype=np.float64) for x in (spacing, accel, relative_speed)
    )
    follower, leader = np.maximum(rel, 0.0), np.maximum(-rel, 0.0)
    return Event(driver_id, "e0", 0.1, spacing, follower, leader, accel)


@pytest.mark.parametrize("quantity", ["spacing", "accel", "relative_speed"])
def test_threshold_values_belong_to_the_upper_level(quantity: str) -> None:
    edges = np.array(getattr(PAPER, quantity))
    below = np.nextafter(edges, -np.inf)
    neutral = {"spacing": 15.0, "accel": 0.0, "relative_speed": 0.0}
    for values, expected in ((edges, np.arange(1, len(edges) + 1)), (below, np.arange(len(edges)))):
        args = {k: np.full(len(values), v) for k, v in neutral.items()} | {quantity: values}
        levels = dict(
            zip(
                ("spacing", "accel", "relative_speed"),
                classify(**args, thresholds=PAPER),
                strict=True,
            )
        )
        np.testing.assert_array_equal(levels[quantity], expected)


def test_hand_built_samples_land_in_their_modes() -> None:
    # (spacing, accel, Δv) → (spacing level, accel level, relative-speed level)
    samples = {
        (5.0, -1.0, -2.0): (0, 0, 0),
        (10.11, -0.08, -0.21): (1, 2, 2),
        (24.69, 0.3, 0.5): (1, 3, 3),
        (24.70, 0.46, 0.89): (2, 4, 4),
        (60.0, -0.2, 1.5): (2, 1, 4),
    }
    spacing, accel, rel = (np.array(col) for col in zip(*samples, strict=True))
    counts = mode_counts([make_event(spacing, accel, rel)])
    expected = np.zeros((3, 5, 5), dtype=np.int64)
    for cell in samples.values():
        expected[cell] += 1
    np.testing.assert_array_equal(counts, expected)


def test_relative_speed_is_positive_when_the_follower_is_faster() -> None:
    leader = np.array([20.0])
    closing_in = Event("d", "e", 0.1, np.array([15.0]), leader + 1.0, leader, np.array([0.0]))
    falling_back = Event("d", "e", 0.1, np.array([15.0]), leader - 1.0, leader, np.array([0.0]))
    assert mode_counts([closing_in])[1, 2, 4] == 1
    assert mode_counts([falling_back])[1, 2, 0] == 1


def test_profile_matrices_sum_to_one_or_are_empty() -> None:
    # Close and long gap only: the normal level is empty.
    ev = make_event([5.0, 6.0, 7.0, 30.0], [0.0, 0.0, -1.0, 0.5], [0.0, 0.0, 0.0, 1.0])
    profile = style_profile([ev])
    assert profile.n_samples == 4 and profile.n_events == 1
    np.testing.assert_array_equal(profile.level_samples, [3, 0, 1])
    assert profile.matrix(1) is None and profile.dominant(1) is None
    for level in (0, 2):
        assert profile.matrix(level).sum() == pytest.approx(1.0)
    close = profile.dominant(0)
    assert (close.accel_level, close.relative_speed_level) == (2, 2)
    assert close.probability == pytest.approx(2 / 3)
    levels = profile.to_dict()["spacing_levels"]
    assert [lv["empty"] for lv in levels] == [False, True, False]
    assert levels[1]["probabilities"] is None and levels[1]["dominant"] is None
    assert levels[0]["dominant"]["acceleration"] == "Keeping acceleration"


def test_synthetic_profiles_are_normalised(synthetic_events: list[Event]) -> None:
    for events in group_by_driver(synthetic_events).values():
        profile = style_profile(events)
        assert profile.n_samples == sum(len(e) for e in events)
        assert profile.distribution.sum() == pytest.approx(1.0)
        for level in range(3):
            m = profile.matrix(level)
            assert (m is None) == profile.is_empty(level)
            if m is not None:
                assert m.sum() == pytest.approx(1.0)


def test_empty_events_are_refused() -> None:
    with pytest.raises(ValueError, match="no samples"):
        style_profile([])


def test_style_distance_is_zero_to_itself_symmetric_and_bounded(
    synthetic_events: list[Event],
) -> None:
    profiles = [style_profile(evs) for evs in group_by_driver(synthetic_events).values()]
    a, b = profiles[:2]
    assert style_distance(a, a) == 0.0
    assert style_distance(a, b) == style_distance(b, a)
    assert 0.0 < style_distance(a, b) <= 1.0
    disjoint = style_distance(
        style_profile([make_event([5.0], [0.0], [0.0])]),
        style_profile([make_event([50.0], [1.0], [2.0])]),
    )
    assert disjoint == pytest.approx(1.0)


def test_alike_pairs_are_ordered(synthetic_events: list[Event]) -> None:
    profiles = [style_profile(evs) for evs in group_by_driver(synthetic_events).values()]
    most, least = alike_pairs(profiles, k=3)
    assert [p.distance for p in most] == sorted(p.distance for p in most)
    assert [p.distance for p in least] == sorted((p.distance for p in least), reverse=True)
    assert most[0].distance <= least[0].distance
    assert len(alike_pairs(profiles, k=100)[0]) == len(profiles) * (len(profiles) - 1) // 2


def test_distance_refuses_different_thresholds(synthetic_events: list[Event]) -> None:
    shifted = Thresholds(PAPER.accel, PAPER.relative_speed, (8.0, 30.0))
    with pytest.raises(ValueError, match="different thresholds"):
        style_distance(style_profile(synthetic_events), style_profile(synthetic_events, shifted))


def test_fit_thresholds_recovers_known_gamma_quantiles() -> None:
    from scipy import stats

    rng = np.random.default_rng(0)
    n = 20_000
    neg, pos = stats.gamma(0.7, scale=0.5), stats.gamma(0.9, scale=0.3)
    accel = np.where(
        rng.random(n) < 0.5, -neg.rvs(n, random_state=rng), pos.rvs(n, random_state=rng)
    )
    rel = rng.normal(0.0, 1.0, n)
    gap = stats.gamma(3.0, scale=7.0)
    fitted = fit_thresholds([make_event(gap.rvs(n, random_state=rng), accel, rel)])
    q = (INNER_QUANTILE, OUTER_QUANTILE)
    expected_accel = [-neg.ppf(q[1]), -neg.ppf(q[0]), pos.ppf(q[0]), pos.ppf(q[1])]
    np.testing.assert_allclose(fitted.accel, expected_accel, rtol=0.08)
    np.testing.assert_allclose(fitted.spacing, gap.ppf(SPACING_QUANTILES), rtol=0.05)
    assert fitted.relative_speed[1] < 0 < fitted.relative_speed[2]
    assert fitted.source.startswith("gamma fit")


def test_fit_thresholds_on_synthetic_data_are_ordered_and_finite(
    synthetic_events: list[Event],
) -> None:
    fitted = fit_thresholds(synthetic_events)
    for edges in (fitted.accel, fitted.relative_speed, fitted.spacing):
        assert np.isfinite(edges).all() and (np.diff(edges) > 0).all()
    assert fitted.accel[1] < 0 < fitted.accel[2]
    assert fitted.relative_speed[1] < 0 < fitted.relative_speed[2]


def test_fit_needs_both_signs() -> None:
    ev = make_event(np.linspace(5, 50, 50), np.linspace(0.1, 1.0, 50), np.linspace(-1, 1, 50))
    with pytest.raises(ValueError, match="negative acceleration"):
        fit_thresholds([ev])


def test_thresholds_validate_and_round_trip() -> None:
    with pytest.raises(ValueError, match="increasing"):
        Thresholds((0.1, -0.1, 0.2, 0.3), PAPER.relative_speed, PAPER.spacing)
    with pytest.raises(ValueError, match="needs 2"):
        Thresholds.from_dict(PAPER.to_dict() | {"spacing": [10.0]})
    assert Thresholds.from_dict(json.loads(json.dumps(PAPER.to_dict()))) == PAPER


def test_safe_filenames_have_no_separators_and_do_not_collide() -> None:
    taken = {"dominant_modes"}
    assert safe_filename("TESLA_MODEL3@ACC-S", taken) == "TESLA_MODEL3@ACC-S"
    assert safe_filename("a/b c", taken) == "a_b_c"
    assert safe_filename("a b/c", taken) == "a_b_c_2"
    assert safe_filename("../x", taken) == "_x"
    assert safe_filename("dominant_modes", taken) == "dominant_modes_2"


def test_cli_writes_pngs_and_json_consistent_with_the_profiles(
    synthetic_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    events = read_events(synthetic_csv)
    chosen = list(group_by_driver(events))[:2]
    out = tmp_path / "style"
    argv = ["style", "--events", str(synthetic_csv), "--out", str(out), "--thresholds", "fit"]
    assert main([*argv, "--drivers", *chosen, "--dpi", "40"]) == 0
    printed = capsys.readouterr().out
    assert "paper [-0.39, -0.08, 0.16, 0.46]" in printed and "most alike" in printed

    for name in [*(f"{d}.png" for d in chosen), "dominant_modes.png"]:
        image = imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 200
    doc = json.loads((out / "style.json").read_text())
    thresholds = fit_thresholds(events)
    assert doc["thresholds"] == thresholds.to_dict()
    assert list(doc["drivers"]) == chosen
    for driver in chosen:
        expected = style_profile(group_by_driver(events)[driver], thresholds).to_dict()
        assert doc["drivers"][driver] == json.loads(json.dumps(expected))
    assert doc["distances"]["most_alike"][0]["distance"] == pytest.approx(
        style_distance(*(style_profile(group_by_driver(events)[d], thresholds) for d in chosen))
    )
    assert not list(out.glob(".*.tmp"))


def test_cli_unknown_driver_fails_cleanly(
    synthetic_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "style"
    argv = ["style", "--events", str(synthetic_csv), "--out", str(out), "--drivers", "nobody"]
    assert main(argv) == 2
    assert "unknown driver(s) nobody" in capsys.readouterr().err
    assert not out.exists()
