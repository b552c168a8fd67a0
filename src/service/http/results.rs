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
//! A clip job stores `clip` (linesplat-clip JSON, also what `application/json` picks) and `svg`
//! (animated); `?frame=N` draws frame N from the stored clip as drawing JSON (`format=json`,
//! the default) or SVG, on each request ([`clip_frame`]). Its input may be several parts:
//! `?part=K` of the input.
//!
//! Behaviour: a result exists once the job has succeeded (409 before); a format the job did
//! not store, a frame past the clip's last or of an image job is 404 (`result_not_stored`), an
//! `Accept` no stored format matches is 406. The
//! event stream is fed by [`crate::service::events::feed`], is never compressed or buffered
//! by proxies (`X-Accel-Buffering: no`) and is refused (503) once shutdown has begun.
//!
//! Limits: results are whole-file responses (no ranges).

use super::{job_id, load_for, AppState};
use crate::service::auth::Caller;
use crate::service::events;
use crate::service::problem::{Code, Problem};
use crate::service::worker::{input_part_key, result_key};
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
    /// A clip job's frame (from 0), with `format=json` or `format=svg`.
    frame: Option<usize>,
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
            "application/json" => Some(if has("clip") { "clip" } else { "json" }),
            "image/png" => Some("brush"),
            "image/*" => ["svg", "brush"].into_iter().find(|f| has(f)),
            "application/*" => Some(if has("clip") { "clip" } else { "json" }),
            "*/*" | "" => ["svg", "json", "clip", "brush"]
                .into_iter()
                .find(|f| has(f)),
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
    let is_clip = row.clip.is_some();
    if let Some(n) = q.frame {
        return clip_frame(&s, &id, is_clip, &stored, q.format.as_deref(), n).await;
    }
    let format = match &q.format {
        Some(f) => {
            let known: Vec<&str> = crate::service::jobs::OUTPUTS
                .iter()
                .chain(crate::service::jobs::CLIP_OUTPUTS)
                .copied()
                .collect();
            if !known.contains(&f.as_str()) {
                return Err(Problem::new(
                    Code::InvalidQuery,
                    format!("format {f:?}: expected svg, json, brush or clip"),
                ));
            }
            if is_clip && f == "json" {
                return Err(Problem::new(
                    Code::ResultNotStored,
                    format!(
                        "job {id} is a clip: its json is one frame's drawing, at \
                         format=json&frame=N (the whole clip is format=clip)"
                    ),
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
    Ok(file_response(bytes, &format, &id))
}

/// A result file with its content type, `Vary: accept` and a file name `NAME.EXT`.
fn file_response(bytes: Vec<u8>, format: &str, name: &str) -> Response {
    let (ctype, ext) = match format {
        "svg" => ("image/svg+xml", "svg"),
        "json" => ("application/json", "json"),
        "clip" => ("application/json", "clip.json"),
        _ => ("image/png", "brush.png"),
    };
    let mut r = bytes.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ctype));
    h.insert(header::VARY, HeaderValue::from_static("accept"));
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{name}.{ext}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    r
}

/// `?frame=N`: frame `n` of a clip job's stored clip, as drawing JSON (`format=json`, the
/// default) or SVG; strokes hidden in that frame are left out, ids are the clip's.
async fn clip_frame(
    s: &AppState,
    id: &str,
    is_clip: bool,
    stored: &[String],
    format: Option<&str>,
    n: usize,
) -> Result<Response, Problem> {
    if !is_clip {
        return Err(Problem::new(
            Code::ResultNotStored,
            format!("job {id} is an image job: only a clip job has frames"),
        ));
    }
    let format = format.unwrap_or("json");
    if !matches!(format, "json" | "svg") {
        return Err(Problem::new(
            Code::ResultNotStored,
            format!("a frame is served as json or svg, not {format}"),
        ));
    }
    if !stored.iter().any(|f| f == "clip") {
        return Err(Problem::new(
            Code::ResultNotStored,
            format!("job {id} stored no clip to draw its frames from"),
        ));
    }
    let bytes = match s.blobs.get(&result_key(id, "clip")).await {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Problem::new(
                Code::ResultNotStored,
                format!("the clip result of job {id} has been removed"),
            ))
        }
        Err(e) => return Err(Problem::internal("reading a result", e)),
    };
    let text = String::from_utf8(bytes).map_err(|e| Problem::internal("a stored clip", e))?;
    let clip = crate::engine::clip::format::from_json(&text)
        .map_err(|e| Problem::internal("a stored clip", e))?;
    if n >= clip.frames.len() {
        return Err(Problem::new(
            Code::ResultNotStored,
            format!(
                "frame {n}: the clip has {} frames (0 to {})",
                clip.frames.len(),
                clip.frames.len().saturating_sub(1)
            ),
        ));
    }
    let d = clip.frame(n);
    let out = if format == "svg" {
        crate::engine::export::to_svg(&d)
    } else {
        crate::engine::export::to_json(&d)
    };
    Ok(file_response(
        out.into_bytes(),
        format,
        &format!("{id}-{}", clip.frames[n].name),
    ))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InputQuery {
    /// A clip's `file` part, from 0.
    part: Option<usize>,
}

/// `GET /v1/jobs/{id}/input`: the image (or video, or a clip's part) the job was given, in
/// its uploaded format.
pub(super) async fn job_input(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
    q: Result<Query<InputQuery>, QueryRejection>,
) -> Result<Response, Problem> {
    let Query(q) = q.map_err(|e| Problem::new(Code::InvalidQuery, e.body_text()))?;
    let id = job_id(&raw)?;
    let row = load_for(&s, &id, &who).await?;
    let parts = row
        .clip
        .as_deref()
        .and_then(|c| serde_json::from_str::<crate::service::clip_input::ClipInfo>(c).ok())
        .map_or(1, |c| c.parts);
    let part = q.part.unwrap_or(0);
    if part >= parts {
        return Err(Problem::new(
            Code::ResultNotStored,
            format!("job {id} has {parts} input part(s); part {part} is past the last"),
        ));
    }
    let bytes = match s.blobs.get(&input_part_key(&id, part)).await {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Problem::new(
                Code::ResultNotStored,
                format!("the input of job {id} has been removed"),
            ))
        }
        Err(e) => return Err(Problem::internal("reading a job's input", e)),
    };
    // The stored format names are the image crate's extensions (png, jpeg, webp, ...) and
    // the video containers; a later part of a clip has its own format, sniffed.
    let (ctype, ext) = match crate::service::clip_input::video_format(&bytes) {
        Some("mp4") => ("video/mp4", "mp4"),
        Some("mov") => ("video/quicktime", "mov"),
        Some(_) => ("video/webm", "webm"),
        None => match image::guess_format(&bytes) {
            Ok(f) => (
                f.to_mime_type(),
                f.extensions_str().first().copied().unwrap_or("bin"),
            ),
            Err(_) => ("application/octet-stream", row.input_format.as_str()),
        },
    };
    let name = if parts > 1 {
        format!("{id}-input-{part}.{ext}")
    } else {
        format!("{id}-input.{}", row.input_format)
    };
    let mut r = bytes.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ctype));
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{name}\"")) {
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
