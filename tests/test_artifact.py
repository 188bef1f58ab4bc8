import dataclasses
import json
import re

import pytest
import torch

from metafollower.adapt import AdaptConfig
from metafollower.artifact import (
    ArtifactError,
    DataSummary,
    Manifest,
    load_artifact,
    read_manifest,
    save_artifact,
    upgrade_artifact,
)
from metafollower.model import CarFollower, ModelConfig

DATA = DataSummary.of([], source="none: a test")


def _save(tmp_path, model: CarFollower) -> Manifest:
    return save_artifact(
        tmp_path / "art", model, AdaptConfig(steps=3, lr=2e-3), data=DATA, training={"note": 1}
    )


def _rewrite(tmp_path, change) -> None:
    path = tmp_path / "art" / "manifest.json"
    raw = json.loads(path.read_text())
    change(raw)
    path.write_text(json.dumps(raw))


def test_artifact_round_trips(tmp_path, small_model: CarFollower) -> None:
    manifest = _save(tmp_path, small_model)
    art = load_artifact(tmp_path / "art")
    assert art.manifest == manifest
    assert art.version == manifest.version
    assert art.config == small_model.config
    assert art.adapt_config == AdaptConfig(steps=3, lr=2e-3)
    assert art.adapt_config is art.manifest.adaptation  # parsed once, held parsed
    for name, p in small_model.named_parameters():
        assert torch.equal(dict(art.model.named_parameters())[name], p.detach())
    on_disk = json.loads((tmp_path / "art" / "manifest.json").read_text())
    assert set(on_disk) == set(Manifest.model_fields)
    assert on_disk["model"]["event_window"] == small_model.config.event_window
    assert on_disk["training"] == {"note": 1} and on_disk["data"]["source"] == "none: a test"
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


MISSING = [
    *Manifest.model_fields,
    *(f"model.{f.name}" for f in dataclasses.fields(ModelConfig)),
    *(f"adaptation.{f.name}" for f in dataclasses.fields(AdaptConfig)),
    *(f"data.{k}" for k in DataSummary.model_fields),
]


@pytest.mark.parametrize("key", [k for k in MISSING if k not in ("format", "format_version")])
def test_a_missing_key_is_refused_by_name(tmp_path, small_model, key: str) -> None:
    _save(tmp_path, small_model)

    def drop(raw: dict) -> None:
        *parents, last = key.split(".")
        for p in parents:
            raw = raw[p]
        del raw[last]

    _rewrite(tmp_path, drop)
    with pytest.raises(ArtifactError, match=re.escape(f"key {key} is missing")):
        load_artifact(tmp_path / "art")


@pytest.mark.parametrize(
    "key", ["normalisation", "idm_bounds", "model.foo", "adaptation.foo", "data.foo"]
)
def test_an_unknown_key_is_refused_by_name(tmp_path, small_model, key: str) -> None:
    _save(tmp_path, small_model)

    def add(raw: dict) -> None:
        *parents, last = key.split(".")
        for p in parents:
            raw = raw[p]
        raw[last] = {}

    _rewrite(tmp_path, add)
    with pytest.raises(ArtifactError, match=re.escape(f"unknown key {key}")):
        read_manifest(tmp_path / "art")


def test_a_mistyped_value_is_refused_by_name(tmp_path, small_model) -> None:
    _save(tmp_path, small_model)
    _rewrite(tmp_path, lambda raw: raw["model"].update(kind="transformer"))
    with pytest.raises(ArtifactError, match=r"model\.kind"):
        load_artifact(tmp_path / "art")


def test_tampered_weights_are_refused(tmp_path, small_model: CarFollower) -> None:
    _save(tmp_path, small_model)
    weights = tmp_path / "art" / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0x01
    weights.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match="sha256"):
        load_artifact(tmp_path / "art")


def test_unknown_format_version_is_refused(tmp_path, small_model: CarFollower) -> None:
    _save(tmp_path, small_model)
    _rewrite(tmp_path, lambda raw: raw.update(format_version=99))
    with pytest.raises(ArtifactError, match="format version 99 is not supported") as e:
        load_artifact(tmp_path / "art")
    assert "upgrade" not in str(e.value)


def _as_v6(raw: dict) -> dict:
    """A format-6 manifest with the content of a current one (how code before 7 wrote it)."""
    new_keys = ("standstill_start", "standstill_choice")
    adaptation = {k: v for k, v in raw.pop("adaptation").items() if k not in new_keys}
    return {**raw, "format_version": 6, "adaptation": adaptation}


def _as_v5(raw: dict) -> dict:
    """A format-5 manifest with the content of a current one (how code before 6 wrote it)."""
    raw = _as_v6(raw)
    adaptation = {k: v for k, v in raw.pop("adaptation").items() if k != "speed_weight"}
    return {**raw, "format_version": 5, "adaptation": adaptation}


def _as_v4(raw: dict) -> dict:
    """A format-4 manifest with the content of a current one (how code before 5 wrote it)."""
    raw = _as_v5(raw)
    model = {k: v for k, v in raw.pop("model").items() if k != "lag"}
    return {**raw, "format_version": 4, "model": model}


