//! Fitting a clip, frame after frame: the first frame is vectorized as the reference; each
//! next frame starts from the last one's strokes carried onto its ink by the tracker
//! ([`super::track::carry`]) and is fitted with the topology frozen (no stroke added, split or
//! pruned; widths, textures and levels held), so every stroke keeps its id through the clip.
//!
//! Visibility: a stroke whose carried samples find ink under less than [`VISIBLE_COVERAGE`] of
//! their length is hidden in that frame (and left out of its fit); it keeps its last position
//! and shows again where its ink comes back. New strokes: where a frame's ink lies farther than
//! `new_stroke_distance` from every tracked stroke over more than [`NEW_INK_PIXELS`] pixels,
//! the frame becomes a keyframe: it is vectorized, and its strokes whose mean distance to the
//! tracked strokes' rendering exceeds that distance join the clip with new ids, hidden in the
//! frames before.
//!
//! Limits: this is the sequential part of paper §4; its joint fit of every frame under the mean
//! loss (eq. 14, with the temporal smoothness terms) and its keyframes chosen by the highest
//! error after a first pass are not built. A wall-clock limit stops fitting; frames after it
//! are carried by the tracker alone, so no frame is lost.

use super::frames::Frames;
use super::track::{self, carry, ink_coverage, nearest_ink};
use super::{Clip, ClipFrame, Track};
use crate::engine::fit::{self, FitOptions, Mode, Progress};
use crate::engine::metrics;
use crate::engine::pipeline::{self, VectorizeError, VectorizeOptions};
use crate::engine::render::{GrayImage, Renderer};
use crate::engine::stroke::{Drawing, Stroke, StrokeId};
use kurbo::Point;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Iteration cap of each tracked frame's fit.
pub const TRACK_ITERATIONS: u32 = 80;
/// Least share of a stroke's length on ink for it to show in a frame.
pub const VISIBLE_COVERAGE: f64 = 0.6;
/// Least count of a frame's ink pixels far from every tracked stroke that makes it a keyframe.
pub const NEW_INK_PIXELS: usize = 40;
/// Default of [`ClipOptions::new_stroke_distance`], px (the paper's d_min).
pub const NEW_STROKE_DISTANCE: f64 = 3.0;

/// How strokes get from one frame to the next before the frame's fit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Tracker {
    /// [`track::carry`]: matched to the next frame's ink.
    #[default]
    Geometric,
    /// Not moved: the last frame's strokes as they are (the simplest alternative, kept for
    /// the comparison in docs/benchmarks.md).
    Unmoved,
}

impl std::str::FromStr for Tracker {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "geometric" => Ok(Tracker::Geometric),
            "unmoved" => Ok(Tracker::Unmoved),
            _ => Err(format!(
                "unknown tracker {s:?}; expected geometric or unmoved"
            )),
        }
    }
}

/// Options of a clip fit.
#[derive(Clone, Debug)]
pub struct ClipOptions {
    /// How keyframes are vectorized (its `time_limit` applies to each keyframe).
    pub vectorize: VectorizeOptions,
    /// Iteration cap of each tracked frame's fit (`None`: [`TRACK_ITERATIONS`]; 0: carried
    /// only).
    pub iterations: Option<u32>,
    /// Wall-clock cap of the whole clip.
    pub time_limit: Option<Duration>,
    pub tracker: Tracker,
    /// d_min, px.
    pub new_stroke_distance: f64,
    /// Set from another thread to stop the fit within one iteration (of a keyframe's
    /// vectorize or a frame's fit); the frames not fitted yet are carried only, as past the
    /// time limit, and the report says it stopped early.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl ClipOptions {
    fn cancelled(&self) -> bool {
        self.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    }

    /// The progress callback of the fits inside a clip fit: stops them on [`Self::cancel`].
    fn inner(&self) -> impl FnMut(&Progress) -> ControlFlow<()> + '_ {
        move |_| {
            if self.cancelled() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        }
    }
}

