//! The reply to a submission: the job resource with 202 Accepted (and `Location`), or, when
//! the client sent `Prefer: wait=N` and the job ended within the wait, 200 with the ended
//! job; a submission whose Idempotency-Key is known replays the job it made.
//!
//! Owns [`accepted`] (the wait and the reply), [`replay`] (same key: same body replays, with
//! `Idempotent-Replayed: true`; another body is 422) and the `Prefer: wait` parsing.
//!
//! Behaviour: the wait follows the job's events through the hub and ends early at shutdown;
//! `Preference-Applied: wait=N` says the wait was honoured (capped at `--max-wait-seconds`).
//!
//! Limits: the wait is bounded by the configured maximum; a wait that ends without the job
//! finishing answers 202 like no wait.

use super::{job_response, AppState};
use crate::service::problem::{Code, Problem};
use crate::service::store::JobRow;
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use std::time::Duration;

/// `Prefer: wait=N`, capped at the configured maximum.
fn prefer_wait(headers: &HeaderMap, max: Duration) -> Option<Duration> {
    let mut out = None;
    for v in headers.get_all("prefer") {
        let Ok(text) = v.to_str() else { continue };
        for pref in text.split(',') {
            let first = pref.split(';').next().unwrap_or("").trim();
            if let Some((k, val)) = first.split_once('=') {
                if k.trim().eq_ignore_ascii_case("wait") {
                    if let Ok(n) = val.trim().trim_matches('"').parse::<u64>() {
                        out = Some(Duration::from_secs(n).min(max));
                    }
                }
            }
        }
    }
    out
}

/// Waits until the job ends, `d` passes or shutdown begins; the row if it ended.
async fn wait_finished(s: &AppState, id: &str, d: Duration) -> Result<Option<JobRow>, Problem> {
    let deadline = tokio::time::Instant::now() + d;
    let mut rx = s.hub.subscribe(id);
    let mut shutdown = s.shutdown_rx();
    let out = loop {
        match s.store.job(id).await? {
            Some(r) if r.is_terminal() => break Some(r),
            None => break None,
            Some(_) => {}
        }
        let again = loop {
            tokio::select! {
                r = rx.recv() => match r {
                    Ok(e) if e.kind != "done" => continue,
                    _ => break true,
                },
                _ = tokio::time::sleep_until(deadline) => break false,
                _ = shutdown.changed() => break false,
            }
        };
        if !again {
            break None;
        }
    };
    drop(rx);
    s.hub.unsubscribe(id);
    Ok(out)
}

/// Replies to a submission with the job, waiting first if the client prefers.
pub(super) async fn accepted(
    s: &AppState,
    row: JobRow,
    headers: &HeaderMap,
    replay: bool,
) -> Response {
    let mut row = row;
    let mut applied = None;
    if !row.is_terminal() {
        if let Some(d) = prefer_wait(headers, s.config.max_wait) {
            applied = Some(d.as_secs());
            match wait_finished(s, &row.id, d).await {
                Ok(Some(r)) => row = r,
                Ok(None) => {}
                Err(p) => return p.into_response(),
            }
        }
    }
    let status = if row.is_terminal() && applied.is_some() {
        StatusCode::OK
    } else {
        StatusCode::ACCEPTED
    };
    let mut r = job_response(status, &row);
    if let Some(n) = applied {
        if let Ok(v) = HeaderValue::from_str(&format!("wait={n}")) {
            r.headers_mut().insert("preference-applied", v);
        }
    }
    if replay {
        r.headers_mut()
            .insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    r
}

pub(super) async fn replay(
    s: &AppState,
    row: JobRow,
    hash: &str,
    headers: &HeaderMap,
) -> Result<Response, Problem> {
    if row.request_hash.as_deref() != Some(hash) {
        return Err(Problem::new(
            Code::IdempotencyKeyReused,
            format!(
                "this Idempotency-Key was used for job {} with a different request body",
                row.id
            ),
        ));
    }
    Ok(accepted(s, row, headers, true).await)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefer_wait_is_parsed_and_capped() {
        let mut h = HeaderMap::new();
        assert_eq!(prefer_wait(&h, Duration::from_secs(60)), None);
        h.insert("prefer", HeaderValue::from_static("respond-async, wait=5"));
        assert_eq!(
            prefer_wait(&h, Duration::from_secs(60)),
            Some(Duration::from_secs(5))
        );
        h.insert("prefer", HeaderValue::from_static("wait=600"));
        assert_eq!(
            prefer_wait(&h, Duration::from_secs(60)),
            Some(Duration::from_secs(60))
        );
        h.insert("prefer", HeaderValue::from_static("wait=soon"));
        assert_eq!(prefer_wait(&h, Duration::from_secs(60)), None);
    }
}
