//! Topology edits between blocks of fitting iterations (paper section 3.3, DESIGN.md section 5):
//! prune strokes that draw almost nothing, add strokes where the input has ink that the drawing
//! does not cover, and drop control points whose removal leaves the centerline within a
//! tolerance.
//!
//! * **Prune**: mean opacity below [`EditOptions::prune_opacity`], or a half-width that stays
//!   below [`EditOptions::min_half_width`] (short strokes stay: they are dots).
//! * **Densify**: input ink (darkness above one half) farther than [`EditOptions::densify_dist`]
//!   from the rendered ink is cut out into a residual image, whose strokes are found by the
//!   initialisation ([`crate::core::init::initialise`]) and added.
//! * **Simplify**: each stroke's centerline is sampled every half pixel and refitted with the
//!   spline fitter at [`EditOptions::simplify_tolerance`]; the refit replaces the stroke when it
//!   has fewer segments. The largest deviation bounds the change of the centerline Chamfer
//!   distance by the tolerance.
//!
//! Frozen strokes are never pruned or refitted; a stroke with frozen control points is never
//! refitted. Limits: densify finds only strokes at least a few pixels long (the
//! initialisation's speck and spur rules apply to the residual).

use super::Stage;
use crate::core::init::{self, distance, fit as spline, InitOptions, Mask};
use crate::core::render::{GrayImage, RenderError, Renderer};
use crate::core::stroke::{ArcLengthTable, Drawing, StrokeId};
use kurbo::{ParamCurve, ParamCurveNearest};

/// Tuning of the edits.
#[derive(Clone, Debug, PartialEq)]
pub struct EditOptions {
    pub prune_opacity: f64,
    /// Densify adds no stroke shorter than this (px).
    pub min_length: f64,
    /// Strokes whose half-width stays below this (px) everywhere are pruned.
    pub min_half_width: f64,
    /// Input ink this far (px) from any rendered ink is residual.
    pub densify_dist: f64,
    /// Residual regions smaller than this many pixels are ignored.
    pub densify_min_area: usize,
    /// Largest deviation (px) a simplified centerline may have from the current one.
    pub simplify_tolerance: f64,
    /// Textured input: densify reads a softened copy of the input and needs larger regions
    /// (grain is not missing ink), and doubled lines are not split (grain lightens centres).
    pub textured: bool,
}

/// On textured input, densify needs regions this many times [`EditOptions::densify_min_area`]
/// and strokes this many times [`EditOptions::min_length`].
pub const TEXTURED_DENSIFY_SCALE: f64 = 4.0;

impl Default for EditOptions {
    fn default() -> Self {
        EditOptions {
            prune_opacity: 0.15,
            min_length: 3.0,
            min_half_width: 0.35,
            densify_dist: 1.5,
            densify_min_area: 12,
            simplify_tolerance: 0.35,
            textured: false,
        }
    }
}

/// What one round of edits did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EditResult {
    pub pruned: usize,
    pub added: usize,
    pub removed_points: usize,
    /// Strokes whose parameter layout changed (their optimiser state must restart).
    pub touched: Vec<StrokeId>,
}

impl EditResult {
    pub fn changed(&self) -> bool {
        self.pruned + self.added + self.removed_points > 0
    }
}

fn stroke_length(s: &crate::core::stroke::Stroke) -> f64 {
    ArcLengthTable::new(s).length()
}

