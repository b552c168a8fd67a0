//! What a job is to the API: the options a client sends ([`SubmitOptions`], the `options`
//! multipart part), the options resolved and stored with the job ([`ResolvedOptions`], the
//! seed always filled in), the metrics of a finished fit, and the job resource JSON
//! ([`job_view`]: `kind` is `clip` for a clip job, whose `input` adds its frames, rate, parts
//! and source). A clip job's options are resolved by [`SubmitOptions::resolve_clip`].
//!
//! Options are checked completely at submission (unknown fields, values, the configured
//! limits), so a job that is accepted can run; the messages name the field at fault.
//!
//! `webhook_url` is checked against the allow-list by the submit handler (it needs the
//! server's webhook settings), not here, and is stored apart from the resolved options.
//!
//! Limits: options are JSON only (no form fields); `iterations` caps each stage, as in the CLI.

use super::clock::rfc3339;
use super::config::Config;
use super::store::JobRow;
use crate::engine::fit::StopReason;
use crate::engine::pipeline::{GroupFreeze, ModeChoice, Report, VectorizeOptions};
use crate::engine::Drawing;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::time::Duration;

/// Output formats a job can store.
pub const OUTPUTS: &[&str] = &["svg", "json", "brush"];
/// Output formats a clip job can store: the clip (linesplat-clip JSON, from which each frame's
/// drawing is served) and its animated SVG.
pub const CLIP_OUTPUTS: &[&str] = &["clip", "svg"];

/// The `options` part of a submission.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubmitOptions {
    /// `auto` (default), `clean` or `textured`.
    pub mode: Option<String>,
    /// Iteration cap per stage (0: initialisation only).
    pub iterations: Option<u32>,
    /// Seconds.
    pub time_limit: Option<f64>,
    pub seed: Option<u64>,
    /// `"points,width"` or `["points", "width"]`.
    pub freeze: Option<FreezeSpec>,
    pub frozen_strokes: Option<Vec<u64>>,
    /// Iterations each stroke keeps its sample layout (default 1: laid out every iteration;
    /// as the CLI's `--relayout-every`).
    pub relayout_every: Option<u32>,
    /// Highest degree of the width polynomial on clean input (0-8; default
    /// [`crate::engine::fit::CLEAN_WIDTH_DEGREE`]; 0: one width per stroke; as the CLI's
    /// `--width-degree`).
    pub width_degree: Option<u32>,
    /// Fit a large drawing at its own resolution, not halved first (as the CLI's
    /// `--full-resolution`).
    pub full_resolution: Option<bool>,
    pub init: Option<InitSpec>,
    pub outputs: Option<Vec<String>>,
    /// Where the job resource is POSTed when the job ends (see [`super::webhooks`]).
    pub webhook_url: Option<String>,
    /// Clip jobs: frames a second, over the file's own rate (stills have none: the animated SVG
    /// then plays at [`crate::engine::clip::svg::DEFAULT_FPS`]).
    pub fps: Option<f64>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum FreezeSpec {
    List(Vec<String>),
    Text(String),
}

/// Where a resume job starts: a finished job's result, or a drawing given inline.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitSpec {
    pub job: Option<String>,
    /// A drawing as linesplat JSON v1 (an object).
    pub drawing: Option<Value>,
}

/// Where the start drawing of a job came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolvedInit {
    /// `job` (a finished job's result) or `drawing` (uploaded).
    pub source: String,
    pub job: Option<String>,
    pub strokes: usize,
}

/// Options as stored with the job and shown by the API.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolvedOptions {
    pub mode: String,
    pub iterations: Option<u32>,
    /// Seconds.
    pub time_limit: f64,
    pub seed: u64,
    pub freeze: Vec<String>,
    pub frozen_strokes: Vec<u64>,
    /// At least 1 (jobs stored before the option existed read as 1, what they ran with).
    #[serde(default = "one")]
    pub relayout_every: u32,
    /// 0-8 (jobs stored before the option existed read as 0: one width per stroke, what they
    /// ran with).
    #[serde(default)]
    pub width_degree: u32,
    /// Jobs stored before the option existed read as false.
    #[serde(default)]
    pub full_resolution: bool,
    pub init: Option<ResolvedInit>,
    pub outputs: Vec<String>,
    /// Clip jobs: the `fps` asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
}

