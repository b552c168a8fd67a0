//! The persistent job queue and event log, through sqlx, on SQLite (one machine, the
//! default) or PostgreSQL (many nodes on one database). Migrations live under
//! `migrations/sqlite` and `migrations/postgres`, are embedded in the binary and are applied on
//! start (on PostgreSQL under sqlx's advisory lock, so nodes starting together are safe).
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
//! One code path: every query is the same text on both databases; what differs (how a write
//! transaction begins, row locks, `SKIP LOCKED` claims, `NOTIFY` of new events) is in
//! [`dialect`]. Each method body is compiled once per database by the `on_db!` macro.
//!
//! SQLite specifics: WAL journal, `synchronous = FULL` (a 202 survives a power cut), foreign
//! keys on (events go with their job), a busy timeout, and writing transactions opened with
//! `BEGIN IMMEDIATE`. PostgreSQL specifics: read-committed transactions that lock the job row
//! they change (so per-job event numbers never collide), claims and the lease reaper with
//! `FOR UPDATE SKIP LOCKED` (nodes never wait on or double-take each other's jobs), and a
//! `NOTIFY` per event (see [`Store::event_listener`]).
//!
//! Limits: the database must be reachable when the service starts; a PostgreSQL database must
//! exist (it is not created).

pub mod dialect;

use super::clock::now_ms;
use dialect::{Dialect, POSTGRES, SQLITE};
use sqlx::postgres::{PgListener, PgPool, PgPoolOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::Row;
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
    /// The API key that submitted the job (`None`: submitted while authentication was off).
    pub owner: Option<String>,
    /// Where the job resource is POSTed when the job ends (`None`: no webhook).
    pub webhook_url: Option<String>,
    /// `pending` (from the end of the job until delivered or failed), `delivered` or
    /// `failed`; `None` while the job runs or without a webhook.
    pub webhook_status: Option<String>,
    /// Delivery tries so far (one is counted when a delivery loop claims the try).
    pub webhook_attempts: i64,
    /// When the next try is due (pending); while a try is in flight, when its claim lapses.
    pub webhook_due_at: Option<i64>,
    pub webhook_last_error: Option<String>,
    pub webhook_delivered_at: Option<i64>,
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
    /// The submitting API key's id (`None` with authentication off).
    pub owner: Option<String>,
    /// The checked webhook URL, if the job names one.
    pub webhook_url: Option<String>,
}

/// One API key (the secret itself is never stored, only its SHA-256).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct KeyRow {
    pub id: String,
    pub name: String,
    pub secret_sha256: String,
    /// Submissions a minute (`None`: the server's `--rate-limit`).
    pub rate_limit: Option<i64>,
    /// Queued + running jobs at once (`None`: no quota).
    pub max_active: Option<i64>,
    pub created_at: i64,
    pub revoked_at: Option<i64>,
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

/// How one webhook try ended.
#[derive(Clone, Debug, PartialEq)]
pub enum WebhookOutcome {
    /// The receiver answered 2xx.
    Delivered,
    /// It failed; try again after `after`.
    Retry { after: Duration, error: String },
    /// It failed and no try is left (or the URL is no longer allowed).
    Failed { error: String },
}

/// The connection pool of one of the two databases.
#[derive(Clone, Debug)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// The job store (SQLite or PostgreSQL).
#[derive(Clone, Debug)]
pub struct Store {
    pool: Pool,
    retention_ms: i64,
}

static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");
static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

const JOB_COLUMNS: &str = "id, status, options, input_format, input_bytes, width, height, \
    has_init, attempts, max_attempts, lease_token, lease_expires_at, cancel_requested, progress, \
    metrics, results, error_code, error_detail, idempotency_key, request_hash, created_at, \
    started_at, finished_at, expires_at, owner, webhook_url, webhook_status, webhook_attempts, \
    webhook_due_at, webhook_last_error, webhook_delivered_at";

/// `SET` clauses of every transition to a terminal state: a job with a webhook gets its
/// delivery queued (due at once) in the same transaction, so it cannot be lost. `$N` is the
/// parameter that holds the current time.
fn webhook_due(now_param: usize) -> String {
    format!(
        "webhook_status = CASE WHEN webhook_url IS NULL THEN NULL ELSE 'pending' END, \
         webhook_due_at = CASE WHEN webhook_url IS NULL THEN NULL ELSE CAST(${now_param} AS BIGINT) END"
    )
}

