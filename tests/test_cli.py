import json
import math
from dataclasses import replace

import numpy as np
import pytest

from metafollower.artifact import load_artifact
from metafollower.events import read_events
from trainer.cli import main
from trainer.evaluate import MODEL_NAMES

TINY = [
    "--pretrain-iters",
    "3",
    "--meta-iters",
    "2",
    "--scratch-iters",
    "3",
    "--finetune-steps",
    "2",
    "--hidden",
    "8",
]
ROW_KEYS = {
    "model",
    "spacing_mse",
    "spacing_mse_driver_median",
    "speed_rmse",
    "collisions",
    "collision_rate_permille",
    "query_events",
    "adapt_seconds_per_driver",
}


def test_evaluate_quick_on_synthetic_gives_every_row(tmp_path, synthetic_csv, capsys) -> None:
    prefix = tmp_path / "report"
    assert (
        main(
            [
                "evaluate",
                "--events",
                str(synthetic_csv),
                "--quick",
                "--out",
                str(prefix),
                "--jobs",
                "1",
                *TINY,
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "report.json").read_text())
    assert [r["model"] for r in report["rows"]] == list(MODEL_NAMES)
    assert "The guard's decisions" in (tmp_path / "report.md").read_text()
    for row in report["rows"]:
        assert set(row) >= ROW_KEYS
        assert row["spacing_mse"] > 0 and row["query_events"] > 0
    assert report["split"][0]["test_drivers"] and report["seeds"] == [0]
    assert report["wall_seconds"] > 0
    # the pooled laws with the handover: calibrated on their own, scored apart
    by_name = {r["model"]: r["spacing_mse"] for r in report["rows"]}
    assert by_name["idm_handover"] != by_name["idm"] and by_name["ghr_handover"] != by_name["ghr"]
    classical = next(j for j in report["jobs"] if j["family"] == "classical")
    assert set(classical["ghr_handover_params"]) == {"alpha", "m", "l"}
    assert classical["idm_handover_params"] != classical["idm_params"]
    md = (tmp_path / "report.md").read_text()
    assert "MetaFollower" in md and "| model |" in md


def test_an_interrupted_evaluation_resumes_from_its_checkpoints(tmp_path, synthetic_csv) -> None:
    args = ["evaluate", "--events", str(synthetic_csv), "--quick", "--jobs", "1", *TINY]
    args += ["--models", "idm", "metafollower", "--checkpoint", str(tmp_path / "jobs")]
    assert main([*args, "--out", str(tmp_path / "first")]) == 0
    saved = sorted(p.name for p in (tmp_path / "jobs").iterdir())
    assert saved == ["split0-fold0-classical-seed0.json", "split0-fold0-lstm_idm-seed0.json"]
    (tmp_path / "jobs" / saved[0]).unlink()  # as if the run had died before that job ended
    assert main([*args, "--out", str(tmp_path / "second")]) == 0
    first, second = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("first", "second"))
    assert second["rows"] == first["rows"]  # the kept job is read back, the lost one re-run
    # other settings do not reuse them
    assert main([*args, "--finetune-steps", "3", "--out", str(tmp_path / "third")]) == 0


def test_transfer_evaluation_uses_all_drivers_of_each_file(tmp_path, synthetic_events) -> None:
    from metafollower.events import write_events

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    drivers = sorted({e.driver_id for e in synthetic_events})
    write_events([e for e in synthetic_events if e.driver_id in drivers[:4]], a)
    write_events([e for e in synthetic_events if e.driver_id in drivers[4:]], b)
    prefix = tmp_path / "transfer"
    argv = [
        "evaluate",
        "--train-events",
        str(a),
        "--test-events",
        str(b),
        "--out",
        str(prefix),
        "--jobs",
        "1",
        "--quick",
        "--models",
        "idm",
        "metafollower",
        *TINY,
    ]
    assert main(argv) == 0
    report = json.loads((tmp_path / "transfer.json").read_text())
    assert report["split"][0]["test_drivers"] == drivers[4:]
    assert report["split"][0]["train_drivers"] == drivers[:4]
    assert [r["model"] for r in report["rows"]] == ["idm", "metafollower"]


