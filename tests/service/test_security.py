"""Security: the API key guards every route but health (compared in constant time), no request names a
filesystem path, checkpoints load through safetensors only (never unpickled), CORS is off unless origins
are set, and then only those origins are allowed."""

from __future__ import annotations

import ast
import hmac
import os
import pickle
import typing
from pathlib import Path

import pydantic
import pytest
from fastapi.testclient import TestClient
from pydantic import BaseModel

from nemf_core.errors import CheckpointError
from nemf_core.model.checkpoint import load_checkpoint, read_metadata
from service import schemas, state
from service.app import create_app
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
UNGUARDED = ("/health",)  # /health, /health/live, /health/ready


def api_routes(app) -> list[tuple[str, str]]:
    """Every (method, path template) the app serves, included routers' prefixes applied."""
    try:  # FastAPI versions that keep included routers as one entry each
        from fastapi.routing import iter_route_contexts

        contexts = [(c.methods, c.path_format or c.path) for c in iter_route_contexts(app.routes)]
    except ImportError:
        contexts = [(getattr(r, "methods", None), r.path) for r in app.routes]
    return sorted((m, path) for methods, path in contexts if methods for m in methods if m != "HEAD")


def concrete(path: str) -> str:
    return path.replace("{job_id}", "feedface")


@pytest.fixture(scope="module")
def routes(client):
    found = api_routes(client.app)
    assert len(found) >= 18 and ("GET", "/v1/model") in found and ("POST", "/v1/reconstruct") in found
    return found


# --- the API key --------------------------------------------------------------------------------------


def test_every_route_but_health_needs_the_key(client, api_key, routes):
    for method, path in routes:
        guarded = not path.startswith(UNGUARDED)
        for headers in ({}, {"X-API-Key": "wrong"}, {"X-API-Key": api_key + "x"}, {"X-API-Key": ""}):
            r = client.request(method, concrete(path), headers=headers)
            assert (r.status_code == 401) == guarded, (method, path, headers, r.status_code)
            if guarded:
                assert r.headers["content-type"] == "application/problem+json"


def test_the_right_key_opens_every_route(client, api_key, routes):
    for method, path in routes:
        r = client.request(
            method, concrete(path), headers={"X-API-Key": api_key}, json={} if method == "POST" else None
        )
        assert r.status_code != 401 and r.status_code < 500, (method, path, r.status_code)


def test_no_key_is_needed_when_none_is_set(client):
    assert client.app.state.service.settings.api_key is None
    assert client.get("/v1/model").status_code == 200


def test_the_key_is_compared_in_constant_time(client, api_key, monkeypatch):
    calls, compare = [], hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return compare(a, b)

    monkeypatch.setattr(state.hmac, "compare_digest", spy)
    assert client.get("/v1/model", headers={"X-API-Key": "guess"}).status_code == 401
    assert client.get("/v1/model", headers={"X-API-Key": api_key}).status_code == 200
    assert calls == [(b"guess", api_key.encode()), (api_key.encode(), api_key.encode())]


def test_the_key_check_has_no_plain_comparison():
    tree = ast.parse(Path(state.__file__).read_text())
    check = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "require_api_key")
    names = {n.id for n in ast.walk(check) if isinstance(n, ast.Name)}
    plain = [
        n
        for n in ast.walk(check)
        if isinstance(n, ast.Compare) and any(isinstance(o, (ast.Eq, ast.NotEq)) for o in n.ops)
    ]
    assert "x_api_key" in names and not plain


def test_a_non_ascii_key_is_401_not_500(client, api_key):
    r = client.get("/v1/model", headers={"X-API-Key": "clé s3cret".encode()})  # raw UTF-8 bytes
    assert r.status_code == 401


@pytest.mark.parametrize("key", ["ключ-s3cret", "clé-s3cret", "s3 cret", " s3cret", "s3cret\t", ""])
def test_a_key_a_header_cannot_carry_is_refused_at_start_up_naming_the_setting(monkeypatch, key):
    """A key beyond visible ASCII (headers are read as latin-1, and clients encode such characters
    differently) or with spaces (trimmed from headers) could never match: refused, never echoed."""
    monkeypatch.setenv("NEMF_API_KEY", key)
    with pytest.raises(pydantic.ValidationError, match="NEMF_API_KEY") as refused:
        Settings()
    assert "visible ASCII" in str(refused.value) and (not key or key not in str(refused.value))


def test_a_key_of_visible_ascii_is_taken(monkeypatch):
    monkeypatch.setenv("NEMF_API_KEY", "!s3cret~._-+/=")
    assert Settings().api_key == "!s3cret~._-+/="


# --- paths --------------------------------------------------------------------------------------------


def request_models() -> list[type[BaseModel]]:
    models = [
        v for v in vars(schemas).values() if isinstance(v, type) and issubclass(v, schemas.RequestModel)
    ]
    return [m for m in models if m is not schemas.RequestModel]


def mentions_path(annotation) -> bool:
    if annotation is None:
        return False
    if isinstance(annotation, type) and issubclass(annotation, os.PathLike):
        return True
    return any(mentions_path(a) for a in typing.get_args(annotation))


