//! What a job produced and what it was given: `GET /v1/jobs/{id}/result` (a stored result
//! file, picked by `?format=` or by content negotiation on `Accept`), `GET
//! /v1/jobs/{id}/input` (the uploaded image, as stored) and `GET /v1/jobs/{id}/events` (the
//! job's events as Server-Sent Events, replayed after `Last-Event-ID`, then live).
//!
//! Algorithm: [`negotiate`] reads the `Accept` ranges with their q-values and picks the stored
//! format of the highest q (ties by header order): `image/svg+xml` is svg, `application/json`
//! json, `image/png` the brush rendering; `image/*` and `*/*` take the first stored of svg,
//! (json,) brush.
//!
//! Behaviour: a result exists once the job has succeeded (409 before); a format the job did
//! not store is 404 (`result_not_stored`), an `Accept` no stored format matches is 406. The
//! event stream is fed by [`crate::service::events::feed`], is never compressed or buffered
//! by proxies (`X-Accel-Buffering: no`) and is refused (503) once shutdown has begun.
//!
//! Limits: results are whole-file responses (no ranges).

use super::{job_id, load_for, AppState};
use crate::service::auth::Caller;
use crate::service::events;
use crate::service::problem::{Code, Problem};
use crate::service::worker::{input_key, result_key};
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, HeaderValue};
use axum::response::sse::{KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tokio_stream::wrappers::ReceiverStream;

/// `GET /v1/jobs/{id}/events`.
pub(super) async fn job_events(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
    headers: HeaderMap,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    load_for(&s, &id, &who).await?;
    if s.shutting_down() {
        return Err(
            Problem::new(Code::ShuttingDown, "the service is shutting down").retry_after(5),
        );
    }
    let last = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|t| t.trim().parse::<i64>().ok())
            .filter(|n| *n >= 0)
            .ok_or_else(|| {
                Problem::new(
                    Code::BadRequest,
                    "Last-Event-ID must be a non-negative integer",
                )
            })?,
    };
    let (tx, rx) = tokio::sync::mpsc::channel(32);
    tokio::spawn(events::feed(s.clone(), id, last, tx));
    let mut r = Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::new().interval(s.config.keepalive))
        .into_response();
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r.headers_mut()
        .insert("x-accel-buffering", HeaderValue::from_static("no"));
    Ok(r)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ResultQuery {
    format: Option<String>,
}

/// Picks a stored format for an `Accept` header (q-values honoured; ties by header order).
pub fn negotiate(accept: &str, stored: &[String]) -> Option<String> {
    let has = |f: &str| stored.iter().any(|s| s == f);
    let mut best: Option<(f64, String)> = None;
    for range in accept.split(',') {
        let mut it = range.split(';');
        let media = it.next().unwrap_or("").trim().to_ascii_lowercase();
        let mut q = 1.0;
        for p in it {
            if let Some((k, v)) = p.split_once('=') {
                if k.trim() == "q" {
                    q = v.trim().parse().unwrap_or(0.0);
                }
            }
        }
        if q <= 0.0 {
            continue;
        }
        let pick: Option<&str> = match media.as_str() {
            "image/svg+xml" => Some("svg"),
            "application/json" => Some("json"),
            "image/png" => Some("brush"),
            "image/*" => ["svg", "brush"].into_iter().find(|f| has(f)),
            "application/*" => Some("json"),
            "*/*" | "" => ["svg", "json", "brush"].into_iter().find(|f| has(f)),
            _ => None,
        };
        if let Some(f) = pick.filter(|f| has(f)) {
            if best.as_ref().is_none_or(|(bq, _)| q > *bq) {
                best = Some((q, f.to_string()));
            }
        }
    }
    best.map(|b| b.1)
}

