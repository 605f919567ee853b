"""docker-compose.yml and the Dockerfile agree with the code: services, commands, settings."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from app.api.settings import ApiSettings
from app.cli.main import cli

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_services_are_redis_with_aof_api_and_worker(compose):
    services = compose["services"]
    # Prometheus is optional: only with `--profile monitoring`
    assert {n for n, svc in services.items() if not svc.get("profiles")} == {"redis", "api", "worker"}
    cmd = services["redis"]["command"]
    assert cmd[0] == "redis-server" and cmd[cmd.index("--appendonly") + 1] == "yes"


def test_commands_exist_in_the_cli(compose):
    names = {c.name for c in cli.registered_commands}
    for svc in ("api", "worker"):
        cmd = compose["services"][svc]["command"]
        assert cmd[0] == "millstab" and cmd[1] in names
    assert compose["services"]["api"]["command"][1] == "serve"
    assert compose["services"]["worker"]["command"][1] == "worker"


def test_environment_names_real_settings_and_shares_the_store(compose):
    fields = {f"MILLSTAB_{n.upper()}" for n in ApiSettings.model_fields}
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    resolved = {}
    for name, svc in (("api", api), ("worker", worker)):
        assert set(svc["environment"]) <= fields
        s = ApiSettings.model_validate({k.removeprefix("MILLSTAB_").lower(): v for k, v in svc["environment"].items()})
        assert not s.embedded
        resolved[name] = s
    # the same broker and the same job store for the API and every worker: the store is the
    # AOF-persisted Redis, reachable over the network (no shared folder)
    assert resolved["api"].broker_url == resolved["worker"].broker_url
    assert resolved["api"].broker_url.startswith("redis://redis:")
    assert resolved["api"].resolved_store_url == resolved["worker"].resolved_store_url
    assert resolved["api"].resolved_store_url.startswith("redis://redis:")
    # a worker needs nothing but Redis: it may run on any machine; the API keeps its campaigns in
    # the job store too, so its replicas share them
    assert "volumes" not in worker and "volumes" not in api
    redis_cmd = compose["services"]["redis"]["command"]
    assert redis_cmd[redis_cmd.index("--appendonly") + 1] == "yes"


def test_dockerfile_installs_the_package_and_warms_kernels():
    text = (ROOT / "Dockerfile").read_text()
    assert "pip install ." in text
    assert "python -m worker.warmup" in text
    assert '"millstab", "serve"' in text


def test_optional_prometheus_scrapes_the_api_metrics(compose):
    import yaml as _yaml

    prom = compose["services"]["prometheus"]
    assert prom["profiles"] == ["monitoring"]
    target = prom["configs"][0]
    config = _yaml.safe_load(compose["configs"][target["source"]]["content"])
    assert target["target"] in prom["command"][0]
    job = config["scrape_configs"][0]
    assert job["metrics_path"] == "/metrics"
    port = compose["services"]["api"]["command"][-1]
    assert job["static_configs"][0]["targets"] == [f"api:{port}"]