def test_train_writes_a_loadable_artifact(tmp_path, synthetic_csv) -> None:
    out = tmp_path / "artifact"
    assert (
        main(
            [
                "train",
                "--events",
                str(synthetic_csv),
                "--out",
                str(out),
                "--quick",
                *TINY,
                "--inner-steps",
                "3",
            ]
        )
        == 0
    )
    art = load_artifact(out)
    assert art.adapt_config.steps == 3
    assert art.manifest.data.drivers == 6
    assert art.config.hidden == 8
    # the manifest says what was trained: the rates it stores are the artifact's own
    training = art.manifest.training
    assert training["meta_trained"] == (training["meta_best_iteration"] not in (None, 0))
    assert art.inner_lrs is not None
    stored = art.inner_lrs["b_head"].flatten().tolist()
    assert stored == pytest.approx(training["inner_rates"]["b_head"])
    assert set(training["meta_validation_drivers"]).isdisjoint(training["meta_train_drivers"])


def test_synthetic_drivers_join_meta_training_only(tmp_path, synthetic_csv) -> None:
    from metafollower.events import group_by_driver, read_events
    from trainer.training import TrainConfig, synthetic_drivers

    real = read_events(synthetic_csv)
    added = synthetic_drivers(TrainConfig(synthetic_drivers=3, synthetic_events=5), real, seed=1)
    assert len(added) == 3 and set(added).isdisjoint(group_by_driver(real))
    assert {(e.dt, len(e)) for evs in added.values() for e in evs} == {(real[0].dt, len(real[0]))}
    assert synthetic_drivers(TrainConfig(synthetic_drivers=0), real, seed=1) == {}
    assert len(synthetic_drivers(TrainConfig(synthetic_events=5), real, seed=1)) == 2  # default
    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main([*args, "--synthetic-drivers", "3"]) == 0
    training = load_artifact(out).manifest.training
    assert len(training["synthetic_drivers"]) == 3
    assert set(training["synthetic_drivers"]).isdisjoint(training["meta_validation_drivers"])
    assert load_artifact(out).manifest.data.drivers == 6  # the data summary: the real drivers


def test_synthetic_drivers_can_respond_through_their_own_lags(tmp_path, synthetic_csv) -> None:
    from trainer.training import TrainConfig, synthetic_drivers

    real = read_events(synthetic_csv)
    config = TrainConfig(synthetic_drivers=3, synthetic_events=5)
    plain = synthetic_drivers(config, real, seed=1)
    lagged = synthetic_drivers(replace(config, synthetic_lags=(0.5, 1.5)), real, seed=1)
    none = synthetic_drivers(replace(config, synthetic_lags=(0.0, 0.0)), real, seed=1)
    assert sorted(plain) == sorted(lagged)
    for d in plain:  # the same leaders and parameters; a lag changes only the response
        np.testing.assert_array_equal(plain[d][0].leader_speed, lagged[d][0].leader_speed)
        np.testing.assert_array_equal(plain[d][0].follower_speed, none[d][0].follower_speed)
        assert not np.array_equal(plain[d][0].follower_speed, lagged[d][0].follower_speed)
    with pytest.raises(ValueError, match="synthetic_lags"):
        TrainConfig(synthetic_lags=(1.5, 0.5))
    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main([*args, "--synthetic-drivers", "2", "--synthetic-lags", "0.2", "1.5"]) == 0
    assert load_artifact(out).manifest.training["config"]["synthetic_lags"] == [0.2, 1.5]
    assert main([*args, "--synthetic-drivers", "2", "--synthetic-accel", "2.5", "4",
                 "--synthetic-accel-stratified"]) == 0  # fmt: skip
    trained = load_artifact(out).manifest.training["config"]
    assert trained["synthetic_accel"] == [2.5, 4.0] and trained["synthetic_accel_stratified"]


def test_stratified_synthetic_drivers_span_the_time_gap_range(synthetic_csv) -> None:
    from trainer.training import TrainConfig, synthetic_drivers, synthetic_params

    config = TrainConfig(synthetic_drivers=4, synthetic_events=3)
    stratified = replace(config, synthetic_stratified=True)
    plain, strata = synthetic_params(config, seed=2), synthetic_params(stratified, seed=2)
    lo, hi = config.synthetic_time_gap
    width = (hi - lo) / 4
    for i, (p, q) in enumerate(zip(plain, strata, strict=True)):  # one driver per quarter
        assert lo + i * width <= q.T <= lo + (i + 1) * width, (i, q.T)
        assert abs(q.T - (lo + i * width + (p.T - lo) / 4)) < 1e-9  # its own draw, scaled in
        assert (q.s0, q.a, q.b, q.v0) == (p.s0, p.a, p.b, p.v0)
    assert sorted(p.T for p in plain) != sorted(q.T for q in strata)
    real = read_events(synthetic_csv)
    events, moved = (
        synthetic_drivers(config, real, seed=2),
        synthetic_drivers(stratified, real, seed=2),
    )
    for d in events:  # the same leaders; the follower answers with its new T
        np.testing.assert_array_equal(events[d][0].leader_speed, moved[d][0].leader_speed)
        assert not np.array_equal(events[d][0].follower_speed, moved[d][0].follower_speed)


