import json

import pytest
import torch

from metafollower.adapt import AdaptConfig
from metafollower.artifact import ArtifactError, load_artifact, save_artifact
from metafollower.model import CarFollower


def _save(tmp_path, model: CarFollower):
    return save_artifact(
        tmp_path / "art", model, AdaptConfig(steps=3, lr=2e-3), training={"data": {"hash": "x"}}
    )


def test_artifact_round_trips(tmp_path, small_model: CarFollower) -> None:
    manifest = _save(tmp_path, small_model)
    art = load_artifact(tmp_path / "art")
    assert art.version == manifest["version"]
    assert art.config == small_model.config
    assert art.adapt_config == AdaptConfig(steps=3, lr=2e-3)
    for name, p in small_model.named_parameters():
        assert torch.equal(dict(art.model.named_parameters())[name], p.detach())
    on_disk = json.loads((tmp_path / "art" / "manifest.json").read_text())
    for key in (
        "format_version",
        "model_config",
        "normalisation",
        "idm_bounds",
        "adaptation",
        "weights_sha256",
        "created",
    ):
        assert key in on_disk
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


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
    manifest_path = tmp_path / "art" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["format_version"] = 99
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ArtifactError, match="format version"):
        load_artifact(tmp_path / "art")


def test_missing_directory_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ArtifactError, match="not a MetaFollower artifact"):
        load_artifact(tmp_path / "nothing")


def test_overwrite_replaces_the_whole_artifact(tmp_path, small_model: CarFollower) -> None:
    first = _save(tmp_path, small_model)
    with torch.no_grad():
        small_model.b_head.add_(0.5)
    second = _save(tmp_path, small_model)
    assert first["weights_sha256"] != second["weights_sha256"]
    assert load_artifact(tmp_path / "art").manifest["weights_sha256"] == second["weights_sha256"]