/// Prunes, densifies and simplifies `d` against `target`.
pub fn edit(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<EditResult, RenderError> {
    let mut r = EditResult::default();
    r.pruned = prune(d, opts) + prune_redundant(d);
    r.removed_points = simplify(d, opts, &mut r.touched);
    if stage == Stage::Geometry && !opts.textured {
        let split = split_doubled(d, target, opts);
        r.added += split.len();
        r.touched.extend(split);
    }
    let added = densify(d, target, renderer, opts, stage)?;
    r.added += added.len();
    r.touched.extend(added);
    Ok(r)
}

/// Removes faint, tiny and hairline strokes; returns how many.
pub fn prune(d: &mut Drawing, opts: &EditOptions) -> usize {
    let before = d.strokes.len();
    d.strokes.retain(|s| {
        if s.freeze.stroke {
            return true;
        }
        // Short strokes stay: with their round caps they are dots.
        let faint = s.texture.mean_opacity() < opts.prune_opacity;
        let thin = (0..=16).all(|i| s.half_width(i as f64 / 16.0) < opts.min_half_width);
        !(faint || thin)
    });
    before - d.strokes.len()
}

/// Refits every stroke with fewer segments where the tolerance allows; returns the number of
/// control points removed.
pub fn simplify(d: &mut Drawing, opts: &EditOptions, touched: &mut Vec<StrokeId>) -> usize {
    let mut removed = 0;
    let global_frozen = d.freeze.points;
    for s in &mut d.strokes {
        if global_frozen
            || s.freeze.stroke
            || s.freeze.points
            || !s.freeze.control_points.is_empty()
            || s.segment_count() < 2
        {
            continue;
        }
        let mut samples = sample_centerline(s, 0.5);
        let knots = remove_knots(&mut samples, s.mean_full_width() / 2.0);
        let refit = spline::fit_spline(&samples, s.closed, opts.simplify_tolerance);
        if (knots > 0 || refit.len() < s.points.len())
            && refit.len() >= 4
            && deviation(&refit, &samples) <= opts.simplify_tolerance * 1.5
        {
            removed += s.points.len().saturating_sub(refit.len()).max(knots);
            s.points = refit;
            if s.closed {
                let n = s.points.len();
                s.points[n - 1] = s.points[0];
            }
            touched.push(s.id);
        }
    }
    removed
}

/// Points along the centerline every `step` px (at least both ends).
pub fn sample_centerline(s: &crate::core::stroke::Stroke, step: f64) -> Vec<kurbo::Point> {
    let mut out = Vec::new();
    for seg in s.segments() {
        let len = kurbo::ParamCurveArclen::arclen(&seg, 0.05);
        let n = ((len / step).ceil() as usize).max(1);
        let from = if out.is_empty() { 0 } else { 1 };
        for j in from..=n {
            out.push(seg.eval(j as f64 / n as f64));
        }
    }
    out
}

/// Largest distance from `samples` to the polyline through the spline `points` (sampled).
fn deviation(points: &[kurbo::Point], samples: &[kurbo::Point]) -> f64 {
    let mut poly = Vec::new();
    for c in points.chunks(3).collect::<Vec<_>>().windows(2) {
        let (a, b) = (c[0], c[1]);
        if a.is_empty() || b.is_empty() || a.len() < 3 {
            continue;
        }
        let seg = kurbo::CubicBez::new(a[0], a[1], a[2], b[0]);
        for j in 0..=32 {
            poly.push(seg.eval(j as f64 / 32.0));
        }
    }
    samples
        .iter()
        .map(|p| {
            poly.windows(2)
                .map(|w| kurbo::Line::new(w[0], w[1]).nearest(*p, 1e-9).distance_sq)
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// Adds strokes where input ink lies far from rendered ink; returns the new ids.
pub fn densify(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<Vec<StrokeId>, RenderError> {
    let rendered = renderer.render(d)?;
    let softened;
    let (target, scale) = if opts.textured {
        softened = init::soften(target);
        (&softened, TEXTURED_DENSIFY_SCALE)
    } else {
        (target, 1.0)
    };
    let (w, h) = (target.width, target.height);
    let span = d.paper - d.ink;
    if span.abs() < 1e-6 {
        return Ok(Vec::new());
    }
    let dark = |v: f32| (d.paper - v as f64) / span;
    // Distance of every pixel to the nearest rendered ink: the transform of "not ink".
    let mut not_ink = Mask::new(w, h);
    for (m, &v) in not_ink.data.iter_mut().zip(&rendered.data) {
        *m = dark(v) < 0.5;
    }
    let dist = distance::distance_transform(&not_ink);
    let mut residual = Mask::new(w, h);
    let mut area = 0usize;
    for ((r, &t), &dd) in residual.data.iter_mut().zip(&target.data).zip(&dist) {
        if dark(t) > 0.5 && dd as f64 > opts.densify_dist {
            *r = true;
            area += 1;
        }
    }
    if (area as f64) < opts.densify_min_area as f64 * scale {
        return Ok(Vec::new());
    }
    // The residual image: the input where residual (grown by one pixel for its soft edge),
    // paper elsewhere.
    let mut img = GrayImage::filled(w, h, d.paper as f32);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let near = (-1..=1).any(|dy| (-1..=1).any(|dx| residual.get(x + dx, y + dy)));
            if near {
                let i = (y * w as i64 + x) as usize;
                img.data[i] = target.data[i];
            }
        }
    }
    let (found, _) = init::initialise(&img, &InitOptions::default());
    let mut ids = Vec::new();
    for mut s in found.strokes {
        if stroke_length(&s) < opts.min_length * scale {
            continue;
        }
        if stage != Stage::Texture {
            let hw = s.mean_full_width() / 2.0;
            s.width = vec![hw.max(super::adam::MIN_HALF_WIDTH)];
        }
        ids.push(d.push(s));
    }
    if stage == Stage::Texture {
        super::to_texture_stage(d, ids.len() as u64);
    }
    Ok(ids)
}

/// Cuts small loops and knots out of a sampled centerline: where the curve comes back within
/// the stroke's half-width of itself after running more than [`KNOT_MIN_RUN`] half-widths (and
/// less than [`KNOT_MAX_RUN`]), the run between is invisible under the stroke's own ink.
/// Returns the number of runs cut.
pub fn remove_knots(samples: &mut Vec<kurbo::Point>, half_width: f64) -> usize {
    let reach = half_width.max(0.75);
    let step = 0.5;
    let (min_run, max_run) = (
        (KNOT_MIN_RUN * reach.max(1.0) / step) as usize,
        (KNOT_MAX_RUN * reach.max(1.0) / step) as usize,
    );
    let mut cuts = 0;
    let mut i = 0;
    while i + min_run < samples.len() {
        let hi = (i + max_run).min(samples.len() - 1);
        // The farthest return within reach, so a whole knot goes at once.
        let back = (i + min_run..=hi)
            .rev()
            .find(|&j| (samples[j] - samples[i]).hypot() < reach);
        if let Some(j) = back {
            samples.drain(i + 1..j);
            cuts += 1;
        }
        i += 1;
    }
    cuts
}

/// A knot is at least this many half-widths of centerline that return to where they started.
pub const KNOT_MIN_RUN: f64 = 4.0;
/// Longer returns are real loops, kept.
pub const KNOT_MAX_RUN: f64 = 14.0;

/// Share of a stroke's centerline that must lie under other strokes' ink for it to be redundant.
pub const REDUNDANT_SHARE: f64 = 0.92;

/// Removes strokes whose centerline lies almost entirely under other strokes (duplicates left
/// by the initialisation or by densify), shortest first; returns how many.
pub fn prune_redundant(d: &mut Drawing) -> usize {
    let (w, h) = (d.width as i64, d.height as i64);
    let mut count = vec![0u16; (w * h) as usize];
    let footprint = |s: &crate::core::stroke::Stroke| -> Vec<usize> {
        let hw = (s.mean_full_width() / 2.0).max(0.5);
        let mut px = Vec::new();
        for p in sample_centerline(s, 0.5) {
            let r = hw.ceil() as i64;
            let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
            for y in cy - r..=cy + r {
                for x in cx - r..=cx + r {
                    let dx = x as f64 + 0.5 - p.x;
                    let dy = y as f64 + 0.5 - p.y;
                    if x >= 0 && y >= 0 && x < w && y < h && dx * dx + dy * dy <= hw * hw {
                        px.push((y * w + x) as usize);
                    }
                }
            }
        }
        px.sort_unstable();
        px.dedup();
        px
    };
    let prints: Vec<Vec<usize>> = d.strokes.iter().map(footprint).collect();
    for fp in &prints {
        for &i in fp {
            count[i] = count[i].saturating_add(1);
        }
    }
    let mut order: Vec<usize> = (0..d.strokes.len()).collect();
    let lengths: Vec<f64> = d.strokes.iter().map(stroke_length).collect();
    order.sort_by(|&a, &b| lengths[a].total_cmp(&lengths[b]));
    let mut remove = vec![false; d.strokes.len()];
    for &k in &order {
        let s = &d.strokes[k];
        if s.freeze.stroke || d.strokes.len() < 2 {
            continue;
        }
        let centre: Vec<usize> = sample_centerline(s, 0.5)
            .iter()
            .filter_map(|p| {
                let (x, y) = (p.x.floor() as i64, p.y.floor() as i64);
                (x >= 0 && y >= 0 && x < w && y < h).then_some((y * w + x) as usize)
            })
            .collect();
        if centre.is_empty() {
            continue;
        }
        let covered = centre.iter().filter(|&&i| count[i] >= 2).count();
        if covered as f64 >= REDUNDANT_SHARE * centre.len() as f64 {
            remove[k] = true;
            for &i in &prints[k] {
                count[i] = count[i].saturating_sub(1);
            }
        }
    }
    let before = d.strokes.len();
    let mut k = 0;
    d.strokes.retain(|_| {
        k += 1;
        !remove[k - 1]
    });
    before - d.strokes.len()
}

/// A sample reads as doubled when both side peaks are this much darker than the centre.
pub const DOUBLED_CONTRAST: f64 = 0.3;
/// Share of a stroke's samples that must read doubled for it to be split.
pub const DOUBLED_SHARE: f64 = 0.6;
/// Strokes narrower than this (full width, px) are never split.
pub const SPLIT_MIN_WIDTH: f64 = 2.5;

fn bilinear(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width as i64, img.height as i64);
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let at =
        |xi: i64, yi: i64| img.data[(yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)) as usize] as f64;
    let (xi, yi) = (x0 as i64, y0 as i64);
    let top = at(xi, yi) * (1.0 - tx) + at(xi + 1, yi) * tx;
    let bot = at(xi, yi + 1) * (1.0 - tx) + at(xi + 1, yi + 1) * tx;
    top * (1.0 - ty) + bot * ty
}

/// Splits constant-width strokes that cover two parallel lines with a light gap between them
/// (pens that draw a letter with parallel strokes) into one stroke per line; returns the new
/// ids.
pub fn split_doubled(d: &mut Drawing, target: &GrayImage, opts: &EditOptions) -> Vec<StrokeId> {
    let span = d.paper - d.ink;
    if span.abs() < 1e-6 || d.freeze.points || d.freeze.width {
        return Vec::new();
    }
    let dark = |x: f64, y: f64| (d.paper - bilinear(target, x, y)) / span;
    let mut replace: Vec<(usize, [Vec<kurbo::Point>; 2], f64)> = Vec::new();
    for (k, s) in d.strokes.iter().enumerate() {
        let full = s.mean_full_width();
        if s.width.len() != 1
            || full < SPLIT_MIN_WIDTH
            || s.closed
            || s.freeze.stroke
            || s.freeze.points
            || s.freeze.width
            || !s.freeze.control_points.is_empty()
        {
            continue;
        }
        let table = ArcLengthTable::new(s);
        let len = table.length();
        let n = (len as usize).max(2);
        let half = full / 2.0;
        let (mut doubled, mut total) = (0usize, 0usize);
        let mut offsets = Vec::new();
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let f = s.frame_at_t(&table, t);
            let at = |u: f64| dark(f.point.x + f.normal.x * u, f.point.y + f.normal.y * u);
            let c = at(0.0);
            let peak = |sign: f64| {
                (1..=8)
                    .map(|j| sign * half * (0.2 + 0.1 * j as f64))
                    .map(|u| (at(u), u))
                    .fold((f64::MIN, 0.0), |a, b| if b.0 > a.0 { b } else { a })
            };
            let (pp, up) = peak(1.0);
            let (pm, um) = peak(-1.0);
            let interior = (0.15..=0.85).contains(&t);
            if interior {
                total += 1;
                if pp.min(pm) - c > DOUBLED_CONTRAST {
                    doubled += 1;
                    offsets.push((up, um));
                }
            }
        }
        if total == 0 || (doubled as f64) < DOUBLED_SHARE * total as f64 {
            continue;
        }
        let med = |mut v: Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let up = med(offsets.iter().map(|o| o.0).collect());
        let um = med(offsets.iter().map(|o| o.1).collect());
        let sep = up - um;
        let each = (full - sep).clamp(0.8, full / 2.0);
        let lines = [up, um].map(|u| {
            (0..=n)
                .map(|i| {
                    let f = s.frame_at_t(&table, i as f64 / n as f64);
                    f.point + f.normal * u
                })
                .collect::<Vec<_>>()
        });
        replace.push((k, lines, each));
    }
    let mut ids = Vec::new();
    for (k, lines, each) in replace.into_iter().rev() {
        let base = d.strokes.remove(k);
        for line in lines {
            let pts = spline::fit_spline(&line, false, opts.simplify_tolerance.max(0.5));
            let mut ns = base.clone();
            ns.points = pts;
            ns.width = vec![each / 2.0];
            if ns.validate().is_ok() {
                ids.push(d.push(ns));
            }
        }
    }
    ids
}
