//! `POST /v1/jobs`: a submission, checked in order of cost, then stored, queued and answered.
//!
//! Owns the handler [`submit`] and each of its checks, run in this order (the first that
//! fails answers): shutdown (503, [`check_running`]), rate limit (429, [`check_rate`]), the
//! key's quota of active jobs (429, [`check_quota`]), content type (415,
//! [`check_content_type`]), declared length (413, [`check_declared_length`]), the
//! Idempotency-Key header (400, [`idempotency_key`]), the multipart body (400 malformed, 413
//! over the limit, 422 an unknown part, 408 a pause longer than the body timeout;
//! [`read_parts`]), a known Idempotency-Key (a replay, or 422 with another body, see
//! [`super::reply`]), queue length (503, [`check_queue`]); a clip (several `file` parts, a
//! video or an animation) goes on in [`super::submit_clip`] from here. Then the
//! options (400/422, [`parse_options`], [`resolve_options`]), the webhook URL (422: not
//! http, its host not on the allow-list, or webhooks not configured; [`check_webhook_url`]),
//! the start drawing (422, [`super::init::resolve_init`]), the file (422 missing or empty,
//! 415 not an accepted format, 413 over the pixel or side limit read from the header, 422
//! undecodable after a full decode; [`the_file`], [`check_not_empty`], [`check_format`],
//! [`decode_size`]), and the start drawing against the image (422,
//! [`super::init::check_start_drawing`]). Only then are blobs written ([`store_blobs`]; 507
//! when the store is full) and the job row committed ([`commit`]), and only then is 202 sent.
//!
//! Behaviour: the request hash that tells an idempotent replay from a reused key covers the
//! parts (name, presence, length, bytes; every `file` part in order), not the headers. Full decodes run on the
//! blocking pool, at most `decode_slots` at once.
//!
//! Limits: the whole body is read into memory (bounded by `--max-upload-bytes`).

