//! The HTTP API (axum): the router, every handler, and the request limits.
//!
//! Routes are added through one table ([`routes`] lists exactly what [`router`] serves, and a
//! test holds that list to openapi.yaml). Submissions are checked in order of cost: shutdown
//! (503), rate limit (429), content type (415), declared length (413), the multipart body
//! (400/413), the Idempotency-Key (400, 422 on reuse with another body, replay otherwise), queue
//! length (503), options (400/422), the file (422 empty, 415 not an accepted format, 413 over
//! the pixel or side limit read from the header, 422 undecodable after a full decode), the
//! start drawing (422), the webhook URL (422: not http, or its host not on the allow-list,
//! or webhooks not configured). Only then are blobs written and the job row committed, and only then
//! is 202 sent. Every error is an RFC 9457 problem ([`super::problem`]); a panic in a handler
//! becomes a 500 problem with nothing of the panic in it.
//!
//! Layers: panic catcher, request id (`x-request-id`, generated when absent, echoed back),
//! tracing spans with the request id, gzip compression (never of event streams), and request
//! metrics.
//!
//! Authentication ([`super::auth`]): every `/v1/` handler takes the [`Caller`] (401 before
//! anything else when keys exist and the request has no valid one) and sees only the
//! caller's jobs (another key's job is 404); submissions are rate-limited per key and held to
//! the key's quota of active jobs (429 with Retry-After).
//!
//! Limits: results are whole-file responses (no ranges).

use super::auth::Caller;
use super::clock::now_ms;
use super::events;
use super::jobs::{job_view, ResolvedInit, SubmitOptions};
use super::problem::{Code, Problem};
use super::store::{CancelOutcome, Inserted, JobRow, NewJob, STATUSES};
use super::webhooks;
use super::worker::{init_key, input_key, result_key, StopCause};
use super::Shared;
use crate::engine::export;
use crate::engine::input::{decode_image, InputError};
use crate::engine::Drawing;
use axum::body::Body;
use axum::extract::multipart::MultipartRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{ConnectInfo, DefaultBodyLimit, Multipart, Path, Query, Request, State};
use axum::handler::Handler;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::sse::{KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{on, MethodFilter};
use axum::{Json, Router};
use bytes::Bytes;
use serde::Deserialize;
use serde_json::json;
use sha2::{Digest, Sha256};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_stream::wrappers::ReceiverStream;
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

pub type AppState = Arc<Shared>;

/// The OpenAPI document served at `/openapi.yaml`.
pub const OPENAPI: &str = include_str!("../../openapi.yaml");

struct Table {
    router: Router<AppState>,
    list: Vec<(&'static str, &'static str)>,
}

impl Table {
    fn add<H, T>(mut self, method: &'static str, path: &'static str, h: H) -> Self
    where
        H: Handler<T, AppState>,
        T: 'static,
    {
        let filter = match method {
            "GET" => MethodFilter::GET,
            "POST" => MethodFilter::POST,
            _ => MethodFilter::DELETE,
        };
        self.router = self.router.route(path, on(filter, h));
        self.list.push((method, path));
        self
    }
}

fn table(max_upload: u64) -> Table {
    let limit = usize::try_from(max_upload).unwrap_or(usize::MAX);
    Table {
        router: Router::new(),
        list: Vec::new(),
    }
    .add(
        "POST",
        "/v1/jobs",
        submit.layer(DefaultBodyLimit::max(limit)),
    )
    .add("GET", "/v1/jobs", list)
    .add("GET", "/v1/jobs/{id}", get_job)
    .add("DELETE", "/v1/jobs/{id}", delete_job)
    .add("GET", "/v1/jobs/{id}/events", job_events)
    .add("GET", "/v1/jobs/{id}/result", job_result)
    .add("POST", "/v1/jobs/{id}/cancel", cancel_job)
    .add("GET", "/healthz", healthz)
    .add("GET", "/readyz", readyz)
    .add("GET", "/metrics", metrics)
    .add("GET", "/openapi.yaml", openapi)
}

/// Every (method, path template) the router serves.
pub fn routes() -> Vec<(&'static str, &'static str)> {
    table(0).list
}

/// The router with its layers, over `shared`.
pub fn router(shared: AppState) -> Router {
    table(shared.config.max_upload_bytes)
        .router
        .fallback(|| async { Problem::new(Code::NotFound, "no such resource") })
        .method_not_allowed_fallback(|| async {
            Problem::new(Code::MethodNotAllowed, "this method is not allowed here")
        })
        .layer(axum::middleware::from_fn_with_state(shared.clone(), track))
        .layer(
            ServiceBuilder::new()
                .layer(CatchPanicLayer::custom(|_: Box<dyn std::any::Any + Send>| {
                    tracing::error!("a request handler panicked");
                    Problem::new(Code::Internal, "an internal error occurred; it has been logged")
                        .into_response()
                }))
                .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
                .layer(
                    TraceLayer::new_for_http().make_span_with(|req: &Request<Body>| {
                        let rid = req
                            .headers()
                            .get("x-request-id")
                            .and_then(|v| v.to_str().ok())
                            .unwrap_or("");
                        tracing::info_span!("http", method = %req.method(), path = %req.uri().path(), request_id = %rid)
                    }),
                )
                .layer(PropagateRequestIdLayer::x_request_id())
                .layer(CompressionLayer::new()),
        )
        .with_state(shared)
}

/// Request metrics (event streams are counted, not timed).
async fn track(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let streaming = req.uri().path().ends_with("/events");
    let t = Instant::now();
    let r = next.run(req).await;
    if !streaming {
        s.metrics.http_duration.observe(t.elapsed());
    }
    s.metrics.inc(&format!(
        "linesplat_http_responses_total{{class=\"{}xx\"}}",
        r.status().as_u16() / 100
    ));
    r
}

/// A job id from the path: a UUID, else no such job.
fn job_id(raw: &str) -> Result<String, Problem> {
    uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| Problem::job_not_found(raw))
}

