"""Model metadata, health endpoints and the optional API key."""


def test_model_describes_skeleton_rate_clip_and_license(client, tiny_checkpoint):
    body = client.get("/v1/model").json()
    sk = body["skeleton"]
    assert sk["joints"][0] == "Hips" and sk["parents"][0] == -1 and len(sk["offsets"]) == len(sk["joints"])
    assert sk["units"] == "m" and sk["up_axis"] == "y"
    assert body["fps"] == 30 and body["clip_length"] == 128
    assert body["config"]["z_local"] > 0 and "license" in body and body["data"]["adapter"] == "bandai-namco"
    from nemf_core.cpu import ISAS, cpu_features

    assert body["cpu"] == cpu_features().as_dict() and body["cpu"]["isa"] in ISAS  # the server's CPU


def test_health_live_and_ready(client):
    assert client.get("/health/live").json() == {"status": "alive"}
    assert client.get("/health/ready").json()["status"] == "ready"


def test_the_api_key_guards_everything_but_health(client, api_key):
    assert client.get("/v1/model").status_code == 401
    assert client.get("/v1/model", headers={"X-API-Key": "wrong"}).status_code == 401
    assert client.get("/v1/model", headers={"X-API-Key": api_key}).status_code == 200
    assert client.get("/health/live").status_code == 200


def test_without_an_api_key_no_header_is_needed(client):
    assert client.get("/v1/jobs").status_code == 200


def test_without_a_readable_checkpoint_the_service_answers_but_is_not_ready(tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    settings = Settings(checkpoint=tmp_path / "missing.safetensors", database=tmp_path / "jobs.sqlite3")
    with TestClient(create_app(settings)) as c:
        assert c.get("/health/live").status_code == 200
        ready = c.get("/health/ready")
        assert ready.status_code == 503 and "missing.safetensors" in ready.json()["detail"]
        assert c.get("/v1/model").status_code == 503
        assert c.post("/v1/sample", json={}).status_code == 503