const KEY_COLUMNS: &str = "id, name, secret_sha256, rate_limit, max_active, created_at, revoked_at";

const INSERT_EVENT: &str = "INSERT INTO job_events (job_id, seq, kind, data, created_at) \
    SELECT $1, COALESCE(MAX(seq), 0) + 1, $2, $3, $4 FROM job_events WHERE job_id = $1 \
    RETURNING seq";

/// Runs `$body` with `$pool` bound to the concrete pool and `$d` to its [`Dialect`]: the
/// body is the same text for both databases and is type-checked once for each.
macro_rules! on_db {
    ($self:expr, $pool:ident, $d:ident => $body:expr) => {
        match &$self.pool {
            Pool::Sqlite($pool) => {
                let $d: &Dialect = &SQLITE;
                let _ = $d;
                $body
            }
            Pool::Postgres($pool) => {
                let $d: &Dialect = &POSTGRES;
                let _ = $d;
                $body
            }
        }
    };
}

/// Appends an event inside the transaction `$tx` (whose job row is locked or written
/// already) and evaluates to it; on PostgreSQL also `NOTIFY`s it.
macro_rules! push_event {
    ($tx:ident, $d:ident, $job:expr, $kind:expr, $data:expr) => {{
        let (job, kind, data): (&str, &str, &str) = ($job, $kind, $data);
        let seq: i64 = sqlx::query_scalar(INSERT_EVENT)
            .bind(job)
            .bind(kind)
            .bind(data)
            .bind(now_ms())
            .fetch_one(&mut *$tx)
            .await?;
        if let Some(n) = $d.notify {
            sqlx::query(n)
                .bind(format!("{job} {seq}"))
                .execute(&mut *$tx)
                .await?;
        }
        StoredEvent {
            job_id: job.to_string(),
            seq,
            kind: kind.to_string(),
            data: data.to_string(),
        }
    }};
}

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

