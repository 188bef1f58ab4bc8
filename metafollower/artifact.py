"""The versioned meta-initialisation artifact: weights.safetensors + manifest.json, verified
by its sha256 before anything is served from it.

`Manifest` is the one definition of what an artifact says about itself: the network (with its
normalisation, head bounds and trained event window), the adaptation the service runs, the
data it was trained on, metrics, and an opaque record of the training. It is parsed strictly,
once, when the artifact is read: a missing or unknown key is an `ArtifactError` naming it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from metafollower.adapt import AdaptConfig, Params
from metafollower.events import Event, events_hash, summarize
from metafollower.model import CarFollower, ModelConfig

INNER_LR_PREFIX = "inner_lr."  # Meta-SGD rates share the weights file
FORMAT = "metafollower-artifact"
FORMAT_VERSION = 7
WEIGHTS_FILE = "weights.safetensors"
MANIFEST_FILE = "manifest.json"
UPGRADE_COMMAND = "python -m trainer upgrade-artifact"
V1_EVENT_WINDOW = 150  # what code reading format 1 cut events and histories to
V2_GUARD_TOLERANCE = 0.0  # the guard of code reading formats 1 and 2: refuse any rise
V3_HANDOVER = 0.0  # code reading formats 1 to 3 started every closed loop at the law's own
V4_LAG = 0.0  # code reading formats 1 to 4 applied the law's acceleration at once
V5_SPEED_WEIGHT = 0.0  # code reading formats 1 to 5 adapted on the spacing loss alone
V6_STANDSTILL_START = False  # code reading formats 1 to 6 started every driver at the start's s0


class ArtifactError(RuntimeError):
    """The artifact is missing, tampered with, or of a format this code cannot read."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class EventsPerDriver(_Strict):
    min: int
    median: float
    max: int


class DataSummary(_Strict):
    """What the artifact was trained on (counts of `metafollower.events.summarize`)."""

    source: str  # a file, or how the events were generated
    hash: str  # `events_hash` of the events
    drivers: int
    events: int
    samples: int
    events_per_driver: EventsPerDriver
    dt: list[float]

    @classmethod
    def of(cls, events: Sequence[Event], *, source: str) -> DataSummary:
        return cls(source=source, hash=events_hash(events), **summarize(events))


