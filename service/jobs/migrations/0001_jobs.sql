-- The jobs table of service.jobs.store_postgres, as SQLite's (service.jobs.store.SCHEMA) has it, plus
-- ``seq``: the insertion order that breaks ties of created_at (SQLite's rowid). spec, result and error
-- are JSON text, stored as written (not jsonb: a result reads back byte for byte, without a reparse).
CREATE TABLE jobs (
    id TEXT PRIMARY KEY,
    seq BIGINT GENERATED ALWAYS AS IDENTITY,
    kind TEXT NOT NULL,
    spec TEXT NOT NULL,
    status TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    body_hash TEXT,
    created_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    iteration INTEGER,
    total INTEGER,
    loss DOUBLE PRECISION,
    result TEXT,
    error TEXT,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    worker_pid INTEGER
);
CREATE INDEX jobs_status ON jobs (status, created_at, seq);
-- changed_since (the monitor's poll) and purge_finished
CREATE INDEX jobs_created ON jobs (created_at);
CREATE INDEX jobs_started ON jobs (started_at);
CREATE INDEX jobs_finished ON jobs (finished_at);
-- the readiness probe's one row (check_writable)
CREATE TABLE probe (id INTEGER PRIMARY KEY CHECK (id = 1), at DOUBLE PRECISION NOT NULL);
