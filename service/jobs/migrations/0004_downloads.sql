-- Reads that take only what they need (service.jobs.store, service.routes.jobs). result_motions: how many
-- motion documents a job's result holds (1 for {"motion": ...}, the list's length for {"motions": [...]}),
-- written with the result, so that a download's index is checked without the result; NULL for results
-- stored before this migration (a download then reads the result to count them).
ALTER TABLE jobs ADD COLUMN result_motions INTEGER;
-- Downloads built from a job's result (service.jobs.exports: binary glTF, BVH), each built once, by name
-- ("glb/0", "bvh/1": the format and the motion's index), deleted with their job.
CREATE TABLE job_exports (
    job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    data BYTEA NOT NULL,
    created_at DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (job_id, name)
);
