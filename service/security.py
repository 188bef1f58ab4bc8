"""API keys: each fleet has its own (two at once while rotating); the admin key opens the admin
routes. Each key has its own rate limit."""

from __future__ import annotations

import hashlib
import hmac
import math
import time
from dataclasses import dataclass

from limits import RateLimitItem, parse_many
from limits.storage import storage_from_string
from limits.strategies import SlidingWindowCounterRateLimiter

from service.problems import Problem

DEFAULT_FLEET = "default"


@dataclass(frozen=True)
class Fleet:
    id: int
    name: str
    key_id: str = ""  # which of the fleet's keys was used (a hash prefix, never the key)


def key_id(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()[:16]


class RateLimiter:
    """Per-key limits ("6000/minute", or several: "100/second;6000/minute") over the `limits`
    library's sliding-window counter; storage "memory://" counts per process, a shared one
    (e.g. "redis://127.0.0.1:6379") across workers and instances."""

    def __init__(self, spec: str, storage: str = "memory://"):
        self.items: list[RateLimitItem] = parse_many(spec) if spec.strip() else []
        self._limiter = SlidingWindowCounterRateLimiter(storage_from_string(storage))

    def check(self, identity: str) -> None:
        for item in self.items:
            if not self._limiter.hit(item, identity):
                reset = self._limiter.get_window_stats(item, identity).reset_time
                wait = max(1, math.ceil(reset - time.time()))
                raise Problem(
                    429,
                    f"rate limit of this key exceeded ({item}); retry after {wait} s",
                    headers={"Retry-After": str(wait)},
                )


class KeyRing:
    """Resolves X-API-Key to a fleet, comparing in constant time against every key."""

    def __init__(
        self,
        fleet_keys: dict[str, tuple[str, ...]],
        admin_key: str | None,
        fleet_ids: dict[str, int],
        limiter: RateLimiter | None = None,
    ):
        self._keys = [
            (key.encode(), Fleet(fleet_ids[name], name, key_id(key)))
            for name, keys in fleet_keys.items()
            for key in keys
        ]
        self._ids = dict(fleet_ids)
        self._admin = admin_key.encode() if admin_key else None
        self.open = not fleet_keys
        self._default = Fleet(fleet_ids[DEFAULT_FLEET], DEFAULT_FLEET) if self.open else None
        self.limiter = limiter

    def fleet(self, api_key: str | None) -> Fleet:
        if self.open:
            assert self._default is not None
            return self._default
        if not api_key:
            raise Problem(401, "missing X-API-Key header", headers={"WWW-Authenticate": "ApiKey"})
        given = api_key.encode()
        found = None
        for key, fleet in self._keys:  # no early exit: timing does not reveal which key matched
            if hmac.compare_digest(given, key):
                found = fleet
        if found is None:
            raise Problem(401, "unknown API key", headers={"WWW-Authenticate": "ApiKey"})
        if self.limiter is not None:
            self.limiter.check(found.key_id)
        return found

    def fleet_id(self, name: str) -> int | None:
        return self._ids.get(name)

    def require_admin(self, api_key: str | None) -> None:
        if self._admin is None:
            raise Problem(403, "the admin API is disabled: set METAFOLLOWER_ADMIN_KEY")
        if not api_key:
            raise Problem(401, "missing X-API-Key header", headers={"WWW-Authenticate": "ApiKey"})
        if not hmac.compare_digest(api_key.encode(), self._admin):
            raise Problem(403, "this key may not use the admin API")
