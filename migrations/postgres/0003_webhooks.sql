-- Webhooks (src/service/webhooks.rs): the URL a job names and the state of its delivery.
-- PostgreSQL types (BIGINT); the same columns as migrations/sqlite/0003_webhooks.sql.
-- A job with a webhook_url gets webhook_status 'pending' in the same transaction that ends it;
-- any node's delivery loop then claims it (webhook_due_at is both the next try and the lease of
-- a try in flight) until it is 'delivered' or, its attempts used up, 'failed'.

ALTER TABLE jobs ADD COLUMN webhook_url TEXT;
ALTER TABLE jobs ADD COLUMN webhook_status TEXT
    CHECK (webhook_status IN ('pending', 'delivered', 'failed'));
ALTER TABLE jobs ADD COLUMN webhook_attempts BIGINT NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN webhook_due_at BIGINT;           -- ms; the next try (pending)
ALTER TABLE jobs ADD COLUMN webhook_last_error TEXT;
ALTER TABLE jobs ADD COLUMN webhook_delivered_at BIGINT;     -- ms

CREATE INDEX jobs_webhooks_due ON jobs (webhook_due_at) WHERE webhook_status = 'pending';
