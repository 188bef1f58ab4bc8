import math

import numpy as np
import pandas as pd
import pytest

from metafollower.events import (
    Event,
    EventsError,
    read_events,
    resample,
    smoothed_accel,
    validate_event,
    write_events,
)
from trainer.cli import _load, main


def _frame(n_events: int = 2, n: int = 30, dt: float = 0.1) -> pd.DataFrame:
    rows = []
    for e in range(n_events):
        for i in range(n):
            rows.append(
                {
                    "driver_id": "drv@human",
                    "event_id": f"e{e}",
                    "t": 100.0 * e + i * dt,
                    "spacing": 20.0 + 0.1 * i,
                    "follower_speed": 10.0 + 0.05 * i,
                    "leader_speed": 11.0,
                    "follower_accel": 0.5,
                }
            )
    return pd.DataFrame(rows)


def test_round_trip(tmp_path, synthetic_events) -> None:
    path = tmp_path / "ev.csv"
    write_events(synthetic_events, path)
    back = read_events(path)
    assert [(e.driver_id, e.event_id) for e in back] == [
        (e.driver_id, e.event_id) for e in synthetic_events
    ]
    np.testing.assert_allclose(back[0].spacing, synthetic_events[0].spacing, rtol=1e-5)
    assert back[0].dt == pytest.approx(0.1)


def test_missing_accel_is_derived_smoothly(tmp_path) -> None:
    df = _frame().drop(columns=["follower_accel"])
    df.to_csv(tmp_path / "a.csv", index=False)
    events = read_events(tmp_path / "a.csv")
    assert events[0].accel_derived
    np.testing.assert_allclose(events[0].follower_accel, 0.5, atol=1e-6)  # v rises 0.05 per 0.1 s


def test_smoothing_differentiator_tames_noise() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(300) * 0.1
    speed = 10 + np.sin(t / 3) + rng.normal(0, 0.02, t.size)
    true = np.cos(t / 3) / 3
    raw_err = np.abs(np.gradient(speed, 0.1) - true).max()
    smooth_err = np.abs(smoothed_accel(speed, 0.1) - true).max()
    assert smooth_err < raw_err / 2


SAVGOL_RTOL = 1e-10  # of the largest |a|: exact weights against scipy's least squares
# smoothed_accel of 20 + (7k mod 13) / 4 m/s (k < 400, exact in float64) at 10 Hz, as float64
# bytes: IEEE arithmetic in a fixed order gives these bits on every CPU (scipy's did not)
ACCEL_DIGEST = "4126d2da8b550c4bd81d353c70a97582b07db83ecaf3e19169553f23202d3bc8"


@pytest.mark.parametrize("n", [3, 4, 5, 10, 11, 12, 13, 151, 1000])
@pytest.mark.parametrize("dt", [0.1, 0.04])
def test_smoothed_accel_is_scipys_savitzky_golay(n: int, dt: float) -> None:
    from scipy.signal import savgol_filter

    speed = 20 + np.cumsum(np.random.default_rng(n).normal(size=n)) * 0.1
    window = min(round(1.1 / dt) | 1, n if n % 2 else n - 1)
    ref = (
        savgol_filter(speed, window, 2, deriv=1, delta=dt, mode="interp")
        if window > 2
        else np.gradient(speed, dt)
    )
    got = smoothed_accel(speed, dt)
    np.testing.assert_allclose(got, ref, rtol=0, atol=SAVGOL_RTOL * np.abs(ref).max())


