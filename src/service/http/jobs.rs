//! The job resource: `GET /v1/jobs` (the caller's jobs, newest first, paged by cursor),
//! `GET /v1/jobs/{id}`, `POST /v1/jobs/{id}/cancel` and `DELETE /v1/jobs/{id}`.
//!
//! Behaviour: another key's job answers 404 like a missing one. Cancelling a queued job ends
//! it at once (200); a running one is asked to stop (202, its worker ends it); a job that
//! ended canceled answers 200 again, one that ended otherwise 409. Deleting removes the row
//! first, then stops a fit running here and removes the blobs (the sweeper removes what is
//! left if that fails), then closes the job's event streams.
//!
//! Limits: the list pages by job id (at most 200 a page, 50 by default); the `Link` header
//! names the next page.

use super::{job_id, job_response, load, load_for, AppState};
use crate::service::auth::Caller;
use crate::service::jobs::job_view;
use crate::service::problem::{Code, Problem};
use crate::service::store::{CancelOutcome, STATUSES};
use crate::service::worker::StopCause;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use serde_json::json;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ListQuery {
    status: Option<String>,
    limit: Option<i64>,
    cursor: Option<String>,
}

/// `GET /v1/jobs`.
pub(super) async fn list(
    State(s): State<AppState>,
    who: Caller,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Response, Problem> {
    let Query(q) = q.map_err(|e| Problem::new(Code::InvalidQuery, e.body_text()))?;
    if let Some(st) = &q.status {
        if !STATUSES.contains(&st.as_str()) {
            return Err(Problem::new(
                Code::InvalidQuery,
                format!("status {st:?}: expected one of {}", STATUSES.join(", ")),
            ));
        }
    }
    let limit = q.limit.unwrap_or(50);
    if !(1..=200).contains(&limit) {
        return Err(Problem::new(
            Code::InvalidQuery,
            format!("limit {limit}: expected 1 to 200"),
        ));
    }
    let cursor = match &q.cursor {
        None => None,
        Some(c) => Some(
            uuid::Uuid::parse_str(c)
                .map(|u| u.hyphenated().to_string())
                .map_err(|_| {
                    Problem::new(Code::InvalidQuery, format!("cursor {c:?} is not valid"))
                })?,
        ),
    };
    let mut rows = s
        .store
        .list(
            q.status.as_deref(),
            cursor.as_deref(),
            who.owner(),
            limit + 1,
        )
        .await?;
    let more = rows.len() as i64 > limit;
    rows.truncate(limit as usize);
    let next = if more {
        rows.last().map(|r| r.id.clone())
    } else {
        None
    };
    let body = json!({
        "jobs": rows.iter().map(job_view).collect::<Vec<_>>(),
        "next_cursor": next,
    });
    let mut r = Json(body).into_response();
    if let Some(n) = &next {
        let mut link = format!("/v1/jobs?limit={limit}&cursor={n}");
        if let Some(st) = &q.status {
            link.push_str(&format!("&status={st}"));
        }
        if let Ok(v) = HeaderValue::from_str(&format!("<{link}>; rel=\"next\"")) {
            r.headers_mut().insert(header::LINK, v);
        }
    }
    Ok(r)
}

/// `GET /v1/jobs/{id}`.
pub(super) async fn get_job(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    let row = load_for(&s, &id, &who).await?;
    Ok(Json(job_view(&row)).into_response())
}

/// `POST /v1/jobs/{id}/cancel`.
pub(super) async fn cancel_job(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    load_for(&s, &id, &who).await?;
    match s.store.cancel(&id).await? {
        CancelOutcome::NotFound => Err(Problem::job_not_found(&id)),
        CancelOutcome::Canceled(evs) => {
            s.hub.publish(&evs);
            s.webhook_wake.notify_one();
            Ok(Json(job_view(&load(&s, &id).await?)).into_response())
        }
        CancelOutcome::Requested => {
            s.stop_running(&id, StopCause::Canceled);
            Ok(job_response(StatusCode::ACCEPTED, &load(&s, &id).await?))
        }
        CancelOutcome::AlreadyEnded(st) if st == "canceled" => {
            Ok(Json(job_view(&load(&s, &id).await?)).into_response())
        }
        CancelOutcome::AlreadyEnded(st) => Err(Problem::new(
            Code::JobAlreadyFinished,
            format!("job {id} has already {st}"),
        )),
    }
}

/// `DELETE /v1/jobs/{id}`.
pub(super) async fn delete_job(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    load_for(&s, &id, &who).await?;
    if !s.store.delete(&id).await? {
        return Err(Problem::job_not_found(&id));
    }
    s.stop_running(&id, StopCause::Canceled);
    if let Err(e) = s.blobs.delete_prefix(&format!("jobs/{id}")).await {
        // The row is gone; the sweeper removes the files later.
        tracing::warn!(job = %id, error = %e, "removing blobs failed");
    }
    s.hub.close(&id);
    Ok(StatusCode::NO_CONTENT.into_response())
}
