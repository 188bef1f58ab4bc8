"""The versioned meta-initialisation artifact: weights.safetensors + manifest.json, verified
by its sha256 before anything is served from it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from metafollower.adapt import AdaptConfig
from metafollower.model import CarFollower, ModelConfig

INNER_LR_PREFIX = "inner_lr."  # Meta-SGD rates share the weights file
FORMAT = "metafollower-artifact"
FORMAT_VERSION = 1
WEIGHTS_FILE = "weights.safetensors"
MANIFEST_FILE = "manifest.json"


class ArtifactError(RuntimeError):
    """The artifact is missing, tampered with, or of a format this code cannot read."""


@dataclass
class Artifact:
    """A loaded, verified artifact: the rebuilt model plus its manifest."""

    model: CarFollower
    manifest: dict[str, Any]
    path: Path
    inner_lrs: dict[str, torch.Tensor] | None = None

    @property
    def version(self) -> str:
        return str(self.manifest["version"])

    @property
    def adapt_config(self) -> AdaptConfig:
        return AdaptConfig.from_dict(self.manifest["adaptation"])

    @property
    def config(self) -> ModelConfig:
        return self.model.config


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_artifact(
    out_dir: str | Path,
    model: CarFollower,
    adapt_config: AdaptConfig,
    *,
    training: dict[str, Any],
    metrics: dict[str, Any] | None = None,
    inner_lrs: dict[str, torch.Tensor] | None = None,
) -> dict[str, Any]:
    """Write the artifact directory atomically: build it beside the target, fsync, rename."""
    out_dir = Path(out_dir)
    if adapt_config.learned_lr != (inner_lrs is not None):
        raise ValueError("learned inner rates and adapt_config.learned_lr must come together")
    tensors = {n: p.detach().contiguous().cpu() for n, p in model.named_parameters()}
    for n, r in (inner_lrs or {}).items():
        tensors[INNER_LR_PREFIX + n] = r.detach().contiguous().cpu()
    weights = save_safetensors(tensors, metadata={"format": FORMAT})
    digest = sha256_bytes(weights)
    created = datetime.now(UTC).replace(microsecond=0)
    cfg = model.config
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "version": f"{cfg.kind}-{created:%Y%m%d%H%M%S}-{digest[:8]}",
        "created": created.isoformat(),
        "weights_file": WEIGHTS_FILE,
        "weights_sha256": digest,
        "model_config": cfg.to_dict(),
        "normalisation": {
            "feature_mean": list(cfg.feature_mean),
            "feature_std": list(cfg.feature_std),
        },
        "idm_bounds": {k: list(v) for k, v in cfg.bounds.items()},
        "adaptation": adapt_config.to_dict(),
        "training": training,
        "metrics": metrics or {},
    }
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    staging.chmod(0o755)  # mkdtemp makes it private; an artifact is meant to be read
    try:
        _write_synced(staging / WEIGHTS_FILE, weights)
        _write_synced(staging / MANIFEST_FILE, json.dumps(manifest, indent=2).encode())
        if out_dir.exists():  # replace: move the old one aside first, then swap in
            old = out_dir.with_name(f".{out_dir.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            out_dir.rename(old)
            staging.rename(out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            staging.rename(out_dir)
        _fsync_dir(out_dir.parent)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return manifest


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of an artifact directory, checked for format (weights not read)."""
    path = Path(path)
    manifest_path = path / MANIFEST_FILE
    if not manifest_path.is_file():
        raise ArtifactError(f"{path}: no {MANIFEST_FILE}: not a MetaFollower artifact")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ArtifactError(f"{manifest_path}: not valid JSON ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ArtifactError(f"{manifest_path}: not a {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(
            f"{manifest_path}: format version {manifest.get('format_version')!r} is not "
            f"supported (this code reads version {FORMAT_VERSION})"
        )
    return manifest


def load_artifact(path: str | Path) -> Artifact:
    """Load and verify an artifact; refuses a bad checksum, format or tensor layout."""
    path = Path(path)
    manifest = read_manifest(path)
    weights_path = path / manifest.get("weights_file", WEIGHTS_FILE)
    try:
        weights = weights_path.read_bytes()
    except OSError as e:
        raise ArtifactError(f"{weights_path}: cannot read weights ({e.strerror})") from None
    digest = sha256_bytes(weights)
    if digest != manifest.get("weights_sha256"):
        raise ArtifactError(
            f"{weights_path}: sha256 {digest[:12]}… does not match the manifest's "
            f"{str(manifest.get('weights_sha256'))[:12]}…: the weights were changed or corrupted"
        )
    try:
        config = ModelConfig.from_dict(manifest["model_config"])
        adapt_config = AdaptConfig.from_dict(manifest["adaptation"])
        tensors = load_safetensors(weights)
        rates = {
            n[len(INNER_LR_PREFIX) :]: t
            for n, t in tensors.items()
            if n.startswith(INNER_LR_PREFIX)
        }
        weights_only = {n: t for n, t in tensors.items() if not n.startswith(INNER_LR_PREFIX)}
        model = CarFollower(config)
        model.load_state_dict(weights_only, strict=True)
        if adapt_config.learned_lr != bool(rates):
            raise ValueError("learned inner rates missing or unexpected")
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        first = str(e).splitlines()[0]
        raise ArtifactError(f"{path}: manifest and weights do not fit together ({first})") from None
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return Artifact(model=model, manifest=manifest, path=path, inner_lrs=rates or None)