def test_smoothed_accel_has_the_same_bits_on_every_cpu() -> None:
    import hashlib
    import os
    import subprocess
    import sys

    k = np.arange(400)
    got = smoothed_accel(20.0 + (k * 7 % 13) / 4.0, 0.1)
    assert hashlib.sha256(got.tobytes()).hexdigest() == ACCEL_DIGEST
    # another BLAS kernel in another process (AVX2's where this CPU has AVX-512): no change
    code = (
        "import hashlib, numpy as np; from metafollower.events import smoothed_accel; "
        "k = np.arange(400); a = smoothed_accel(20.0 + (k * 7 % 13) / 4.0, 0.1); "
        "print(hashlib.sha256(a.tobytes()).hexdigest())"
    )
    env = {**os.environ, "OPENBLAS_CORETYPE": "Haswell"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == ACCEL_DIGEST, out.stderr


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda df: df.drop(columns=["spacing"]), "missing column(s) spacing"),
        (
            lambda df: df.assign(spacing=df["spacing"].where(df.index != 5, np.inf)),
            "non-finite spacing at sample 5",
        ),
        (
            lambda df: df.assign(t=df["t"].where(df.index != 10, df["t"] + 0.05)),
            "dt is not constant",
        ),
        (
            lambda df: df.assign(spacing=df["spacing"].where(df.index != 3, -1.0)),
            "spacing must be > 0",
        ),
        (
            lambda df: df.assign(follower_speed=df["follower_speed"].where(df.index != 3, 90.0)),
            "follower_speed 90",
        ),
        (
            lambda df: pd.concat([df.iloc[:10], df.iloc[30:40], df.iloc[10:30], df.iloc[40:]]),
            "not consecutive",
        ),
        (
            lambda df: df.astype({"spacing": object}).assign(
                spacing=df["spacing"].astype(object).where(df.index != 2, "abc")
            ),
            "is not a number",
        ),
    ],
)
def test_bad_files_name_the_file_event_and_problem(tmp_path, mutate, message) -> None:
    path = tmp_path / "bad.csv"
    mutate(_frame()).to_csv(path, index=False)
    with pytest.raises(EventsError) as info:
        read_events(path)
    text = str(info.value)
    assert message in text and str(path) in text
    if "column" not in message and "not a number" not in message:
        assert "drv@human" in text


