from service.settings import Settings


def test_defaults_match_the_documented_limits(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    s = Settings()
    assert (s.checkpoint, s.workers, s.queue_limit, s.max_frames, s.max_keyframes) == (None, 1, 32, 128, 128)
    assert (s.max_iterations, s.max_body_bytes, s.job_timeout_s, s.result_retention_s) == (2000, 5_000_000, 600, 86400)
    assert s.database == tmp_path / "nemf-jobs.sqlite3"
    assert (s.api_key, s.cors_origins, s.host, s.port) == (None, [], "127.0.0.1", 8000)
    assert s.threads_per_worker >= 1


def test_environment_variables_with_the_prefix_override(monkeypatch):
    monkeypatch.setenv("NEMF_WORKERS", "2")
    monkeypatch.setenv("NEMF_API_KEY", "k")
    monkeypatch.setenv("NEMF_CORS_ORIGINS", "http://a.test, http://b.test")
    s = Settings()
    assert s.workers == 2 and s.api_key == "k" and s.cors_origins == ["http://a.test", "http://b.test"]


def test_threads_per_worker_splits_the_cores(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 8)
    assert Settings(workers=3).threads_per_worker == 2
    assert Settings(workers=16).threads_per_worker == 1
