//! What both kinds of submission (an image, [`super::submit`]; a clip,
//! [`super::submit_clip`]) check and do the same way once the request is read: the options
//! against the server's limits, the webhook URL, each uploaded part (not empty, of an accepted
//! format), and at the end the blobs stored and the job row committed before the answer.
//!
//! Limits: formats are sniffed from the bytes; the declared part content type is ignored.

use super::reply::{accepted, replay};
use super::{load, AppState};
use crate::service::jobs::{ResolvedOptions, SubmitOptions};
use crate::service::problem::{Code, Problem};
use crate::service::store::{is_unavailable, Inserted, NewJob};
use crate::service::webhooks;
use crate::service::worker::{init_key, input_part_key};
use crate::service::Shared;
use axum::http::HeaderMap;
use axum::response::Response;
use bytes::Bytes;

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

/// The options resolved against the server's defaults and limits (422 over a limit or
/// invalid); `seed_source` seeds a job that names no seed.
pub(super) fn resolve_options(
    s: &Shared,
    opts: &SubmitOptions,
    seed_source: u64,
) -> Result<ResolvedOptions, Problem> {
    opts.resolve(&s.config, seed_source)
        .map_err(options_problem)
}

/// The answer to options that do not resolve: 422 `limit_exceeded` past a configured limit,
/// else 422 `invalid_options`, naming the field.
pub(super) fn options_problem((limit, m): (bool, String)) -> Problem {
    Problem::new(
        if limit {
            Code::LimitExceeded
        } else {
            Code::InvalidOptions
        },
        format!("options: {m}"),
    )
}

/// The webhook URL: checked against the allow-list now (and again at every try).
pub(super) fn check_webhook_url(
    s: &Shared,
    opts: &SubmitOptions,
) -> Result<Option<String>, Problem> {
    Ok(match &opts.webhook_url {
        None => None,
        Some(u) => Some(webhooks::check_url(&s.config.webhooks, u)?.url.to_string()),
    })
}

/// 422 for a file of no bytes.
pub(super) fn check_not_empty(file: &Bytes) -> Result<(), Problem> {
    if file.is_empty() {
        return Err(Problem::new(Code::EmptyFile, "the file part has no bytes"));
    }
    Ok(())
}

/// The image format sniffed from the bytes; 415 when it is none or not accepted here.
pub(super) fn check_format(s: &Shared, file: &Bytes) -> Result<&'static str, Problem> {
    let format = image::guess_format(file)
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
    Ok(format)
}

/// Writes the upload (each `file` part, see [`input_part_key`]; and the start drawing's JSON)
/// under `jobs/<id>/`; on a failure removes what was written and answers 500 (507 when the
/// store is full).
pub(super) async fn store_blobs(
    s: &Shared,
    id: &str,
    files: &[Bytes],
    init_json: Option<String>,
) -> Result<(), Problem> {
    let stored = async {
        for (k, file) in files.iter().enumerate() {
            s.blobs.put(&input_part_key(id, k), file.to_vec()).await?;
        }
        if let Some(j) = init_json {
            s.blobs.put(&init_key(id), j.into_bytes()).await?;
        }
        Ok::<(), std::io::Error>(())
    }
    .await;
    if stored.is_ok() {
        crate::service::crashpoint::hit("upload-stored");
    }
    if let Err(e) = stored {
        let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
        if e.kind() == std::io::ErrorKind::StorageFull {
            tracing::error!(error = %e, "storing an upload: the blob store is full");
            return Err(Problem::new(
                Code::InsufficientStorage,
                "the blob store is full; nothing was queued: try again later",
            )
            .retry_after(60));
        }
        return Err(Problem::internal("storing an upload", e));
    }
    Ok(())
}

/// Commits the queued job (its blobs are stored) and replies. A job of the same
/// Idempotency-Key committed meanwhile wins: this one's blobs are removed and that one is
/// replayed; a failed insert removes the blobs too.
pub(super) async fn commit(
    s: &AppState,
    new: &NewJob,
    headers: &HeaderMap,
    format: &str,
    width: u32,
    height: u32,
) -> Result<Response, Problem> {
    let id = &new.id;
    let inserted = s.store.insert(new).await;
    match inserted {
        Ok(Inserted::New(evs)) => {
            crate::service::crashpoint::hit("upload-committed");
            s.hub.publish(&evs);
            s.wake.notify_one();
            s.metrics.inc("linesplat_jobs_submitted_total");
            tracing::info!(job = %id, format, width, height, "job accepted");
            let row = load(s, id).await?;
            Ok(accepted(s, row, headers, false).await)
        }
        Ok(Inserted::KeyTaken(row)) => {
            let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
            replay(s, *row, &new.request_hash, headers).await
        }
        Err(e) => {
            // A lost connection may have come after the commit: keep the files then (the
            // sweeper removes them if the row never came to be), so an accepted job never
            // loses its input.
            if !is_unavailable(&e) {
                let _ = s.blobs.delete_prefix(&format!("jobs/{id}")).await;
            }
            Err(e.into())
        }
    }
}