fn ms(d: Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

/// The columns of a finished job: (status, metrics, results, error code, error detail).
type Ending = (
    &'static str,
    Option<String>,
    Option<String>,
    Option<String>,
    Option<String>,
);

fn ending(f: &Finish) -> Ending {
    match f {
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
    }
}

/// Whether `url` names a PostgreSQL database.
pub fn is_postgres_url(url: &str) -> bool {
    url.starts_with("postgres:") || url.starts_with("postgresql:")
}

impl Store {
    /// Opens the database at `url` (`sqlite://PATH`, created if missing, or
    /// `postgres://USER:PASSWORD@HOST/DB`, which must exist) and applies the migrations.
    pub async fn open(url: &str, retention: Duration) -> Result<Store, String> {
        // The URL may hold a password: errors name the database without it.
        let shown = redact(url);
        let pool = if is_postgres_url(url) {
            let pool = PgPoolOptions::new()
                .max_connections(16)
                .acquire_timeout(Duration::from_secs(15))
                .connect(url)
                .await
                .map_err(|e| format!("opening database {shown:?}: {e}"))?;
            POSTGRES_MIGRATOR
                .run(&pool)
                .await
                .map_err(|e| format!("migrating database {shown:?}: {e}"))?;
            Pool::Postgres(pool)
        } else if url.starts_with("sqlite:") {
            let opts = SqliteConnectOptions::from_str(url)
                .map_err(|e| format!("database URL {shown:?}: {e}"))?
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
                .map_err(|e| format!("opening database {shown:?}: {e}"))?;
            SQLITE_MIGRATOR
                .run(&pool)
                .await
                .map_err(|e| format!("migrating database {shown:?}: {e}"))?;
            Pool::Sqlite(pool)
        } else {
            return Err(format!(
                "database URL {shown:?}: expected sqlite://PATH or postgres://USER:PASSWORD@HOST/DB"
            ));
        };
        Ok(Store {
            pool,
            retention_ms: ms(retention),
        })
    }

    /// Which database this is ("SQLite" or "PostgreSQL").
    pub fn backend(&self) -> &'static str {
        on_db!(self, _p, d => d.name)
    }

    pub async fn close(&self) {
        on_db!(self, pool, d => pool.close().await)
    }

    /// A listener of the events every node commits (PostgreSQL `LISTEN`): each notification's
    /// payload is `"JOB SEQ"`. `None` on SQLite, where all writers share this process's hub.
    pub async fn event_listener(&self) -> Result<Option<PgListener>, sqlx::Error> {
        match &self.pool {
            Pool::Sqlite(_) => Ok(None),
            Pool::Postgres(pool) => {
                let mut l = PgListener::connect_with(pool).await?;
                l.listen(dialect::EVENTS_CHANNEL).await?;
                Ok(Some(l))
            }
        }
    }

    /// Checks the database answers (readiness).
    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        on_db!(self, pool, d => sqlx::query("SELECT 1").execute(pool).await.map(|_| ()))
    }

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
                 webhook_url) \
                 VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13)",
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

    /// Adds an API key.
    pub async fn add_key(&self, k: &KeyRow) -> Result<(), sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query(
                "INSERT INTO api_keys (id, name, secret_sha256, rate_limit, max_active, \
                 created_at, revoked_at) VALUES ($1, $2, $3, $4, $5, $6, $7)",
            )
            .bind(&k.id)
            .bind(&k.name)
            .bind(&k.secret_sha256)
            .bind(k.rate_limit)
            .bind(k.max_active)
            .bind(k.created_at)
            .bind(k.revoked_at)
            .execute(pool)
            .await
            .map(|_| ())
        })
    }

    /// Every API key, revoked ones included, oldest first.
    pub async fn keys(&self) -> Result<Vec<KeyRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, KeyRow>(&format!(
                "SELECT {KEY_COLUMNS} FROM api_keys ORDER BY created_at, id"
            ))
            .fetch_all(pool)
            .await
        })
    }

    /// Revokes a key now; whether an unrevoked key of that id existed.
    pub async fn revoke_key(&self, id: &str) -> Result<bool, sqlx::Error> {
        let n = on_db!(self, pool, d => {
            sqlx::query("UPDATE api_keys SET revoked_at = $1 WHERE id = $2 AND revoked_at IS NULL")
                .bind(now_ms())
                .bind(id)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(n == 1)
    }

    /// The unrevoked key whose secret has this SHA-256 (hex).
    pub async fn key_by_secret(&self, sha256: &str) -> Result<Option<KeyRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, KeyRow>(&format!(
                "SELECT {KEY_COLUMNS} FROM api_keys WHERE secret_sha256 = $1 \
                 AND revoked_at IS NULL"
            ))
            .bind(sha256)
            .fetch_optional(pool)
            .await
        })
    }

    /// Number of unrevoked keys (authentication is on when there is one).
    pub async fn active_keys(&self) -> Result<i64, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_scalar("SELECT COUNT(*) FROM api_keys WHERE revoked_at IS NULL")
                .fetch_one(pool)
                .await
        })
    }

    /// Claims the oldest queued job for `token` for `lease`.
    pub async fn claim(
        &self,
        token: &str,
        lease: Duration,
    ) -> Result<Option<(JobRow, Vec<StoredEvent>)>, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let now = now_ms();
            let row = sqlx::query_as::<_, JobRow>(&format!(
                "UPDATE jobs SET status = 'running', lease_token = $1, lease_expires_at = $2, \
                 attempts = attempts + 1, started_at = COALESCE(started_at, $3) \
                 WHERE status = 'queued' AND id = (SELECT id FROM jobs WHERE status = 'queued' \
                             ORDER BY created_at, id LIMIT 1{}) \
                 RETURNING {JOB_COLUMNS}",
                d.skip_locked
            ))
            .bind(token)
            .bind(now.saturating_add(ms(lease)))
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row) = row else {
                tx.rollback().await?;
                return Ok(None);
            };
            let data =
                serde_json::json!({"status": "running", "attempt": row.attempts}).to_string();
            let ev = push_event!(tx, d, &row.id, "status", &data);
            tx.commit().await?;
            Ok(Some((row, vec![ev])))
        })
    }

    /// Renews the lease of a running job held by `token`.
    pub async fn heartbeat(
        &self,
        id: &str,
        token: &str,
        lease: Duration,
    ) -> Result<Heartbeat, sqlx::Error> {
        let r: Option<bool> = on_db!(self, pool, d => {
            sqlx::query_scalar(
                "UPDATE jobs SET lease_expires_at = $1 WHERE id = $2 AND lease_token = $3 \
                 AND status = 'running' RETURNING cancel_requested",
            )
            .bind(now_ms().saturating_add(ms(lease)))
            .bind(id)
            .bind(token)
            .fetch_optional(pool)
            .await?
        });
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
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let held = if kind == "progress" {
                sqlx::query(
                    "UPDATE jobs SET progress = $1 WHERE id = $2 AND lease_token = $3 \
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
                sqlx::query_scalar::<_, i64>(&format!(
                    "SELECT CAST(1 AS BIGINT) FROM jobs WHERE id = $1 AND lease_token = $2 \
                     AND status = 'running'{}",
                    d.lock
                ))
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
            let ev = push_event!(tx, d, id, kind, data);
            tx.commit().await?;
            Ok(Some(ev))
        })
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
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let now = now_ms();
            let cancel: Option<bool> = sqlx::query_scalar(&format!(
                "SELECT cancel_requested FROM jobs WHERE id = $1 AND lease_token = $2 \
                 AND status = 'running'{}",
                d.lock
            ))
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
            let (status, metrics, results, code, detail) = ending(f);
            sqlx::query(&format!(
                "UPDATE jobs SET status = $1, metrics = COALESCE($2, metrics), results = $3, \
                 error_code = $4, error_detail = $5, finished_at = $6, expires_at = $7, \
                 lease_token = NULL, lease_expires_at = NULL, {} WHERE id = $8",
                webhook_due(6)
            ))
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
                let data = serde_json::json!({"code": code, "detail": detail}).to_string();
                evs.push(push_event!(tx, d, id, "error", &data));
            }
            let data = serde_json::json!({"status": status}).to_string();
            evs.push(push_event!(tx, d, id, "status", &data));
            let data = done_data(id, status, results.as_deref());
            evs.push(push_event!(tx, d, id, "done", &data));
            tx.commit().await?;
            Ok(Some((status.to_string(), evs)))
        })
    }

    /// Hands a running job back to the queue (graceful shutdown): the attempt is not counted.
    pub async fn release(
        &self,
        id: &str,
        token: &str,
    ) -> Result<Option<Vec<StoredEvent>>, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let n = sqlx::query(
                "UPDATE jobs SET status = 'queued', lease_token = NULL, lease_expires_at = NULL, \
                 attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END \
                 WHERE id = $1 AND lease_token = $2 \
                 AND status = 'running' AND cancel_requested = FALSE",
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
            let data = serde_json::json!({"status": "queued", "reason": "released at shutdown"})
                .to_string();
            let ev = push_event!(tx, d, id, "status", &data);
            tx.commit().await?;
            Ok(Some(vec![ev]))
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

    /// Running jobs whose lease ran out: re-queued while attempts remain, else failed; those
    /// asked to cancel end canceled. Returns the events written. On PostgreSQL, rows another
    /// node's reaper (or a finishing worker) holds are skipped: they are that one's to settle.
    pub async fn expire_leases(&self) -> Result<Vec<StoredEvent>, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let now = now_ms();
            let rows = sqlx::query(&format!(
                "SELECT id, attempts, max_attempts, cancel_requested FROM jobs \
                 WHERE status = 'running' AND lease_expires_at < $1{}",
                d.skip_locked
            ))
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
                    sqlx::query(&format!(
                        "UPDATE jobs SET status = $1, error_code = $2, error_detail = $3, \
                         finished_at = $4, expires_at = $5, lease_token = NULL, \
                         lease_expires_at = NULL, {} WHERE id = $6",
                        webhook_due(4)
                    ))
                    .bind(status)
                    .bind(code)
                    .bind(&detail)
                    .bind(now)
                    .bind(now.saturating_add(self.retention_ms))
                    .bind(&id)
                    .execute(&mut *tx)
                    .await?;
                    if let (Some(code), Some(detail)) = (code, &detail) {
                        let data =
                            serde_json::json!({"code": code, "detail": detail}).to_string();
                        evs.push(push_event!(tx, d, &id, "error", &data));
                    }
                    let data = serde_json::json!({"status": status}).to_string();
                    evs.push(push_event!(tx, d, &id, "status", &data));
                    let data = done_data(&id, status, None);
                    evs.push(push_event!(tx, d, &id, "done", &data));
                } else {
                    sqlx::query(
                        "UPDATE jobs SET status = 'queued', lease_token = NULL, \
                         lease_expires_at = NULL WHERE id = $1",
                    )
                    .bind(&id)
                    .execute(&mut *tx)
                    .await?;
                    let data = serde_json::json!({
                        "status": "queued",
                        "attempt": attempts,
                        "reason": "lease expired"
                    })
                    .to_string();
                    evs.push(push_event!(tx, d, &id, "status", &data));
                }
            }
            tx.commit().await?;
            Ok(evs)
        })
    }

    /// Events of a job after `seq`, in order.
    pub async fn events_after(&self, id: &str, seq: i64) -> Result<Vec<StoredEvent>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, StoredEvent>(
                "SELECT job_id, seq, kind, data FROM job_events WHERE job_id = $1 AND seq > $2 \
                 ORDER BY seq",
            )
            .bind(id)
            .bind(seq)
            .fetch_all(pool)
            .await
        })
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

    /// Claims the oldest due webhook delivery for one try: its attempt counter goes up and
    /// its due time moves to `now + lease`, so no other loop (on any node) takes it meanwhile,
    /// and if this process dies the try is taken up again once the lease lapses.
    pub async fn claim_webhook(&self, lease: Duration) -> Result<Option<JobRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            let mut tx = pool.begin_with(d.begin).await?;
            let now = now_ms();
            let row = sqlx::query_as::<_, JobRow>(&format!(
                "UPDATE jobs SET webhook_attempts = webhook_attempts + 1, webhook_due_at = $1 \
                 WHERE webhook_status = 'pending' AND webhook_due_at <= $2 \
                 AND id = (SELECT id FROM jobs WHERE webhook_status = 'pending' \
                           AND webhook_due_at <= $2 ORDER BY webhook_due_at, id LIMIT 1{}) \
                 RETURNING {JOB_COLUMNS}",
                d.skip_locked
            ))
            .bind(now.saturating_add(ms(lease)))
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(row)
        })
    }

    /// Records the outcome of the webhook try `attempt` of job `id` (fenced by the attempt
    /// number: a try whose lease lapsed and was taken up again writes nothing). Whether it
    /// was recorded.
    pub async fn webhook_outcome(
        &self,
        id: &str,
        attempt: i64,
        outcome: &WebhookOutcome,
    ) -> Result<bool, sqlx::Error> {
        let now = now_ms();
        let (status, due, error, delivered) = match outcome {
            WebhookOutcome::Delivered => ("delivered", None, None, Some(now)),
            WebhookOutcome::Retry { after, error } => (
                "pending",
                Some(now.saturating_add(ms(*after))),
                Some(error.as_str()),
                None,
            ),
            WebhookOutcome::Failed { error } => ("failed", None, Some(error.as_str()), None),
        };
        let n = on_db!(self, pool, d => {
            sqlx::query(
                "UPDATE jobs SET webhook_status = $1, webhook_due_at = $2, \
                 webhook_last_error = $3, webhook_delivered_at = $4 \
                 WHERE id = $5 AND webhook_attempts = $6 AND webhook_status = 'pending'",
            )
            .bind(status)
            .bind(due)
            .bind(error)
            .bind(delivered)
            .bind(id)
            .bind(attempt)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(n == 1)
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

/// `url` with any password replaced by `***` (for messages and logs).
pub fn redact(url: &str) -> String {
    if let Some((scheme, rest)) = url.split_once("://") {
        if let Some((cred, host)) = rest.split_once('@') {
            if let Some((user, _)) = cred.split_once(':') {
                return format!("{scheme}://{user}:***@{host}");
            }
        }
    }
    url.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_are_not_shown() {
        assert_eq!(
            redact("postgres://u:secret@h:5432/db"),
            "postgres://u:***@h:5432/db"
        );
        assert_eq!(redact("sqlite:///tmp/x.db"), "sqlite:///tmp/x.db");
        assert!(is_postgres_url("postgresql://h/db") && !is_postgres_url("sqlite://x"));
    }

    #[tokio::test]
    async fn unknown_schemes_are_refused_by_name() {
        let e = Store::open("mysql://h/db", Duration::from_secs(1))
            .await
            .unwrap_err();
        assert!(
            e.contains("mysql://h/db") && e.contains("postgres://"),
            "{e}"
        );
    }
}