fn job_response(status: StatusCode, row: &JobRow) -> Response {
    let mut r = (status, Json(job_view(row))).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{}", row.id)) {
        r.headers_mut().insert(header::LOCATION, v);
    }
    r
}

async fn load(s: &Shared, id: &str) -> Result<JobRow, Problem> {
    s.store
        .job(id)
        .await?
        .ok_or_else(|| Problem::job_not_found(id))
}

/// The job if `who` may see it; another key's job is "not found", like a missing one.
async fn load_for(s: &Shared, id: &str, who: &Caller) -> Result<JobRow, Problem> {
    let row = load(s, id).await?;
    if who.may_see(&row) {
        Ok(row)
    } else {
        Err(Problem::job_not_found(id))
    }
}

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
async fn accepted(s: &AppState, row: JobRow, headers: &HeaderMap, replay: bool) -> Response {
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

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, Problem> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let bad = || {
        Problem::new(
            Code::InvalidIdempotencyKey,
            "Idempotency-Key must be 1 to 255 visible ASCII characters",
        )
    };
    let t = v.to_str().map_err(|_| bad())?.trim();
    if t.is_empty() || t.len() > 255 || !t.bytes().all(|b| b.is_ascii_graphic() || b == b' ') {
        return Err(bad());
    }
    Ok(Some(t.to_string()))
}

fn multipart_problem(e: axum::extract::multipart::MultipartError) -> Problem {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        Problem::new(
            Code::PayloadTooLarge,
            "the request body is over the upload limit",
        )
    } else {
        Problem::new(Code::MalformedMultipart, e.body_text())
    }
}

fn image_format_name(f: image::ImageFormat) -> &'static str {
    use image::ImageFormat as F;
    match f {
        F::Png => "png",
        F::Jpeg => "jpeg",
        F::WebP => "webp",
        F::Bmp => "bmp",
        F::Tiff => "tiff",
        F::Gif => "gif",
        _ => "other",
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The parts of a submission.
#[derive(Default)]
struct Parts {
    file: Option<Bytes>,
    options: Option<Bytes>,
    init: Option<Bytes>,
}

async fn read_parts(mut mp: Multipart) -> Result<Parts, Problem> {
    let mut p = Parts::default();
    while let Some(field) = mp.next_field().await.map_err(multipart_problem)? {
        let name = field.name().unwrap_or("").to_string();
        let slot = match name.as_str() {
            "file" => &mut p.file,
            "options" => &mut p.options,
            "init" => &mut p.init,
            other => {
                return Err(Problem::new(
                    Code::UnknownPart,
                    format!("unknown part {other:?}; expected file, options and init"),
                ))
            }
        };
        if slot.is_some() {
            return Err(Problem::new(
                Code::MalformedMultipart,
                format!("the part {name:?} appears twice"),
            ));
        }
        *slot = Some(field.bytes().await.map_err(multipart_problem)?);
    }
    Ok(p)
}

fn request_hash(p: &Parts) -> String {
    let mut h = Sha256::new();
    for (name, part) in [
        ("file", &p.file),
        ("options", &p.options),
        ("init", &p.init),
    ] {
        h.update(name.as_bytes());
        match part {
            None => h.update([0u8]),
            Some(b) => {
                h.update([1u8]);
                h.update((b.len() as u64).to_le_bytes());
                h.update(b);
            }
        }
    }
    hex(&h.finalize())
}

fn retry_after_queue(s: &Shared, queued: i64) -> u64 {
    // The queue drains at about `workers` jobs per mean job time (5 s before any job ran).
    let mean = s.metrics.job_duration.mean().unwrap_or(5.0);
    ((queued as f64 / s.config.workers as f64) * mean).clamp(1.0, 300.0) as u64
}

/// Resolves the start drawing: `(drawing, what it is, the source job)`.
async fn resolve_init(
    s: &Shared,
    who: &Caller,
    opts: &SubmitOptions,
    init_part: Option<&Bytes>,
) -> Result<Option<(Drawing, ResolvedInit, Option<JobRow>)>, Problem> {
    let invalid = |m: String| Problem::new(Code::InvalidInit, m);
    let spec = opts.init.as_ref();
    if spec.is_some() && init_part.is_some() {
        return Err(Problem::new(
            Code::InvalidOptions,
            "give the start drawing either as options.init or as the init part, not both",
        ));
    }
    if let Some(b) = init_part {
        let d = export::read_drawing(b).map_err(|e| invalid(format!("init part: {e}")))?;
        let r = ResolvedInit {
            source: "drawing".into(),
            job: None,
            strokes: d.strokes.len(),
        };
        return Ok(Some((d, r, None)));
    }
    let Some(spec) = spec else { return Ok(None) };
    if let Some(v) = &spec.drawing {
        let text = v.to_string();
        let d = export::read_drawing(text.as_bytes())
            .map_err(|e| invalid(format!("init.drawing: {e}")))?;
        let r = ResolvedInit {
            source: "drawing".into(),
            job: None,
            strokes: d.strokes.len(),
        };
        return Ok(Some((d, r, None)));
    }
    let Some(raw) = &spec.job else {
        return Ok(None);
    };
    let id = uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| invalid(format!("init.job: no job with id {raw:?}")))?;
    let src = s
        .store
        .job(&id)
        .await?
        .filter(|j| who.may_see(j))
        .ok_or_else(|| invalid(format!("init.job: no job with id {raw:?}")))?;
    if src.status != "succeeded" {
        return Err(invalid(format!(
            "init.job: job {id} is {}; only a succeeded job can be resumed",
            src.status
        )));
    }
    let formats: Vec<String> = src
        .results
        .as_deref()
        .and_then(|r| serde_json::from_str(r).ok())
        .unwrap_or_default();
    let format = ["json", "svg"]
        .into_iter()
        .find(|f| formats.iter().any(|x| x == f))
        .ok_or_else(|| invalid(format!("init.job: job {id} stored no drawing")))?;
    let bytes = s.blobs.get(&result_key(&id, format)).await.map_err(|e| {
        invalid(format!(
            "init.job: the result of job {id} cannot be read: {e}"
        ))
    })?;
    let d = export::read_drawing(&bytes)
        .map_err(|e| invalid(format!("init.job: the result of job {id}: {e}")))?;
    let r = ResolvedInit {
        source: "job".into(),
        job: Some(id),
        strokes: d.strokes.len(),
    };
    Ok(Some((d, r, Some(src))))
}

/// `POST /v1/jobs`.
async fn submit(
    State(s): State<AppState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    who: Caller,
    headers: HeaderMap,
    mp: Result<Multipart, MultipartRejection>,
) -> Result<Response, Problem> {
    if s.shutting_down() {
        return Err(
            Problem::new(Code::ShuttingDown, "the service is shutting down").retry_after(5),
        );
    }
    let limited = match &who {
        Caller::Open => s.rate.check(peer.ip()).map_err(|w| {
            (
                w,
                format!(
                    "more than {} submissions a minute from this address",
                    s.config.rate_limit
                ),
            )
        }),
        Caller::Key(k) => {
            let rate = k
                .rate_limit
                .map(|r| r.clamp(0, u32::MAX as i64) as u32)
                .unwrap_or(s.config.rate_limit);
            s.rate.check_key(&k.id, rate).map_err(|w| {
                (
                    w,
                    format!("more than {rate} submissions a minute with this API key"),
                )
            })
        }
    };
    if let Err((wait, detail)) = limited {
        return Err(
            Problem::new(Code::RateLimited, detail).retry_after(wait.as_secs_f64().ceil() as u64)
        );
    }
    if let Caller::Key(k) = &who {
        if let Some(max) = k.max_active {
            let active = s.store.active_of(&k.id).await?;
            if active >= max {
                return Err(Problem::new(
                    Code::QuotaExceeded,
                    format!("this API key has {active} queued or running jobs; its quota is {max}"),
                )
                .retry_after(retry_after_queue(&s, active)));
            }
        }
    }
    let ctype = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !ctype
        .trim_start()
        .to_ascii_lowercase()
        .starts_with("multipart/form-data")
    {
        return Err(Problem::new(
            Code::UnsupportedMediaType,
            format!("expected multipart/form-data, got {ctype:?}"),
        ));
    }
    if let Some(n) = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
    {
        if n > s.config.max_upload_bytes {
            return Err(Problem::new(
                Code::PayloadTooLarge,
                format!(
                    "the request body is {n} bytes; the limit is {}",
                    s.config.max_upload_bytes
                ),
            ));
        }
    }
    let key = idempotency_key(&headers)?;
    let mp = mp.map_err(|e| Problem::new(Code::MalformedMultipart, e.body_text()))?;
    let parts = read_parts(mp).await?;
    let hash = request_hash(&parts);
    if let Some(k) = &key {
        if let Some(row) = s.store.job_by_key(k, who.owner()).await? {
            return replay(&s, row, &hash, &headers).await;
        }
    }
    let queued = s.store.queued().await?;
    if queued >= s.config.max_queue as i64 {
        return Err(Problem::new(
            Code::QueueFull,
            format!(
                "{queued} jobs are queued, the limit is {}",
                s.config.max_queue
            ),
        )
        .retry_after(retry_after_queue(&s, queued)));
    }
    let opts = match &parts.options {
        None => SubmitOptions::default(),
        Some(b) => SubmitOptions::parse(b).map_err(|(syntax, m)| {
            if syntax {
                Problem::new(Code::OptionsNotJson, format!("options: {m}"))
            } else {
                Problem::new(Code::InvalidOptions, format!("options: {m}"))
            }
        })?,
    };
    let id = uuid::Uuid::now_v7();
    let seed_source = u64::from_le_bytes(
        uuid::Uuid::new_v4().as_bytes()[..8]
            .try_into()
            .unwrap_or([0; 8]),
    );
    let mut resolved = opts.resolve(&s.config, seed_source).map_err(|(limit, m)| {
        Problem::new(
            if limit {
                Code::LimitExceeded
            } else {
                Code::InvalidOptions
            },
            format!("options: {m}"),
        )
    })?;
    // The webhook URL: checked against the allow-list now (and again at every try).
    let webhook_url = match &opts.webhook_url {
        None => None,
        Some(u) => Some(webhooks::check_url(&s.config.webhooks, u)?.url.to_string()),
    };
    let init = resolve_init(&s, &who, &opts, parts.init.as_ref()).await?;
    // The image: the upload, or the source job's input when a resume job sends none.
    let file = match (&parts.file, &init) {
        (Some(f), _) => f.clone(),
        (None, Some((_, _, Some(src)))) => Bytes::from(
            s.blobs
                .get(&input_key(&src.id))
                .await
                .map_err(|e| Problem::internal("reading a source job's input", e))?,
        ),
        (None, _) => {
            return Err(Problem::new(
                Code::MissingFile,
                "the multipart body needs a file part with the drawing",
            ))
        }
    };
    if file.is_empty() {
        return Err(Problem::new(Code::EmptyFile, "the file part has no bytes"));
    }
    let format = image::guess_format(&file)
        .map(image_format_name)
        .map_err(|_| {
            Problem::new(
                Code::UnsupportedImageFormat,
                format!(
                    "the file is not an image in an accepted format ({})",
                    s.config.formats.join(", ")
                ),
            )
        })?;
    if !s.config.formats.iter().any(|f| f == format) {
        return Err(Problem::new(
            Code::UnsupportedImageFormat,
            format!(
                "{format} images are not accepted here; accepted: {}",
                s.config.formats.join(", ")
            ),
        ));
    }
    let (width, height) = {
        let _slot = s
            .decode_slots
            .acquire()
            .await
            .map_err(|e| Problem::internal("decode slots", e))?;
        let limits = s.config.input_limits;
        let f = file.clone();
        let r = tokio::task::spawn_blocking(move || {
            decode_image(&f, &limits).map(|g| (g.width, g.height))
        })
        .await
        .map_err(|e| Problem::internal("decoding an upload", e))?;
        r.map_err(|e| match e {
            InputError::TooLarge { .. } => Problem::new(Code::ImageTooLarge, e.to_string()),
            InputError::UnknownFormat => Problem::new(Code::UnsupportedImageFormat, e.to_string()),
            InputError::Empty { .. } | InputError::Decode(_) => {
                Problem::new(Code::ImageUndecodable, e.to_string())
            }
        })?
    };
    if !resolved.frozen_strokes.is_empty() && init.is_none() {
        return Err(Problem::new(
            Code::InvalidOptions,
            "options.frozen_strokes names strokes of a start drawing; give options.init or an init part",
        ));
    }
    let mut init_json = None;
    if let Some((d, r, _)) = init {
        if (d.width, d.height) != (width, height) {
            return Err(Problem::new(
                Code::InvalidInit,
                format!(
                    "the start drawing is {}x{} but the image is {width}x{height}",
                    d.width, d.height
                ),
            ));
        }
        d.validate()
            .and_then(|()| crate::engine::splat::budget::check(&d))
            .map_err(|m| Problem::new(Code::InvalidInit, format!("the start drawing: {m}")))?;
        for sid in &resolved.frozen_strokes {
            if !d.strokes.iter().any(|st| st.id == *sid) {
                return Err(Problem::new(
                    Code::InvalidInit,
                    format!("options.frozen_strokes: stroke {sid} is not in the start drawing"),
                ));
            }
        }
        init_json = Some(export::to_json(&d));
        resolved.init = Some(r);
    }
    let id = id.hyphenated().to_string();
    let options = serde_json::to_string(&resolved)
        .map_err(|e| Problem::internal("serialising options", e))?;
    let stored = async {
        s.blobs.put(&input_key(&id), file.to_vec()).await?;
        if let Some(j) = init_json.take() {
            s.blobs.put(&init_key(&id), j.into_bytes()).await?;
        }
        Ok::<(), std::io::Error>(())
    }
    .await;
    if let Err(e) = stored {
        let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
        return Err(Problem::internal("storing an upload", e));
    }
    let new = NewJob {
        id: id.clone(),
        options,
        input_format: format.to_string(),
        input_bytes: file.len() as i64,
        width: width as i64,
        height: height as i64,
        has_init: resolved.init.is_some(),
        max_attempts: s.config.max_attempts as i64,
        idempotency_key: key,
        request_hash: hash.clone(),
        owner: who.owner().map(str::to_string),
        webhook_url,
    };
    let inserted = s.store.insert(&new).await;
    match inserted {
        Ok(Inserted::New(evs)) => {
            s.hub.publish(&evs);
            s.wake.notify_one();
            s.metrics.inc("linesplat_jobs_submitted_total");
            tracing::info!(job = %id, format, width, height, "job accepted");
            let row = load(&s, &id).await?;
            Ok(accepted(&s, row, &headers, false).await)
        }
        Ok(Inserted::KeyTaken(row)) => {
            let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
            replay(&s, *row, &hash, &headers).await
        }
        Err(e) => {
            let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
            Err(e.into())
        }
    }
}

async fn replay(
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ListQuery {
    status: Option<String>,
    limit: Option<i64>,
    cursor: Option<String>,
}

/// `GET /v1/jobs`.
async fn list(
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
async fn get_job(
    State(s): State<AppState>,
    who: Caller,
    Path(raw): Path<String>,
) -> Result<Response, Problem> {
    let id = job_id(&raw)?;
    let row = load_for(&s, &id, &who).await?;
    Ok(Json(job_view(&row)).into_response())
}

/// `POST /v1/jobs/{id}/cancel`.
async fn cancel_job(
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
async fn delete_job(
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

/// `GET /v1/jobs/{id}/events`.
async fn job_events(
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
struct ResultQuery {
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
async fn job_result(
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
            if !super::jobs::OUTPUTS.contains(&f.as_str()) {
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

/// `GET /healthz`: the process is up.
async fn healthz() -> Response {
    Json(json!({"status": "ok"})).into_response()
}

/// `GET /readyz`: the database and the blob store answer and the service is not stopping.
async fn readyz(State(s): State<AppState>) -> Result<Response, Problem> {
    if s.shutting_down() {
        return Err(Problem::new(Code::NotReady, "the service is shutting down").retry_after(5));
    }
    if let Err(e) = s.store.ping().await {
        tracing::warn!(error = %e, "readiness: database");
        return Err(Problem::new(Code::NotReady, "the database does not answer").retry_after(5));
    }
    if let Err(e) = s.blobs.check().await {
        tracing::warn!(error = %e, "readiness: blob store");
        return Err(
            Problem::new(Code::NotReady, "the blob store cannot be written").retry_after(5),
        );
    }
    Ok(Json(json!({
        "status": "ready",
        "workers": s.config.workers,
        "busy": s.busy(),
        "renderer": s.renderer.name(),
        "time": super::clock::rfc3339(now_ms()),
    }))
    .into_response())
}

/// `GET /metrics`.
async fn metrics(State(s): State<AppState>) -> Result<Response, Problem> {
    let counts = s.store.counts().await?;
    let text = s.metrics.render(&counts, s.config.workers, s.busy());
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        text,
    )
        .into_response())
}

/// `GET /openapi.yaml`.
async fn openapi() -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/yaml"),
        )],
        OPENAPI,
    )
        .into_response()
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

    #[test]
    fn routes_are_unique() {
        let r = routes();
        let mut seen = std::collections::HashSet::new();
        for e in &r {
            assert!(seen.insert(*e), "{e:?} twice");
        }
        assert_eq!(r.len(), 11);
    }
}
