//! The persistent job queue and event log, through sqlx, on SQLite (one machine, the
//! default) or PostgreSQL (many nodes on one database). Migrations live under
//! `migrations/sqlite` and `migrations/postgres`, are embedded in the binary and are applied on
//! start (on PostgreSQL under sqlx's advisory lock, so nodes starting together are safe).
//!
//! Modules: this file holds the connection ([`Store::open`], the migrations), the job row and
//! the macros every query goes through; the methods of [`Store`] are grouped by what they
//! change: [`jobs`] (insert, read, list, cancel, delete), [`leases`] (a worker's claim,
//! heartbeat, progress, finish, release, and the reaper of expired leases), [`events`] (the
//! event log read back, and PostgreSQL `LISTEN`), [`keys`] (API keys) and [`webhooks`]
//! (delivery claims and outcomes).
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

use sqlx::postgres::{PgPool, PgPoolOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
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
    /// A clip job's frames as read at submission (JSON, see `migrations/*/0004_clips.sql`);
    /// `None` for a job of one image.
    pub clip: Option<String>,
}

impl JobRow {
    pub fn is_terminal(&self) -> bool {
        matches!(self.status.as_str(), "succeeded" | "failed" | "canceled")
    }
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
    webhook_due_at, webhook_last_error, webhook_delivered_at, clip";

const INSERT_EVENT: &str = "INSERT INTO job_events (job_id, seq, kind, data, created_at) \
    SELECT $1, COALESCE(MAX(seq), 0) + 1, $2, $3, $4 FROM job_events WHERE job_id = $1 \
    RETURNING seq";

/// Runs `$body` with `$pool` bound to the concrete pool and `$d` to its [`Dialect`]: the
/// body is the same text for both databases and is type-checked once for each. Its paths are
/// absolute, so the submodules of the store use it without importing what it names.
macro_rules! on_db {
    ($self:expr, $pool:ident, $d:ident => $body:expr) => {
        match &$self.pool {
            $crate::service::store::Pool::Sqlite($pool) => {
                let $d: &$crate::service::store::dialect::Dialect =
                    &$crate::service::store::dialect::SQLITE;
                let _ = $d;
                $body
            }
            $crate::service::store::Pool::Postgres($pool) => {
                let $d: &$crate::service::store::dialect::Dialect =
                    &$crate::service::store::dialect::POSTGRES;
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
        let seq: i64 = sqlx::query_scalar($crate::service::store::INSERT_EVENT)
            .bind(job)
            .bind(kind)
            .bind(data)
            .bind($crate::service::clock::now_ms())
            .fetch_one(&mut *$tx)
            .await?;
        if let Some(n) = $d.notify {
            sqlx::query(n)
                .bind(format!("{job} {seq}"))
                .execute(&mut *$tx)
                .await?;
        }
        $crate::service::store::StoredEvent {
            job_id: job.to_string(),
            seq,
            kind: kind.to_string(),
            data: data.to_string(),
        }
    }};
}

// Declared after the macros, which are in scope only below their definition.
mod events;
mod jobs;
mod keys;
mod leases;
mod webhooks;

pub use events::StoredEvent;
pub use jobs::{CancelOutcome, Inserted, NewJob};
pub use keys::KeyRow;
pub use leases::{Finish, Heartbeat};
pub use webhooks::WebhookOutcome;

/// A duration in whole milliseconds, saturating (what the database stores).
fn ms(d: Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

/// How long an operation waits for a connection unless told otherwise (`--database-timeout-seconds`).
pub const DEFAULT_ACQUIRE_TIMEOUT: Duration = Duration::from_secs(15);

/// Whether `url` names a PostgreSQL database.
pub fn is_postgres_url(url: &str) -> bool {
    url.starts_with("postgres:") || url.starts_with("postgresql:")
}

impl Store {
    /// Opens the database at `url` (`sqlite://PATH`, created if missing, or
    /// `postgres://USER:PASSWORD@HOST/DB`, which must exist) and applies the migrations.
    pub async fn open(url: &str, retention: Duration) -> Result<Store, String> {
        Store::open_with(url, retention, DEFAULT_ACQUIRE_TIMEOUT).await
    }

    /// [`Store::open`] with the longest wait for a connection: past it an operation fails with
    /// `sqlx::Error::PoolTimedOut`, which the API answers 503 `database_unavailable`.
    pub async fn open_with(
        url: &str,
        retention: Duration,
        acquire_timeout: Duration,
    ) -> Result<Store, String> {
        // The URL may hold a password: errors name the database without it.
        let shown = redact(url);
        let pool = if is_postgres_url(url) {
            let pool = PgPoolOptions::new()
                .max_connections(16)
                .acquire_timeout(acquire_timeout)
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
                .acquire_timeout(acquire_timeout)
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

    /// Checks the database answers (readiness).
    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        on_db!(self, pool, d => sqlx::query("SELECT 1").execute(pool).await.map(|_| ()))
    }
}

/// Whether `e` says the database cannot be reached now (gone, restarting, out of
/// connections) rather than that a query is wrong: such a failure is worth a retry.
pub fn is_unavailable(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::PoolTimedOut
        | sqlx::Error::PoolClosed
        | sqlx::Error::Io(_)
        | sqlx::Error::Tls(_)
        | sqlx::Error::WorkerCrashed => true,
        // PostgreSQL's class 08 (connection exception) and 57P01-57P03 (the server is shutting
        // down, crashed, or not yet accepting connections).
        sqlx::Error::Database(d) => d
            .code()
            .is_some_and(|c| c.starts_with("08") || matches!(&*c, "57P01" | "57P02" | "57P03")),
        _ => false,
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