use super::init::{check_start_drawing, resolve_init, StartDrawing};
use super::intake::{
    check_format, check_not_empty, check_webhook_url, commit, resolve_options, store_blobs,
};
use super::reply::replay;
use super::AppState;
use crate::engine::input::{decode_image, InputError};
use crate::service::auth::Caller;
use crate::service::jobs::SubmitOptions;
use crate::service::problem::{Code, Problem};
use crate::service::store::NewJob;
use crate::service::worker::input_key;
use crate::service::Shared;
use axum::extract::multipart::MultipartRejection;
use axum::extract::{ConnectInfo, Multipart, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::Response;
use bytes::Bytes;
use sha2::{Digest, Sha256};
use std::net::SocketAddr;
use std::time::Duration;

/// `POST /v1/jobs`.
pub(super) async fn submit(
    State(s): State<AppState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    who: Caller,
    headers: HeaderMap,
    mp: Result<Multipart, MultipartRejection>,
) -> Result<Response, Problem> {
    check_running(&s)?;
    check_rate(&s, &who, peer)?;
    check_quota(&s, &who).await?;
    check_content_type(&headers)?;
    check_declared_length(&s, &headers)?;
    let key = idempotency_key(&headers)?;
    let mp = mp.map_err(|e| Problem::new(Code::MalformedMultipart, e.body_text()))?;
    let parts = read_parts(mp, s.config.body_timeout).await?;
    let hash = request_hash(&parts);
    if let Some(k) = &key {
        if let Some(row) = s.store.job_by_key(k, who.owner()).await? {
            return replay(&s, row, &hash, &headers).await;
        }
    }
    check_queue(&s).await?;
    let opts = parse_options(parts.options.as_ref())?;
    let id = uuid::Uuid::now_v7();
    let seed_source = u64::from_le_bytes(
        uuid::Uuid::new_v4().as_bytes()[..8]
            .try_into()
            .unwrap_or([0; 8]),
    );
    if crate::service::clip_input::may_be_clip(&parts.files) {
        let sub = super::submit_clip::Submission {
            who: &who,
            headers: &headers,
            files: &parts.files,
            opts: &opts,
            key: key.clone(),
            hash: hash.clone(),
            seed_source,
        };
        if let Some(r) = super::submit_clip::submit_clip(&s, sub).await? {
            return Ok(r);
        }
    }
    let mut resolved = resolve_options(&s, &opts, seed_source)?;
    let webhook_url = check_webhook_url(&s, &opts)?;
    let init = resolve_init(&s, &who, &opts, parts.init.as_ref()).await?;
    let file = the_file(&s, &parts, &init).await?;
    check_not_empty(&file)?;
    let format = check_format(&s, &file)?;
    let (width, height) = decode_size(&s, &file).await?;
    let init_json = check_start_drawing(&mut resolved, init, width, height)?;
    let id = id.hyphenated().to_string();
    let options = serde_json::to_string(&resolved)
        .map_err(|e| Problem::internal("serialising options", e))?;
    store_blobs(&s, &id, std::slice::from_ref(&file), init_json).await?;
    let new = NewJob {
        id,
        options,
        input_format: format.to_string(),
        input_bytes: file.len() as i64,
        width: width as i64,
        height: height as i64,
        has_init: resolved.init.is_some(),
        max_attempts: s.config.max_attempts as i64,
        idempotency_key: key,
        request_hash: hash,
        owner: who.owner().map(str::to_string),
        webhook_url,
        clip: None,
    };
    commit(&s, &new, &headers, format, width, height).await
}

/// 503 once shutdown has begun.
fn check_running(s: &Shared) -> Result<(), Problem> {
    if s.shutting_down() {
        return Err(
            Problem::new(Code::ShuttingDown, "the service is shutting down").retry_after(5),
        );
    }
    Ok(())
}

/// 429 over the rate limit: per address with authentication off, per key (its own limit or
/// the server's) with it on. Takes a token when it passes.
fn check_rate(s: &Shared, who: &Caller, peer: SocketAddr) -> Result<(), Problem> {
    let limited = match who {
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
    Ok(())
}

/// 429 when the caller's key has its quota of queued and running jobs.
async fn check_quota(s: &Shared, who: &Caller) -> Result<(), Problem> {
    if let Caller::Key(k) = who {
        if let Some(max) = k.max_active {
            let active = s.store.active_of(&k.id).await?;
            if active >= max {
                return Err(Problem::new(
                    Code::QuotaExceeded,
                    format!("this API key has {active} queued or running jobs; its quota is {max}"),
                )
                .retry_after(retry_after_queue(s, active)));
            }
        }
    }
    Ok(())
}

/// 415 unless the request says it is `multipart/form-data`.
fn check_content_type(headers: &HeaderMap) -> Result<(), Problem> {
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
    Ok(())
}

/// 413 when `Content-Length` is over the upload limit (before the body is read).
fn check_declared_length(s: &Shared, headers: &HeaderMap) -> Result<(), Problem> {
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
    Ok(())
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

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The parts of a submission.
#[derive(Default)]
struct Parts {
    /// The `file` parts in order: one image, one video or animation, or several stills of a
    /// clip.
    files: Vec<Bytes>,
    options: Option<Bytes>,
    init: Option<Bytes>,
}

/// `step`, or 408 when the body pauses longer than `wait` (a slow or stalled upload).
async fn timed<T>(
    wait: Duration,
    step: impl std::future::Future<Output = Result<T, axum::extract::multipart::MultipartError>>,
) -> Result<T, Problem> {
    match tokio::time::timeout(wait, step).await {
        Ok(r) => r.map_err(multipart_problem),
        Err(_) => Err(Problem::new(
            Code::BodyTimeout,
            format!(
                "the request body paused for more than {} s (--body-timeout-seconds)",
                wait.as_secs_f64()
            ),
        )),
    }
}

/// One part's bytes, with [`timed`] pieces.
async fn read_field(
    field: &mut axum::extract::multipart::Field<'_>,
    wait: Duration,
) -> Result<Bytes, Problem> {
    let mut buf = bytes::BytesMut::new();
    while let Some(chunk) = timed(wait, field.chunk()).await? {
        buf.extend_from_slice(&chunk);
    }
    Ok(buf.freeze())
}

/// The parts, read piece by piece so that a pause longer than `wait` ends the upload.
async fn read_parts(mut mp: Multipart, wait: Duration) -> Result<Parts, Problem> {
    let mut p = Parts::default();
    while let Some(mut field) = timed(wait, mp.next_field()).await? {
        let name = field.name().unwrap_or("").to_string();
        let slot = match name.as_str() {
            "file" => {
                let b = read_field(&mut field, wait).await?;
                p.files.push(b);
                continue;
            }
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
        *slot = Some(read_field(&mut field, wait).await?);
    }
    Ok(p)
}

fn request_hash(p: &Parts) -> String {
    let mut h = Sha256::new();
    // A body of one file part hashes as it did before clips took several.
    let first = p.files.first().cloned();
    let rest = p.files.iter().skip(1).map(|f| ("file", Some(f.clone())));
    for (name, part) in [
        ("file", first),
        ("options", p.options.clone()),
        ("init", p.init.clone()),
    ]
    .into_iter()
    .chain(rest)
    {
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

/// 503 when the queue is full, with a Retry-After from how fast it drains.
async fn check_queue(s: &Shared) -> Result<(), Problem> {
    let queued = s.store.queued().await?;
    if queued >= s.config.max_queue as i64 {
        return Err(Problem::new(
            Code::QueueFull,
            format!(
                "{queued} jobs are queued, the limit is {}",
                s.config.max_queue
            ),
        )
        .retry_after(retry_after_queue(s, queued)));
    }
    Ok(())
}

/// The `options` part parsed (400 not JSON, 422 not valid options); defaults without one.
fn parse_options(raw: Option<&Bytes>) -> Result<SubmitOptions, Problem> {
    Ok(match raw {
        None => SubmitOptions::default(),
        Some(b) => SubmitOptions::parse(b).map_err(|(syntax, m)| {
            if syntax {
                Problem::new(Code::OptionsNotJson, format!("options: {m}"))
            } else {
                Problem::new(Code::InvalidOptions, format!("options: {m}"))
            }
        })?,
    })
}

/// The image: the upload, or the source job's input when a resume job sends none (422
/// when there is neither).
async fn the_file(
    s: &Shared,
    parts: &Parts,
    init: &Option<StartDrawing>,
) -> Result<Bytes, Problem> {
    Ok(match (parts.files.first(), init) {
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
    })
}

/// The image's size after a full decode on the blocking pool, holding a decode slot: 413
/// over the pixel or side limit (read from the header, before decoding), 415 an unknown
/// format, 422 undecodable or empty.
async fn decode_size(s: &Shared, file: &Bytes) -> Result<(u32, u32), Problem> {
    let _slot = s
        .decode_slots
        .acquire()
        .await
        .map_err(|e| Problem::internal("decode slots", e))?;
    let limits = s.config.input_limits;
    let f = file.clone();
    let r =
        tokio::task::spawn_blocking(move || decode_image(&f, &limits).map(|g| (g.width, g.height)))
            .await
            .map_err(|e| Problem::internal("decoding an upload", e))?;
    r.map_err(|e| match e {
        InputError::TooLarge { .. } => Problem::new(Code::ImageTooLarge, e.to_string()),
        InputError::UnknownFormat => Problem::new(Code::UnsupportedImageFormat, e.to_string()),
        InputError::Empty { .. } | InputError::Decode(_) => {
            Problem::new(Code::ImageUndecodable, e.to_string())
        }
    })
}
