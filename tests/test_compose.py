"""compose.yaml (not run here: no container engine) is kept correct: it parses, its services
depend on services that exist, every METAFOLLOWER_* variable is a real setting, every
command is one the CLI accepts, and RabbitMQ's delivery timeout outlasts the longest job."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from service.cli import build_parser
from service.config import Settings
from service.jobs.queue import JOB_TIME_LIMIT_MS, TRAIN_TIME_LIMIT_MS

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())


def _app_services(compose: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {
        name: svc
        for name, svc in compose["services"].items()
        if svc.get("image", "").startswith("metafollower")
    }


def test_the_shape_n_instances_workers_postgres_broker(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert {"postgres", "rabbitmq", "migrate", "api", "worker", "trainer"} <= set(services)
    assert services["api"]["deploy"]["replicas"] >= 2
    assert services["worker"]["deploy"]["replicas"] >= 2
    for name, svc in services.items():
        for dep, cond in (svc.get("depends_on") or {}).items():
            assert dep in services and dep != name, (name, dep)
            assert cond["condition"] in ("service_healthy", "service_completed_successfully")
            if cond["condition"] == "service_healthy":
                assert "healthcheck" in services[dep], dep
        for volume in svc.get("volumes", []):
            source = volume.split(":", 1)[0]
            assert source in compose["volumes"], (name, volume)
    for name in ("postgres", "rabbitmq", "api", "worker", "trainer"):
        assert "test" in services[name]["healthcheck"], name


def test_every_setting_is_real_and_points_at_the_services(compose: dict[str, Any]) -> None:
    fields = set(Settings.model_fields)
    apps = _app_services(compose)
    assert set(apps) == {"migrate", "api", "worker", "trainer"}
    for name, svc in apps.items():
        env = svc["environment"]
        for var in env:
            assert var.startswith("METAFOLLOWER_"), (name, var)
            assert var.removeprefix("METAFOLLOWER_").lower() in fields, (name, var)
        assert "@postgres:5432/" in env["METAFOLLOWER_DATABASE_URL"]
        assert env["METAFOLLOWER_DATABASE_URL"].startswith("postgresql+psycopg://")
        assert re.match(r"amqp://[^@]+@rabbitmq:5672/", env["METAFOLLOWER_BROKER_URL"])
        assert env["METAFOLLOWER_AUTO_MIGRATE"] == "false"  # `migrate` runs them, once
        assert "artifacts:/data/artifacts" in svc["volumes"]  # one artifact store for all
        if name != "migrate":
            assert svc["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
    # the literal values parse as the settings do (placeholders stand for ${…} secrets)
    env = dict(apps["api"]["environment"])
    env["METAFOLLOWER_API_KEYS"] = "fleet-a:0123456789abcdef"
    env["METAFOLLOWER_ADMIN_KEY"] = "admin-0123456789abcdef"
    env["METAFOLLOWER_DATABASE_URL"] = "postgresql+psycopg://u:p@postgres:5432/metafollower"
    env["METAFOLLOWER_BROKER_URL"] = "amqp://u:p@rabbitmq:5672/"
    settings = Settings(**{k.removeprefix("METAFOLLOWER_").lower(): v for k, v in env.items()})
    assert settings.broker_url is not None and not settings.auto_migrate


def test_every_command_is_one_the_cli_accepts(compose: dict[str, Any]) -> None:
    parser = build_parser()
    seen = set()
    for name, svc in _app_services(compose).items():
        command = svc["command"]
        assert command[0] == "metafollower-service", name
        args = parser.parse_args(command[1:])
        seen.add(args.command)
        if args.command == "worker":
            assert args.metrics_port, name  # its health check reads the metrics port
            port = str(args.metrics_port)
            assert port in " ".join(svc["healthcheck"]["test"]), name
    assert seen == {"migrate", "serve", "worker"}
    workers = _app_services(compose)
    queues = {
        q
        for n in ("worker", "trainer")
        for q in build_parser().parse_args(workers[n]["command"][1:]).queues
    }
    assert queues == {"jobs", "fleet", "train"}  # every queue has a consumer


def test_rabbitmq_waits_for_the_longest_job(compose: dict[str, Any]) -> None:
    args = compose["services"]["rabbitmq"]["environment"]["RABBITMQ_SERVER_ADDITIONAL_ERL_ARGS"]
    timeout_ms = int(re.search(r"consumer_timeout (\d+)", args).group(1))  # type: ignore[union-attr]
    assert timeout_ms > max(JOB_TIME_LIMIT_MS, TRAIN_TIME_LIMIT_MS)
