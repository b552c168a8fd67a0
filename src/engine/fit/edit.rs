//! Topology edits between blocks of fitting iterations (paper section 3.3, DESIGN.md section 5):
//! prune strokes that draw almost nothing, add strokes where the input has ink that the drawing
//! does not cover, and drop control points whose removal leaves the centerline within a
//! tolerance.
//!
//! * **Prune**: mean opacity below [`EditOptions::prune_opacity`], or a half-width that stays
//!   below [`EditOptions::min_half_width`] (short strokes stay: they are dots).
//! * **Densify**: input ink (darkness above one half) farther than [`EditOptions::densify_dist`]
//!   from the rendered ink is cut out into a residual image, whose strokes are found by the
//!   initialisation ([`crate::engine::init::initialise`]) and added.
//! * **Simplify**: each stroke's centerline is sampled every half pixel and refitted with the
//!   spline fitter at [`EditOptions::simplify_tolerance`]; the refit replaces the stroke when it
//!   has fewer segments. The largest deviation bounds the change of the centerline Chamfer
//!   distance by the tolerance.
//!
//! * **Split** (clean input, geometry stage): where a constant-width stroke covers two
//!   parallel lines with a light gap between them (pen-plotter fonts draw the thick parts of a
//!   letter so), it is rerouted onto one line and a new stroke follows the other
//!   ([`split_doubled`]).
//! * **Join** (when [`EditOptions::join`]; geometry stage): two stroke ends that continue each
//!   other (gap within [`JOIN_GAP_WIDTHS`] half-widths, directions within [`JOIN_MAX_ANGLE_DEG`],
//!   widths within [`JOIN_WIDTH_RATIO`]) become one stroke, bridged by a cubic along both
//!   tangents; pairs are taken best first, each end once. Textured input breaks strokes at dry
//!   gaps and grain, which this repairs.
//!
//! Frozen strokes are never pruned, joined or refitted; a stroke with frozen control points is never
//! refitted. Limits: densify finds only strokes at least a few pixels long (the
//! initialisation's speck and spur rules apply to the residual).

use super::Stage;
use crate::engine::init::spline_fit::weighted_poly_fit;
use crate::engine::init::{self, distance, spline_fit, InitOptions, Mask};
use crate::engine::render::{GrayImage, RenderError, Renderer};
use crate::engine::stroke::{ArcLengthTable, Drawing, StrokeId};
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
    /// Join strokes whose ends continue each other (geometry stage).
    pub join: bool,
}

/// [`EditOptions::densify_dist`] on clean input ([`super::FitOptions::for_mode`]): ink whose
/// distance to the rendered ink is a diagonal pixel step (√2 px of the exact distance
/// transform) or more is residual. Measured on ../shared/bench clean after the local bend
/// pitch (2026-12-15): CD 0.225 → 0.218 px, length difference 3.57 → 3.24 %, PSNR 33.97 →
/// 34.04 dB, 33.8 → 34.6 strokes (GT 34.4) against the default 1.5 (which reads 2 px and
/// more). On textured input the default stays: 1.25 gave 36.8 strokes for 27.3 (1.35×).
pub const CLEAN_DENSIFY_DIST: f64 = 1.25;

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
            join: false,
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

fn stroke_length(s: &crate::engine::stroke::Stroke) -> f64 {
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
    let mut r = EditResult {
        pruned: prune(d, opts) + prune_redundant(d),
        ..EditResult::default()
    };
    if opts.join && stage == Stage::Geometry {
        let before = d.strokes.len();
        let joined = join_ends(d, target);
        r.pruned += before - d.strokes.len();
        r.touched.extend(joined);
    }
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
        let refit = spline_fit::fit_spline(&samples, s.closed, opts.simplify_tolerance);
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
pub fn sample_centerline(s: &crate::engine::stroke::Stroke, step: f64) -> Vec<kurbo::Point> {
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
            s.width = vec![hw.max(crate::engine::optim::MIN_HALF_WIDTH)];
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
    let footprint = |s: &crate::engine::stroke::Stroke| -> Vec<usize> {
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

/// Largest gap between two joined ends, in mean half-widths of the two strokes (at least
/// [`JOIN_MAX_GAP_PX`]).
pub const JOIN_GAP_WIDTHS: f64 = 3.0;
/// Gaps up to this many pixels are joinable whatever the width (dry-brush breaks of thin
/// strokes run to 10-20 px at 512 px).
pub const JOIN_MAX_GAP_PX: f64 = 24.0;
/// Gaps longer than this (px) are joined only across ink: dry brush leaves specks in the gap,
/// a dashed line leaves paper.
pub const JOIN_FREE_GAP_PX: f64 = 3.0;
/// Share of the bridge's samples that must see ink (see [`JOIN_FREE_GAP_PX`]).
pub const JOIN_INK_SHARE: f64 = 0.5;
/// A bridge sample sees ink when a pixel within one pixel of it is this much of the way from
/// paper to ink.
pub const JOIN_INK_LEVEL: f64 = 0.25;
/// Largest angle between the two ends' directions (and, for gaps over a pixel, between each
/// direction and the gap).
pub const JOIN_MAX_ANGLE_DEG: f64 = 45.0;
/// Largest ratio of the two strokes' widths.
pub const JOIN_WIDTH_RATIO: f64 = 3.5;

/// One end of a stroke: position and the unit direction pointing out of the stroke.
#[derive(Clone, Copy)]
struct End {
    stroke: usize,
    at_start: bool,
    point: kurbo::Point,
    out: kurbo::Vec2,
}

fn ends_of(k: usize, s: &crate::engine::stroke::Stroke) -> [End; 2] {
    let n = s.points.len();
    let dir = |a: kurbo::Point, b: kurbo::Point, c: kurbo::Point| {
        // Direction from the handle to the end point; the next point when the handle
        // coincides with the end.
        let v = if (a - b).hypot() > 1e-6 { a - b } else { a - c };
        let l = v.hypot();
        if l > 1e-9 {
            v / l
        } else {
            kurbo::Vec2::ZERO
        }
    };
    [
        End {
            stroke: k,
            at_start: true,
            point: s.points[0],
            out: dir(s.points[0], s.points[1], s.points[n.min(4) - 1]),
        },
        End {
            stroke: k,
            at_start: false,
            point: s.points[n - 1],
            out: dir(
                s.points[n - 1],
                s.points[n - 2],
                s.points[n.saturating_sub(4)],
            ),
        },
    ]
}

/// A stroke the join may touch: not closed, not frozen in any way, a width polynomial of
/// degree at most [`JOIN_MAX_WIDTH_DEGREE`] and a solid texture (the geometry stage's strokes).
fn joinable(s: &crate::engine::stroke::Stroke, d: &Drawing) -> bool {
    !s.closed
        && s.points.len() >= 4
        && !s.freeze.stroke
        && !s.freeze.points
        && !s.freeze.width
        && !s.freeze.texture
        && s.freeze.control_points.is_empty()
        && !d.freeze.points
        && s.width.len() <= JOIN_MAX_WIDTH_DEGREE + 1
        && s.texture.rows * s.texture.cols == 1
}

/// Strokes with width polynomials up to this degree are joined (the initialisation's).
pub const JOIN_MAX_WIDTH_DEGREE: usize = 3;
/// Samples per stroke of the half-width when the joined width polynomial is fitted.
const JOIN_WIDTH_SAMPLES: usize = 24;

/// True when at least [`JOIN_INK_SHARE`] of the samples (one per pixel) of the segment `a`-`b`
/// see ink in `target` (see [`JOIN_INK_LEVEL`]).
fn bridge_on_ink(d: &Drawing, target: &GrayImage, a: kurbo::Point, b: kurbo::Point) -> bool {
    let contrast = d.paper - d.ink;
    if contrast.abs() < 1e-6 {
        return false;
    }
    let n = ((b - a).hypot().ceil() as usize).max(1);
    let (w, h) = (target.width as i64, target.height as i64);
    let inked = (0..=n)
        .filter(|&k| {
            let p = a.lerp(b, k as f64 / n as f64);
            let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
            (cy - 1..=cy + 1).any(|y| {
                (cx - 1..=cx + 1).any(|x| {
                    x >= 0
                        && y >= 0
                        && x < w
                        && y < h
                        && (d.paper - f64::from(target.get(x as u32, y as u32))) / contrast
                            >= JOIN_INK_LEVEL
                })
            })
        })
        .count();
    inked as f64 >= JOIN_INK_SHARE * (n + 1) as f64
}

/// Joins strokes whose ends continue each other (see the module doc); returns the ids of the
/// joined strokes.
pub fn join_ends(d: &mut Drawing, target: &GrayImage) -> Vec<StrokeId> {
    let cos_max = JOIN_MAX_ANGLE_DEG.to_radians().cos();
    let lengths: Vec<f64> = d.strokes.iter().map(stroke_length).collect();
    let ends: Vec<End> = d
        .strokes
        .iter()
        .enumerate()
        .filter(|(_, s)| joinable(s, d))
        .flat_map(|(k, s)| ends_of(k, s))
        .collect();
    // Candidate pairs with a score (lower is better): gap in half-widths plus the bend.
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, a) in ends.iter().enumerate() {
        for (j, b) in ends.iter().enumerate().skip(i + 1) {
            if a.stroke == b.stroke {
                continue;
            }
            let (sa, sb) = (&d.strokes[a.stroke], &d.strokes[b.stroke]);
            // Half-widths at the two ends.
            let at = |e: &End| if e.at_start { 0.0 } else { 1.0 };
            let (wa, wb) = (sa.half_width(at(a)).abs(), sb.half_width(at(b)).abs());
            if wa.max(wb) > JOIN_WIDTH_RATIO * wa.min(wb) {
                continue;
            }
            let hw = 0.5 * (wa + wb);
            let gap = b.point - a.point;
            let g = gap.hypot();
            if g > (JOIN_GAP_WIDTHS * hw).max(JOIN_MAX_GAP_PX) {
                continue;
            }
            // The two ends face each other...
            let facing = -a.out.dot(b.out);
            if facing < cos_max {
                continue;
            }
            // ...and, across a real gap, both point along it.
            if g > 1.0 {
                let u = gap / g;
                if a.out.dot(u) < cos_max || b.out.dot(-u) < cos_max {
                    continue;
                }
            }
            if g > JOIN_FREE_GAP_PX && !bridge_on_ink(d, target, a.point, b.point) {
                continue;
            }
            pairs.push((g / hw.max(0.5) + (1.0 - facing) * 4.0, i, j));
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    // Union of strokes into chains: each end is used once, and a pair whose two strokes are
    // already in one chain would close a loop (left alone).
    let mut used = vec![false; ends.len()];
    let mut chain: Vec<usize> = (0..d.strokes.len()).collect();
    fn root(chain: &mut [usize], mut k: usize) -> usize {
        while chain[k] != k {
            chain[k] = chain[chain[k]];
            k = chain[k];
        }
        k
    }
    let mut links: Vec<(usize, usize)> = Vec::new();
    for &(_, i, j) in &pairs {
        if used[i] || used[j] {
            continue;
        }
        let (ra, rb) = (
            root(&mut chain, ends[i].stroke),
            root(&mut chain, ends[j].stroke),
        );
        if ra == rb {
            continue;
        }
        used[i] = true;
        used[j] = true;
        chain[ra] = rb;
        links.push((i, j));
    }
    if links.is_empty() {
        return Vec::new();
    }
    // Walk each chain from a stroke end that has no link, appending strokes in order.
    let mut partner: std::collections::HashMap<(usize, bool), (usize, bool)> =
        std::collections::HashMap::new();
    for &(i, j) in &links {
        let (a, b) = (ends[i], ends[j]);
        partner.insert((a.stroke, a.at_start), (b.stroke, b.at_start));
        partner.insert((b.stroke, b.at_start), (a.stroke, a.at_start));
    }
    let mut done = vec![false; d.strokes.len()];
    let mut new_strokes: Vec<crate::engine::stroke::Stroke> = Vec::new();
    let mut joined_ids = Vec::new();
    for k in 0..d.strokes.len() {
        if done[k] {
            continue;
        }
        let linked_start = partner.contains_key(&(k, true));
        let linked_end = partner.contains_key(&(k, false));
        if !linked_start && !linked_end {
            continue;
        }
        if linked_start && linked_end {
            // Inside a chain: it is reached from the chain's free end.
            continue;
        }
        // Start from k's free end: orient k so its linked end is last.
        let mut order = vec![(k, linked_start)]; // (stroke, reversed)
        done[k] = true;
        // The linked end of k.
        let mut cur = (k, linked_start);
        while let Some(&(next, next_at_start)) = partner.get(&cur) {
            if done[next] {
                break;
            }
            done[next] = true;
            // Entered at `next_at_start`: reversed when entered at its end.
            order.push((next, !next_at_start));
            cur = (next, !next_at_start);
        }
        let longest = order
            .iter()
            .map(|&(m, _)| m)
            .max_by(|&x, &y| lengths[x].total_cmp(&lengths[y]))
            .unwrap_or(k);
        let mut points: Vec<kurbo::Point> = Vec::new();
        // Half-width samples (arc length from the chain's start, half-width) and the solid
        // texture's logit weighted by length.
        let (mut samples, mut logit, mut along) = (Vec::new(), 0.0, 0.0);
        let mut degree = 0;
        for &(m, rev) in &order {
            let s = &d.strokes[m];
            let l = lengths[m].max(1e-6);
            logit += s.texture.logits[0] * l;
            degree = degree.max(s.width.len() - 1);
            let mut pts = s.points.clone();
            if rev {
                pts.reverse();
            }
            match points.last().copied() {
                None => points.extend(&pts),
                Some(pa) => {
                    let pb = pts[0];
                    let g = (pb - pa).hypot();
                    if g < 0.5 {
                        *points.last_mut().expect("non-empty") = pa.midpoint(pb);
                        points.extend(&pts[1..]);
                    } else {
                        let n = points.len();
                        let ua = (pa - points[n - 2]).normalize();
                        let ub = (pb - pts[1]).normalize();
                        let ua = if ua.is_finite() { ua } else { (pb - pa) / g };
                        let ub = if ub.is_finite() { ub } else { (pa - pb) / g };
                        points.push(pa + ua * (g / 3.0));
                        points.push(pb + ub * (g / 3.0));
                        points.extend(&pts);
                        along += g;
                    }
                }
            }
            for q in 0..=JOIN_WIDTH_SAMPLES {
                let t = q as f64 / JOIN_WIDTH_SAMPLES as f64;
                let hw = s.half_width(if rev { 1.0 - t } else { t });
                samples.push((along + t * l, hw));
            }
            along += l;
        }
        let total = along.max(1e-6);
        let ts: Vec<f64> = samples.iter().map(|&(a, _)| a / total).collect();
        let ws: Vec<f64> = samples.iter().map(|&(_, w)| w).collect();
        let mean_hw = ws.iter().sum::<f64>() / ws.len().max(1) as f64;
        let width = weighted_poly_fit(&ts, &ws, &vec![1.0; ts.len()], degree)
            .filter(|c| c.iter().all(|v| v.is_finite()))
            .unwrap_or_else(|| vec![mean_hw]);
        let lsum: f64 = order.iter().map(|&(m, _)| lengths[m].max(1e-6)).sum();
        let mut s = d.strokes[longest].clone();
        s.points = points;
        s.width = width;
        s.texture.logits = vec![logit / lsum];
        joined_ids.push(s.id);
        new_strokes.push(s);
    }
    // Strokes of chains are replaced by their joined strokes, appended (compositing is
    // order independent).
    let mut out = Vec::with_capacity(d.strokes.len());
    let in_chain: Vec<bool> = (0..d.strokes.len())
        .map(|k| partner.contains_key(&(k, true)) || partner.contains_key(&(k, false)))
        .collect();
    for (k, s) in d.strokes.drain(..).enumerate() {
        if !in_chain[k] {
            out.push(s);
        }
    }
    out.extend(new_strokes);
    d.strokes = out;
    joined_ids
}

/// A sample reads as doubled when the deepest valley of its profile across the stroke lies
/// this much (in darkness, 0 paper to 1 ink) below the lower of the peaks on its two sides.
pub const DOUBLED_CONTRAST: f64 = 0.3;
/// Both peaks of a doubled sample are at least this dark: two lines, not grain on one.
pub const DOUBLED_PEAK: f64 = 0.6;
/// Strokes narrower than this (full width, px) are never split.
pub const SPLIT_MIN_WIDTH: f64 = 2.5;
/// Step (px) of the profile across a stroke.
pub const PROFILE_STEP_PX: f64 = 0.25;
/// The profile reaches this far (px) past the stroke's sides, so that the lines under it can
/// be measured to their outer edges (the valley itself must lie under the stroke).
pub const PROFILE_MARGIN_PX: f64 = 1.5;
/// A doubled run is split when it is at least this many full widths long ...
pub const SPLIT_MIN_RUN_WIDTHS: f64 = 2.0;
/// ... and at least this long (px).
pub const SPLIT_MIN_RUN_PX: f64 = 4.0;
/// Holes of up to this many samples (1 px apart) in a doubled run are bridged.
pub const SPLIT_RUN_GAP: usize = 2;
/// Past the ends of a doubled run, the new lines follow the edges of the ink while it is at
/// least this many line widths wide (two lines that touch, side by side).
pub const SPLIT_BAND_WIDTHS: f64 = 1.25;
/// A profile's ink band: darkness at least this, around the stroke's centre.
pub const BAND_LEVEL: f64 = 0.5;
/// Narrowest line (full width, px) a split makes.
pub const SPLIT_MIN_LINE_WIDTH: f64 = 0.8;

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

/// One line found in a profile: its centre (offset along the normal, px) and full width.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Line {
    centre: f64,
    width: f64,
}

/// The two lines on either side of the deepest valley of a darkness profile `p` (samples
/// [`PROFILE_STEP_PX`] apart, offset `u = (i - p.len() / 2) · step`), when the valley lies
/// within `reach` of the centre, is [`DOUBLED_CONTRAST`] deep below the lower of the two
/// peaks, and both peaks reach [`DOUBLED_PEAK`]. Each line spans the samples at least half
/// as dark as its peak (linearly interpolated); on the valley side it ends at the valley
/// when the valley stays darker than that. `None` when there is no such valley, or a line's
/// outer edge lies past the end of the profile.
fn doubled_lines(p: &[f64], reach: f64) -> Option<(Line, Line)> {
    let n = p.len();
    if n < 3 {
        return None;
    }
    let mut left = vec![0usize; n];
    for i in 1..n {
        left[i] = if p[i] > p[left[i - 1]] {
            i
        } else {
            left[i - 1]
        };
    }
    let mut right = vec![n - 1; n];
    for i in (0..n - 1).rev() {
        right[i] = if p[i] > p[right[i + 1]] {
            i
        } else {
            right[i + 1]
        };
    }
    let c = (n / 2) as f64;
    let u = |x: f64| (x - c) * PROFILE_STEP_PX;
    let (mut best, mut at) = (DOUBLED_CONTRAST, None);
    for i in 1..n - 1 {
        if u(i as f64).abs() > reach {
            continue;
        }
        let depth = p[left[i]].min(p[right[i]]) - p[i];
        if depth > best {
            best = depth;
            at = Some(i);
        }
    }
    let v = at?;
    let (l, r) = (left[v], right[v]);
    if p[l].min(p[r]) < DOUBLED_PEAK {
        return None;
    }
    // Where the profile first drops below `thr` walking from `from` in steps of `dir`,
    // interpolated between samples; `stop` bounds the walk (returned when reached).
    let edge = |from: usize, dir: isize, thr: f64, stop: Option<usize>| -> Option<f64> {
        let mut i = from as isize;
        loop {
            let j = i + dir;
            if j < 0 || j >= n as isize {
                return None;
            }
            let (a, b) = (p[i as usize], p[j as usize]);
            if b < thr {
                return Some(i as f64 + dir as f64 * (a - thr) / (a - b));
            }
            if stop == Some(j as usize) {
                return Some(j as f64);
            }
            i = j;
        }
    };
    let line = |peak: usize, outward: isize| -> Option<Line> {
        let thr = 0.5 * p[peak];
        let outer = edge(peak, outward, thr, None)?;
        let inner = edge(peak, -outward, thr, Some(v))?;
        Some(Line {
            centre: u((outer + inner) / 2.0),
            width: (outer - inner).abs() * PROFILE_STEP_PX,
        })
    };
    Some((line(l, -1)?, line(r, 1)?))
}

/// The band of ink around the centre of a profile (as in [`doubled_lines`]): the offsets of
/// its edges, where the darkness crosses [`BAND_LEVEL`] (interpolated). `None` when the centre
/// is lighter or an edge lies past the end of the profile.
fn band(p: &[f64]) -> Option<(f64, f64)> {
    let n = p.len();
    let c = n / 2;
    if n < 3 || p[c] < BAND_LEVEL {
        return None;
    }
    let u = |x: f64| (x - c as f64) * PROFILE_STEP_PX;
    let mut lo = c;
    while p[lo] >= BAND_LEVEL {
        lo = lo.checked_sub(1)?;
    }
    let mut hi = c;
    while p[hi] >= BAND_LEVEL {
        hi += 1;
        if hi == n {
            return None;
        }
    }
    let cross = |out: usize, inn: usize| -> f64 {
        let (a, b) = (p[inn], p[out]);
        inn as f64 + (out as f64 - inn as f64) * (a - BAND_LEVEL) / (a - b)
    };
    Some((u(cross(lo, lo + 1)), u(cross(hi, hi - 1))))
}

/// Runs `[start, end]` of `true` in `flags`, with holes of up to [`SPLIT_RUN_GAP`] bridged.
fn runs(flags: &[bool]) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for (i, &f) in flags.iter().enumerate() {
        if !f {
            continue;
        }
        match out.last_mut() {
            Some(last) if i - last.1 <= SPLIT_RUN_GAP + 1 => last.1 = i,
            _ => out.push((i, i)),
        }
    }
    out
}

/// Median filter of radius 2.
fn median5(v: &[f64]) -> Vec<f64> {
    (0..v.len())
        .map(|i| {
            let mut w: Vec<f64> = v[i.saturating_sub(2)..(i + 3).min(v.len())].to_vec();
            w.sort_by(|a, b| a.total_cmp(b));
            w[w.len() / 2]
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Splits constant-width strokes where they cover two parallel lines with a light gap between
/// them (pens that draw the thick parts of a letter with parallel strokes, which meet where
/// the letter thins): along each run of doubled samples the stroke is rerouted onto one line
/// and a new stroke follows the other, each at its line's measured width; outside the runs
/// the stroke keeps its centerline, and both ramp to it over one full width at the ends of a
/// run, where the lines meet. Returns the ids of the rerouted and the new strokes.
///
/// The profile across each 1 px sample spans the stroke's width and [`PROFILE_MARGIN_PX`]
/// more on both sides (`doubled_lines`). A stroke is split where runs of doubled samples are
/// at least [`SPLIT_MIN_RUN_WIDTHS`] widths and [`SPLIT_MIN_RUN_PX`] long. Limits: one split
/// per stroke and round (three lines side by side take two edit rounds); samples within half
/// a width of a stroke's ends (its caps) are not read; closed strokes are read as open at
/// their seam.
pub fn split_doubled(d: &mut Drawing, target: &GrayImage, opts: &EditOptions) -> Vec<StrokeId> {
    let span = d.paper - d.ink;
    if span.abs() < 1e-6 || d.freeze.points || d.freeze.width {
        return Vec::new();
    }
    let dark = |x: f64, y: f64| (d.paper - bilinear(target, x, y)) / span;
    struct Split {
        k: usize,
        rerouted: Vec<kurbo::Point>,
        width: f64,
        added: Vec<(Vec<kurbo::Point>, f64)>,
    }
    let mut splits = Vec::new();
    for (k, s) in d.strokes.iter().enumerate() {
        let full = s.mean_full_width();
        if s.width.len() != 1
            || full < SPLIT_MIN_WIDTH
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
        let m = ((half + PROFILE_MARGIN_PX) / PROFILE_STEP_PX).floor() as i64;
        let frames: Vec<_> = (0..=n)
            .map(|i| s.frame_at_t(&table, i as f64 / n as f64))
            .collect();
        let mut found: Vec<Option<(Line, Line)>> = vec![None; n + 1];
        let mut bands: Vec<Option<(f64, f64)>> = vec![None; n + 1];
        let mut profile = Vec::with_capacity((2 * m + 1) as usize);
        for (i, f) in frames.iter().enumerate() {
            let arc = len * i as f64 / n as f64;
            if !s.closed && (arc < half || arc > len - half) {
                continue;
            }
            profile.clear();
            profile.extend((-m..=m).map(|j| {
                let u = j as f64 * PROFILE_STEP_PX;
                dark(f.point.x + f.normal.x * u, f.point.y + f.normal.y * u)
            }));
            found[i] = doubled_lines(&profile, half);
            bands[i] = band(&profile);
        }
        let flags: Vec<bool> = found.iter().map(Option::is_some).collect();
        let min_run = (SPLIT_MIN_RUN_WIDTHS * full).max(SPLIT_MIN_RUN_PX) * n as f64 / len;
        let long: Vec<(usize, usize)> = runs(&flags)
            .into_iter()
            .filter(|&(a, b)| (b - a + 1) as f64 >= min_run)
            .collect();
        if long.is_empty() {
            continue;
        }
        let ramp = (full * n as f64 / len).ceil().max(1.0) as usize;
        let mut off: Vec<f64> = vec![0.0; n + 1];
        let mut added = Vec::new();
        let mut left_widths = Vec::new();
        for &(a, b) in &long {
            // Holes of the run take the lines of the last doubled sample before them.
            let mut lines: Vec<(Line, Line)> = Vec::new();
            for f in &found[a..=b] {
                match f {
                    Some(x) => lines.push(*x),
                    None => lines.push(*lines.last().expect("a run starts doubled")),
                }
            }
            let wl = median(lines.iter().map(|x| x.0.width).collect());
            let wr = median(lines.iter().map(|x| x.1.width).collect());
            let widest = lines
                .iter()
                .map(|x| x.1.centre + x.1.width / 2.0 - x.0.centre + x.0.width / 2.0)
                .fold(0.0, f64::max);
            // Beyond the run the lines touch (no valley) but stay side by side while the ink
            // is wider than one line: follow the band's edges until the lines meet.
            let side_by_side = |i: usize| -> Option<(f64, f64)> {
                let (le, re) = bands[i]?;
                let w = re - le;
                (w >= SPLIT_BAND_WIDTHS * wl.max(wr) && w <= widest + PROFILE_STEP_PX)
                    .then_some((le + wl / 2.0, re - wr / 2.0))
            };
            let (mut a2, mut b2) = (a, b);
            let mut before = Vec::new();
            while a2 > 0 {
                match side_by_side(a2 - 1) {
                    Some(x) => before.push(x),
                    None => break,
                }
                a2 -= 1;
            }
            before.reverse();
            let mut after = Vec::new();
            while b2 < n {
                match side_by_side(b2 + 1) {
                    Some(x) => after.push(x),
                    None => break,
                }
                b2 += 1;
            }
            let centres: Vec<(f64, f64)> = before
                .into_iter()
                .chain(lines.iter().map(|x| (x.0.centre, x.1.centre)))
                .chain(after)
                .collect();
            let (a, b) = (a2, b2);
            let l = median5(&centres.iter().map(|x| x.0).collect::<Vec<_>>());
            let r = median5(&centres.iter().map(|x| x.1).collect::<Vec<_>>());
            left_widths.push(wl);
            let lo = a.saturating_sub(ramp);
            let hi = (b + ramp).min(n);
            let ramped = |i: usize, line: &[f64]| -> f64 {
                if i < a {
                    line[0] * (1.0 - (a - i) as f64 / (ramp + 1) as f64)
                } else if i > b {
                    line[b - a] * (1.0 - (i - b) as f64 / (ramp + 1) as f64)
                } else {
                    line[i - a]
                }
            };
            for (i, o) in off.iter_mut().enumerate().take(hi + 1).skip(lo) {
                let v = ramped(i, &l);
                if v.abs() > o.abs() {
                    *o = v;
                }
            }
            let pts: Vec<kurbo::Point> = (lo..=hi)
                .map(|i| frames[i].point + frames[i].normal * ramped(i, &r))
                .collect();
            added.push((pts, wr.max(SPLIT_MIN_LINE_WIDTH)));
        }
        let mut rerouted: Vec<kurbo::Point> = frames
            .iter()
            .zip(&off)
            .map(|(f, &o)| f.point + f.normal * o)
            .collect();
        if s.closed {
            rerouted.pop();
        }
        splits.push(Split {
            k,
            rerouted,
            width: median(left_widths).max(SPLIT_MIN_LINE_WIDTH),
            added,
        });
    }
    let tol = opts.simplify_tolerance.max(0.5);
    let mut ids = Vec::new();
    for sp in splits {
        let base = d.strokes[sp.k].clone();
        let mut routed = base.clone();
        routed.points = spline_fit::fit_spline(&sp.rerouted, base.closed, tol);
        routed.width = vec![sp.width / 2.0];
        if routed.validate().is_err() {
            continue;
        }
        d.strokes[sp.k] = routed;
        ids.push(base.id);
        for (line, width) in sp.added {
            let mut ns = base.clone();
            ns.closed = false;
            ns.points = spline_fit::fit_spline(&line, false, tol);
            ns.width = vec![width / 2.0];
            if ns.validate().is_ok() {
                ids.push(d.push(ns));
            }
        }
    }
    ids
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::Stroke;
    use kurbo::Point;

    fn line(id: StrokeId, a: (f64, f64), b: (f64, f64), full_width: f64) -> Stroke {
        let (a, b) = (Point::new(a.0, a.1), Point::new(b.0, b.1));
        Stroke::new(
            id,
            vec![a, a.lerp(b, 1.0 / 3.0), a.lerp(b, 2.0 / 3.0), b],
            full_width,
        )
    }

    /// Paper 1, ink 0 along y = 20 for x in `inked` ranges.
    fn target(inked: &[(f64, f64)]) -> GrayImage {
        let mut t = GrayImage::filled(120, 40, 1.0);
        for y in 19..=20u32 {
            for x in 0..120u32 {
                if inked
                    .iter()
                    .any(|&(a, b)| (x as f64) >= a && (x as f64) < b)
                {
                    t.data[(y * 120 + x) as usize] = 0.0;
                }
            }
        }
        t
    }

    fn drawing(strokes: Vec<Stroke>) -> Drawing {
        let mut d = Drawing::new(120, 40);
        d.strokes = strokes;
        d
    }

    #[test]
    fn ends_that_continue_each_other_across_ink_are_joined() {
        // Three pieces of one line (the middle one reversed), gaps of 8 px over ink specks.
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 2.0),
            line(2, (70.0, 20.0), (48.0, 20.0), 3.0),
            line(3, (78.0, 20.5), (110.0, 20.5), 2.0),
        ]);
        let t = target(&[(10.0, 111.0)]);
        let ids = join_ends(&mut d, &t);
        assert_eq!(d.strokes.len(), 1, "{:?}", d.strokes);
        let s = &d.strokes[0];
        assert_eq!(ids, vec![s.id]);
        // The longest piece's id survives; the chain runs from one free end to the other.
        assert_eq!(s.id, 3);
        let (first, last) = (s.points[0], *s.points.last().unwrap());
        let ends = [first.x.min(last.x), first.x.max(last.x)];
        assert_eq!(ends, [10.0, 110.0]);
        assert_eq!(s.points.len(), 3 * 5 + 1, "three pieces and two bridges");
        // Consecutive control points never jump back: the joined line is monotone in x.
        let dx: Vec<f64> = s.points.windows(2).map(|w| w[1].x - w[0].x).collect();
        assert!(
            dx.iter().all(|&v| v >= -1e-9) || dx.iter().all(|&v| v <= 1e-9),
            "{dx:?}"
        );
        // The width is the pieces' widths, fitted over the joined length.
        let mean = s.mean_full_width();
        assert!((2.0..=3.0).contains(&mean), "{mean}");
    }

    #[test]
    fn dashes_corners_and_frozen_strokes_stay_apart() {
        // Over paper (a dashed line): not joined.
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 2.0),
            line(2, (48.0, 20.0), (80.0, 20.0), 2.0),
        ]);
        assert!(join_ends(&mut d, &target(&[(10.0, 40.0), (48.0, 80.0)])).is_empty());
        assert_eq!(d.strokes.len(), 2);
        // A gap of a pixel needs no ink.
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 2.0),
            line(2, (41.0, 20.0), (80.0, 20.0), 2.0),
        ]);
        assert_eq!(join_ends(&mut d, &target(&[])).len(), 1);
        // A right angle: not joined.
        let ink = target(&[(0.0, 120.0)]);
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 2.0),
            line(2, (41.0, 21.0), (41.0, 39.0), 2.0),
        ]);
        assert!(join_ends(&mut d, &ink).is_empty());
        // Widths too different, or a frozen piece: not joined.
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 1.0),
            line(2, (41.0, 20.0), (80.0, 20.0), 6.0),
        ]);
        assert!(join_ends(&mut d, &ink).is_empty());
        let mut d = drawing(vec![
            line(1, (10.0, 20.0), (40.0, 20.0), 2.0),
            line(2, (41.0, 20.0), (80.0, 20.0), 2.0),
        ]);
        d.strokes[1].freeze.points = true;
        assert!(join_ends(&mut d, &ink).is_empty());
        assert_eq!(d.strokes.len(), 2);
    }

    /// Paper 1 with ink 0 on the given pixel rows, across the whole 120 px width.
    fn rows(inked: &[u32]) -> GrayImage {
        let mut t = GrayImage::filled(120, 40, 1.0);
        for &y in inked {
            for x in 0..120u32 {
                t.data[(y * 120 + x) as usize] = 0.0;
            }
        }
        t
    }

    /// The centre height and full width of a horizontal stroke.
    fn height_and_width(s: &Stroke) -> (f64, f64) {
        let ys: Vec<f64> = sample_centerline(s, 1.0).iter().map(|p| p.y).collect();
        (
            ys.iter().sum::<f64>() / ys.len() as f64,
            s.mean_full_width(),
        )
    }

    #[test]
    fn a_profile_of_two_lines_gives_their_centres_and_widths() {
        // Two 2 px lines (8 samples of 0.25 px) with a 1 px gap, centred on the profile.
        let mut p = vec![0.0; 33];
        for v in &mut p[6..14] {
            *v = 1.0;
        }
        for v in &mut p[18..26] {
            *v = 1.0;
        }
        let (l, r) = doubled_lines(&p, 2.0).expect("doubled");
        assert!(
            (l.centre + 1.625).abs() < 0.2 && (r.centre - 1.375).abs() < 0.2,
            "{l:?} {r:?}"
        );
        assert!(
            (l.width - 2.0).abs() < 0.3 && (r.width - 2.0).abs() < 0.3,
            "{l:?} {r:?}"
        );
        // The valley must lie under the stroke (within `reach` of the centre): shifted by
        // 1 px, the gap spans offsets -1.5 to -0.75 px.
        let shifted: Vec<f64> = p[4..].iter().copied().chain([0.0; 4]).collect();
        assert!(doubled_lines(&shifted, 2.0).is_some());
        assert!(doubled_lines(&shifted, 0.5).is_none());
        // A shallow valley, a solid band, or a faint line are not two lines.
        let mut shallow = p.clone();
        for v in &mut shallow[14..18] {
            *v = 0.8;
        }
        assert!(doubled_lines(&shallow, 2.0).is_none());
        let solid: Vec<f64> = (0..33)
            .map(|i| if (6..26).contains(&i) { 1.0 } else { 0.0 })
            .collect();
        assert!(doubled_lines(&solid, 2.0).is_none());
        let mut faint = p.clone();
        for v in &mut faint[18..26] {
            *v = 0.4;
        }
        assert!(doubled_lines(&faint, 2.0).is_none());
        // A line cut off by the end of the profile is not measured.
        assert!(doubled_lines(&p[6..], 2.0).is_none());
        // The band spans both lines, edges at half darkness.
        let (lo, hi) = band(&solid).expect("band");
        assert!(
            (lo + 2.5).abs() < 0.2 && (hi - 2.5).abs() < 0.2,
            "{lo} {hi}"
        );
        assert!(band(&p).is_none(), "the centre of the profile is the gap");
    }

    #[test]
    fn a_stroke_over_two_parallel_lines_is_split_onto_them() {
        // Lines on rows 17-18 (centre y 18) and 20-21 (centre y 21), a gap on row 19; one
        // 6 px stroke covers both.
        let t = rows(&[17, 18, 20, 21]);
        let mut d = drawing(vec![line(1, (10.0, 19.5), (110.0, 19.5), 6.0)]);
        let ids = split_doubled(&mut d, &t, &EditOptions::default());
        assert_eq!(d.strokes.len(), 2, "{:?}", d.strokes);
        assert_eq!(ids.len(), 2);
        assert!(ids.contains(&1), "the stroke keeps its id: {ids:?}");
        let mut lines: Vec<(f64, f64)> = d.strokes.iter().map(height_and_width).collect();
        lines.sort_by(|a, b| a.0.total_cmp(&b.0));
        for ((y, w), want) in lines.iter().zip([18.0, 21.0]) {
            assert!((y - want).abs() < 0.35, "{lines:?}");
            assert!((w - 2.0).abs() < 0.5, "{lines:?}");
        }
        // The new stroke spans the doubled run, nearly the stroke's whole length.
        let new = d.strokes.iter().find(|s| s.id != 1).unwrap();
        assert!(stroke_length(new) > 80.0, "{}", stroke_length(new));
    }

    #[test]
    fn solid_strokes_neighbours_and_frozen_strokes_are_not_split() {
        let opts = EditOptions::default();
        // A solid 5 px band.
        let mut d = drawing(vec![line(1, (10.0, 19.5), (110.0, 19.5), 6.0)]);
        assert!(split_doubled(&mut d, &rows(&[17, 18, 19, 20, 21]), &opts).is_empty());
        // A 3 px stroke on the upper line: the gap lies past its side, under no stroke.
        let t = rows(&[17, 18, 20, 21]);
        let mut d = drawing(vec![line(1, (10.0, 17.8), (110.0, 17.8), 3.0)]);
        assert!(split_doubled(&mut d, &t, &opts).is_empty());
        // Frozen strokes, points or widths.
        for k in 0..3 {
            let mut d = drawing(vec![line(1, (10.0, 19.5), (110.0, 19.5), 6.0)]);
            match k {
                0 => d.strokes[0].freeze.stroke = true,
                1 => d.strokes[0].freeze.points = true,
                _ => d.freeze.width = true,
            }
            assert!(split_doubled(&mut d, &t, &opts).is_empty(), "{k}");
            assert_eq!(d.strokes.len(), 1);
        }
        // A short doubled stretch (under two widths) is left alone.
        let mut t = GrayImage::filled(120, 40, 1.0);
        for y in 17..=21u32 {
            for x in 0..120u32 {
                let gap = y == 19 && (50..58).contains(&x);
                t.data[(y * 120 + x) as usize] = if gap { 1.0 } else { 0.0 };
            }
        }
        let mut d = drawing(vec![line(1, (10.0, 19.5), (110.0, 19.5), 6.0)]);
        assert!(split_doubled(&mut d, &t, &opts).is_empty());
    }
}
