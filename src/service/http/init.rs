//! The start drawing of a submission: given as the `init` part, as `options.init.drawing`,
//! or as `options.init.job` (resume: the drawing a succeeded job stored, and its input image
//! when the submission sends no file).
//!
//! Owns [`resolve_init`] (which source, read and parsed; 422, before the image is looked
//! at) and [`check_start_drawing`] (once the image's size is known: the drawing's size, its
//! validity and stroke budget, and that every `options.frozen_strokes` id is in it).
//!
//! Behaviour: every failure is 422 `invalid_init` except giving both an init part and
//! `options.init` (422 `invalid_options`) and `frozen_strokes` without a start drawing
//! (`invalid_options`). A resume source must be visible to the caller (another key's job
//! reads as missing) and have succeeded; its json result is preferred to its svg.
//!
//! Limits: the drawing is held in memory whole (it is bounded by the upload limit).

use crate::engine::export;
use crate::engine::Drawing;
use crate::service::auth::Caller;
use crate::service::jobs::{ResolvedInit, ResolvedOptions, SubmitOptions};
use crate::service::problem::{Code, Problem};
use crate::service::store::JobRow;
use crate::service::worker::result_key;
use crate::service::Shared;
use bytes::Bytes;

/// A resolved start drawing: the drawing, what it is (stored with the job's options), and
/// the source job of a resume.
pub(super) type StartDrawing = (Drawing, ResolvedInit, Option<JobRow>);

/// Resolves the start drawing: `(drawing, what it is, the source job)`.
pub(super) async fn resolve_init(
    s: &Shared,
    who: &Caller,
    opts: &SubmitOptions,
    init_part: Option<&Bytes>,
) -> Result<Option<StartDrawing>, Problem> {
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

/// Checks the start drawing against the image (`width` x `height`) and the options' frozen
/// strokes; records what it is in `resolved` and returns it as JSON for the blob store.
pub(super) fn check_start_drawing(
    resolved: &mut ResolvedOptions,
    init: Option<StartDrawing>,
    width: u32,
    height: u32,
) -> Result<Option<String>, Problem> {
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
    Ok(init_json)
}
