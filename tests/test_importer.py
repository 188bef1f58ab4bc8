import gzip
import itertools
from pathlib import Path

import numpy as np
from conftest import SHARED_DATA, requires_shared_data

from metafollower.events import group_by_driver, read_events, write_events
from trainer.importers.openacc import (
    ImportConfig,
    ImportReport,
    check_windows,
    import_file,
    import_openacc,
    part_order,
    read_header,
    source_type,
)


def _write_raw(path: Path, day: int, time0: float, speed: float, seconds: float = 31.0) -> None:
    """A two-car raw OpenACC file: constant 20 m spacing, both cars at the same speed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    n = round(seconds / 0.1)
    t = time0 + 0.1 * np.arange(n)
    v = speed + 0.5 * np.sin(t / 3.0)
    lines = [
        f"Date,{day},10,2019",
        "Vehicle_order,LEAD_CAR,CAR_A",
        "Number_of_vehicles,2",
        "ACC,1",
        "Distance_setting,S",
        "Time,Speed1,Speed2,IVS1",
        *(f"{ti:.1f},{vi:.6f},{vi:.6f},20.0" for ti, vi in zip(t, v, strict=True)),
    ]
    with gzip.open(path, "wt") as f:
        f.write("\n".join(lines) + "\n")


def test_events_follow_date_then_part_then_time_although_time_restarts(tmp_path) -> None:
    # Time restarts: part 2 starts at 0 s, part 1 at 100 s; the folders sort part 2 first.
    _write_raw(tmp_path / "a" / "dynamic_part2.csv.gz", 8, 0.0, 10.0)
    _write_raw(tmp_path / "b" / "dynamic_part1.csv.gz", 8, 100.0, 12.0)
    _write_raw(tmp_path / "a" / "handling_part1.csv.gz", 9, 0.0, 14.0)  # the next day
    # the same moment as part 2's first 16 s, recorded again in a later file
    _write_raw(tmp_path / "a" / "dynamic_part3.csv.gz", 8, 0.0, 10.0, seconds=16.0)
    events, report = import_openacc(tmp_path, ImportConfig(min_events=1))
    assert list(group_by_driver(events)) == ["CAR_A@ACC-S"]
    assert [e.event_id for e in events] == [
        "b.dynamic_part1.ivs1.t100.0",
        "b.dynamic_part1.ivs1.t115.0",
        "a.dynamic_part2.ivs1.t0.0",
        "a.dynamic_part2.ivs1.t15.0",
        "a.handling_part1.ivs1.t0.0",
        "a.handling_part1.ivs1.t15.0",
    ]
    assert sum(report.windows_dropped.values()) == 1  # the repeated window, nothing else
    assert [source_type(e.event_id) for e in events] == ["dynamic"] * 4 + ["handling"] * 2
    # the written file keeps the order and the ids
    out = tmp_path / "events.csv"
    write_events(events, out)
    assert [e.event_id for e in read_events(out)] == [e.event_id for e in events]


def test_part_order_and_source_type_read_the_file_name() -> None:
    names = ["handling_part3", "dynamic_part10", "other_run", "dynamic_part9", "handling_part12"]
    assert sorted(names, key=part_order) == [
        "dynamic_part9",
        "dynamic_part10",
        "handling_part3",
        "handling_part12",
        "other_run",
    ]
    assert source_type("long_setting.dynamic_part16.ivs2.t480.0") == "dynamic"
    assert source_type("no_ACC.handling_part22.ivs2.t5370.0") == "handling"
    assert source_type("synthetic-3.e7") == "other"
    assert source_type("mydynamic_partx.ivs1.t0.0") == "other"


@requires_shared_data()
def test_real_files_whose_time_restarts_are_ordered_by_part(tmp_path) -> None:
    names = [
        "short_setting/dynamic_part4.csv.gz",  # Time 0.1–224.9 s
        "short_setting/dynamic_part1.csv.gz",  # Time 0.2–549.8 s, recorded before part 4
        "short_setting/handling_part1.csv.gz",  # 9 October
    ]
    for name in names:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).symlink_to(SHARED_DATA / name)
    events, _ = import_openacc(tmp_path, ImportConfig(min_events=1))
    rank = {"dynamic_part1": 0, "dynamic_part4": 1, "handling_part1": 2}
    restarted = 0
    for evs in group_by_driver(events).values():
        files = [rank[e.event_id.split(".")[1]] for e in evs]
        assert files == sorted(files)
        for (fa, a), (fb, b) in itertools.pairwise(zip(files, evs, strict=True)):
            if fa == fb:
                assert b.t0 > a.t0  # Time within a file
            elif b.t0 < a.t0:
                restarted += 1
    assert restarted > 0  # sorting by the date and Time alone would have interleaved them


@requires_shared_data()
def test_header_is_the_authority_for_the_condition() -> None:
    header, _ = read_header(SHARED_DATA / "long_setting" / "handling_part23.csv.gz")
    assert header.condition == "ACC-S"  # declared S although it sits in long_setting/
    human, _ = read_header(SHARED_DATA / "no_ACC" / "handling_part22.csv.gz")
    assert human.condition == "human"
    assert human.date == (2019, 10, 9)
    assert human.vehicles[:3] == ["SKODA_TARGET", "TESLA_MODELX", "TESLA_MODEL3"]


@requires_shared_data()
def test_one_real_file_gives_clean_windows(tmp_path) -> None:
    path = SHARED_DATA / "no_ACC" / "handling_part22.csv.gz"
    config = ImportConfig()
    report = ImportReport()
    raw = import_file(path, config, report, label="no_ACC.handling_part22")
    events = check_windows(raw, config, report)
    assert report.files == 1 and report.follower_samples > 0
    assert len(events) > 20
    # pairing: IVS2 is the gap behind vehicle 2 (TESLA_MODELX), i.e. vehicle 3 follows
    followers = {e.driver_id for e in events}
    assert followers <= {f"{name}@human" for name in read_header(path)[0].vehicles[1:]}
    assert any(e.event_id.startswith("no_ACC.handling_part22.ivs2.") for e in raw)
    assert {e.driver_id for e in raw if ".ivs2." in e.event_id} == {"TESLA_MODEL3@human"}
    for ev in events:
        assert len(ev) == 150
        assert (
            ev.spacing > config.min_spacing
        ).all() and ev.spacing.max() <= config.car_following_ceiling
        assert np.abs(np.diff(ev.spacing)).max() <= config.max_jump
        assert np.abs(ev.follower_accel).max() < 8.0  # smoothed, not raw differences
    # windows of one follower are chronological and do not overlap
    by_driver: dict[str, list[float]] = {}
    for ev in events:
        by_driver.setdefault(ev.driver_id, []).append(ev.t0)
    for starts in by_driver.values():
        assert all(b - a >= 15.0 - 1e-6 for a, b in itertools.pairwise(starts))
    # written in the canonical schema, readable back as-is
    out = tmp_path / "events.csv"
    write_events(events, out)
    back = read_events(out)
    assert len(back) == len(events) and not back[0].accel_derived
    dropped = sum(report.windows_dropped.values())
    assert dropped + len(events) == len(raw)
