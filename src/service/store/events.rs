//! The event log read back: a job's events after a sequence number (SSE replay, and a
//! stream catching up after a gap), and on PostgreSQL the `LISTEN` connection through which
//! every node learns of the events any node commits. Events are written by the transitions
//! themselves, through `push_event!` in [`super`], in the transaction that changes the job.
//!
//! Owns [`StoredEvent`] and the data of the closing `done` event ([`done_data`]: the final
//! status and a link per stored result).
//!
//! Limits: events are never rewritten; they go with their job (foreign key, cascade).

use super::Store;
use super::{dialect, Pool};
use sqlx::postgres::PgListener;

/// One persisted event.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct StoredEvent {
    pub job_id: String,
    pub seq: i64,
    pub kind: String,
    pub data: String,
}

/// The data of a `done` event: the final status and the result links.
pub(super) fn done_data(id: &str, status: &str, results: Option<&str>) -> String {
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
}