def test_cli_rejects_bad_input_with_one_line_and_writes_nothing(tmp_path, capsys) -> None:
    path = tmp_path / "bad.csv"
    _frame().drop(columns=["leader_speed"]).to_csv(path, index=False)
    out = tmp_path / "art"
    assert main(["train", "--events", str(path), "--out", str(out), "--quick"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "leader_speed" in err and str(path) in err
    assert not out.exists()


def test_cli_rejects_short_events_and_small_drivers(tmp_path, capsys) -> None:
    short = tmp_path / "short.csv"
    _frame(n_events=3, n=8).to_csv(short, index=False)
    assert main(["evaluate", "--events", str(short), "--out", str(tmp_path / "r"), "--quick"]) == 2
    assert "shorter than the 11" in capsys.readouterr().err
    few = tmp_path / "few.csv"
    _frame(n_events=2).to_csv(few, index=False)
    assert main(["evaluate", "--events", str(few), "--out", str(tmp_path / "r"), "--quick"]) == 2
    assert "has 2 events, fewer than the 3" in capsys.readouterr().err
    assert not list(tmp_path.glob("r.*"))


def test_malformed_csv(tmp_path) -> None:
    path = tmp_path / "m.csv"
    path.write_bytes(b"\x00\xff\xfe garbage")
    with pytest.raises(EventsError, match=str(path)):
        read_events(path)


def test_gzip_and_parquet_files(tmp_path, synthetic_events) -> None:
    for name in ("ev.csv.gz", "ev.parquet"):
        path = tmp_path / name
        write_events(synthetic_events[:3], path)
        back = read_events(path)
        assert [e.event_id for e in back] == [e.event_id for e in synthetic_events[:3]]
        np.testing.assert_allclose(
            back[2].leader_speed, synthetic_events[2].leader_speed, rtol=1e-5
        )


def _wave(dt: float, seconds: float = 20.0, *, derived: bool = False) -> Event:
    """A follower whose speed swings slowly (period 8 s) around 12 m/s behind a 12 m/s leader."""
    t = dt * np.arange(round(seconds / dt) + 1)
    speed = 12.0 + 2.0 * np.sin(2 * np.pi * t / 8.0)
    accel = 2.0 * (2 * np.pi / 8.0) * np.cos(2 * np.pi * t / 8.0)
    spacing = 30.0 - (2.0 * 8.0 / (2 * np.pi)) * (1.0 - np.cos(2 * np.pi * t / 8.0))
    return Event("d@human", "e0", dt, spacing, speed, np.full_like(t, 12.0), accel, 5.0, derived)


@pytest.mark.parametrize("dt", [0.04, 0.2, 0.5])
def test_resample_keeps_a_slow_signal_and_the_grid(dt: float) -> None:
    src = _wave(0.1)
    out = resample(src, dt)
    assert out.dt == dt and out.t0 == src.t0 and (out.driver_id, out.event_id) == ("d@human", "e0")
    assert len(out) == math.floor(20.0 / dt + 1e-9) + 1  # first sample to no later than the last
    truth = _wave(dt)
    n = len(out)
    # interpolation and the moving average over dt cost little on an 8 s swing (away from edges)
    inner = slice(3, n - 3)
    # m/s: straight lines between samples; the average over dt shaves the peaks
    tolerance = {0.04: 2e-3, 0.2: 0.02, 0.5: 0.1}[dt]
    np.testing.assert_allclose(
        out.follower_speed[inner], truth.follower_speed[:n][inner], atol=tolerance
    )
    np.testing.assert_allclose(out.spacing[inner], truth.spacing[:n][inner], atol=5 * tolerance)
    validate_event(out)
    back = resample(out, 0.1)
    np.testing.assert_allclose(
        back.follower_speed[5:-5], src.follower_speed[: len(back)][5:-5], atol=2 * tolerance
    )


def test_resample_averages_rather_than_aliases() -> None:
    """A jitter at the old rate's Nyquist frequency is averaged away on a coarser grid; picking
    every third sample would turn it into a constant offset of its full size."""
    src = _wave(0.1)
    jitter = 0.5 * (-1.0) ** np.arange(len(src))
    noisy = Event(
        src.driver_id,
        src.event_id,
        0.1,
        src.spacing,
        src.follower_speed + 1.0 + jitter,
        src.leader_speed,
        src.follower_accel,
    )
    out = resample(noisy, 0.3)
    clean = resample(
        Event(
            src.driver_id,
            src.event_id,
            0.1,
            src.spacing,
            src.follower_speed + 1.0,
            src.leader_speed,
            src.follower_accel,
        ),
        0.3,
    )
    assert np.abs(out.follower_speed - clean.follower_speed)[1:-1].max() < 0.5 / 3 + 1e-9
    assert np.abs(noisy.follower_speed[::3] - clean.follower_speed).max() == pytest.approx(
        0.5, abs=0.05
    )


def test_resample_derives_a_derived_acceleration_again() -> None:
    out = resample(_wave(0.1, derived=True), 0.2)
    assert out.accel_derived
    np.testing.assert_allclose(out.follower_accel, smoothed_accel(out.follower_speed, 0.2))
    src = _wave(0.1)
    assert resample(src, 0.1 * (1 + 1e-5)) is src  # within the dt tolerance: left as it is


def test_cli_resample_and_a_test_file_at_another_dt(tmp_path, capsys) -> None:
    path = tmp_path / "fine.csv"
    _frame(n_events=3, n=60, dt=0.05).to_csv(path, index=False)
    out = tmp_path / "coarse.csv"
    assert main(["resample", "--events", str(path), "--dt", "0.1", "--out", str(out)]) == 0
    assert "3 events from dt 0.05 s to 0.1 s" in capsys.readouterr().out
    events = read_events(out)
    assert {e.dt for e in events} == {0.1} and [len(e) for e in events] == [30, 30, 30]
    # evaluate puts a test file at another dt on the training file's, and says so
    events, dts = _load(str(path), 11, dt=0.1)
    assert dts == [0.05] and {e.dt for e in events} == {0.1}
    assert "resampled to 0.1 s" in capsys.readouterr().out
    # one file at two dt is refused, with the command that mends it
    mixed = pd.concat(
        [
            _frame(n_events=3),
            _frame(n_events=3, dt=0.05).assign(event_id=lambda d: "f" + d.event_id),
        ]
    )
    mixed.to_csv(tmp_path / "mixed.csv", index=False)
    with pytest.raises(EventsError, match="python -m trainer resample"):
        _load(str(tmp_path / "mixed.csv"), 11)
