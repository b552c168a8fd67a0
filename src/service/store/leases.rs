//! A worker's hold on a job: the claim (with a lease token and an expiry), the heartbeat that
//! renews it, progress records, the end of the job, the hand-back at shutdown, and the reaper
//! of leases that ran out.
//!
//! Behaviour: every write is fenced by the lease token and `status = 'running'`, so a worker
//! that lost its lease writes nothing and each job finishes exactly once. A job that ends
//! (here or by the reaper) gets its webhook delivery queued in the same transaction. A
//! success asked to be canceled meanwhile ends canceled; a lease that ran out re-queues the
//! job while attempts remain, else fails it (`attempts_exhausted`).
//!
//! Limits: the reaper settles what it finds in one transaction; on PostgreSQL rows another
//! node holds are skipped (`SKIP LOCKED`) and left to it.

use super::events::{done_data, StoredEvent};
use super::webhooks::webhook_due;
use super::{ms, JobRow, Store, JOB_COLUMNS};
use crate::service::clock::now_ms;
use sqlx::Row;
use std::time::Duration;

/// What a heartbeat found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heartbeat {
    /// The lease was renewed; whether a cancel was asked for.
    Renewed { cancel_requested: bool },
    /// The job is no longer ours (lease expired and re-claimed, job deleted or finished).
    Lost,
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

impl Store {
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
}
