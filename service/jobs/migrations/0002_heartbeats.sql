-- Step 2 (service.jobs.queue_procrastinate): jobs run by Procrastinate workers on any machine.
-- heartbeat_at: the database's clock (epoch seconds) when the worker running the job last said it was alive;
-- a running job whose heartbeat is older than the timeout is failed ("worker lost"). queue_job_id: the id of
-- the Procrastinate job (procrastinate_jobs.id) that runs it, for its abort; NULL until deferred.
ALTER TABLE jobs ADD COLUMN heartbeat_at DOUBLE PRECISION, ADD COLUMN queue_job_id BIGINT;
CREATE INDEX jobs_running_heartbeat ON jobs (heartbeat_at) WHERE status = 'running';
-- third-party schemas that `nemf db upgrade` applied (Procrastinate's), with their version
CREATE TABLE queue_schema (name TEXT PRIMARY KEY, version TEXT NOT NULL, applied_at DOUBLE PRECISION NOT NULL);
