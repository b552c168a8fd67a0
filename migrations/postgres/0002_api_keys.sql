-- API keys (`linesplat keys add|list|revoke`) and the owner of each job.
-- Only the SHA-256 of a key's secret is stored; the secret is shown once, when it is made.

CREATE TABLE api_keys (
    id             TEXT PRIMARY KEY NOT NULL,  -- public id, the token's prefix (ls_ID_SECRET)
    name           TEXT NOT NULL,
    secret_sha256  TEXT NOT NULL,              -- hex SHA-256 of the whole token
    rate_limit     BIGINT,                     -- submissions a minute; NULL: the server's default
    max_active     BIGINT,                     -- queued + running jobs at once; NULL: no quota
    created_at     BIGINT NOT NULL,
    revoked_at     BIGINT
);
CREATE UNIQUE INDEX api_keys_secret ON api_keys (secret_sha256);

-- The key that submitted the job (NULL: submitted while authentication was off).
ALTER TABLE jobs ADD COLUMN owner TEXT;
CREATE INDEX jobs_owner ON jobs (owner, id);
CREATE INDEX jobs_owner_active ON jobs (owner) WHERE status IN ('queued', 'running');

-- Idempotency keys are per owner: two keys may use the same Idempotency-Key independently.
DROP INDEX jobs_idempotency;
CREATE UNIQUE INDEX jobs_idempotency ON jobs (COALESCE(owner, ''), idempotency_key)
    WHERE idempotency_key IS NOT NULL;
