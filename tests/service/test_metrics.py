"""``GET /metrics``: Prometheus text with request, job, queue and worker metrics, behind the API key."""

import time

from tests.service.conftest import wait_for

NAMES = (
    "nemf_http_requests_total",
    "nemf_job_duration_seconds_bucket",
    "nemf_job_duration_seconds_count",
    "nemf_queue_depth",
    "nemf_workers_alive",
    "nemf_worker_restarts_total",
)


def test_the_exposition_has_every_metric_after_one_job(client, backend):
    job = client.post("/v1/sample", json={}).json()
    assert wait_for(client, job["id"])["status"] == "succeeded"
    deadline = time.monotonic() + 10
    while 'nemf_job_duration_seconds_count{kind="sample",status="succeeded"}' not in (
        text := client.get("/metrics").text
    ):
        assert time.monotonic() < deadline, "the finished job never reached the histogram"
        time.sleep(0.1)
    for name in NAMES:
        assert name in text, name
    assert 'nemf_http_requests_total{method="POST",route="/v1/sample",status="202"}' in text
    assert 'route="/v1/jobs/{job_id}"' in text  # templates, not concrete ids
    assert "nemf_workers_alive 1.0" in text and "nemf_queue_depth 0.0" in text
    assert "nemf_jobs_running 0.0" in text
    from nemf_core.cpu import cpu_features

    cpu = cpu_features()  # the server's CPU kind, as an info metric
    assert (
        f'nemf_cpu_info{{bf16_hardware="{str(cpu.bf16_hardware).lower()}",hardware_isa="{cpu.hardware_isa}",isa="{cpu.isa}"'
        in text
    )
    if backend == "postgres":  # busy workers are counted from the database
        assert "nemf_workers_busy 0.0" in text
    else:
        assert "nemf_workers_busy" not in text


def test_metrics_need_the_api_key_when_one_is_set(client, api_key):
    assert client.get("/metrics").status_code == 401
    assert client.get("/metrics", headers={"X-API-Key": api_key}).status_code == 200
    assert client.get("/health/live").status_code == 200


def test_two_apps_in_one_process_have_their_own_registries(service_settings):
    from service.app import create_app

    a, b = create_app(service_settings), create_app(service_settings)
    assert a.state.metrics.registry is not b.state.metrics.registry