def _as_v3(raw: dict) -> dict:
    """A format-3 manifest with the content of a current one (how code before 4 wrote it)."""
    raw = _as_v4(raw)
    model = {k: v for k, v in raw.pop("model").items() if k != "handover"}
    return {**raw, "format_version": 3, "model": model}


def _as_v2(raw: dict) -> dict:
    """A format-2 manifest with the content of a current one (how code before 3 wrote it)."""
    raw = _as_v3(raw)
    adaptation = {k: v for k, v in raw.pop("adaptation").items() if k != "guard_tolerance"}
    return {**raw, "format_version": 2, "adaptation": adaptation}


def _as_v1(raw: dict) -> dict:
    """A format-1 manifest with the content of a current one (how code before 2 wrote it)."""
    raw = _as_v2(raw)
    model = dict(raw.pop("model"))
    del model["event_window"]
    data = raw.pop("data")
    return {
        **raw,
        "format_version": 1,
        "model_config": model,
        "normalisation": {k: model[k] for k in ("feature_mean", "feature_std")},
        "idm_bounds": json.loads(json.dumps(model["bounds"])),
        "training": {"data": data, **raw["training"]},
    }


def test_an_old_format_is_refused_saying_how_to_upgrade_it(tmp_path, small_model) -> None:
    saved = _save(tmp_path, small_model)
    _rewrite(tmp_path, lambda raw: raw.update(_as_v1(dict(raw))))
    with pytest.raises(ArtifactError, match="python -m trainer upgrade-artifact DIR"):
        load_artifact(tmp_path / "art")
    weights = (tmp_path / "art" / "weights.safetensors").read_bytes()
    old, upgraded = upgrade_artifact(tmp_path / "art")
    assert old == 1 and upgraded == saved  # the same manifest, event window 150 included
    assert (tmp_path / "art" / "weights.safetensors").read_bytes() == weights
    assert load_artifact(tmp_path / "art").manifest == saved
    assert upgrade_artifact(tmp_path / "art") == (7, saved)  # idempotent


@pytest.mark.parametrize(
    ("version", "as_old", "served"),
    [
        (2, _as_v2, lambda m: m.adaptation.guard_tolerance),  # format 2's guard: refuse any rise
        (3, _as_v3, lambda m: m.model.handover),  # format 3's closed loop: the law's from the start
        (4, _as_v4, lambda m: m.model.lag),  # format 4's: the law's acceleration applied at once
        (5, _as_v5, lambda m: m.adaptation.speed_weight),  # format 5's: the spacing loss alone
        (6, _as_v6, lambda m: m.adaptation.standstill_start),  # format 6's: the start's s0
    ],
)
def test_an_old_format_upgrades_to_what_it_was_served_with(
    tmp_path, small_model, version, as_old, served
) -> None:
    saved = _save(tmp_path, small_model)
    _rewrite(tmp_path, lambda raw: raw.update(as_old(dict(raw))))
    with pytest.raises(ArtifactError, match=f"format version {version} is not supported"):
        load_artifact(tmp_path / "art")
    old, upgraded = upgrade_artifact(tmp_path / "art")
    assert old == version and upgraded == saved
    assert served(upgraded) == 0.0


def test_upgrade_cli_rewrites_an_old_artifact(tmp_path, small_model, capsys) -> None:
    from trainer.cli import main

    _save(tmp_path, small_model)
    _rewrite(tmp_path, lambda raw: raw.update(_as_v1(dict(raw))))
    assert main(["upgrade-artifact", str(tmp_path / "art")]) == 0
    assert "format version 1 -> 7" in capsys.readouterr().out
    assert load_artifact(tmp_path / "art").config.event_window == 150
    _rewrite(tmp_path, lambda raw: raw.update(format_version=8))
    assert main(["upgrade-artifact", str(tmp_path / "art")]) == 2


def test_upgrade_refuses_copies_that_disagree(tmp_path, small_model) -> None:
    _save(tmp_path, small_model)

    def skew(raw: dict) -> None:
        raw.update(_as_v1(dict(raw)))
        raw["idm_bounds"]["T"] = [0.1, 9.0]

    _rewrite(tmp_path, skew)
    with pytest.raises(ArtifactError, match="disagree"):
        upgrade_artifact(tmp_path / "art")


def test_the_bundled_artifact_is_of_the_current_format() -> None:
    from service.config import DEFAULT_ARTIFACT

    art = load_artifact(DEFAULT_ARTIFACT)
    assert art.config.event_window == 150 and art.inner_lrs is not None
    assert art.manifest.data.drivers == 40


def test_missing_directory_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ArtifactError, match="not a MetaFollower artifact"):
        load_artifact(tmp_path / "nothing")


def test_overwrite_replaces_the_whole_artifact(tmp_path, small_model: CarFollower) -> None:
    first = _save(tmp_path, small_model)
    with torch.no_grad():
        small_model.b_head.add_(0.5)
    second = _save(tmp_path, small_model)
    assert first.weights_sha256 != second.weights_sha256
    assert load_artifact(tmp_path / "art").manifest.weights_sha256 == second.weights_sha256