impl Default for ClipOptions {
    fn default() -> Self {
        ClipOptions {
            vectorize: VectorizeOptions::default(),
            iterations: None,
            time_limit: None,
            tracker: Tracker::Geometric,
            new_stroke_distance: NEW_STROKE_DISTANCE,
            cancel: None,
        }
    }
}

/// Where a clip fit is.
#[derive(Clone, Debug)]
pub struct ClipProgress {
    /// `keyframe` (vectorizing a reference frame) or `track`.
    pub stage: &'static str,
    /// The frame being worked on, from 0.
    pub frame: usize,
    pub frames: usize,
    pub keyframes: usize,
    pub strokes: usize,
    /// Lowest PSNR of the frames done so far, dB.
    pub worst_psnr: f64,
    /// The latest reference: the first frame's drawing once vectorized, then each keyframe's
    /// (its frame's strokes with those it brought).
    pub reference: Option<Drawing>,
}

/// What a clip fit did.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipReport {
    pub mode: Mode,
    /// Frames vectorized as references, in order (the first is frame 0).
    pub keyframes: Vec<usize>,
    /// PSNR of each frame's fitted drawing against it, dB.
    pub psnr: Vec<f64>,
    pub strokes: usize,
    /// Whether the fit stopped early (cancelled or out of time); the later frames are carried.
    pub stopped_early: bool,
    pub elapsed: Duration,
}

/// One base stroke while the clip is fitted.
struct Tracked {
    stroke: Stroke,
    /// Frame at which it joined (its base position is where it was then).
    first: usize,
    /// Per frame so far: its control points and whether it showed.
    at: Vec<(Vec<Point>, bool)>,
}

fn drawing_of(template: &Drawing, strokes: impl Iterator<Item = Stroke>) -> Drawing {
    let mut d = template.clone();
    d.strokes = strokes.collect();
    d
}

