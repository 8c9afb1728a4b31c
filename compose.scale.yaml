# Scaled out on PostgreSQL (compose.yaml stays the single-machine service on SQLite):
#   docker compose -f compose.scale.yaml up --build --scale worker=4
# PostgreSQL 15, a one-shot `nemf db upgrade`, an API replica on http://localhost:8000 (`nemf serve
# --no-workers`) and `nemf worker`s that scale; every job lives in the database. The workers publish no
# port and have no health check (they serve no HTTP; a dead one's job is failed "worker lost" by the
# heartbeat sweeper, and `nemf_workers_alive` on the API's /metrics counts the live ones).
x-nemf: &nemf
  build: .
  image: nemf:latest
  environment: &nemf-env
    NEMF_DATABASE: "postgresql://nemf:nemf@postgres:5432/nemf"
    NEMF_LOG_LEVEL: "INFO"
    # NEMF_CHECKPOINT: /data/model.safetensors   # default: the bundled model (each worker needs it)

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: nemf
      POSTGRES_PASSWORD: nemf
      POSTGRES_DB: nemf
    volumes:
      - nemf-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U nemf -d nemf"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  migrate:
    <<: *nemf
    command: ["nemf", "db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      disable: true
    restart: "no"

  api:
    <<: *nemf
    command: ["nemf", "serve", "--no-workers"]
    ports:
      - "8000:8000"
    environment:
      <<: *nemf-env
      NEMF_QUEUE_LIMIT: "256"
      NEMF_MAX_ITERATIONS: "2000"
      NEMF_JOB_TIMEOUT_S: "600"
      # NEMF_API_KEY: "change-me"         # guards everything but /health/*
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health/ready', timeout=4)"]
      interval: 15s
      timeout: 5s
      start_period: 60s
      retries: 3
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    restart: unless-stopped

  worker:
    <<: *nemf
    command: ["nemf", "worker"]
    environment:
      <<: *nemf-env
      NEMF_WORKER_CONCURRENCY: "1"
      NEMF_THREADS_PER_WORKER: "1"
      NEMF_JOB_TIMEOUT_S: "600"
    healthcheck:
      disable: true   # the image's check asks /health/ready, which a worker does not serve
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  nemf-pg:
