//! The persistent job queue and event log in SQLite, through sqlx (migrations under
//! `migrations/sqlite`, embedded in the binary and applied on start).
//!
//! Owns every state change of a job, each in one transaction together with the events it
//! emits, so what a client replays from the event log always matches the job row:
//! queued (accepted: committed before the 202) → running (claimed by a worker with a lease
//! token and an expiry; the attempt counter goes up) → succeeded / failed / canceled. Every
//! write by a worker is fenced by its lease token and `status = 'running'`, so a worker that
//! lost its lease (it stalled, its lease expired and another worker took the job) cannot
//! overwrite the job: each job finishes exactly once. Expired leases are re-queued, or fail
//! once the attempts are used up.
//!
//! SQLite specifics: WAL journal, `synchronous = FULL` (a 202 survives a power cut), foreign
//! keys on (events go with their job), a busy timeout, and writing transactions opened with
//! `BEGIN IMMEDIATE` so two writers never deadlock on a lock upgrade.
//!
//! Limits: SQLite only (one machine; the PostgreSQL backend with `SKIP LOCKED` claims is not
//! implemented, and a `postgres://` URL is refused with a message saying so).

use super::clock::now_ms;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use std::str::FromStr;
use std::time::Duration;

/// Job states.
pub const STATUSES: &[&str] = &["queued", "running", "succeeded", "failed", "canceled"];

/// One row of `jobs`.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct JobRow {
    pub id: String,
    pub status: String,
    pub options: String,
    pub input_format: String,
    pub input_bytes: i64,
    pub width: i64,
    pub height: i64,
    pub has_init: bool,
    pub attempts: i64,
    pub max_attempts: i64,
    pub lease_token: Option<String>,
    pub lease_expires_at: Option<i64>,
    pub cancel_requested: bool,
    pub progress: Option<String>,
    pub metrics: Option<String>,
    pub results: Option<String>,
    pub error_code: Option<String>,
    pub error_detail: Option<String>,
    pub idempotency_key: Option<String>,
    pub request_hash: Option<String>,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub expires_at: Option<i64>,
}

impl JobRow {
    pub fn is_terminal(&self) -> bool {
        matches!(self.status.as_str(), "succeeded" | "failed" | "canceled")
    }
}

/// One persisted event.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct StoredEvent {
    pub job_id: String,
    pub seq: i64,
    pub kind: String,
    pub data: String,
}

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
}

/// What an insert did.
#[derive(Debug)]
pub enum Inserted {
    New(Vec<StoredEvent>),
    /// A job with the same idempotency key exists already.
    KeyTaken(Box<JobRow>),
}

/// What a heartbeat found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heartbeat {
    /// The lease was renewed; whether a cancel was asked for.
    Renewed { cancel_requested: bool },
    /// The job is no longer ours (lease expired and re-claimed, job deleted or finished).
    Lost,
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

/// How a running job ends.
#[derive(Clone, Debug)]
pub enum Finish {
    Succeeded {
        metrics: String,
        results: String,
    },
    Failed {
        code: String,
        detail: String,
        metrics: Option<String>,
    },
    Canceled {
        metrics: Option<String>,
    },
}

/// The SQLite store.
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
    retention_ms: i64,
}

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");

const JOB_COLUMNS: &str = "id, status, options, input_format, input_bytes, width, height, \
    has_init, attempts, max_attempts, lease_token, lease_expires_at, cancel_requested, progress, \
    metrics, results, error_code, error_detail, idempotency_key, request_hash, created_at, \
    started_at, finished_at, expires_at";

fn done_data(id: &str, status: &str, results: Option<&str>) -> String {
    let formats: Vec<String> = results
        .and_then(|r| serde_json::from_str(r).ok())
        .unwrap_or_default();
    let links: serde_json::Map<String, serde_json::Value> = formats
        .iter()
        .map(|f| {
            (
                f.clone(),
                serde_json::Value::String(format!("/v1/jobs/{id}/result?format={f}")),
            )
        })
        .collect();
    serde_json::json!({ "status": status, "results": links }).to_string()
}

impl Store {
    /// Opens (creating if missing) the database at `url` and applies the migrations.
    pub async fn open(url: &str, retention: Duration) -> Result<Store, String> {
        if url.starts_with("postgres:") || url.starts_with("postgresql:") {
            return Err(format!(
                "database URL {url:?}: the PostgreSQL backend is not implemented yet; \
                 use a sqlite:// URL (the default)"
            ));
        }
        if !url.starts_with("sqlite:") {
            return Err(format!(
                "database URL {url:?}: expected sqlite://PATH (only SQLite is implemented)"
            ));
        }
        let opts = SqliteConnectOptions::from_str(url)
            .map_err(|e| format!("database URL {url:?}: {e}"))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .acquire_timeout(Duration::from_secs(15))
            .connect_with(opts)
            .await
            .map_err(|e| format!("opening database {url:?}: {e}"))?;
        MIGRATOR
            .run(&pool)
            .await
            .map_err(|e| format!("migrating database {url:?}: {e}"))?;
        Ok(Store {
            pool,
            retention_ms: i64::try_from(retention.as_millis()).unwrap_or(i64::MAX),
        })
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    async fn write_tx(&self) -> Result<Transaction<'static, Sqlite>, sqlx::Error> {
        self.pool.begin_with("BEGIN IMMEDIATE").await
    }

    /// Appends an event inside a transaction and returns it.
    async fn push_event(
        tx: &mut Transaction<'static, Sqlite>,
        job_id: &str,
        kind: &str,
        data: &str,
    ) -> Result<StoredEvent, sqlx::Error> {
        let seq: i64 = sqlx::query_scalar(
            "INSERT INTO job_events (job_id, seq, kind, data, created_at) \
             SELECT ?1, COALESCE(MAX(seq), 0) + 1, ?2, ?3, ?4 FROM job_events WHERE job_id = ?1 \
             RETURNING seq",
        )
        .bind(job_id)
        .bind(kind)
        .bind(data)
        .bind(now_ms())
        .fetch_one(&mut **tx)
        .await?;
        Ok(StoredEvent {
            job_id: job_id.to_string(),
            seq,
            kind: kind.to_string(),
            data: data.to_string(),
        })
    }

    /// Checks the database answers (readiness).
    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        sqlx::query("SELECT 1")
            .execute(&self.pool)
            .await
            .map(|_| ())
    }

    /// Inserts a queued job and its first event, in one transaction.
    pub async fn insert(&self, j: &NewJob) -> Result<Inserted, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        if let Some(key) = &j.idempotency_key {
            let existing = sqlx::query_as::<_, JobRow>(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = ?"
            ))
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = existing {
                return Ok(Inserted::KeyTaken(Box::new(row)));
            }
        }
        sqlx::query(
            "INSERT INTO jobs (id, status, options, input_format, input_bytes, width, height, \
             has_init, max_attempts, idempotency_key, request_hash, created_at) \
             VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
        .execute(&mut *tx)
        .await?;
        let ev = Self::push_event(
            &mut tx,
            &j.id,
            "status",
            &serde_json::json!({"status": "queued", "attempt": 0}).to_string(),
        )
        .await?;
        tx.commit().await?;
        Ok(Inserted::New(vec![ev]))
    }

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query_as::<_, JobRow>(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn job_by_key(&self, key: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query_as::<_, JobRow>(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = ?"
        ))
        .bind(key)
        .fetch_optional(&self.pool)
        .await
    }

    /// Jobs newest first, after the `cursor` id, optionally of one status; at most `limit`.
    pub async fn list(
        &self,
        status: Option<&str>,
        cursor: Option<&str>,
        limit: i64,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        sqlx::query_as::<_, JobRow>(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR status = ?1) \
             AND (?2 IS NULL OR id < ?2) ORDER BY id DESC LIMIT ?3"
        ))
        .bind(status)
        .bind(cursor)
        .bind(limit)
        .fetch_all(&self.pool)
        .await
    }

    /// Number of jobs in each state (every state listed, zeros included).
    pub async fn counts(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&self.pool)
            .await?;
        let mut out: Vec<(String, i64)> = STATUSES.iter().map(|s| (s.to_string(), 0)).collect();
        for r in rows {
            let s: String = r.try_get("status")?;
            let n: i64 = r.try_get("n")?;
            if let Some(e) = out.iter_mut().find(|e| e.0 == s) {
                e.1 = n;
            }
        }
        Ok(out)
    }

    pub async fn queued(&self) -> Result<i64, sqlx::Error> {
        sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
            .fetch_one(&self.pool)
            .await
    }

    /// Claims the oldest queued job for `token` until `lease_until`.
    pub async fn claim(
        &self,
        token: &str,
        lease: Duration,
    ) -> Result<Option<(JobRow, Vec<StoredEvent>)>, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let now = now_ms();
        let row = sqlx::query_as::<_, JobRow>(&format!(
            "UPDATE jobs SET status = 'running', lease_token = ?1, lease_expires_at = ?2, \
             attempts = attempts + 1, started_at = COALESCE(started_at, ?3) \
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' \
                         ORDER BY created_at, id LIMIT 1) \
             RETURNING {JOB_COLUMNS}"
        ))
        .bind(token)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            tx.rollback().await?;
            return Ok(None);
        };
        let ev = Self::push_event(
            &mut tx,
            &row.id,
            "status",
            &serde_json::json!({"status": "running", "attempt": row.attempts}).to_string(),
        )
        .await?;
        tx.commit().await?;
        Ok(Some((row, vec![ev])))
    }

    /// Renews the lease of a running job held by `token`.
    pub async fn heartbeat(
        &self,
        id: &str,
        token: &str,
        lease: Duration,
    ) -> Result<Heartbeat, sqlx::Error> {
        let r: Option<bool> = sqlx::query_scalar(
            "UPDATE jobs SET lease_expires_at = ? WHERE id = ? AND lease_token = ? \
             AND status = 'running' RETURNING cancel_requested",
        )
        .bind(now_ms() + lease.as_millis() as i64)
        .bind(id)
        .bind(token)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match r {
            Some(c) => Heartbeat::Renewed {
                cancel_requested: c,
            },
            None => Heartbeat::Lost,
        })
    }

    /// Records progress (the row's `progress` and a `kind` event) while `token` holds the job.
    pub async fn record(
        &self,
        id: &str,
        token: &str,
        kind: &str,
        data: &str,
    ) -> Result<Option<StoredEvent>, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let held = if kind == "progress" {
            sqlx::query(
                "UPDATE jobs SET progress = ? WHERE id = ? AND lease_token = ? \
                 AND status = 'running'",
            )
            .bind(data)
            .bind(id)
            .bind(token)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                == 1
        } else {
            sqlx::query_scalar::<_, i64>(
                "SELECT 1 FROM jobs WHERE id = ? AND lease_token = ? AND status = 'running'",
            )
            .bind(id)
            .bind(token)
            .fetch_optional(&mut *tx)
            .await?
            .is_some()
        };
        if !held {
            tx.rollback().await?;
            return Ok(None);
        }
        let ev = Self::push_event(&mut tx, id, kind, data).await?;
        tx.commit().await?;
        Ok(Some(ev))
    }

    /// Ends a running job held by `token`: the state, its data and the closing events in one
    /// transaction. `None` when the job is no longer ours (nothing is written). A success
    /// asked to be canceled meanwhile ends canceled.
    pub async fn finish(
        &self,
        id: &str,
        token: &str,
        finish: &Finish,
    ) -> Result<Option<(String, Vec<StoredEvent>)>, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let now = now_ms();
        let cancel: Option<bool> = sqlx::query_scalar(
            "SELECT cancel_requested FROM jobs WHERE id = ? AND lease_token = ? \
             AND status = 'running'",
        )
        .bind(id)
        .bind(token)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(cancel) = cancel else {
            tx.rollback().await?;
            return Ok(None);
        };
        let canceled = Finish::Canceled { metrics: None };
        let f = match finish {
            Finish::Succeeded { .. } if cancel => &canceled,
            f => f,
        };
        let (status, metrics, results, code, detail) = match f {
            Finish::Succeeded { metrics, results } => (
                "succeeded",
                Some(metrics.clone()),
                Some(results.clone()),
                None,
                None,
            ),
            Finish::Failed {
                code,
                detail,
                metrics,
            } => (
                "failed",
                metrics.clone(),
                None,
                Some(code.clone()),
                Some(detail.clone()),
            ),
            Finish::Canceled { metrics } => ("canceled", metrics.clone(), None, None, None),
        };
        sqlx::query(
            "UPDATE jobs SET status = ?, metrics = COALESCE(?, metrics), results = ?, \
             error_code = ?, error_detail = ?, finished_at = ?, expires_at = ?, \
             lease_token = NULL, lease_expires_at = NULL WHERE id = ?",
        )
        .bind(status)
        .bind(metrics)
        .bind(&results)
        .bind(&code)
        .bind(&detail)
        .bind(now)
        .bind(now.saturating_add(self.retention_ms))
        .bind(id)
        .execute(&mut *tx)
        .await?;
        let mut evs = Vec::new();
        if let (Some(code), Some(detail)) = (&code, &detail) {
            evs.push(
                Self::push_event(
                    &mut tx,
                    id,
                    "error",
                    &serde_json::json!({"code": code, "detail": detail}).to_string(),
                )
                .await?,
            );
        }
        evs.push(
            Self::push_event(
                &mut tx,
                id,
                "status",
                &serde_json::json!({"status": status}).to_string(),
            )
            .await?,
        );
        evs.push(
            Self::push_event(
                &mut tx,
                id,
                "done",
                &done_data(id, status, results.as_deref()),
            )
            .await?,
        );
        tx.commit().await?;
        Ok(Some((status.to_string(), evs)))
    }

    /// Hands a running job back to the queue (graceful shutdown): the attempt is not counted.
    pub async fn release(
        &self,
        id: &str,
        token: &str,
    ) -> Result<Option<Vec<StoredEvent>>, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let n = sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_token = NULL, lease_expires_at = NULL, \
             attempts = MAX(attempts - 1, 0) WHERE id = ? AND lease_token = ? \
             AND status = 'running' AND cancel_requested = 0",
        )
        .bind(id)
        .bind(token)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 0 {
            tx.rollback().await?;
            return Ok(None);
        }
        let ev = Self::push_event(
            &mut tx,
            id,
            "status",
            &serde_json::json!({"status": "queued", "reason": "released at shutdown"}).to_string(),
        )
        .await?;
        tx.commit().await?;
        Ok(Some(vec![ev]))
    }

    /// Cancels a queued job now, or asks the worker of a running one to stop.
    pub async fn cancel(&self, id: &str) -> Result<CancelOutcome, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let status: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        let out = match status.as_deref() {
            None => CancelOutcome::NotFound,
            Some("queued") => {
                let now = now_ms();
                sqlx::query(
                    "UPDATE jobs SET status = 'canceled', cancel_requested = 1, finished_at = ?, \
                     expires_at = ? WHERE id = ?",
                )
                .bind(now)
                .bind(now.saturating_add(self.retention_ms))
                .bind(id)
                .execute(&mut *tx)
                .await?;
                let a = Self::push_event(
                    &mut tx,
                    id,
                    "status",
                    &serde_json::json!({"status": "canceled"}).to_string(),
                )
                .await?;
                let b =
                    Self::push_event(&mut tx, id, "done", &done_data(id, "canceled", None)).await?;
                CancelOutcome::Canceled(vec![a, b])
            }
            Some("running") => {
                sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ?")
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                CancelOutcome::Requested
            }
            Some(s) => CancelOutcome::AlreadyEnded(s.to_string()),
        };
        tx.commit().await?;
        Ok(out)
    }

    /// Deletes a job and its events; whether it existed.
    pub async fn delete(&self, id: &str) -> Result<bool, sqlx::Error> {
        let n = sqlx::query("DELETE FROM jobs WHERE id = ?")
            .bind(id)
            .execute(&self.pool)
            .await?
            .rows_affected();
        Ok(n == 1)
    }

    /// Running jobs whose lease ran out: re-queued while attempts remain, else failed; those
    /// asked to cancel end canceled. Returns the events written.
    pub async fn expire_leases(&self) -> Result<Vec<StoredEvent>, sqlx::Error> {
        let mut tx = self.write_tx().await?;
        let now = now_ms();
        let rows = sqlx::query(
            "SELECT id, attempts, max_attempts, cancel_requested FROM jobs \
             WHERE status = 'running' AND lease_expires_at < ?",
        )
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let mut evs = Vec::new();
        for r in rows {
            let id: String = r.try_get("id")?;
            let attempts: i64 = r.try_get("attempts")?;
            let max: i64 = r.try_get("max_attempts")?;
            let cancel: bool = r.try_get("cancel_requested")?;
            if cancel || attempts >= max {
                let (status, code, detail) = if cancel {
                    ("canceled", None, None)
                } else {
                    (
                        "failed",
                        Some("attempts_exhausted"),
                        Some(format!(
                            "the worker running attempt {attempts} of {max} stopped \
                             renewing its lease (it crashed or stalled)"
                        )),
                    )
                };
                sqlx::query(
                    "UPDATE jobs SET status = ?, error_code = ?, error_detail = ?, \
                     finished_at = ?, expires_at = ?, lease_token = NULL, \
                     lease_expires_at = NULL WHERE id = ?",
                )
                .bind(status)
                .bind(code)
                .bind(&detail)
                .bind(now)
                .bind(now.saturating_add(self.retention_ms))
                .bind(&id)
                .execute(&mut *tx)
                .await?;
                if let (Some(code), Some(detail)) = (code, &detail) {
                    evs.push(
                        Self::push_event(
                            &mut tx,
                            &id,
                            "error",
                            &serde_json::json!({"code": code, "detail": detail}).to_string(),
                        )
                        .await?,
                    );
                }
                evs.push(
                    Self::push_event(
                        &mut tx,
                        &id,
                        "status",
                        &serde_json::json!({"status": status}).to_string(),
                    )
                    .await?,
                );
                evs.push(
                    Self::push_event(&mut tx, &id, "done", &done_data(&id, status, None)).await?,
                );
            } else {
                sqlx::query(
                    "UPDATE jobs SET status = 'queued', lease_token = NULL, \
                     lease_expires_at = NULL WHERE id = ?",
                )
                .bind(&id)
                .execute(&mut *tx)
                .await?;
                evs.push(
                    Self::push_event(
                        &mut tx,
                        &id,
                        "status",
                        &serde_json::json!({
                            "status": "queued",
                            "attempt": attempts,
                            "reason": "lease expired"
                        })
                        .to_string(),
                    )
                    .await?,
                );
            }
        }
        tx.commit().await?;
        Ok(evs)
    }

    /// Events of a job after `seq`, in order.
    pub async fn events_after(&self, id: &str, seq: i64) -> Result<Vec<StoredEvent>, sqlx::Error> {
        sqlx::query_as::<_, StoredEvent>(
            "SELECT job_id, seq, kind, data FROM job_events WHERE job_id = ? AND seq > ? \
             ORDER BY seq",
        )
        .bind(id)
        .bind(seq)
        .fetch_all(&self.pool)
        .await
    }

    /// Ids of finished jobs past their expiry.
    pub async fn expired(&self, limit: i64) -> Result<Vec<String>, sqlx::Error> {
        sqlx::query_scalar("SELECT id FROM jobs WHERE expires_at < ? ORDER BY expires_at LIMIT ?")
            .bind(now_ms())
            .bind(limit)
            .fetch_all(&self.pool)
            .await
    }

    /// Which of `ids` are jobs.
    pub async fn exists(&self, id: &str) -> Result<bool, sqlx::Error> {
        Ok(
            sqlx::query_scalar::<_, i64>("SELECT 1 FROM jobs WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
                .is_some(),
        )
    }
}
