//! `POST /v1/jobs` for a clip: several `file` parts (stills in order), or one video or animated
//! image ([`crate::service::clip_input`]). Called by [`super::submit::submit`] after the checks
//! every submission shares (rate, quota, body, Idempotency-Key, queue, options syntax).
//!
//! Checks, in order: each part not empty (422) and of an accepted format (415: images as for
//! image jobs; a video's container must be in `--formats`), every frame decoded on the blocking
//! pool, holding a decode slot (413 past `--max-clip-frames`, `--max-clip-pixels`,
//! `--max-clip-seconds` or the per-frame pixel limits; 415 a video without FFmpeg; 422
//! undecodable, no frames or mixed frame sizes), the clip's options (422,
//! [`crate::service::jobs::SubmitOptions::resolve_clip`]) and the webhook URL (422). Only then
//! are the parts stored and the job committed, as for an image.
//!
//! Limits: a one-frame GIF is decoded here and found not to be a clip; it is then submitted as
//! an image (and decoded once more).

use super::intake::{
    check_format, check_not_empty, check_webhook_url, commit, options_problem, store_blobs,
};
use super::AppState;
use crate::service::auth::Caller;
use crate::service::clip_input::{self, ClipInfo, Source};
use crate::service::jobs::SubmitOptions;
use crate::service::problem::{Code, Problem};
use crate::service::store::NewJob;
use axum::http::HeaderMap;
use axum::response::Response;
use bytes::Bytes;

/// What [`submit_clip`] needs of the request.
pub(super) struct Submission<'a> {
    pub who: &'a Caller,
    pub headers: &'a HeaderMap,
    pub files: &'a [Bytes],
    pub opts: &'a SubmitOptions,
    pub key: Option<String>,
    pub hash: String,
    pub seed_source: u64,
}

/// Queues the clip and answers 202, or `None` when the one part is a one-frame animation (an
/// image job after all).
pub(super) async fn submit_clip(
    s: &AppState,
    sub: Submission<'_>,
) -> Result<Option<Response>, Problem> {
    let files = sub.files;
    let mut format = "";
    for (k, f) in files.iter().enumerate() {
        check_not_empty(f).map_err(|p| in_part(p, k, files.len()))?;
        let this = match clip_input::video_format(f) {
            Some(v) => {
                if !s.config.formats.iter().any(|a| a == v) {
                    return Err(Problem::new(
                        Code::UnsupportedImageFormat,
                        format!(
                            "{v} videos are not accepted here; accepted: {}",
                            s.config.formats.join(", ")
                        ),
                    ));
                }
                v
            }
            None => check_format(s, f).map_err(|p| in_part(p, k, files.len()))?,
        };
        if k == 0 {
            format = this;
        }
    }
    let decoded = {
        let _slot = s
            .decode_slots
            .acquire()
            .await
            .map_err(|e| Problem::internal("decode slots", e))?;
        let (parts, limits) = (files.to_vec(), s.config.clip_limits);
        let (ffmpeg, tmp) = (s.config.ffmpeg.clone(), s.config.data_dir.join("tmp"));
        tokio::task::spawn_blocking(move || {
            clip_input::decode(&parts, &limits, ffmpeg.as_deref(), &tmp)
                .map(|f| (f.images.len(), f.images[0].width, f.images[0].height, f.fps))
        })
        .await
        .map_err(|e| Problem::internal("decoding a clip", e))?
    };
    let source = clip_input::source_of(files);
    let (n, width, height, file_fps) = match decoded {
        Ok(d) => d,
        Err(e) => return Err(clip_input::problem(&e)),
    };
    if n == 1 && source == Source::Animation {
        return Ok(None);
    }
    let resolved = sub
        .opts
        .resolve_clip(&s.config, sub.seed_source)
        .map_err(options_problem)?;
    let webhook_url = check_webhook_url(s, sub.opts)?;
    let info = ClipInfo {
        frames: n,
        fps: resolved.fps.or(file_fps),
        parts: files.len(),
        source,
    };
    let id = uuid::Uuid::now_v7().hyphenated().to_string();
    let options = serde_json::to_string(&resolved)
        .map_err(|e| Problem::internal("serialising options", e))?;
    let clip =
        serde_json::to_string(&info).map_err(|e| Problem::internal("serialising a clip", e))?;
    store_blobs(s, &id, files, None).await?;
    let new = NewJob {
        id,
        options,
        input_format: format.to_string(),
        input_bytes: files.iter().map(|f| f.len() as i64).sum(),
        width: i64::from(width),
        height: i64::from(height),
        has_init: false,
        max_attempts: s.config.max_attempts as i64,
        idempotency_key: sub.key,
        request_hash: sub.hash,
        owner: sub.who.owner().map(str::to_string),
        webhook_url,
        clip: Some(clip),
    };
    commit(s, &new, sub.headers, format, width, height)
        .await
        .map(Some)
}

/// A part's problem, naming the part when there are several.
fn in_part(mut p: Problem, k: usize, parts: usize) -> Problem {
    if parts > 1 {
        p.detail = format!("file part {k}: {}", p.detail);
    }
    p
}
