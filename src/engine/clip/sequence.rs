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
//! frames before. After this forward pass, keyframes are chosen by the highest error ([`Refine`]):
//! the worst frame's missing strokes join and are tracked both ways, so a stroke the first
//! frame's vectorize missed shows wherever its ink is. At most [`ClipOptions::max_keyframes`].
//!
//! Limits: this is the sequential part of paper §4; its joint fit of every frame under the mean
//! loss (eq. 14, with the temporal smoothness terms) is not built. A wall-clock limit stops fitting; frames after it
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
/// Default of [`ClipOptions::max_keyframes`]: reference frames vectorized in one clip, the
/// first included.
pub const KEYFRAME_BUDGET: usize = 8;
/// A frame whose PSNR lies this far below the first frame's (a full vectorize: what a frame's
/// drawing can reach) is a candidate keyframe after the forward pass, dB.
pub const KEYFRAME_DROP_DB: f64 = 2.0;
/// Least count of a candidate's ink pixels farther than d_min from its strokes' rendering for
/// it to be vectorized: below it, the error is not missing strokes.
pub const MISSING_INK_PIXELS: usize = 10;
/// A frame fitted again after strokes joined it fits only those (the others are held where the
/// forward pass left them): it gets this share of the forward pass's iterations (one over it).
pub const REFIT_SHARE: u32 = 4;
/// Margin about the missing ink of the part of a frame vectorized for its joining strokes, px:
/// wider than a stroke, so the strokes that join are whole.
pub const CROP_MARGIN: u32 = 24;
/// Strokes of the clip carried along with a joining stroke to guide its shift (the nearest).
pub const GUIDE_STROKES: usize = 8;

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
    /// Most keyframes (vectorized reference frames, the first included) in one clip.
    pub max_keyframes: usize,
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
            max_keyframes: KEYFRAME_BUDGET,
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
            if far > NEW_INK_PIXELS && keyframes.len() < opts.max_keyframes {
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

    if !stopped {
        let mut pass = Refine {
            frames,
            template: &template,
            opts,
            renderer,
            out_of_time: &out_of_time,
            mode,
            iterations: iterations.div_ceil(REFIT_SHARE),
            start,
        };
        stopped = pass.run(
            &mut tracked,
            &mut psnr,
            &mut keyframes,
            &mut next_id,
            &mut progress,
            on_progress,
        )?;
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

/// The drawing of frame `f` so far: the tracked strokes that show there, where they are.
fn drawing_at(template: &Drawing, tracked: &[Tracked], f: usize) -> Drawing {
    drawing_of(
        template,
        tracked.iter().filter(|t| t.at[f].1).map(|t| {
            let mut s = t.stroke.clone();
            s.points = t.at[f].0.clone();
            s
        }),
    )
}

/// Keyframes by the highest error, after the forward pass (paper §4): the frame of the lowest
/// PSNR, while it lies [`KEYFRAME_DROP_DB`] below the first frame's and has at least
/// [`MISSING_INK_PIXELS`] of ink far from its strokes, is vectorized; its strokes farther than
/// d_min from the clip's join it and are tracked from there to every frame, forward and
/// backward ([`carry`] one frame at a time), showing where their ink is. Within the keyframe
/// budget; it stops at the first candidate that brings no stroke, since the error then comes
/// from somewhere else (drift, texture) that more keyframes do not mend.
struct Refine<'a> {
    frames: &'a Frames,
    template: &'a Drawing,
    opts: &'a ClipOptions,
    renderer: &'a dyn Renderer,
    out_of_time: &'a dyn Fn() -> bool,
    mode: Mode,
    /// Of each frame's fit of the strokes that joined (the forward pass's cap over
    /// [`REFIT_SHARE`]).
    iterations: u32,
    start: Instant,
}

impl Refine<'_> {
    /// Returns whether the clip fit was stopped (cancelled, out of time) meanwhile.
    fn run(
        &mut self,
        tracked: &mut Vec<Tracked>,
        psnr: &mut [f64],
        keyframes: &mut Vec<usize>,
        next_id: &mut StrokeId,
        progress: &mut ClipProgress,
        on_progress: &mut dyn FnMut(&ClipProgress) -> ControlFlow<()>,
    ) -> Result<bool, VectorizeError> {
        let n = psnr.len();
        let reachable = psnr[0];
        let d_min = self.opts.new_stroke_distance;
        let mut tried: Vec<bool> = (0..n).map(|f| keyframes.contains(&f)).collect();
        while keyframes.len() < self.opts.max_keyframes {
            if (self.out_of_time)() {
                return Ok(true);
            }
            let Some(f) = (0..n)
                .filter(|&f| !tried[f])
                .min_by(|&a, &b| psnr[a].total_cmp(&psnr[b]))
            else {
                break;
            };
            if psnr[f] >= reachable - KEYFRAME_DROP_DB {
                break;
            }
            tried[f] = true;
            let img = &self.frames.images[f];
            let here = drawing_at(self.template, tracked, f);
            let rendered = self.renderer.render(&here)?;
            let near = nearest_ink(&rendered);
            if far_ink(img, &near, d_min) < MISSING_INK_PIXELS {
                break;
            }
            progress.stage = "keyframe";
            progress.frame = f;
            if on_progress(progress).is_break() {
                return Ok(true);
            }
            // Only the part of the frame around the missing ink is vectorized: the strokes
            // that join come from there.
            let Some((x0, y0, part)) = far_ink_crop(img, &near, d_min) else {
                break;
            };
            let mut quiet = self.opts.inner();
            let kf = pipeline::vectorize(&part, &self.opts.vectorize, self.renderer, &mut quiet)?;
            let at = kurbo::Vec2::new(f64::from(x0), f64::from(y0));
            let new: Vec<Stroke> = kf
                .drawing
                .strokes
                .into_iter()
                .map(|mut s| {
                    for p in &mut s.points {
                        *p += at;
                    }
                    s
                })
                .filter(|s| mean_distance(s, &near, &rendered) > d_min)
                .collect();
            if new.is_empty() {
                break;
            }
            let joined = tracked.len();
            let new: Vec<Stroke> = new
                .into_iter()
                .map(|mut s| {
                    s.id = *next_id;
                    *next_id += 1;
                    s
                })
                .collect();
            let paths = self.track_both_ways(tracked, &new, f);
            for (s, at) in new.into_iter().zip(paths) {
                tracked.push(Tracked {
                    stroke: s,
                    first: f,
                    at,
                });
            }
            keyframes.push(f);
            progress.keyframes = keyframes.len();
            // Every frame the strokes that joined show in is fitted again with them (the
            // topology frozen, as in the forward pass), and its error taken anew.
            for (g, p) in psnr.iter_mut().enumerate() {
                if !tracked[joined..].iter().any(|t| t.at[g].1) {
                    continue;
                }
                // Only the strokes that joined move: the others keep the forward pass's fit.
                let mut d = drawing_at(self.template, tracked, g);
                let joined_ids: Vec<StrokeId> =
                    tracked[joined..].iter().map(|t| t.stroke.id).collect();
                for s in &mut d.strokes {
                    s.freeze.stroke |= !joined_ids.contains(&s.id);
                }
                let fit = !(self.out_of_time)();
                let loss = track_fit(
                    &mut d,
                    &self.frames.images[g],
                    self.mode,
                    self.iterations,
                    fit,
                    self.opts,
                    self.start,
                    self.renderer,
                )?;
                for s in d.strokes.iter().filter(|s| joined_ids.contains(&s.id)) {
                    if let Some(t) = tracked.iter_mut().find(|t| t.stroke.id == s.id) {
                        if t.at[g].0.len() == s.points.len() {
                            t.at[g].0 = s.points.clone();
                        }
                    }
                }
                *p = metrics::raster::psnr_from_mse(loss);
            }
            progress.worst_psnr = psnr.iter().copied().fold(f64::INFINITY, f64::min);
            progress.reference = Some(drawing_at(self.template, tracked, f));
        }
        Ok(false)
    }

    /// Where each of the strokes `new` of frame `from` is in every frame, and whether it shows
    /// there: carried from frame to frame on their ink, away from `from` both ways, together with
    /// the clip's strokes as they were in the frame before (so the drawing's shift is searched on
    /// all of them, not on a short new stroke alone, which could lock onto a neighbour's ink).
    fn track_both_ways(
        &self,
        tracked: &[Tracked],
        new: &[Stroke],
        from: usize,
    ) -> Vec<Vec<(Vec<Point>, bool)>> {
        let n = self.frames.images.len();
        let mut at: Vec<Vec<(Vec<Point>, bool)>> = new
            .iter()
            .map(|s| {
                let mut a = vec![(s.points.clone(), false); n];
                a[from].1 = true;
                a
            })
            .collect();
        let forward: Vec<(usize, usize)> = (from + 1..n).map(|g| (g - 1, g)).collect();
        let backward: Vec<(usize, usize)> = (0..from).rev().map(|g| (g + 1, g)).collect();
        for way in [forward, backward] {
            let mut cur: Vec<Stroke> = new.to_vec();
            for (prev, g) in way {
                let img = &self.frames.images[g];
                let mut d = drawing_at(self.template, tracked, prev);
                // The strokes nearest the new ones guide the shift; the far ones would only
                // cost their own matching.
                let centre = cur
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .fold((kurbo::Vec2::ZERO, 0.0_f64), |(a, k), p| {
                        (a + p.to_vec2(), k + 1.0)
                    });
                let centre = (centre.0 / centre.1.max(1.0)).to_point();
                d.strokes.sort_by(|a, b| {
                    let da = a.points[0].distance(centre);
                    let db = b.points[0].distance(centre);
                    da.total_cmp(&db)
                });
                d.strokes.truncate(GUIDE_STROKES);
                let others = d.strokes.len();
                d.strokes.extend(cur.iter().cloned());
                let carried = carry(&d, img);
                cur = carried.strokes[others..].to_vec();
                let site = nearest_ink(img);
                for (k, c) in cur.iter().enumerate() {
                    let reach = (c.mean_full_width() / 2.0 + 1.0).max(1.5);
                    let shows = ink_coverage(c, &site, img, reach) >= VISIBLE_COVERAGE;
                    at[k][g] = (c.points.clone(), shows);
                }
            }
        }
        at
    }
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

/// The part of `img` around its ink farther than `d` from a rendering's (`near`), with
/// [`CROP_MARGIN`] about it: (left, top, the part); `None` without such ink.
fn far_ink_crop(img: &GrayImage, near: &[u32], d: f64) -> Option<(u32, u32, GrayImage)> {
    let w = img.width;
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for (i, &v) in img.data.iter().enumerate() {
        if v >= track::INK_LEVEL {
            continue;
        }
        let (x, y) = (i as u32 % w, i as u32 / w);
        let s = near[i];
        let far = s == u32::MAX || {
            let (sx, sy) = ((s % w) as f64, (s / w) as f64);
            (x as f64 - sx).hypot(y as f64 - sy) > d
        };
        if far {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    if x0 > x1 {
        return None;
    }
    let (x0, y0) = (
        x0.saturating_sub(CROP_MARGIN),
        y0.saturating_sub(CROP_MARGIN),
    );
    let x1 = (x1 + CROP_MARGIN).min(w - 1);
    let y1 = (y1 + CROP_MARGIN).min(img.height - 1);
    let (cw, ch) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut data = Vec::with_capacity((cw * ch) as usize);
    for y in y0..=y1 {
        let row = (y * w) as usize;
        data.extend_from_slice(&img.data[row + x0 as usize..=row + x1 as usize]);
    }
    Some((
        x0,
        y0,
        GrayImage {
            width: cw,
            height: ch,
            data,
        },
    ))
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
