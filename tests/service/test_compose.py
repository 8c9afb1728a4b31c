"""The compose files, parsed (no Docker engine runs here): ``compose.yaml`` is the single-machine service
on SQLite; ``compose.scale.yaml`` is PostgreSQL, a one-shot migration, an API replica and workers that
scale (``docker compose -f compose.scale.yaml up --scale worker=4``)."""

from pathlib import Path

import yaml

from service.jobs.stores import is_postgres

ROOT = Path(__file__).resolve().parents[2]


def load(name: str) -> dict:
    return yaml.safe_load((ROOT / name).read_text())


def test_the_single_machine_compose_file_is_one_service_on_sqlite():
    services = load("compose.yaml")["services"]
    assert list(services) == ["nemf"]
    assert "NEMF_DATABASE" not in services["nemf"]["environment"]  # the image's SQLite file on /data


def test_the_scale_compose_file_runs_postgres_a_migration_an_api_and_scalable_workers():
    services = load("compose.scale.yaml")["services"]
    assert set(services) == {"postgres", "migrate", "api", "worker"}

    pg = services["postgres"]
    assert pg["image"] == "postgres:15"
    assert "pg_isready" in " ".join(pg["healthcheck"]["test"])
    user, db = pg["environment"]["POSTGRES_USER"], pg["environment"]["POSTGRES_DB"]

    for name in ("migrate", "api", "worker"):
        service = services[name]
        url = service["environment"]["NEMF_DATABASE"]
        assert is_postgres(url) and f"{user}:" in url and url.endswith(f"@postgres:5432/{db}"), name
        assert service["depends_on"]["postgres"]["condition"] == "service_healthy", name
    for name in ("api", "worker"):
        assert services[name]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"

    assert services["migrate"]["command"] == ["nemf", "db", "upgrade"]
    assert services["migrate"]["restart"] == "no"
    assert services["api"]["command"] == ["nemf", "serve", "--no-workers"]
    assert services["api"]["ports"] == ["8000:8000"]
    assert "/health/ready" in " ".join(services["api"]["healthcheck"]["test"])
    worker = services["worker"]
    assert worker["command"] == ["nemf", "worker"]
    assert "ports" not in worker and "container_name" not in worker  # `--scale worker=4` needs neither
    # the image's HEALTHCHECK asks /health/ready, which a worker does not serve; the one-shot neither
    assert worker["healthcheck"] == {"disable": True} and services["migrate"]["healthcheck"] == {
        "disable": True
    }
    assert all(s.get("build") == "." for n, s in services.items() if n != "postgres")  # the repo's image