def test_synthetic_accel_range_moves_only_their_a(synthetic_csv) -> None:
    from metafollower.synthetic import IDENTIFICATION_RANGES, identification_drivers
    from trainer.training import TrainConfig, synthetic_drivers, synthetic_params

    config = TrainConfig(synthetic_drivers=6, synthetic_events=3)
    plain = synthetic_params(config, seed=3)  # the default range: the identification draw
    assert plain == identification_drivers(6, seed=3 + 104_729, ranges=IDENTIFICATION_RANGES)
    hard = synthetic_params(replace(config, synthetic_accel=(2.5, 4.0)), seed=3)
    for p, q in zip(plain, hard, strict=True):  # the same stream: a rescaled, the rest equal
        lo, hi = IDENTIFICATION_RANGES["a"]
        assert 2.5 <= q.a <= 4.0 and abs((q.a - 2.5) / 1.5 - (p.a - lo) / (hi - lo)) < 1e-9
        assert (q.T, q.s0, q.b, q.v0) == (p.T, p.s0, p.b, p.v0)
    real = read_events(synthetic_csv)
    launches = synthetic_drivers(replace(config, synthetic_accel=(2.5, 4.0)), real, seed=3)
    gentle = synthetic_drivers(config, real, seed=3)
    peak = {k: max(float(np.max(np.diff(e.follower_speed))) for e in v) for k, v in gentle.items()}
    assert sum(max(float(np.max(np.diff(e.follower_speed))) for e in v) > peak[k]
               for k, v in launches.items()) >= 4  # fmt: skip
    spread = replace(config, synthetic_drivers=4, synthetic_accel=(0.8, 4.0))
    strata = synthetic_params(replace(spread, synthetic_accel_stratified=True), seed=3)
    for i, (p, q) in enumerate(zip(synthetic_params(spread, seed=3), strata, strict=True)):
        assert 0.8 + 0.8 * i <= q.a <= 0.8 + 0.8 * (i + 1)  # one launcher per quarter
        assert abs(q.a - (0.8 + 0.8 * i + (p.a - 0.8) / 4)) < 1e-9 and q.T == p.T
    with pytest.raises(ValueError, match="synthetic_accel"):
        TrainConfig(synthetic_accel=(2.0, 1.0))


def test_lag_option_reaches_the_served_network(tmp_path, synthetic_csv) -> None:
    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main([*args, "--lag", "0.5"]) == 0  # a fixed lag replaces the default learned one
    art = load_artifact(out)
    assert art.config.lag == 0.5 and art.model.compiled_net(art.model.state_dict()).net.lag == 0.5
    assert "lag" not in art.config.bounds


def test_each_driver_has_a_lag_in_the_head_by_default(tmp_path, synthetic_csv) -> None:
    from metafollower.model import LAG_BOUNDS, static_params

    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main(args) == 0
    art = load_artifact(out)
    assert art.config.lag == 0.0 and art.config.bounds["lag"] == LAG_BOUNDS
    assert art.model.compiled_net(art.model.state_dict()).net.lag_index == 6
    lag = static_params(art.model, dict(art.model.state_dict()))["lag"]
    assert LAG_BOUNDS[0] < lag < LAG_BOUNDS[1]
    assert main([*args, "--learned-lag", "--lag", "0.5"]) == 2  # one lag or the other
    assert main([*args, "--no-learned-lag"]) == 0
    assert "lag" not in load_artifact(out).config.bounds


def test_a_learned_lags_inner_rate_starts_larger(tmp_path, synthetic_csv) -> None:
    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    for flags, scale in (([], 10.0), (["--lag-rate-scale", "1"], 1.0)):  # the default: 10×
        assert main([*args, *flags]) == 0
        manifest = load_artifact(out).manifest
        rates = manifest.training["inner_rates"]["b_head"]
        # two outer Adam steps (rate_lr 0.02) move each log rate by < 0.1: the start shows
        assert scale * math.exp(-0.2) < rates[6] / np.median(rates[:6]) < scale * math.exp(0.2)
        assert manifest.training["config"]["lag_rate_scale"] == scale
    assert main([*args, "--no-learned-lag", "--lag-rate-scale", "10"]) == 2  # no lag to scale