def test_no_request_field_is_a_filesystem_path():
    models = request_models()
    assert len(models) >= 8
    for model in models:
        for name, info in model.model_fields.items():
            assert not mentions_path(info.annotation), f"{model.__name__}.{name}"


def test_the_openapi_schema_has_no_path_formats(client):
    text = str(client.app.openapi())
    assert "'format': 'path'" not in text and "checkpoint" not in text


@pytest.mark.parametrize("field", ["checkpoint", "path", "output", "database"])
def test_a_request_naming_a_path_is_refused(client, tmp_path, field):
    target = tmp_path / "written"
    r = client.post("/v1/sample", json={"count": 1, field: str(target)})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == field
    r = client.post(
        f"/v1/reconstruct?{field}={target}", content="HIERARCHY\n", headers={"content-type": "text/plain"}
    )
    assert r.status_code == 422 and field in [e["field"] for e in r.json()["errors"]]
    assert not target.exists()


def test_the_model_is_the_settings_checkpoint(client, service_settings):
    assert client.app.state.service.metadata == read_metadata(service_settings.checkpoint)


# --- no unpickling ------------------------------------------------------------------------------------


def python_files() -> list[Path]:
    return [ROOT / "nemf_core" / "model" / "checkpoint.py", *sorted((ROOT / "service").rglob("*.py"))]


def test_checkpoint_and_service_code_never_unpickle():
    for path in python_files():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                modules = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                assert not any(
                    m.split(".")[0] in ("pickle", "dill", "joblib", "cloudpickle") for m in modules
                ), path
            if isinstance(node, ast.Attribute) and node.attr == "load" and isinstance(node.value, ast.Name):
                assert node.value.id not in ("torch", "pickle", "np", "numpy"), f"{path}:{node.lineno}"


class _Planted:
    """Pickles into a call that creates ``marker``: loading the file must never run it."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.mkdir, (str(self.marker),)


def test_a_pickle_named_safetensors_fails_cleanly_without_running(tmp_path):
    marker = tmp_path / "pickle-ran"
    bad = tmp_path / "model.safetensors"
    bad.write_bytes(pickle.dumps({"prior": _Planted(marker)}))
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        read_metadata(bad)
    with pytest.raises(CheckpointError):
        load_checkpoint(bad)
    assert not marker.exists()


def test_the_service_refuses_a_pickle_checkpoint_and_stays_up(tmp_path):
    marker = tmp_path / "pickle-ran"
    bad = tmp_path / "model.safetensors"
    bad.write_bytes(pickle.dumps(_Planted(marker)))
    with TestClient(create_app(Settings(checkpoint=bad, database=tmp_path / "j.sqlite3"))) as c:
        assert c.get("/health/live").status_code == 200
        ready = c.get("/health/ready")
        assert ready.status_code == 503 and "not a safetensors file" in ready.json()["detail"]
        assert c.post("/v1/sample", json={}).status_code == 503
    assert not marker.exists()


# --- CORS ---------------------------------------------------------------------------------------------

ORIGIN = "https://tool.example"
PREFLIGHT = {
    "Access-Control-Request-Method": "POST",
    "Access-Control-Request-Headers": "content-type,x-api-key",
}


def test_cors_is_off_by_default(client):
    assert client.app.state.service.settings.cors_origins == []
    r = client.get("/health/live", headers={"Origin": ORIGIN})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    r = client.options("/v1/sample", headers={"Origin": ORIGIN, **PREFLIGHT})
    assert "access-control-allow-origin" not in r.headers


@pytest.fixture
def cors_client(tmp_path):
    settings = Settings(database=tmp_path / "j.sqlite3", cors_origins=[ORIGIN])
    return TestClient(create_app(settings))  # no lifespan needed: /health/live and preflights only


def test_a_configured_origin_is_allowed(cors_client):
    r = cors_client.options("/v1/sample", headers={"Origin": ORIGIN, **PREFLIGHT})
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == ORIGIN
    assert "x-api-key" in r.headers["access-control-allow-headers"].lower()
    r = cors_client.get("/health/live", headers={"Origin": ORIGIN})
    assert r.headers["access-control-allow-origin"] == ORIGIN
    assert "location" in r.headers["access-control-expose-headers"].lower()


@pytest.mark.parametrize("origin", ["https://evil.example", "https://tool.example.evil.example", "null"])
def test_another_origin_is_not(cors_client, origin):
    r = cors_client.options("/v1/sample", headers={"Origin": origin, **PREFLIGHT})
    assert r.status_code == 400 and "access-control-allow-origin" not in r.headers
    r = cors_client.get("/health/live", headers={"Origin": origin})
    assert "access-control-allow-origin" not in r.headers


def test_origins_come_from_a_comma_separated_environment_variable(monkeypatch):
    monkeypatch.setenv("NEMF_CORS_ORIGINS", f"{ORIGIN}, https://other.example")
    assert Settings().cors_origins == [ORIGIN, "https://other.example"]