fn one() -> u32 {
    1
}

impl SubmitOptions {
    /// Parses the `options` part; `Err((is_syntax, message))`.
    pub fn parse(bytes: &[u8]) -> Result<SubmitOptions, (bool, String)> {
        let v: Value = serde_json::from_slice(bytes).map_err(|e| (true, e.to_string()))?;
        if !v.is_object() {
            return Err((false, "options must be a JSON object".into()));
        }
        // (With the field's path: serde alone says "invalid type" without naming it.)
        serde_path_to_error::deserialize(v).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            if path == "." {
                (false, inner.to_string())
            } else {
                (false, format!("{path}: {inner}"))
            }
        })
    }

    /// Checks values and limits and fills in the defaults (the seed from `seed_source`).
    /// `Err((is_limit, message))`.
    pub fn resolve(
        &self,
        cfg: &Config,
        seed_source: u64,
    ) -> Result<ResolvedOptions, (bool, String)> {
        if self.fps.is_some() {
            return Err((
                false,
                "fps: only a clip job (a video, an animation or several file parts) has a frame rate"
                    .into(),
            ));
        }
        let mode = self.mode.clone().unwrap_or_else(|| "auto".into());
        mode.parse::<ModeChoice>()
            .map_err(|e| (false, format!("mode: {e}")))?;
        if let Some(n) = self.iterations {
            if n > cfg.max_iterations {
                return Err((
                    true,
                    format!(
                        "iterations: {n} is over this service's limit of {}",
                        cfg.max_iterations
                    ),
                ));
            }
        }
        let max = cfg.max_job_time.as_secs_f64();
        let time_limit = match self.time_limit {
            None => max,
            Some(t) if !t.is_finite() || t <= 0.0 => {
                return Err((
                    false,
                    format!("time_limit: {t} is not a positive number of seconds"),
                ))
            }
            Some(t) if t > max => {
                return Err((
                    true,
                    format!("time_limit: {t} s is over this service's limit of {max} s"),
                ))
            }
            Some(t) => t,
        };
        let freeze_text = match &self.freeze {
            None => String::new(),
            Some(FreezeSpec::Text(s)) => s.clone(),
            Some(FreezeSpec::List(l)) => l.join(","),
        };
        let g: GroupFreeze = freeze_text
            .parse()
            .map_err(|e| (false, format!("freeze: {e}")))?;
        let mut freeze = Vec::new();
        for (on, name) in [
            (g.points, "points"),
            (g.width, "width"),
            (g.texture, "texture"),
        ] {
            if on {
                freeze.push(name.to_string());
            }
        }
        let mut outputs: Vec<String> = match &self.outputs {
            None => OUTPUTS.iter().map(|s| s.to_string()).collect(),
            Some(o) => o.clone(),
        };
        for o in &outputs {
            if !OUTPUTS.contains(&o.as_str()) {
                return Err((
                    false,
                    format!("outputs: unknown format {o:?}; expected svg, json or brush"),
                ));
            }
        }
        outputs.sort_by_key(|o| OUTPUTS.iter().position(|x| x == o));
        outputs.dedup();
        if !outputs.iter().any(|o| o == "svg" || o == "json") {
            return Err((
                false,
                "outputs: needs svg or json (a drawing to resume from)".into(),
            ));
        }
        let frozen_strokes = self.frozen_strokes.clone().unwrap_or_default();
        let relayout_every = match self.relayout_every {
            None => 1,
            Some(0) => {
                return Err((
                    false,
                    "relayout_every: 0 is not a number of iterations (at least 1)".into(),
                ))
            }
            Some(k) => k,
        };
        let width_degree = match self.width_degree {
            None => crate::engine::fit::CLEAN_WIDTH_DEGREE as u32,
            Some(n) if n as usize <= crate::engine::init::width_fit::MAX_WIDTH_DEGREE => n,
            Some(n) => {
                return Err((
                    false,
                    format!(
                        "width_degree: {n} is above the highest degree fitted ({})",
                        crate::engine::init::width_fit::MAX_WIDTH_DEGREE
                    ),
                ))
            }
        };
        if let Some(init) = &self.init {
            match (&init.job, &init.drawing) {
                (Some(_), Some(_)) | (None, None) => {
                    return Err((false, "init: give exactly one of job or drawing".into()))
                }
                _ => {}
            }
        }
        Ok(ResolvedOptions {
            mode,
            iterations: self.iterations,
            time_limit,
            seed: self.seed.unwrap_or(seed_source & ((1 << 53) - 1)),
            freeze,
            frozen_strokes,
            relayout_every,
            width_degree,
            full_resolution: self.full_resolution.unwrap_or(false),
            init: None,
            outputs,
            fps: None,
        })
    }

    /// As [`SubmitOptions::resolve`], for a clip job: outputs among [`CLIP_OUTPUTS`] (both by
    /// default, `clip` always), `fps` checked; resuming (`init`) and held strokes
    /// (`freeze`, `frozen_strokes`) are refused, since clip jobs do not resume yet.
    pub fn resolve_clip(
        &self,
        cfg: &Config,
        seed_source: u64,
    ) -> Result<ResolvedOptions, (bool, String)> {
        for (given, name) in [
            (self.init.is_some(), "init"),
            (self.freeze.is_some(), "freeze"),
            (self.frozen_strokes.is_some(), "frozen_strokes"),
        ] {
            if given {
                return Err((
                    false,
                    format!(
                        "{name}: clip jobs do not resume or hold strokes yet; fit an edited clip \
                         again with `linesplat video --init CLIP.json`"
                    ),
                ));
            }
        }
        let mut outputs: Vec<String> = match &self.outputs {
            None => CLIP_OUTPUTS.iter().map(|s| s.to_string()).collect(),
            Some(o) => o.clone(),
        };
        for o in &outputs {
            if !CLIP_OUTPUTS.contains(&o.as_str()) {
                return Err((
                    false,
                    format!("outputs: {o:?} is not a clip job's output; expected clip and svg"),
                ));
            }
        }
        if !outputs.iter().any(|o| o == "clip") {
            return Err((
                false,
                "outputs: a clip job always stores clip (its frames are served from it)".into(),
            ));
        }
        outputs.sort_by_key(|o| CLIP_OUTPUTS.iter().position(|x| x == o));
        outputs.dedup();
        if let Some(r) = self.fps {
            if !(r.is_finite() && r > 0.0 && r <= 1000.0) {
                return Err((false, format!("fps: {r}: expected a rate in (0, 1000]")));
            }
        }
        let plain = SubmitOptions {
            outputs: None,
            fps: None,
            ..self.clone()
        };
        let mut r = plain.resolve(cfg, seed_source)?;
        r.outputs = outputs;
        r.fps = self.fps;
        Ok(r)
    }
}

impl ResolvedOptions {
    /// The pipeline's options, starting from `init` when the job resumes.
    pub fn to_vectorize(&self, init: Option<Drawing>) -> VectorizeOptions {
        VectorizeOptions {
            mode: self.mode.parse().unwrap_or_default(),
            iterations: self.iterations,
            time_limit: Duration::try_from_secs_f64(self.time_limit).ok(),
            seed: self.seed,
            freeze: self.freeze.join(",").parse().unwrap_or_default(),
            frozen_strokes: self.frozen_strokes.clone(),
            relayout_every: Some(self.relayout_every),
            width_degree: Some(self.width_degree as usize),
            full_resolution: self.full_resolution,
            init,
            ..VectorizeOptions::default()
        }
    }
}

fn finite(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// Stop reason as the API names it.
pub fn stop_str(s: StopReason) -> &'static str {
    match s {
        StopReason::Done => "done",
        StopReason::TimeLimit => "time_limit",
        StopReason::Cancelled => "canceled",
    }
}

/// Metrics of a finished (or stopped) fit, for the job resource.
pub fn metrics_json(r: &Report, attempt: i64, queue_ms: i64) -> Value {
    json!({
        "mode": r.mode.as_str(),
        "strokes": r.strokes,
        "psnr": finite(r.psnr),
        "iterations": { "geometry": r.fit.iterations[0], "texture": r.fit.iterations[1] },
        "initial_loss": finite(r.fit.initial_loss),
        "loss": finite(r.fit.loss),
        "pruned": r.fit.pruned,
        "added": r.fit.added,
        "removed_points": r.fit.removed_points,
        "stopped": stop_str(r.fit.stopped),
        "fit_seconds": r.fit.elapsed.as_secs_f64(),
        "seconds": r.elapsed.as_secs_f64(),
        "queue_seconds": queue_ms as f64 / 1000.0,
        "attempt": attempt,
        "init": r.init.as_ref().map(|i| json!({
            "strokes": i.strokes,
            "textured": i.textured,
            "ink": finite(i.ink),
            "paper": finite(i.paper),
            "typical_width": finite(i.typical_width),
            "cues": i.cues,
        })),
    })
}

