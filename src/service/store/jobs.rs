//! Jobs as a client sees them: insert (with the Idempotency-Key check), read, list, count,
//! cancel and delete, and the retention sweeper's query of expired jobs.
//!
//! Behaviour: an insert and its first event are one transaction; an Idempotency-Key is unique
//! per owner, and two nodes inserting the same key at once end with one job (the loser gets
//! the winner's row). Cancelling a queued job ends it at once (with its webhook queued);
//! cancelling a running one only sets `cancel_requested`, which its worker's next heartbeat
//! reads.
//!
//! Limits: listing pages by id (UUIDv7, so newest first is id order).

use super::events::{done_data, StoredEvent};
use super::webhooks::webhook_due;
use super::{JobRow, Store, JOB_COLUMNS, STATUSES};
use crate::service::clock::now_ms;
use sqlx::Row;

/// A job to insert.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub id: String,
    pub options: String,
    pub input_format: String,
    pub input_bytes: i64,
    pub width: i64,
    pub height: i64,
    pub has_init: bool,
    pub max_attempts: i64,
    pub idempotency_key: Option<String>,
    pub request_hash: String,
    /// The submitting API key's id (`None` with authentication off).
    pub owner: Option<String>,
    /// The checked webhook URL, if the job names one.
    pub webhook_url: Option<String>,
    /// A clip job's frames (see [`super::JobRow::clip`]); `None` for one image.
    pub clip: Option<String>,
}

/// What an insert did.
#[derive(Debug)]
pub enum Inserted {
    New(Vec<StoredEvent>),
    /// A job with the same idempotency key exists already.
    KeyTaken(Box<JobRow>),
}

/// What a cancel request did.
#[derive(Debug)]
pub enum CancelOutcome {
    NotFound,
    /// A queued job was canceled at once.
    Canceled(Vec<StoredEvent>),
    /// A running job was asked to stop; its worker ends it.
    Requested,
    /// The job had already ended in this state.
    AlreadyEnded(String),
}