def test_the_learned_lags_inner_rate_starts_at_ten_times_by_default() -> None:
    import pytest

    from metafollower.adapt import AdaptConfig
    from trainer.training import LAG_RATE_SCALE, TrainConfig

    assert LAG_RATE_SCALE == 10.0 and TrainConfig().lag_rate_start == LAG_RATE_SCALE
    assert TrainConfig().to_dict()["lag_rate_scale"] == LAG_RATE_SCALE  # the manifest's record
    # no learned lag, or no learned rates: nothing to scale, and no refusal for the default
    assert TrainConfig(learned_lag=False).lag_rate_start == 1.0
    assert TrainConfig(adapt=AdaptConfig(learned_lr=False)).lag_rate_start == 1.0
    assert TrainConfig(lag_rate_scale=3.0).lag_rate_start == 3.0
    with pytest.raises(ValueError, match="scales a learned lag"):
        TrainConfig(learned_lag=False, lag_rate_scale=10.0)
    with pytest.raises(ValueError, match="positive"):
        TrainConfig(lag_rate_scale=float("nan"))


def test_the_inner_loss_speed_weight_reaches_the_artifact(tmp_path, synthetic_csv) -> None:
    from metafollower.adapt import support_loss
    from metafollower.simulate import Batch

    out = tmp_path / "artifact"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main([*args, "--speed-weight", "5"]) == 0
    art = load_artifact(out)
    assert art.adapt_config.speed_weight == 5.0  # what the service's inner loop will read
    batch = Batch.from_events(read_events(synthetic_csv)[:4])
    params = dict(art.model.named_parameters())
    spacing_only = float(support_loss(art.model, params, batch))
    assert float(support_loss(art.model, params, batch, speed_weight=5.0)) > spacing_only
    assert main([*args, "--speed-weight", "-1"]) == 2


def test_the_standstill_start_reaches_the_artifact_and_the_service_s_adapter(
    tmp_path, synthetic_csv, capsys
) -> None:
    """Meta-train drivers that never stand switch it on (`standstill_auto`), drivers that
    stand leave it off, either flag decides; the service's adapter then reads s0 off a
    standing driver's events."""
    from metafollower.adapt import apply_delta
    from metafollower.events import write_events
    from metafollower.model import static_params
    from metafollower.personalize import Adapter

    out = tmp_path / "artifact"
    args = ["train", "--out", str(out), "--quick", *TINY]
    assert main([*args, "--events", str(synthetic_csv)]) == 0  # these drivers never stand
    printed = capsys.readouterr().out
    assert "standstill start: on (0% of the meta-train drivers stand 2 s)" in printed
    art = load_artifact(out)
    assert art.adapt_config.standstill_start  # what the service's inner loop will read
    assert art.manifest.training["standing_drivers_share"] == 0.0
    events = read_events(synthetic_csv)
    for e in events:  # each event stands 3 s, 2.2 m behind its leader, before it moves
        e.spacing[:30], e.follower_speed[:30], e.leader_speed[:30] = 2.2, 0.0, 0.0
    assert art.adapt_config.standstill_choice  # the recipe's: the held-out events choose
    adapter = Adapter.of(art)
    forced = replace(adapter, config=replace(adapter.config, standstill_choice=False))
    outcome = forced.personalize(events[:8], steps=0)
    personal = static_params(art.model, apply_delta(adapter.start, outcome.delta))
    assert abs(personal["s0"] - 2.2) < 1e-3
    assert main([*args, "--events", str(synthetic_csv), "--no-standstill-start"]) == 0
    assert not load_artifact(out).adapt_config.standstill_start
    standing = tmp_path / "standing.csv"
    write_events(events, standing)
    assert main([*args, "--events", str(standing)]) == 0  # every driver stands: left off
    assert not load_artifact(out).adapt_config.standstill_start
    assert main([*args, "--events", str(standing), "--standstill-start"]) == 0
    assert load_artifact(out).adapt_config.standstill_start


def test_subset_keeps_the_matching_drivers_or_the_others(tmp_path, synthetic_csv) -> None:
    from metafollower.events import group_by_driver, read_events

    out = tmp_path / "some.csv"
    assert (
        main(["subset", "--events", str(synthetic_csv), "--match", "syn0[01]@", "--out", str(out)])
        == 0
    )
    assert sorted(group_by_driver(read_events(out))) == ["syn00@idm", "syn01@idm"]
    rest = tmp_path / "rest.csv"
    args = ["subset", "--events", str(synthetic_csv), "--match", "syn0[01]@", "--exclude"]
    assert main([*args, "--out", str(rest)]) == 0
    assert len(group_by_driver(read_events(rest))) == 4
    assert (
        main(["subset", "--events", str(synthetic_csv), "--match", "nobody", "--out", str(out)])
        == 2
    )


