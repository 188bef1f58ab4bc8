"""Everything a request needs, built once at start-up and kept on app.state."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from service.adaptations.pool import AdaptPool
from service.config import Settings
from service.db import Database
from service.jobs.runner import JobRunner
from service.lookup import Lookup
from service.registry import Registry, StyleCache
from service.security import KeyRing


@dataclass
class AppState:
    settings: Settings
    db: Database
    registry: Registry
    keys: KeyRing
    jobs: JobRunner
    lookup: Lookup
    adapter: AdaptPool = field(default_factory=lambda: AdaptPool(0))
    style_cache: StyleCache = field(default_factory=StyleCache)
    watcher: Any = None  # startup.ModelWatcher, when enabled
