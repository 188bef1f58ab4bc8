"""Settings from the environment (METAFOLLOWER_*), validated once at start-up."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_ARTIFACT = PACKAGE_DIR / "artifacts" / "default"
# Secrets that are obviously not secret; refused so a copied example never goes live.
PLACEHOLDER_SECRETS = {
    "changethis",
    "changeme",
    "secret",
    "password",
    "key",
    "apikey",
    "admin",
    "test",
}
MIN_KEY_LENGTH = 12


def _check_secret(value: str, what: str) -> None:
    if value.lower() in PLACEHOLDER_SECRETS or len(value) < MIN_KEY_LENGTH:
        raise ValueError(f"{what} is a placeholder or shorter than {MIN_KEY_LENGTH} characters")


class SettingsError(ValueError):
    """Refused settings: which variable and why, never the value given (keys among them)."""


class Settings(BaseSettings):
    # hide_input_in_errors: a refused setting never echoes its value (keys among them).
    model_config = SettingsConfigDict(
        env_prefix="METAFOLLOWER_", env_file=".env", extra="ignore", hide_input_in_errors=True
    )

    database_url: str = "sqlite:///./metafollower.db"
    artifact: Path = DEFAULT_ARTIFACT
    api_keys: SecretStr | None = None  # "fleet:key,fleet:key"; unset: open, one default fleet
    admin_key: SecretStr | None = None  # unset: the admin API is disabled
    artifact_dir: Path = Path("./artifacts")  # retraining writes here; registration reads here
    allow_any_artifact_path: bool = False  # register artifacts from outside artifact_dir too
    auto_migrate: bool = True  # apply Alembic migrations at start-up
    cache_size: int = 4096  # drivers whose adapted weights stay in memory (LRU)
    # "strict": each prediction reads the driver's active delta id (a deletion or activation
    # on any worker is seen at once); "ttl": trust the cache until cache_ttl_s.
    consistency: Literal["strict", "ttl"] = "strict"
    cache_ttl_s: float = 30.0  # with "ttl": re-read the database after this long
    model_refresh_s: float = 10.0  # follow an activation made by another worker or instance
    job_workers: int = 1  # threads of the in-process worker (no broker)
    # Durable jobs (service.jobs.runner): unset, jobs run on an in-process worker over the
    # jobs table; "amqp://user:pass@host:5672/vhost": on RabbitMQ, run by
    # `metafollower-service worker`.
    broker_url: SecretStr | None = None
    queue_prefix: str = "metafollower"  # queue names: PREFIX.jobs, PREFIX.train
    job_retries: int = 3  # transient failures retried this often, then dead-lettered
    job_backoff_ms: int = 1000  # first retry after about this long, doubling each time …
    job_backoff_max_ms: int = 60_000  # … up to this
    job_heartbeat_s: float = 10.0  # a running job's worker says it is alive this often
    readapt_chunk: int = 25  # drivers per message of a fleet re-adaptation
    adapt_processes: int = 1  # adaptations run in these worker processes (0: in-process)
    # OS priority of those processes (added niceness, 0-19): the serving process's requests
    # get the CPU before an adaptation's inner loop does.
    adapt_nice: int = Field(10, ge=0, le=19)
    # threads of one adaptation in those processes: its events' backward on this many (the
    # same delta to the bit); for one worker on an otherwise idle machine, not for several
    adapt_threads: int = Field(1, ge=1)
    torch_threads: int = 1  # small tensors: one thread per request beats shared threads
    rate_limit: str = "6000/minute"  # per API key ("100/second;6000/minute"); "": none
    # "memory://": per process; "database": token buckets in the service's database, shared
    # by every worker and instance on it; "redis://host:6379": shared through Redis.
    rate_limit_storage: str = "memory://"
    max_body_bytes: int = 16 * 1024 * 1024  # larger uploads: several requests
    max_events_per_request: int = 200
    max_event_samples: int = 36_000
    max_histories: int = 1024
    max_rollout_steps: int = 36_000
    max_adapt_steps: int = 50
    log_level: str = "INFO"
    log_json: bool = True

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as e:
            # pydantic keeps each refused input in e.errors(): none of it leaves this frame.
            lines = [
                f"{_variable(err['loc'])}: {err['msg']}"
                for err in e.errors(include_input=False, include_context=False, include_url=False)
            ]
            raise SettingsError("invalid settings: " + "; ".join(lines)) from None

    @field_validator("api_keys")
    @classmethod
    def _keys_well_formed(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and value.get_secret_value().strip():
            parse_fleet_keys(value.get_secret_value())
            return value
        return None

    @field_validator("rate_limit")
    @classmethod
    def _rate_limit_parses(cls, value: str) -> str:
        from limits import parse_many

        if value.strip():
            parse_many(value)  # ValueError names what it cannot read
        return value

    @field_validator("rate_limit_storage")
    @classmethod
    def _rate_limit_storage_known(cls, value: str) -> str:
        if value != "database":
            from limits.storage import storage_from_string

            try:
                storage_from_string(value)  # the scheme is known and its client installed
            except Exception as e:
                raise ValueError(f"not a usable rate-limit storage ({type(e).__name__})") from None
        return value

    @field_validator("admin_key")
    @classmethod
    def _admin_not_placeholder(cls, value: SecretStr | None) -> SecretStr | None:
        if value is None or not value.get_secret_value():
            return None
        _check_secret(value.get_secret_value(), "METAFOLLOWER_ADMIN_KEY")
        return value

    @model_validator(mode="after")
    def _admin_key_is_not_a_fleet_key(self) -> Settings:
        if self.admin_key and self.api_keys:
            admin = self.admin_key.get_secret_value()
            fleet_keys = parse_fleet_keys(self.api_keys.get_secret_value())
            if any(admin in keys for keys in fleet_keys.values()):
                raise ValueError("METAFOLLOWER_ADMIN_KEY must differ from every fleet key")
        return self

    @property
    def fleet_keys(self) -> dict[str, tuple[str, ...]]:
        """Fleet name → its keys; empty when the service runs open."""
        return parse_fleet_keys(self.api_keys.get_secret_value()) if self.api_keys else {}

    @field_validator("broker_url")
    @classmethod
    def _broker_is_rabbitmq(cls, value: SecretStr | None) -> SecretStr | None:
        if value is None or not value.get_secret_value().strip():
            return None
        if not value.get_secret_value().startswith(("amqp://", "amqps://")):
            raise ValueError("an AMQP URL (RabbitMQ): amqp://user:password@host:5672/vhost")
        return value

    @field_validator("queue_prefix")
    @classmethod
    def _queue_prefix_plain(cls, value: str) -> str:
        if not value or not all(c.isalnum() or c in "-_." for c in value):
            raise ValueError("letters, digits, '-', '_' and '.' only")
        return value

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")


def _variable(loc: tuple[int | str, ...]) -> str:
    return "METAFOLLOWER_" + ".".join(map(str, loc)).upper() if loc else "settings"


def parse_fleet_keys(text: str) -> dict[str, tuple[str, ...]]:
    """Fleet → its keys. A fleet may be listed more than once: each of its keys is valid (a
    new key goes live beside the old one, clients move over, then the old one is removed)."""
    keys: dict[str, list[str]] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        fleet, sep, key = item.partition(":")
        if not sep or not fleet.strip() or not key.strip():
            raise ValueError("METAFOLLOWER_API_KEYS must be 'fleet:key,fleet:key'")
        _check_secret(key.strip(), f"a key of fleet {fleet.strip()!r}")
        keys.setdefault(fleet.strip(), []).append(key.strip())
    every = [k for ks in keys.values() for k in ks]
    if len(set(every)) != len(every):
        raise ValueError("a key is listed twice in METAFOLLOWER_API_KEYS (keys must differ)")
    return {fleet: tuple(ks) for fleet, ks in keys.items()}


@lru_cache
def get_settings() -> Settings:
    return Settings()