def test_subset_keeps_the_events_in_a_speed_range(tmp_path, synthetic_csv, capsys) -> None:
    """--min-speed / --max-speed select events by their mean follower speed; a driver left
    with fewer events than a support : query split needs is dropped, and said so."""
    from metafollower.events import read_events

    events = read_events(synthetic_csv)
    speeds = sorted(float(e.follower_speed.mean()) for e in events)
    cut = speeds[len(speeds) // 2]
    slow, fast = tmp_path / "slow.csv", tmp_path / "fast.csv"
    base = ["subset", "--events", str(synthetic_csv)]
    assert main([*base, "--max-speed", str(cut), "--out", str(slow)]) == 0
    assert main([*base, "--min-speed", str(cut), "--match", "syn0[0-2]@", "--out", str(fast)]) == 0
    kept_slow, kept_fast = read_events(slow), read_events(fast)

    def expected(keep) -> list[tuple[str, str]]:
        chosen = [e for e in events if keep(e)]
        counts = {d: sum(e.driver_id == d for e in chosen) for d in {e.driver_id for e in chosen}}
        return [(e.driver_id, e.event_id) for e in chosen if counts[e.driver_id] >= 3]

    def ids(kept: list) -> list[tuple[str, str]]:
        return [(e.driver_id, e.event_id) for e in kept]

    assert kept_slow and ids(kept_slow) == expected(lambda e: e.follower_speed.mean() <= cut)
    fast_ids = expected(lambda e: e.follower_speed.mean() >= cut and e.driver_id < "syn03")
    assert kept_fast and ids(kept_fast) == fast_ids
    few = expected(lambda e: e.follower_speed.mean() <= speeds[8])  # 9 events: some drivers < 3
    assert main([*base, "--max-speed", str(speeds[8]), "--out", str(slow)]) == 0
    assert ids(read_events(slow)) == few and len(few) < 9
    assert "driver dropped, fewer than 3 events left" in capsys.readouterr().out
    nobody = ["--min-speed", str(speeds[-1] + 1.0), "--out", str(slow)]
    assert main([*base, *nobody]) == 2
    assert main([*base, "--out", str(slow)]) == 2  # nothing to select by


def test_second_order_meta_training_writes_an_artifact_too(tmp_path, synthetic_csv) -> None:
    out = tmp_path / "so"
    args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
    assert main([*args, "--no-first-order"]) == 0
    training = load_artifact(out).manifest.training
    assert training["config"]["first_order"] is False
    assert training["meta_validation"][0][0] == 0


def test_train_reads_its_options_from_a_config_file(tmp_path, synthetic_csv) -> None:
    """`train --config FILE` (how the service starts a training job): the file's options,
    overridden by the command line; an unknown key is refused by name."""
    out = tmp_path / "from-config"
    config = tmp_path / "train.json"
    options = {"events": str(synthetic_csv), "out": str(out), "quick": True, "inner_steps": 4}
    options |= {"pretrain_iters": 3, "meta_iters": 2, "hidden": 8, "seed": 1}
    config.write_text(json.dumps(options))
    assert main(["train", "--config", str(config), "--inner-steps", "2"]) == 0
    art = load_artifact(out)
    assert art.adapt_config.steps == 2  # the command line wins
    assert art.config.hidden == 8 and art.manifest.training["seed"] == 1
    config.write_text(json.dumps({**options, "meta_iterations": 5}))
    with pytest.raises(SystemExit) as refused:
        main(["train", "--config", str(config)])
    assert refused.value.code == 2


def test_training_on_two_threads_writes_the_same_weights(
    tmp_path, synthetic_csv, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`train --threads 2` runs each inner loop's events on two threads: the same bits."""
    from metafollower import kernel

    calls = []
    parallel = kernel._loss_and_grad_parallel
    monkeypatch.setattr(
        kernel, "_loss_and_grad_parallel", lambda *a: calls.append(1) or parallel(*a)
    )
    weights = {}
    for threads in (1, 2):
        out = tmp_path / f"threads{threads}"
        args = ["train", "--events", str(synthetic_csv), "--out", str(out), "--quick", *TINY]
        assert main([*args, "--threads", str(threads)]) == 0
        weights[threads] = (out / "weights.safetensors").read_bytes()
        if threads == 1:
            assert not calls
    assert weights[2] == weights[1]
    assert calls or kernel.POOL_THREADS == 1  # the threaded kernel ran (with a pool to run on)
