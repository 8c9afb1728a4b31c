"""``GET /health``: the first check a new user makes. It answers 200 while the process does, says whether
the model was read and where the probes are, and needs no API key."""

from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings


def test_health_says_the_service_is_up_and_names_the_probes(client):
    r = client.get("/health")
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert r.json() == {"status": "up", "model": "loaded", "live": "/health/live", "ready": "/health/ready"}
    for route in (r.json()["live"], r.json()["ready"]):
        assert client.get(route).status_code == 200


def test_health_needs_no_api_key(client, api_key):
    assert client.get("/v1/model").status_code == 401
    assert client.get("/health").status_code == 200


def test_health_is_in_the_openapi_schema(client):
    assert "get" in client.get("/openapi.json").json()["paths"]["/health"]


def test_without_a_readable_checkpoint_the_service_is_up_but_the_model_unavailable(tmp_path):
    settings = Settings(checkpoint=tmp_path / "missing.safetensors", database=tmp_path / "jobs.sqlite3")
    with TestClient(create_app(settings)) as c:
        r = c.get("/health")
        assert r.status_code == 200 and r.json()["status"] == "up" and r.json()["model"] == "unavailable"
        assert c.get("/health/ready").status_code == 503