class Manifest(_Strict):
    """manifest.json of format version 3."""

    format: str  # FORMAT, and
    format_version: int  # FORMAT_VERSION: `parse` refuses others
    version: str  # KIND-CREATED-SHA256[:8]: what the service calls the model
    created: str  # ISO 8601, UTC
    weights_file: str
    weights_sha256: str
    model: ModelConfig  # rebuilds the network: normalisation, head bounds, event window
    # the inner loop the service runs; learned_lr: the weights file holds Meta-SGD rates
    adaptation: AdaptConfig
    data: DataSummary
    training: dict[str, Any]  # how it was trained: a record for people, read by no code
    metrics: dict[str, Any]

    @classmethod
    def parse(cls, raw: Any, *, source: str | Path) -> Manifest:
        """The manifest of a parsed manifest.json; refuses another format or version, and
        any missing, unknown or mistyped key (named in the message)."""
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise ArtifactError(f"{source}: not a {FORMAT} manifest")
        version = raw.get("format_version")
        if version != FORMAT_VERSION:
            how = (
                f"; upgrade it with `{UPGRADE_COMMAND} DIR`"
                if isinstance(version, int) and 1 <= version < FORMAT_VERSION
                else ""
            )
            raise ArtifactError(
                f"{source}: format version {version!r} is not supported (this code reads "
                f"version {FORMAT_VERSION}){how}"
            )
        problems = list(_key_problems(raw, cls))
        if not problems:
            try:
                return cls.model_validate(raw)
            except ValidationError as e:
                problems = [_describe(err) for err in e.errors()]
        raise ArtifactError(f"{source}: {'; '.join(problems)}")

    def to_json(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


def _key_problems(raw: dict[str, Any], cls: type[BaseModel]) -> list[str]:
    """Missing and unknown keys of the sections pydantic fills from code defaults: the
    dataclasses (model, adaptation) that code also builds with defaults."""
    out = []
    for name, info in cls.model_fields.items():
        section, kind = raw.get(name), info.annotation
        if not (isinstance(section, dict) and dataclasses.is_dataclass(kind)):
            continue
        known = [f.name for f in dataclasses.fields(kind)]
        out += [f"key {name}.{k} is missing" for k in known if k not in section]
        out += [f"unknown key {name}.{k}" for k in section if k not in known]
    return out


def _describe(err: Any) -> str:
    loc = ".".join(str(p) for p in err["loc"])
    if err["type"] == "missing":
        return f"key {loc} is missing"
    if err["type"] == "extra_forbidden":
        return f"unknown key {loc}"
    return f"{loc}: {err['msg']}"


@dataclass(frozen=True)
class Artifact:
    """A loaded, verified artifact: the rebuilt model, its parsed manifest, its rates."""

    model: CarFollower
    manifest: Manifest
    path: Path
    inner_lrs: Params | None = None

    @property
    def version(self) -> str:
        return self.manifest.version

    @property
    def adapt_config(self) -> AdaptConfig:
        return self.manifest.adaptation

    @property
    def config(self) -> ModelConfig:
        return self.manifest.model


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_artifact(
    out_dir: str | Path,
    model: CarFollower,
    adapt_config: AdaptConfig,
    *,
    data: DataSummary,
    training: dict[str, Any],
    metrics: dict[str, Any] | None = None,
    inner_lrs: Params | None = None,
) -> Manifest:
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
    manifest = Manifest(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        version=f"{model.config.kind}-{created:%Y%m%d%H%M%S}-{digest[:8]}",
        created=created.isoformat(),
        weights_file=WEIGHTS_FILE,
        weights_sha256=digest,
        model=model.config,
        adaptation=adapt_config,
        data=data,
        training=training,
        metrics=metrics or {},
    )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    staging.chmod(0o755)  # mkdtemp makes it private; an artifact is meant to be read
    try:
        _write_synced(staging / WEIGHTS_FILE, weights)
        _write_synced(staging / MANIFEST_FILE, _manifest_bytes(manifest.to_json()))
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


def _manifest_bytes(manifest: dict[str, Any]) -> bytes:
    return json.dumps(manifest, indent=2).encode()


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


def _read_json(path: Path) -> Any:
    manifest_path = path / MANIFEST_FILE
    if not manifest_path.is_file():
        raise ArtifactError(f"{path}: no {MANIFEST_FILE}: not a MetaFollower artifact")
    try:
        return json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ArtifactError(f"{manifest_path}: not valid JSON ({e})") from None


def read_manifest(path: str | Path) -> Manifest:
    """The parsed manifest of an artifact directory (the weights are not read)."""
    path = Path(path)
    return Manifest.parse(_read_json(path), source=path / MANIFEST_FILE)


def load_artifact(path: str | Path) -> Artifact:
    """Load and verify an artifact; refuses a bad checksum, format or tensor layout."""
    path = Path(path)
    manifest = read_manifest(path)
    weights_path = path / manifest.weights_file
    try:
        weights = weights_path.read_bytes()
    except OSError as e:
        raise ArtifactError(f"{weights_path}: cannot read weights ({e.strerror})") from None
    digest = sha256_bytes(weights)
    if digest != manifest.weights_sha256:
        raise ArtifactError(
            f"{weights_path}: sha256 {digest[:12]}… does not match the manifest's "
            f"{manifest.weights_sha256[:12]}…: the weights were changed or corrupted"
        )
    try:
        tensors = load_safetensors(weights)
        rates = {
            n[len(INNER_LR_PREFIX) :]: t
            for n, t in tensors.items()
            if n.startswith(INNER_LR_PREFIX)
        }
        weights_only = {n: t for n, t in tensors.items() if not n.startswith(INNER_LR_PREFIX)}
        model = CarFollower(manifest.model)
        model.load_state_dict(weights_only, strict=True)
        if manifest.adaptation.learned_lr != bool(rates):
            raise ValueError("learned inner rates missing or unexpected")
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        first = str(e).splitlines()[0]
        raise ArtifactError(f"{path}: manifest and weights do not fit together ({first})") from None
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return Artifact(model=model, manifest=manifest, path=path, inner_lrs=rates or None)


# -- upgrading older formats -------------------------------------------------------------


def upgrade_artifact(path: str | Path) -> tuple[int, Manifest]:
    """Rewrite an artifact's manifest in the current format (the weights file is untouched);
    returns the format version it had and the new manifest, verified with the weights."""
    path = Path(path)
    raw = _read_json(path)
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ArtifactError(f"{path / MANIFEST_FILE}: not a {FORMAT} manifest")
    old = raw.get("format_version")
    if old == FORMAT_VERSION:
        return old, load_artifact(path).manifest
    if old not in _UPGRADES:
        raise ArtifactError(f"{path / MANIFEST_FILE}: no upgrade from format version {old!r}")
    for version in range(old, FORMAT_VERSION):
        raw = _UPGRADES[version](raw, path / MANIFEST_FILE)
    manifest = Manifest.parse(raw, source=path / MANIFEST_FILE)
    target = path / MANIFEST_FILE
    tmp = path / f".{MANIFEST_FILE}.tmp"
    _write_synced(tmp, _manifest_bytes(manifest.to_json()))
    tmp.replace(target)
    _fsync_dir(path)
    return old, load_artifact(path).manifest


def _from_v1(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 1 → 2: the network config gains the event window code then assumed (150); the
    copies of normalisation and bounds go (refused if they disagree with the config); the
    data summary moves out of the training record."""
    v1 = dict(raw)
    try:
        config = dict(v1.pop("model_config"))
        norm, bounds = v1.pop("normalisation"), v1.pop("idm_bounds")
        training = dict(v1.pop("training"))
        data = training.pop("data")
    except KeyError as e:
        raise ArtifactError(f"{source}: format 1 manifest without key {e}") from None
    copies = {k: config.get(k) for k in ("feature_mean", "feature_std")}
    if norm != copies or bounds != config.get("bounds"):
        raise ArtifactError(
            f"{source}: normalisation or idm_bounds disagree with model_config; not upgraded"
        )
    config.setdefault("event_window", V1_EVENT_WINDOW)
    return {**v1, "format_version": 2, "model": config, "data": data, "training": training}


def _from_v2(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 2 → 3: the adaptation gains the guard's tolerance; 0 is the guard code reading
    format 2 ran (any rise of the held-out error refuses the delta)."""
    adaptation = raw.get("adaptation")
    if not isinstance(adaptation, dict):
        raise ArtifactError(f"{source}: format 2 manifest without key 'adaptation'")
    adaptation = {**adaptation, "guard_tolerance": V2_GUARD_TOLERANCE}
    return {**raw, "format_version": 3, "adaptation": adaptation}


def _from_v3(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 3 → 4: the network config gains the handover; 0 is the closed loop code reading
    format 3 ran (from the first step, the law's own acceleration)."""
    model = raw.get("model")
    if not isinstance(model, dict):
        raise ArtifactError(f"{source}: format 3 manifest without key 'model'")
    return {**raw, "format_version": 4, "model": {**model, "handover": V3_HANDOVER}}


def _from_v4(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 4 → 5: the network config gains the acceleration lag; 0 is the closed loop code
    reading format 4 ran (the law's acceleration applied at once)."""
    model = raw.get("model")
    if not isinstance(model, dict):
        raise ArtifactError(f"{source}: format 4 manifest without key 'model'")
    return {**raw, "format_version": 5, "model": {**model, "lag": V4_LAG}}


def _from_v5(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 5 → 6: the adaptation gains the inner loss's speed weight; 0 is the inner loss
    code reading format 5 ran (the spacing loss alone)."""
    adaptation = raw.get("adaptation")
    if not isinstance(adaptation, dict):
        raise ArtifactError(f"{source}: format 5 manifest without key 'adaptation'")
    adaptation = {**adaptation, "speed_weight": V5_SPEED_WEIGHT}
    return {**raw, "format_version": 6, "adaptation": adaptation}


def _from_v6(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """Format 6 → 7: the adaptation gains the standstill start and its choice; off is the
    inner loop code reading format 6 ran (every driver from the start's own s0 and T)."""
    adaptation = raw.get("adaptation")
    if not isinstance(adaptation, dict):
        raise ArtifactError(f"{source}: format 6 manifest without key 'adaptation'")
    adaptation = {
        **adaptation,
        "standstill_start": V6_STANDSTILL_START,
        "standstill_choice": V6_STANDSTILL_START,
    }
    return {**raw, "format_version": 7, "adaptation": adaptation}


_UPGRADES = {1: _from_v1, 2: _from_v2, 3: _from_v3, 4: _from_v4, 5: _from_v5, 6: _from_v6}
