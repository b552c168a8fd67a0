//! Webhook deliveries in the database: the `SET` clauses that queue one when a job ends
//! ([`webhook_due`], used by every transition to a terminal state), the claim of a due
//! delivery for one try, and the recorded outcome of a try.
//!
//! Behaviour: a claim is a lease on the row (its due time moves past the try's timeout), so
//! one try runs at a time across every node; an outcome is fenced by the attempt number.
//!
//! Limits: deliveries are claimed one at a time, oldest due first.

use super::{ms, JobRow, Store, JOB_COLUMNS};
use crate::service::clock::now_ms;
use std::time::Duration;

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

/// `SET` clauses of every transition to a terminal state: a job with a webhook gets its
/// delivery queued (due at once) in the same transaction, so it cannot be lost. `$N` is the
/// parameter that holds the current time.
pub(super) fn webhook_due(now_param: usize) -> String {
    format!(
        "webhook_status = CASE WHEN webhook_url IS NULL THEN NULL ELSE 'pending' END, \
         webhook_due_at = CASE WHEN webhook_url IS NULL THEN NULL ELSE CAST(${now_param} AS BIGINT) END"
    )
}

impl Store {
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
}