/// `GET /v1/jobs/{id}/result`.
pub(super) async fn job_result(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
    q: Result<Query<ResultQuery>, QueryRejection>,
    headers: HeaderMap,
) -> Result<Response, Problem> {
    let Query(q) = q.map_err(|e| Problem::new(Code::InvalidQuery, e.body_text()))?;
    let id = job_id(&raw)?;
    let row = load_for(&s, &id, &who).await?;
    if row.status != "succeeded" {
        return Err(Problem::new(
            Code::JobNotSucceeded,
            format!(
                "job {id} is {}; results exist once it has succeeded",
                row.status
            ),
        ));
    }
    let stored: Vec<String> = row
        .results
        .as_deref()
        .and_then(|r| serde_json::from_str(r).ok())
        .unwrap_or_default();
    let format = match &q.format {
        Some(f) => {
            if !crate::service::jobs::OUTPUTS.contains(&f.as_str()) {
                return Err(Problem::new(
                    Code::InvalidQuery,
                    format!("format {f:?}: expected svg, json or brush"),
                ));
            }
            if !stored.contains(f) {
                return Err(Problem::new(
                    Code::ResultNotStored,
                    format!(
                        "job {id} has no {f} result (stored: {})",
                        if stored.is_empty() {
                            "none".into()
                        } else {
                            stored.join(", ")
                        }
                    ),
                ));
            }
            f.clone()
        }
        None => {
            let accept = headers
                .get(header::ACCEPT)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("*/*");
            negotiate(accept, &stored).ok_or_else(|| {
                Problem::new(
                    Code::NotAcceptable,
                    format!(
                        "no stored result matches Accept: {accept} (stored: {})",
                        stored.join(", ")
                    ),
                )
            })?
        }
    };
    let bytes = match s.blobs.get(&result_key(&id, &format)).await {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Problem::new(
                Code::ResultNotStored,
                format!("the {format} result of job {id} has been removed"),
            ))
        }
        Err(e) => return Err(Problem::internal("reading a result", e)),
    };
    let (ctype, ext) = match format.as_str() {
        "svg" => ("image/svg+xml", "svg"),
        "json" => ("application/json", "json"),
        _ => ("image/png", "brush.png"),
    };
    let mut r = bytes.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ctype));
    h.insert(header::VARY, HeaderValue::from_static("accept"));
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{id}.{ext}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(r)
}

/// `GET /v1/jobs/{id}/input`: the image the job was given, in its uploaded format.
pub(super) async fn job_input(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    let row = load_for(&s, &id, &who).await?;
    let bytes = match s.blobs.get(&input_key(&id)).await {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Problem::new(
                Code::ResultNotStored,
                format!("the input of job {id} has been removed"),
            ))
        }
        Err(e) => return Err(Problem::internal("reading a job's input", e)),
    };
    // The stored format names are the image crate's extensions (png, jpeg, webp, ...).
    let ctype = image::ImageFormat::from_extension(&row.input_format)
        .map_or("application/octet-stream", |f| f.to_mime_type());
    let mut r = bytes.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ctype));
    if let Ok(v) = HeaderValue::from_str(&format!(
        "inline; filename=\"{id}-input.{}\"",
        row.input_format
    )) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accept_negotiation() {
        let all: Vec<String> = ["svg", "json", "brush"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let clean: Vec<String> = ["svg", "json"].iter().map(|s| s.to_string()).collect();
        assert_eq!(negotiate("*/*", &all).as_deref(), Some("svg"));
        assert_eq!(negotiate("application/json", &all).as_deref(), Some("json"));
        assert_eq!(
            negotiate("image/svg+xml;q=0.5, application/json", &all).as_deref(),
            Some("json")
        );
        assert_eq!(negotiate("image/png", &clean), None);
        assert_eq!(
            negotiate("image/png, */*;q=0.1", &clean).as_deref(),
            Some("svg")
        );
        assert_eq!(negotiate("text/html", &all), None);
        assert_eq!(negotiate("application/json;q=0", &all), None);
    }
}