fn parse_json(s: &Option<String>) -> Value {
    s.as_deref()
        .and_then(|t| serde_json::from_str(t).ok())
        .unwrap_or(Value::Null)
}

/// The `webhook` field of the job resource: `null` without a webhook; its status is
/// `waiting` until the job ends, then `pending`, `delivered` or `failed`.
fn webhook_view(j: &JobRow) -> Value {
    let Some(url) = &j.webhook_url else {
        return Value::Null;
    };
    let status = j.webhook_status.as_deref().unwrap_or("waiting");
    json!({
        "url": url,
        "status": status,
        "attempts": j.webhook_attempts,
        "last_error": j.webhook_last_error,
        "next_attempt_at": (status == "pending").then_some(j.webhook_due_at).flatten().map(rfc3339),
        "delivered_at": j.webhook_delivered_at.map(rfc3339),
    })
}

/// The job resource.
pub fn job_view(j: &JobRow) -> Value {
    let base = format!("/v1/jobs/{}", j.id);
    let formats: Vec<String> = j
        .results
        .as_deref()
        .and_then(|r| serde_json::from_str(r).ok())
        .unwrap_or_default();
    let results: serde_json::Map<String, Value> = formats
        .iter()
        .map(|f| (f.clone(), json!(format!("{base}/result?format={f}"))))
        .collect();
    let clip: Option<super::clip_input::ClipInfo> =
        j.clip.as_deref().and_then(|c| serde_json::from_str(c).ok());
    let error = match (&j.error_code, &j.error_detail) {
        (Some(c), d) => json!({"code": c, "detail": d.clone().unwrap_or_default()}),
        _ => Value::Null,
    };
    let mut input = json!({
        "format": j.input_format,
        "bytes": j.input_bytes,
        "width": j.width,
        "height": j.height,
    });
    let mut links = json!({
        "self": base,
        "events": format!("{base}/events"),
        "cancel": format!("{base}/cancel"),
        "results": results,
    });
    if let Some(c) = &clip {
        input["frames"] = json!(c.frames);
        input["fps"] = json!(c.fps);
        input["parts"] = json!(c.parts);
        input["source"] = json!(c.source);
        if j.status == "succeeded" {
            links["frame"] = json!({
                "json": format!("{base}/result?format=json&frame={{n}}"),
                "svg": format!("{base}/result?format=svg&frame={{n}}"),
            });
        }
    }
    json!({
        "id": j.id,
        "kind": if clip.is_some() { "clip" } else { "image" },
        "status": j.status,
        "created_at": rfc3339(j.created_at),
        "started_at": j.started_at.map(rfc3339),
        "finished_at": j.finished_at.map(rfc3339),
        "expires_at": j.expires_at.map(rfc3339),
        "attempts": j.attempts,
        "max_attempts": j.max_attempts,
        "cancel_requested": j.cancel_requested,
        "input": input,
        "options": parse_json(&Some(j.options.clone())),
        "progress": parse_json(&j.progress),
        "metrics": parse_json(&j.metrics),
        "error": error,
        "webhook": webhook_view(j),
        "links": links,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::for_dir("/tmp/unused").unwrap()
    }

    #[test]
    fn defaults_fill_seed_time_and_outputs() {
        let o = SubmitOptions::parse(b"{}").unwrap();
        let r = o.resolve(&cfg(), u64::MAX).unwrap();
        assert_eq!(r.mode, "auto");
        assert_eq!(r.seed, (1 << 53) - 1);
        assert_eq!(r.time_limit, 600.0);
        assert_eq!(r.outputs, vec!["svg", "json", "brush"]);
        assert_eq!(r.relayout_every, 1);
        let v = r.to_vectorize(None);
        assert_eq!(v.seed, (1 << 53) - 1);
        assert_eq!(v.relayout_every, Some(1));
        assert_eq!(v.time_limit, Some(Duration::from_secs(600)));
        assert_eq!(
            r.width_degree,
            crate::engine::fit::CLEAN_WIDTH_DEGREE as u32
        );
        assert_eq!(v.width_degree, Some(crate::engine::fit::CLEAN_WIDTH_DEGREE));
        // A stored job from before the option read back: the constant width it ran with.
        let mut old = serde_json::to_value(&r).unwrap();
        old.as_object_mut().unwrap().remove("width_degree");
        let old: ResolvedOptions = serde_json::from_value(old).unwrap();
        assert_eq!(old.width_degree, 0);
        let r = SubmitOptions::parse(br#"{"width_degree": 0}"#)
            .unwrap()
            .resolve(&cfg(), 1)
            .unwrap();
        assert_eq!(r.to_vectorize(None).width_degree, Some(0));
        // Large drawings are halved unless asked otherwise; older jobs read as halved.
        assert!(!v.full_resolution);
        let r = SubmitOptions::parse(br#"{"full_resolution": true}"#)
            .unwrap()
            .resolve(&cfg(), 1)
            .unwrap();
        assert!(r.full_resolution && r.to_vectorize(None).full_resolution);
        let mut old = serde_json::to_value(&r).unwrap();
        old.as_object_mut().unwrap().remove("full_resolution");
        let old: ResolvedOptions = serde_json::from_value(old).unwrap();
        assert!(!old.full_resolution);
        assert!(SubmitOptions::parse(br#"{"full_resolution": "yes"}"#)
            .unwrap_err()
            .1
            .contains("full_resolution"));
    }

    #[test]
    fn values_are_checked_and_named() {
        let c = cfg();
        let bad = |s: &str| {
            SubmitOptions::parse(s.as_bytes())
                .and_then(|o| o.resolve(&c, 1))
                .unwrap_err()
        };
        assert!(bad("{").0, "syntax");
        assert!(bad(r#"{"colour": 1}"#).1.contains("colour"));
        assert!(bad(r#"{"mode": "fuzzy"}"#).1.starts_with("mode:"));
        assert!(bad(r#"{"freeze": "points,hue"}"#).1.contains("hue"));
        assert!(bad(r#"{"iterations": 999999}"#).0, "a limit");
        assert!(bad(r#"{"time_limit": -1}"#).1.starts_with("time_limit"));
        assert!(bad(r#"{"outputs": ["brush"]}"#).1.contains("svg or json"));
        assert!(bad(r#"{"init": {}}"#).1.contains("exactly one"));
        assert!(bad("[1]").1.contains("object"));
        assert!(bad(r#"{"width_degree": 9}"#).1.starts_with("width_degree:"));
        assert!(bad(r#"{"width_degree": -1}"#).1.contains("width_degree"));
        assert!(bad(r#"{"relayout_every": 0}"#)
            .1
            .starts_with("relayout_every:"));
        assert!(bad(r#"{"relayout_every": -2}"#)
            .1
            .contains("relayout_every"));
        let r = SubmitOptions::parse(
            br#"{"freeze": ["width", "points"], "seed": 7, "outputs": ["json", "svg", "json"]}"#,
        )
        .unwrap()
        .resolve(&c, 1)
        .unwrap();
        assert_eq!(r.freeze, vec!["points", "width"]);
        assert_eq!(r.seed, 7);
        assert_eq!(r.outputs, vec!["svg", "json"]);
        assert!(r.to_vectorize(None).freeze.points);
        let r = SubmitOptions::parse(br#"{"relayout_every": 4}"#)
            .unwrap()
            .resolve(&c, 1)
            .unwrap();
        assert_eq!(r.to_vectorize(None).relayout_every, Some(4));
    }

    /// Options stored before `relayout_every` existed still load, as what they ran with.
    #[test]
    fn stored_options_without_relayout_every_load() {
        let r = SubmitOptions::parse(b"{}")
            .unwrap()
            .resolve(&cfg(), 3)
            .unwrap();
        let mut v = serde_json::to_value(&r).unwrap();
        v.as_object_mut().unwrap().remove("relayout_every");
        let back: ResolvedOptions = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
    }
}
