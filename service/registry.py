"""The active artifact and an LRU cache of drivers' adapted weights."""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from metafollower.adapt import Params
from metafollower.artifact import Artifact, ArtifactError, load_artifact
from metafollower.inference import Weights
from metafollower.model import CarFollower
from metafollower.personalize import Adapter
from metafollower.style import StyleProfile


@dataclass(frozen=True)
class ActiveModel:
    """A verified artifact ready to serve: its network, and its adapter (the
    meta-initialisation, the inner loop and its rates, as the manifest and weights say)."""

    artifact: Artifact
    adapter: Adapter

    @classmethod
    def of(cls, artifact: Artifact) -> ActiveModel:
        return cls(artifact, Adapter.of(artifact))

    @property
    def version(self) -> str:
        return self.artifact.version

    @property
    def model(self) -> CarFollower:
        return self.artifact.model

    @property
    def meta_init(self) -> Params:
        return self.adapter.start

    @property
    def dt(self) -> float:
        return self.artifact.config.dt

    @property
    def window(self) -> int:
        return self.artifact.config.history

    @classmethod
    def load(cls, path: str | Path) -> ActiveModel:
        try:
            artifact = load_artifact(path)  # raises ArtifactError when anything is off...
        except ArtifactError:
            raise
        except Exception as e:  # ...nearly: a weights file that is not safetensors at all
            first = (str(e).splitlines() or [""])[0]
            raise ArtifactError(
                f"{path}: not a loadable artifact ({type(e).__name__}: {first})"
            ) from None
        return cls.of(artifact)


@dataclass(frozen=True)
class DriverWeights:
    version: str
    weights: Weights  # torch and NumPy forms, built once per cached driver
    personalized: bool
    adaptation_id: int | None = None  # the stored delta these weights came from
    model: ActiveModel | None = None  # the fallback artifact they belong to (service.jobs.fleet)


class DriverCache:
    """Bounded LRU of (fleet, driver) → weights for one model version. With the per-request
    check (the default) an entry is used only while it matches the driver's stored delta;
    otherwise the TTL bounds how long another instance's change goes unseen."""

    def __init__(self, size: int, ttl_s: float):
        self.size, self.ttl_s = size, ttl_s
        self._items: OrderedDict[tuple[int, str], tuple[float, DriverWeights]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[int, str], version: str) -> DriverWeights | None:
        with self._lock:
            item = self._items.get(key)
            if item is None:
                return None
            expires, weights = item
            if weights.version != version or expires < time.monotonic():
                del self._items[key]
                return None
            self._items.move_to_end(key)
            return weights

    def put(self, key: tuple[int, str], weights: DriverWeights) -> None:
        with self._lock:
            self._items[key] = (time.monotonic() + self.ttl_s, weights)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def invalidate(self, key: tuple[int, str]) -> None:
        with self._lock:
            self._items.pop(key, None)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


class Registry:
    """Holds the active model; switching is atomic and clears the cache.

    The last few models served stay loaded (`KEEP`), so that following a switch made through
    another worker or instance, or a switch back, costs no load."""

    KEEP = 3
    RETRY_REFUSED_S = 10.0  # a version that failed to load is tried again after this long

    def __init__(self, cache: DriverCache):
        self.cache = cache
        self._active: ActiveModel | None = None
        self._fallback: ActiveModel | None = None  # service.jobs.fleet: old deltas' model
        self._lock = threading.RLock()
        self._loaded: OrderedDict[str, ActiveModel] = OrderedDict()
        self._refused: dict[str, float] = {}
        self.load_error: str | None = None

    @property
    def active(self) -> ActiveModel | None:
        return self._active

    @property
    def fallback(self) -> ActiveModel | None:
        """During a fleet re-adaptation: the previous model, whose deltas still serve the
        drivers not re-adapted yet (service.jobs.fleet)."""
        return self._fallback

    def activate(self, model: ActiveModel, fallback: ActiveModel | None = None) -> None:
        with self._lock:
            self.remember(model)
            self._active = model
            self._fallback = fallback if fallback is not model else None
            self.load_error = None
            self.cache.clear()

    def set_fallback(self, fallback: ActiveModel | None) -> None:
        with self._lock:
            if fallback is not None:
                self.remember(fallback)
            self._fallback = fallback
            self.cache.clear()

    def loaded(self, version: str) -> ActiveModel | None:
        """A model kept loaded (the active one, the fallback, a recent one), or None."""
        with self._lock:
            for model in (self._active, self._fallback):
                if model is not None and model.version == version:
                    return model
            return self._loaded.get(version)

    def remember(self, model: ActiveModel) -> None:
        """Keep a verified model loaded (e.g. before it is marked active in the database)."""
        with self._lock:
            self._loaded[model.version] = model
            self._loaded.move_to_end(model.version)
            self._refused.pop(model.version, None)
            while len(self._loaded) > self.KEEP:
                self._loaded.popitem(last=False)

    def follow(self, version: str, path: Callable[[], str | None]) -> ActiveModel | None:
        """Serve `version`, the one the database marks active: from the models kept loaded,
        else loaded from `path()` (verified). A version that cannot be loaded leaves the
        current model serving, and is not tried again for RETRY_REFUSED_S."""
        with self._lock:
            current = self._active
            if current is not None and current.version == version:
                return current
            model = self._loaded.get(version)
            if model is None:
                refused = self._refused.get(version)
                if refused is not None and time.monotonic() - refused < self.RETRY_REFUSED_S:
                    return current
                where = path()
                try:
                    if where is None:
                        raise ArtifactError(f"version {version!r} is not registered")
                    model = ActiveModel.load(where)
                    if model.version != version:
                        raise ArtifactError(f"{where} holds {model.version}, not {version}")
                except ArtifactError:
                    self._refused[version] = time.monotonic()
                    raise
            self.activate(model)
            return model


def configure_torch(threads: int) -> None:
    torch.set_num_threads(max(1, threads))


class StyleCache:
    """Profiles by (fleet, driver), valid while the driver's events are unchanged."""

    def __init__(self, size: int = 256):
        self.size = size
        self._items: OrderedDict[tuple[int, str], tuple[tuple[int, int], StyleProfile]] = (
            OrderedDict()
        )
        self._lock = threading.Lock()

    def get(self, key: tuple[int, str], stamp: tuple[int, int]) -> StyleProfile | None:
        with self._lock:
            item = self._items.get(key)
            if item is None or item[0] != stamp:
                return None
            self._items.move_to_end(key)
            return item[1]

    def put(self, key: tuple[int, str], stamp: tuple[int, int], profile: StyleProfile) -> None:
        with self._lock:
            self._items[key] = (stamp, profile)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
