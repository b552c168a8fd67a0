-- linesplat service: the job queue and the persisted job events (SSE replay).
-- Times are milliseconds since the Unix epoch (UTC).

CREATE TABLE jobs (
    id               TEXT PRIMARY KEY NOT NULL,   -- UUIDv7: time-ordered, the list cursor
    status           TEXT NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'canceled')),
    options          TEXT NOT NULL,               -- resolved options, JSON (seed included)
    input_format     TEXT NOT NULL,
    input_bytes      INTEGER NOT NULL,
    width            INTEGER NOT NULL,
    height           INTEGER NOT NULL,
    has_init         INTEGER NOT NULL DEFAULT 0,  -- blob jobs/<id>/init.json holds the start drawing
    attempts         INTEGER NOT NULL DEFAULT 0,  -- claims by a worker so far
    max_attempts     INTEGER NOT NULL,
    lease_token      TEXT,                        -- the claim holding the job while running
    lease_expires_at INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    progress         TEXT,                        -- last progress, JSON
    metrics          TEXT,                        -- report of the finished fit, JSON
    results          TEXT,                        -- stored result formats, JSON array
    error_code       TEXT,
    error_detail     TEXT,
    idempotency_key  TEXT,
    request_hash     TEXT,                        -- SHA-256 of the submitted parts
    created_at       INTEGER NOT NULL,
    started_at       INTEGER,
    finished_at      INTEGER,
    expires_at       INTEGER                      -- the sweeper removes the job after this
);

CREATE INDEX jobs_queue ON jobs (created_at, id) WHERE status = 'queued';
CREATE INDEX jobs_leases ON jobs (lease_expires_at) WHERE status = 'running';
CREATE INDEX jobs_by_status ON jobs (status, id);
CREATE INDEX jobs_expiry ON jobs (expires_at) WHERE expires_at IS NOT NULL;
CREATE UNIQUE INDEX jobs_idempotency ON jobs (idempotency_key) WHERE idempotency_key IS NOT NULL;

CREATE TABLE job_events (
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq        INTEGER NOT NULL,                  -- 1, 2, ... per job: the SSE event id
    kind       TEXT NOT NULL,                     -- status, progress, preview, error, done
    data       TEXT NOT NULL,                     -- JSON
    created_at INTEGER NOT NULL,
    PRIMARY KEY (job_id, seq)
) WITHOUT ROWID;
