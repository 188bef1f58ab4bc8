"""API keys: each fleet has its own; the admin key opens the admin routes."""

from __future__ import annotations

import hmac
from dataclasses import dataclass

from service.problems import Problem

DEFAULT_FLEET = "default"


@dataclass(frozen=True)
class Fleet:
    id: int
    name: str


class KeyRing:
    """Resolves X-API-Key to a fleet, comparing in constant time against every key."""

    def __init__(
        self, fleet_keys: dict[str, str], admin_key: str | None, fleet_ids: dict[str, int]
    ):
        self._keys = [
            (key.encode(), Fleet(fleet_ids[name], name)) for name, key in fleet_keys.items()
        ]
        self._ids = dict(fleet_ids)
        self._admin = admin_key.encode() if admin_key else None
        self.open = not fleet_keys
        self._default = Fleet(fleet_ids[DEFAULT_FLEET], DEFAULT_FLEET) if self.open else None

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