impl Store {
    /// Inserts a queued job and its first event, in one transaction.
    pub async fn insert(&self, j: &NewJob) -> Result<Inserted, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            if let Some(key) = &j.idempotency_key {
                let existing = sqlx::query_as::<_, JobRow>(&format!(
                    "SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = $1 \
                     AND COALESCE(owner, '') = $2"
                ))
                .bind(key)
                .bind(j.owner.as_deref().unwrap_or(""))
                .fetch_optional(&mut *tx)
                .await?;
                if let Some(row) = existing {
                    return Ok(Inserted::KeyTaken(Box::new(row)));
                }
            }
            let inserted = sqlx::query(
                "INSERT INTO jobs (id, status, options, input_format, input_bytes, width, height, \
                 has_init, max_attempts, idempotency_key, request_hash, created_at, owner, \
                 webhook_url, clip) \
                 VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
            )
            .bind(&j.id)
            .bind(&j.options)
            .bind(&j.input_format)
            .bind(j.input_bytes)
            .bind(j.width)
            .bind(j.height)
            .bind(j.has_init)
            .bind(j.max_attempts)
            .bind(&j.idempotency_key)
            .bind(&j.request_hash)
            .bind(now_ms())
            .bind(&j.owner)
            .bind(&j.webhook_url)
            .bind(&j.clip)
            .execute(&mut *tx)
            .await;
            // Two nodes inserting the same owner's Idempotency-Key at once (PostgreSQL; SQLite
            // serializes writers): the loser answers with the winner's job.
            let violation = matches!(
                &inserted,
                Err(sqlx::Error::Database(e)) if e.is_unique_violation()
            );
            if let (true, Some(key)) = (violation, &j.idempotency_key) {
                tx.rollback().await?;
                if let Some(row) = self.job_by_key(key, j.owner.as_deref()).await? {
                    return Ok(Inserted::KeyTaken(Box::new(row)));
                }
                // Not the key after all: the original error (the fallback never happens).
                return Err(inserted.err().unwrap_or(sqlx::Error::RowNotFound));
            }
            inserted?;
            let data = serde_json::json!({"status": "queued", "attempt": 0}).to_string();
            let ev = push_event!(tx, d, &j.id, "status", &data);
            tx.commit().await?;
            Ok(Inserted::New(vec![ev]))
        })
    }

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, JobRow>(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// The job of `owner` (`None`: no owner) submitted with this Idempotency-Key.
    pub async fn job_by_key(
        &self,
        key: &str,
        owner: Option<&str>,
    ) -> Result<Option<JobRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, JobRow>(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = $1 \
                 AND COALESCE(owner, '') = $2"
            ))
            .bind(key)
            .bind(owner.unwrap_or(""))
            .fetch_optional(pool)
            .await
        })
    }

    /// Jobs newest first, after the `cursor` id, optionally of one status and one owner; at
    /// most `limit`.
    pub async fn list(
        &self,
        status: Option<&str>,
        cursor: Option<&str>,
        owner: Option<&str>,
        limit: i64,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, JobRow>(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs \
                 WHERE (CAST($1 AS TEXT) IS NULL OR status = CAST($1 AS TEXT)) \
                 AND (CAST($2 AS TEXT) IS NULL OR id < CAST($2 AS TEXT)) \
                 AND (CAST($4 AS TEXT) IS NULL OR owner = CAST($4 AS TEXT)) \
                 ORDER BY id DESC LIMIT $3"
            ))
            .bind(status)
            .bind(cursor)
            .bind(limit)
            .bind(owner)
            .fetch_all(pool)
            .await
        })
    }

    /// Number of jobs in each state (every state listed, zeros included).
    pub async fn counts(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        let rows: Vec<(String, i64)> = on_db!(self, pool, d => {
            let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
                .fetch_all(pool)
                .await?;
            let mut v = Vec::new();
            for r in rows {
                v.push((r.try_get::<String, _>("status")?, r.try_get::<i64, _>("n")?));
            }
            v
        });
        let mut out: Vec<(String, i64)> = STATUSES.iter().map(|s| (s.to_string(), 0)).collect();
        for (s, n) in rows {
            if let Some(e) = out.iter_mut().find(|e| e.0 == s) {
                e.1 = n;
            }
        }
        Ok(out)
    }

    pub async fn queued(&self) -> Result<i64, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
                .fetch_one(pool)
                .await
        })
    }

    /// Queued and running jobs of `owner` (its quota).
    pub async fn active_of(&self, owner: &str) -> Result<i64, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_scalar(
                "SELECT COUNT(*) FROM jobs WHERE owner = $1 AND status IN ('queued', 'running')",
            )
            .bind(owner)
            .fetch_one(pool)
            .await
        })
    }

    /// Cancels a queued job now, or asks the worker of a running one to stop.
    pub async fn cancel(&self, id: &str) -> Result<CancelOutcome, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let status: Option<String> =
                sqlx::query_scalar(&format!("SELECT status FROM jobs WHERE id = $1{}", d.lock))
                    .bind(id)
                    .fetch_optional(&mut *tx)
                    .await?;
            let out = match status.as_deref() {
                None => CancelOutcome::NotFound,
                Some("queued") => {
                    let now = now_ms();
                    sqlx::query(&format!(
                        "UPDATE jobs SET status = 'canceled', cancel_requested = TRUE, \
                         finished_at = $1, expires_at = $2, {} WHERE id = $3",
                        webhook_due(1)
                    ))
                    .bind(now)
                    .bind(now.saturating_add(self.retention_ms))
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                    let data = serde_json::json!({"status": "canceled"}).to_string();
                    let a = push_event!(tx, d, id, "status", &data);
                    let data = done_data(id, "canceled", None);
                    let b = push_event!(tx, d, id, "done", &data);
                    CancelOutcome::Canceled(vec![a, b])
                }
                Some("running") => {
                    sqlx::query("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1")
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    CancelOutcome::Requested
                }
                Some(s) => CancelOutcome::AlreadyEnded(s.to_string()),
            };
            tx.commit().await?;
            Ok(out)
        })
    }

    /// Deletes a job and its events; whether it existed.
    pub async fn delete(&self, id: &str) -> Result<bool, sqlx::Error> {
        let n = on_db!(self, pool, d => {
            sqlx::query("DELETE FROM jobs WHERE id = $1")
                .bind(id)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(n == 1)
    }

    /// Ids of finished jobs past their expiry.
    pub async fn expired(&self, limit: i64) -> Result<Vec<String>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_scalar(
                "SELECT id FROM jobs WHERE expires_at < $1 ORDER BY expires_at LIMIT $2",
            )
            .bind(now_ms())
            .bind(limit)
            .fetch_all(pool)
            .await
        })
    }

    /// Whether `id` is a job.
    pub async fn exists(&self, id: &str) -> Result<bool, sqlx::Error> {
        let r: Option<i64> = on_db!(self, pool, d => {
            sqlx::query_scalar("SELECT CAST(1 AS BIGINT) FROM jobs WHERE id = $1")
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        Ok(r.is_some())
    }
}
