import itertools

import numpy as np
from conftest import SHARED_DATA, requires_shared_data

from metafollower.events import read_events, write_events
from trainer.importers.openacc import (
    ImportConfig,
    ImportReport,
    check_windows,
    import_file,
    read_header,
)

pytestmark = requires_shared_data()


def test_header_is_the_authority_for_the_condition() -> None:
    header, _ = read_header(SHARED_DATA / "long_setting" / "handling_part23.csv.gz")
    assert header.condition == "ACC-S"  # declared S although it sits in long_setting/
    human, _ = read_header(SHARED_DATA / "no_ACC" / "handling_part22.csv.gz")
    assert human.condition == "human"
    assert human.date == (2019, 10, 9)
    assert human.vehicles[:3] == ["SKODA_TARGET", "TESLA_MODELX", "TESLA_MODEL3"]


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