/// Fits the clip `frames` (see the module doc).
pub fn fit_clip(
    frames: &Frames,
    opts: &ClipOptions,
    renderer: &dyn Renderer,
    on_progress: &mut dyn FnMut(&ClipProgress) -> ControlFlow<()>,
) -> Result<(Clip, ClipReport), VectorizeError> {
    let start = Instant::now();
    let n = frames.images.len();
    let Some(first) = frames.images.first() else {
        return Err(VectorizeError::EmptyImage);
    };
    let out_of_time = || opts.cancelled() || opts.time_limit.is_some_and(|t| start.elapsed() >= t);
    let mut stopped = false;
    let mut progress = ClipProgress {
        stage: "keyframe",
        frame: 0,
        frames: n,
        keyframes: 0,
        strokes: 0,
        worst_psnr: f64::INFINITY,
        reference: None,
    };
    if on_progress(&progress).is_break() {
        stopped = true;
    }
    let mut quiet = opts.inner();
    let reference = pipeline::vectorize(first, &opts.vectorize, renderer, &mut quiet)?;
    let mode = reference.report.mode;
    let mut template = reference.drawing.clone();
    template.strokes.clear();
    template.freeze.width = true;
    template.freeze.texture = true;
    template.freeze.levels = true;
    template.freeze.density = true;
    let mut next_id = reference.drawing.next_id();
    let mut tracked: Vec<Tracked> = reference
        .drawing
        .strokes
        .iter()
        .map(|s| Tracked {
            stroke: s.clone(),
            first: 0,
            at: vec![(s.points.clone(), true)],
        })
        .collect();
    let mut psnr = vec![reference.report.psnr];
    let mut keyframes = vec![0];
    progress.keyframes = 1;
    progress.worst_psnr = reference.report.psnr;
    progress.reference = Some(reference.drawing.clone());
    let iterations = opts.iterations.unwrap_or(TRACK_ITERATIONS);

    for (f, img) in frames.images.iter().enumerate().skip(1) {
        stopped |= out_of_time();
        progress.stage = "track";
        progress.frame = f;
        progress.strokes = tracked.len();
        if !stopped && on_progress(&progress).is_break() {
            stopped = true;
        }
        // Every stroke at its last position, carried onto this frame's ink.
        let last = drawing_of(
            &template,
            tracked.iter().map(|t| {
                let mut s = t.stroke.clone();
                s.points = t.at[f - 1].0.clone();
                s
            }),
        );
        let carried = match opts.tracker {
            Tracker::Geometric => carry(&last, img),
            Tracker::Unmoved => last,
        };
        let site = nearest_ink(img);
        let shows: Vec<bool> = carried
            .strokes
            .iter()
            .map(|s| {
                let reach = (s.mean_full_width() / 2.0 + 1.0).max(1.5);
                ink_coverage(s, &site, img, reach) >= VISIBLE_COVERAGE
            })
            .collect();
        let mut fitted = drawing_of(
            &template,
            carried
                .strokes
                .iter()
                .zip(&shows)
                .filter(|(_, &v)| v)
                .map(|(s, _)| s.clone()),
        );
        let loss = track_fit(
            &mut fitted,
            img,
            mode,
            iterations,
            !stopped,
            opts,
            start,
            renderer,
        )?;
        let mut frame_psnr = metrics::raster::psnr_from_mse(loss);
        // Record each stroke's points here (a fitted stroke keeps its point count; the
        // carried points stand in if it did not).
        for (k, t) in tracked.iter_mut().enumerate() {
            let carried_pts = &carried.strokes[k].points;
            let pts = fitted
                .strokes
                .iter()
                .find(|s| s.id == t.stroke.id)
                .map(|s| s.points.clone())
                .filter(|p| p.len() == carried_pts.len())
                .unwrap_or_else(|| carried_pts.clone());
            t.at.push((pts, shows[k]));
        }
        // Ink no tracked stroke explains: a keyframe.
        if !stopped {
            let rendered = renderer.render(&fitted)?;
            let near = nearest_ink(&rendered);
            let d_min = opts.new_stroke_distance;
            let far = far_ink(img, &near, d_min);
            if far > NEW_INK_PIXELS {
                progress.stage = "keyframe";
                if on_progress(&progress).is_break() {
                    stopped = true;
                } else {
                    let kf = pipeline::vectorize(img, &opts.vectorize, renderer, &mut quiet)?;
                    let mut added = 0;
                    for s in kf.drawing.strokes {
                        if mean_distance(&s, &near, &rendered) > d_min {
                            let mut s = s;
                            s.id = next_id;
                            next_id += 1;
                            let mut at = vec![(s.points.clone(), false); f];
                            at.push((s.points.clone(), true));
                            tracked.push(Tracked {
                                stroke: s,
                                first: f,
                                at,
                            });
                            added += 1;
                        }
                    }
                    if added > 0 {
                        keyframes.push(f);
                        progress.keyframes = keyframes.len();
                        // The frame's error with the strokes it brought.
                        let with = drawing_of(
                            &template,
                            tracked.iter().filter(|t| t.at[f].1).map(|t| {
                                let mut s = t.stroke.clone();
                                s.points = t.at[f].0.clone();
                                s
                            }),
                        );
                        frame_psnr = metrics::raster::psnr_from_mse(pipeline::mse(
                            &renderer.render(&with)?,
                            img,
                        ));
                        progress.reference = Some(with);
                    }
                }
            }
        }
        progress.worst_psnr = progress.worst_psnr.min(frame_psnr);
        psnr.push(frame_psnr);
    }

    // The base drawing: each stroke where it joined; displacements from there.
    let mut base = template.clone();
    base.freeze = reference.drawing.freeze.clone();
    let mut tracks = Vec::with_capacity(tracked.len());
    for t in &tracked {
        let origin = &t.at[t.first].0;
        let mut s = t.stroke.clone();
        s.points = origin.clone();
        let segs = s.segment_count();
        tracks.push(Track {
            id: s.id,
            displacement: t
                .at
                .iter()
                .map(|(pts, _)| pts.iter().zip(origin).map(|(p, o)| *p - *o).collect())
                .collect(),
            visibility: t
                .at
                .iter()
                .map(|(_, v)| vec![if *v { 1.0 } else { 0.0 }; segs])
                .collect(),
        });
        base.strokes.push(s);
    }
    let fps = frames.fps;
    let clip = Clip {
        drawing: base,
        frames: frames
            .names
            .iter()
            .enumerate()
            .map(|(i, name)| ClipFrame {
                name: name.clone(),
                time: fps.map_or(i as f64, |r| i as f64 / r),
            })
            .collect(),
        fps,
        tracks,
    };
    let report = ClipReport {
        mode,
        keyframes,
        psnr,
        strokes: clip.drawing.strokes.len(),
        stopped_early: stopped,
        elapsed: start.elapsed(),
    };
    Ok((clip, report))
}

/// One tracked frame's fit: the topology frozen, `iterations` at most, within what is left of
/// the clip's time (`fit` false: none). Returns the frame's MSE.
#[allow(clippy::too_many_arguments)]
fn track_fit(
    d: &mut Drawing,
    img: &GrayImage,
    mode: Mode,
    iterations: u32,
    fit: bool,
    opts: &ClipOptions,
    start: Instant,
    renderer: &dyn Renderer,
) -> Result<f64, VectorizeError> {
    if !fit || iterations == 0 || d.strokes.is_empty() {
        return Ok(pipeline::mse(&renderer.render(d)?, img));
    }
    let mut fo = FitOptions::for_input(mode, img.width, img.height);
    fo.edit_every = 0;
    fo.geometry_iterations = iterations;
    fo.texture_iterations = 0;
    fo.seed = opts.vectorize.seed;
    fo.time_limit = opts.time_limit.map(|t| t.saturating_sub(start.elapsed()));
    let mut quiet = opts.inner();
    let r = fit::fit(d, img, renderer, &fo, &mut quiet).map_err(|e| match e {
        fit::FitError::Render(r) => VectorizeError::Render(r),
    })?;
    Ok(r.loss)
}

/// Ink pixels of `img` farther than `d` from the ink of a rendering (`near`, its nearest-ink
/// map).
fn far_ink(img: &GrayImage, near: &[u32], d: f64) -> usize {
    let w = img.width;
    img.data
        .iter()
        .enumerate()
        .filter(|(i, &v)| {
            v < track::INK_LEVEL && {
                let s = near[*i];
                s == u32::MAX || {
                    let (x, y) = ((*i as u32 % w) as f64, (*i as u32 / w) as f64);
                    let (sx, sy) = ((s % w) as f64, (s / w) as f64);
                    (x - sx).hypot(y - sy) > d
                }
            }
        })
        .count()
}

/// Mean distance of a stroke's samples to the ink of `rendered`.
fn mean_distance(s: &Stroke, near: &[u32], rendered: &GrayImage) -> f64 {
    let w = rendered.width;
    let ps = track::samples(s);
    if ps.is_empty() {
        return 0.0;
    }
    let total: f64 = ps
        .iter()
        .map(|p| {
            let (x, y) = (p.x.floor(), p.y.floor());
            if x < 0.0 || y < 0.0 || x >= w as f64 || y >= rendered.height as f64 {
                return 0.0;
            }
            let sidx = near[y as usize * w as usize + x as usize];
            if sidx == u32::MAX {
                return f64::INFINITY;
            }
            let q = Point::new((sidx % w) as f64 + 0.5, (sidx / w) as f64 + 0.5);
            q.distance(*p)
        })
        .sum();
    total / ps.len() as f64
}

/// Why an edited clip cannot be fitted again to these frames.
#[derive(Debug, thiserror::Error)]
pub enum RefitError {
    #[error("the clip has {clip} frames but {given} were given")]
    FrameCount { clip: usize, given: usize },
    #[error("the clip is {cw}x{ch} but the frames are {fw}x{fh}")]
    Size { cw: u32, ch: u32, fw: u32, fh: u32 },
    #[error("frozen stroke {0} is not in the clip")]
    UnknownStroke(StrokeId),
    #[error(transparent)]
    Fit(#[from] VectorizeError),
}

/// Fits an (edited) clip to its frames again: each frame starts where the clip puts its strokes
/// (the base drawing moved by the frame's displacements) and is fitted with the topology frozen;
/// strokes in `frozen` are held entirely, in every frame, and `freeze` holds parameter groups of
/// every stroke. Visibilities and the base drawing are kept; only displacements change. No
/// keyframes: strokes are neither added nor removed.
pub fn refit_clip(
    frames: &Frames,
    clip: &Clip,
    frozen: &[StrokeId],
    freeze: pipeline::GroupFreeze,
    opts: &ClipOptions,
    renderer: &dyn Renderer,
    on_progress: &mut dyn FnMut(&ClipProgress) -> ControlFlow<()>,
) -> Result<(Clip, ClipReport), RefitError> {
    let start = Instant::now();
    if frames.images.len() != clip.frames.len() {
        return Err(RefitError::FrameCount {
            clip: clip.frames.len(),
            given: frames.images.len(),
        });
    }
    let (cw, ch) = (clip.drawing.width, clip.drawing.height);
    if let Some(img) = frames
        .images
        .iter()
        .find(|i| (i.width, i.height) != (cw, ch))
    {
        return Err(RefitError::Size {
            cw,
            ch,
            fw: img.width,
            fh: img.height,
        });
    }
    if let Some(&id) = frozen
        .iter()
        .find(|id| !clip.drawing.strokes.iter().any(|s| s.id == **id))
    {
        return Err(RefitError::UnknownStroke(id));
    }
    let textured = clip
        .drawing
        .strokes
        .iter()
        .any(|s| s.texture.rows * s.texture.cols > 1);
    let mode = if textured {
        Mode::Textured
    } else {
        Mode::Clean
    };
    let mut out = clip.clone();
    let iterations = opts.iterations.unwrap_or(TRACK_ITERATIONS);
    let mut psnr = Vec::with_capacity(frames.images.len());
    let mut stopped = false;
    let mut progress = ClipProgress {
        stage: "track",
        frame: 0,
        frames: frames.images.len(),
        keyframes: 0,
        strokes: clip.drawing.strokes.len(),
        worst_psnr: f64::INFINITY,
        reference: None,
    };
    for (f, img) in frames.images.iter().enumerate() {
        stopped |= opts.cancelled() || opts.time_limit.is_some_and(|t| start.elapsed() >= t);
        progress.frame = f;
        if !stopped && on_progress(&progress).is_break() {
            stopped = true;
        }
        let mut d = clip.frame(f);
        d.freeze.width = true;
        d.freeze.texture = true;
        d.freeze.levels = true;
        d.freeze.density = true;
        d.freeze.points |= freeze.points;
        for s in &mut d.strokes {
            if frozen.contains(&s.id) {
                s.freeze.stroke = true;
            }
        }
        let loss = track_fit(
            &mut d, img, mode, iterations, !stopped, opts, start, renderer,
        )?;
        for s in &d.strokes {
            let k = clip
                .drawing
                .strokes
                .iter()
                .position(|b| b.id == s.id)
                .expect("a frame's strokes are the clip's");
            let base = &clip.drawing.strokes[k].points;
            if s.points.len() == base.len() && !frozen.contains(&s.id) {
                out.tracks[k].displacement[f] =
                    s.points.iter().zip(base).map(|(p, b)| *p - *b).collect();
            }
        }
        let p = metrics::raster::psnr_from_mse(loss);
        progress.worst_psnr = progress.worst_psnr.min(p);
        psnr.push(p);
    }
    let report = ClipReport {
        mode,
        keyframes: Vec::new(),
        psnr,
        strokes: out.drawing.strokes.len(),
        stopped_early: stopped,
        elapsed: start.elapsed(),
    };
    Ok((out, report))
}
