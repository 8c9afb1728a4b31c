-- The machine a running job's worker runs on (its host name, ``service.jobs.store_postgres.HOST``), next to
-- its process id: a server's local pool fails or re-queues the jobs of its own dead workers by (host, pid),
-- so a worker with the same pid on another machine keeps its job.
ALTER TABLE jobs ADD COLUMN worker_host TEXT;
