//! The sample layout of one stroke: where its centerline samples sit, how many rows each has
//! in which band ([`profile::Band`]), and how much centerline each stands for.
//!
//! Owns: [`Sample`] (one laid-out sample), the bend-aware spacing along a stroke
//! ([`along_layout`]), the layout of one stroke ([`stroke_samples`]: body samples, round caps,
//! the interior samples of split bands) and the rule a sample's rows follow its band extent by
//! ([`rows_at`], up to [`ROW_HEADROOM`] rows more than laid out).
//!
//! Algorithm: the stroke's arc-length table is probed at equidistant `T`; at each probe the
//! stretch `1 + a|κ|` of the outer rows (for the interior, `1 + b|κ|`) says how much sparser
//! they are than the centerline. The pitch is [`profile::ALONG_PITCH_MAX`] (interior samples:
//! [`profile::INTERIOR_PITCH`]) where the largest stretch within the band's reach stays at or
//! below [`BEND_STRETCH_OK`], shorter by the stretch elsewhere; the samples sit at equal steps
//! of the cumulative sample density, so the pitch changes smoothly, and each stands for half
//! the distance between its neighbours. Open strokes get cap samples beyond each end, one
//! pitch apart on the half disc.
//!
//! Behaviour: a stroke that bends nowhere gets exactly the equidistant layout `T = j / n`.
//! A layout depends on its stroke alone (not on other strokes or the thread count).
//!
//! Limits: a layout is fixed within an evaluation (nothing differentiates it); the stretch
//! counts up to [`F_MAX`], so the pitch is shortened at most to `BEND_STRETCH_OK / F_MAX` of
//! the longest.

use super::profile::F_MAX;
use super::profile::{self, Band, BandCalibration, ALONG_PITCH_MAX, INTERIOR_PITCH};
use crate::engine::stroke::{ArcLengthTable, Stroke};

/// Outer rows may be this much sparser than the centerline before the pitch is shortened.
pub(super) const BEND_STRETCH_OK: f64 = 1.3;

/// Where a centerline sample sits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum SampleKind {
    /// On the centerline at Bézier parameter `t` of `segment`.
    Body { segment: usize, t: f64 },
    /// On a round cap, `u` px beyond the start (`at_end = false`) or the end.
    Cap { at_end: bool, u: f64 },
}

/// A centerline sample and the rows it expands to; kept so the adjoint can replay it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Sample {
    pub(super) stroke: usize,
    pub(super) kind: SampleKind,
    /// Normalised arc length (0 or 1 on caps).
    pub(super) t_norm: f64,
    pub(super) rows: usize,
    pub(super) band: Band,
    /// Length of centerline the sample stands for (its along-pitch), px.
    pub(super) cell: f64,
    /// `cell` as the layout set it: a kept layout scales it with the stroke's length
    /// ([`follow_stroke`](super::kept::follow_stroke)).
    pub(super) laid_cell: f64,
    /// The most rows a kept layout lets the sample follow its band to
    /// ([`follow_stroke`](super::kept::follow_stroke)), and so the Gaussian slots a device
    /// chain packs it with: `rows` + [`ROW_HEADROOM`] where the rows follow the width (full
    /// bands, interior rows, caps), `rows` on edge bands (always `2 · EDGE_ROWS`).
    pub(super) slots: usize,
}

/// Rows a kept layout's sample may gain over its layout's
/// ([`super::device::SampleView::slots`]): its band follows the stroke's width up to that many
/// rows more (and down to none). One row lets a kept layout's rows keep up with the width
/// as the fit changes it between layouts (more rows of headroom gain nothing past the
/// spread of the scores, see docs/benchmarks.md), and each row of headroom is a Gaussian
/// slot per sample in a device chain, so one.
pub const ROW_HEADROOM: usize = 1;

/// The slots of a sample laid out with `rows` rows in band `band` ([`Sample::slots`]).
fn slots_for(band: Band, rows: usize) -> usize {
    match band {
        Band::Edge => rows,
        Band::Full | Band::Interior => rows + ROW_HEADROOM,
    }
}

/// The rows a sample of band `band` has at band extent `a` (on caps, the half chord), as the
/// layout gives them: what a kept layout's rows follow
/// ([`follow_stroke`](super::kept::follow_stroke)), and what `shaders/rows.wgsl` computes in a
/// device chain.
pub(super) fn rows_at(band: Band, a: f64) -> usize {
    match band {
        Band::Full => profile::rows_for(a),
        Band::Edge => 2 * profile::EDGE_ROWS,
        Band::Interior => profile::interior_rows_for(a),
    }
}

/// Reach of the bend window beyond the band's half-extent, px: a sample's pitch is shortened
/// for the largest stretch within `a + BEND_WINDOW_PAD` of it along the centerline, so the
/// pitch changes gradually into and out of a bend.
const BEND_WINDOW_PAD: f64 = 2.0;

/// The along-layout of one set of samples of a stroke: normalised arc lengths `T` and the
/// length of centerline each sample stands for (its cell), px.
#[derive(Default)]
struct AlongLayout {
    t_norm: Vec<f64>,
    cell: Vec<f64>,
}

/// Samples along a stroke of length `len` at most `pitch_max` px apart where the band does
/// not bend, and closer where it does (both ends included on open strokes).
///
/// `stretch[j]` is the stretch `1 + a|κ|` of the band's outer rows at probe `j` of `probes + 1`
/// equidistant probes (`T = j / probes`). Where the largest stretch within `window` probes
/// stays below [`BEND_STRETCH_OK`] the pitch is `pitch_max`; elsewhere it is shortened by
/// `BEND_STRETCH_OK / stretch` (down to `1 / F_MAX` of the stretch). The samples follow the
/// cumulative sample density, so the pitch varies smoothly along the stroke; each sample's
/// cell is half the distance between its neighbours (the full gap at the ends of an open
/// stroke). A stroke that bends nowhere gets exactly the equidistant layout `T = j / n`.
/// The pitch is shortened only around a bend, not along the whole stroke, so a curvy wide
/// stroke has about the Gaussians per pixel of length of a straight one.
fn along_layout(
    len: f64,
    pitch_max: f64,
    closed: bool,
    stretch: &[f64],
    window: usize,
    out: &mut AlongLayout,
) {
    out.t_norm.clear();
    out.cell.clear();
    let shorten = |s: f64| {
        if s > BEND_STRETCH_OK {
            pitch_max * BEND_STRETCH_OK / s.min(F_MAX)
        } else {
            pitch_max
        }
    };
    let probes = stretch.len().saturating_sub(1);
    let bends = stretch.iter().any(|&s| s > BEND_STRETCH_OK);
    if !bends || probes == 0 || len <= 1e-6 {
        let n = ((len / pitch_max).ceil() as usize).max(1);
        let count = if closed { n } else { n + 1 };
        // A dot (zero length) still needs a positive cell for its mass.
        let pitch = if len / n as f64 > 1e-6 {
            len / n as f64
        } else {
            pitch_max
        };
        let denom = if closed { count } else { count - 1 }.max(1) as f64;
        for j in 0..count {
            out.t_norm
                .push(if count == 1 { 0.0 } else { j as f64 / denom });
            out.cell.push(pitch);
        }
        return;
    }
    // Pitch at each probe: the shortening for the largest stretch within the window (on a
    // closed stroke the window wraps around).
    let pitch: Vec<f64> = (0..=probes)
        .map(|j| {
            let m = if closed {
                // Probe `probes` is probe 0 again.
                let w = window.min(probes / 2);
                (j + probes - w..=j + probes + w)
                    .map(|k| stretch[k % probes])
                    .fold(1.0, f64::max)
            } else {
                stretch[j.saturating_sub(window)..=(j + window).min(probes)]
                    .iter()
                    .fold(1.0, |m: f64, &s| m.max(s))
            };
            shorten(m)
        })
        .collect();
    // Cumulative sample density N(T) over the probe intervals (each at the denser of its
    // two ends), then samples where N takes the values j · N(1) / n.
    let step = len / probes as f64;
    let mut cum = Vec::with_capacity(probes + 1);
    cum.push(0.0);
    for i in 0..probes {
        let rate = 1.0 / pitch[i].min(pitch[i + 1]);
        cum.push(cum[i] + rate * step);
    }
    let total = cum[probes];
    let n = (total.ceil() as usize).max(1);
    let count = if closed { n } else { n + 1 };
    let mut i = 0;
    for j in 0..count {
        let target = total * j as f64 / n as f64;
        while i + 1 < probes && cum[i + 1] <= target {
            i += 1;
        }
        let frac = ((target - cum[i]) / (cum[i + 1] - cum[i])).clamp(0.0, 1.0);
        let t = if !closed && j == n {
            1.0
        } else {
            ((i as f64 + frac) / probes as f64).min(1.0)
        };
        out.t_norm.push(t);
    }
    for j in 0..count {
        let gap = |a: usize, b: usize| {
            let d = out.t_norm[b] - out.t_norm[a];
            (if d < 0.0 { d + 1.0 } else { d }) * len
        };
        let c = if closed {
            if count == 1 {
                len
            } else {
                0.5 * (gap((j + count - 1) % count, j) + gap(j, (j + 1) % count))
            }
        } else if j == 0 {
            gap(0, 1)
        } else if j == count - 1 {
            gap(j - 1, j)
        } else {
            0.5 * gap(j - 1, j + 1)
        };
        out.cell.push(c.max(MIN_CELL));
    }
}

/// What [`stroke_samples`] works in, kept per thread: it runs once per stroke and
/// evaluation, and allocating these vectors each time would add to every layout.
#[derive(Default)]
pub(super) struct LayoutScratch {
    pub(super) table: ArcLengthTable,
    /// [`Stroke::curvature_bound`] of each segment.
    kappa_bound: Vec<f64>,
    stretch: Vec<f64>,
    stretch_in: Vec<f64>,
    at_probe: Vec<(crate::engine::stroke::SplinePos, f64)>,
    lay: AlongLayout,
}

thread_local! {
    pub(super) static LAYOUT_SCRATCH: std::cell::RefCell<LayoutScratch> =
        std::cell::RefCell::default();
}

/// Lays out the centerline samples of one stroke; returns its length.
pub(super) fn stroke_samples(stroke: &Stroke, index: usize, out: &mut Vec<Sample>) -> f64 {
    LAYOUT_SCRATCH.with_borrow_mut(|scratch| {
        stroke_samples_in(stroke, index, out, scratch, true);
        scratch.table.length()
    })
}

/// Shortest cell a sample stands for, px (a dot's samples still carry mass).
pub const MIN_CELL: f64 = 1e-6;

/// The band's half-extent at `T` on `stroke`. A constant width (one coefficient: every
/// stroke of a clean fit) has one, found once: `half_width` is then that coefficient at
/// every `T` (`0·T + c`), so this is the same value bit for bit, without a table lookup and
/// a division per probe and sample.
pub(super) fn extent_along(stroke: &Stroke) -> impl Fn(f64) -> f64 + '_ {
    let cal = BandCalibration::get();
    let constant = (stroke.width.len() == 1).then(|| cal.half_extent(stroke.width[0]));
    move |t_norm: f64| match constant {
        Some(a) => a,
        None => cal.half_extent(stroke.half_width(t_norm)),
    }
}

/// [`stroke_samples`] in `s`; `by_bound`: skip the curvature of probes whose segment's
/// curvature bound keeps the stretch below the threshold (false: every probe's, the
/// reference the tests hold the skipping to).
fn stroke_samples_in(
    stroke: &Stroke,
    index: usize,
    out: &mut Vec<Sample>,
    s: &mut LayoutScratch,
    by_bound: bool,
) {
    s.table.rebuild(stroke);
    let table = &s.table;
    let len = table.length();
    let extent_at = extent_along(stroke);
    // The stretch 1 + a|κ| of the outer rows at equidistant probes (for the interior samples,
    // 1 + b|κ| over the interior), which shortens the pitch on bends so the outer rows stay
    // dense.
    let probes = ((len / ALONG_PITCH_MAX).ceil() as usize).max(1);
    let stretch = &mut s.stretch;
    let stretch_in = &mut s.stretch_in;
    stretch.clear();
    stretch_in.clear();
    // Each probe's spline position and band extent: where the stroke does not bend, the
    // body samples sit exactly on the probes and reuse them.
    let at_probe = &mut s.at_probe;
    at_probe.clear();
    let kappa_bound = &mut s.kappa_bound;
    kappa_bound.clear();
    kappa_bound.extend((0..stroke.segment_count()).map(|i| stroke.curvature_bound(i)));
    let mut any_split = false;
    let mut a_max: f64 = 0.0;
    // The probes and each set of samples are in increasing `T`: the table is walked, not
    // bisected, from one to the next.
    let mut hint = 0;
    for j in 0..=probes {
        let t_norm = j as f64 / probes as f64;
        let pos = table.locate_from(t_norm, &mut hint);
        let a = extent_at(t_norm);
        // A stretch at or below the threshold counts as none (`along_layout`): where the
        // segment's curvature bound keeps it there, the probe's own curvature is not needed
        // (the layout is the same bit for bit, and the curvature is costly to evaluate).
        let bound = kappa_bound
            .get(pos.segment)
            .copied()
            .unwrap_or(f64::INFINITY);
        let curvature = if by_bound && 1.0 + a * bound <= BEND_STRETCH_OK {
            0.0
        } else {
            stroke.curvature_at(pos)
        };
        at_probe.push((pos, a));
        a_max = a_max.max(a);
        let mut s_in = 1.0;
        if profile::split_band(a) {
            any_split = true;
            s_in = 1.0 + (a - profile::EDGE_EXTENT) * curvature.abs();
        }
        stretch_in.push(s_in);
        stretch.push(1.0 + a * curvature.abs());
    }
    let step = len / probes as f64;
    let window = if step > 1e-9 {
        ((a_max + BEND_WINDOW_PAD) / step).ceil() as usize
    } else {
        0
    };
    let lay = &mut s.lay;
    let mut hint = 0;
    along_layout(len, ALONG_PITCH_MAX, stroke.closed, stretch, window, lay);
    for (j, (&t_norm, &cell)) in lay.t_norm.iter().zip(&lay.cell).enumerate() {
        let (pos, a) = match at_probe.get(j) {
            Some(&probe) if j as f64 / probes as f64 == t_norm => probe,
            _ => (table.locate_from(t_norm, &mut hint), extent_at(t_norm)),
        };
        let (band, rows) = if profile::split_band(a) {
            (Band::Edge, 2 * profile::EDGE_ROWS)
        } else {
            (Band::Full, profile::rows_for(a))
        };
        out.push(Sample {
            stroke: index,
            kind: SampleKind::Body {
                segment: pos.segment,
                t: pos.t,
            },
            t_norm,
            rows,
            band,
            cell,
            laid_cell: cell,
            slots: slots_for(band, rows),
        });
    }
    if !stroke.closed {
        let last = lay.cell.len() - 1;
        for (at_end, t_norm, pitch) in [(false, 0.0, lay.cell[0]), (true, 1.0, lay.cell[last])] {
            let a_end = extent_at(t_norm);
            if a_end <= 0.0 {
                continue;
            }
            // Samples on the half disc; the last one appears with a zero chord, so the count
            // changing with w does not make the image jump.
            let caps = (a_end / pitch + 0.5).ceil() as usize;
            for j in 1..=caps {
                let u = j as f64 * pitch;
                let chord = (a_end * a_end - u * u).max(0.0).sqrt();
                out.push(Sample {
                    stroke: index,
                    kind: SampleKind::Cap { at_end, u },
                    t_norm,
                    rows: profile::rows_for(chord),
                    band: Band::Full,
                    cell: pitch,
                    laid_cell: pitch,
                    slots: slots_for(Band::Full, profile::rows_for(chord)),
                });
            }
        }
    }
    // Interior samples: the same rule at the interior pitch, where the band is split.
    if any_split {
        along_layout(len, INTERIOR_PITCH, stroke.closed, stretch_in, window, lay);
        let mut hint = 0;
        for (&t_norm, &cell) in lay.t_norm.iter().zip(&lay.cell) {
            let a = extent_at(t_norm);
            let rows = profile::interior_rows_for(a);
            if rows == 0 {
                continue;
            }
            let pos = table.locate_from(t_norm, &mut hint);
            out.push(Sample {
                stroke: index,
                kind: SampleKind::Body {
                    segment: pos.segment,
                    t: pos.t,
                },
                t_norm,
                rows,
                band: Band::Interior,
                cell,
                laid_cell: cell,
                slots: slots_for(Band::Interior, rows),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::expand;
    use crate::engine::stroke::{Drawing, Texture};
    use kurbo::Point;

    /// Skipping the probes' curvature where the segment's bound allows changes no sample:
    /// the layouts of curvy strokes of every width equal those from every probe's curvature.
    #[test]
    fn skipping_bounded_curvature_leaves_the_layout_as_it_is() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (mut skipped, mut bends) = (0, 0);
        for k in 0..120 {
            let mut pts = vec![Point::new(100.0, 100.0)];
            let spread = [3.0, 15.0, 40.0][k % 3];
            for _ in 0..3 * (1 + k % 4) {
                let last = pts[pts.len() - 1];
                pts.push(Point::new(
                    last.x + rng.random_range(-spread..spread) + 6.0,
                    last.y + rng.random_range(-spread..spread),
                ));
            }
            let mut stroke = Stroke::new(1, pts, 0.5 + (k % 10) as f64 * 1.2);
            stroke.width.push(rng.random_range(-0.5..0.5));
            let (mut a, mut b) = (LayoutScratch::default(), LayoutScratch::default());
            let (mut fast, mut exact) = (Vec::new(), Vec::new());
            stroke_samples_in(&stroke, 0, &mut fast, &mut a, true);
            stroke_samples_in(&stroke, 0, &mut exact, &mut b, false);
            assert_eq!(format!("{fast:?}"), format!("{exact:?}"), "stroke {k}");
            let probes = a.stretch.len();
            skipped += a
                .stretch
                .iter()
                .zip(&b.stretch)
                .filter(|(x, y)| x != y)
                .count();
            bends += b.stretch.iter().filter(|&&v| v > BEND_STRETCH_OK).count();
            assert_eq!(probes, b.stretch.len());
        }
        // Both kinds occur: probes skipped, and bends that shorten the pitch.
        assert!(
            skipped > 1000 && bends > 100,
            "{skipped} skipped, {bends} bends"
        );
    }

    /// A constant width's extent, found once per stroke, lays out the same samples as the
    /// general path, which evaluates it per probe and sample (the same width written with a
    /// zero slope takes that path), for widths below, within and past the band table.
    #[test]
    fn a_constant_width_lays_out_as_the_general_path_does() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        for k in 0..60 {
            let mut pts = vec![Point::new(100.0, 100.0)];
            for _ in 0..3 * (1 + k % 3) {
                let last = pts[pts.len() - 1];
                pts.push(Point::new(
                    last.x + rng.random_range(-20.0..20.0) + 8.0,
                    last.y + rng.random_range(-20.0..20.0),
                ));
            }
            let w = [0.0, 0.2, 0.5, 1.3, 3.0, 7.5, 40.0][k % 7] + rng.random_range(0.0..0.1);
            let constant = Stroke::new(1, pts, 2.0 * w);
            let mut sloped = constant.clone();
            sloped.width.push(0.0);
            let (mut a, mut b) = (LayoutScratch::default(), LayoutScratch::default());
            let (mut once, mut each) = (Vec::new(), Vec::new());
            stroke_samples_in(&constant, 0, &mut once, &mut a, true);
            stroke_samples_in(&sloped, 0, &mut each, &mut b, true);
            assert_eq!(
                format!("{once:?}"),
                format!("{each:?}"),
                "stroke {k}, w {w}"
            );
            assert!(w < 0.1 || !once.is_empty());
        }
    }
    /// A wide stroke is split (interior samples, about 2× fewer Gaussians than full-band
    /// rows), with a one-cell texture or a textured one alike; a narrow one is not.
    #[test]
    fn wide_strokes_are_split_whatever_their_texture() {
        let pts = vec![
            Point::new(10.0, 50.0),
            Point::new(40.0, 20.0),
            Point::new(70.0, 80.0),
            Point::new(100.0, 50.0),
        ];
        let layout = |w: f64, rows: usize, cols: usize| {
            let mut d = Drawing::new(128, 128);
            let mut s = Stroke::new(0, pts.clone(), w);
            s.texture = Texture {
                rows,
                cols,
                logits: vec![1.5; rows * cols],
                k: 1.0,
                d: 0.0,
            };
            d.push(s);
            let sp = expand(&d);
            let interior = sp.parts[0]
                .samples
                .iter()
                .filter(|s| s.band == Band::Interior)
                .count();
            let len = ArcLengthTable::new(&d.strokes[0]).length();
            (sp.gaussians.len(), interior, len)
        };
        let (one_cell, interior, len) = layout(14.0, 1, 1);
        let (textured, interior_tex, _) = layout(14.0, 16, 32);
        assert!(interior > 0 && interior_tex == interior);
        assert_eq!(textured, one_cell);
        // Full-band rows would be 2a / ROW_PITCH_MAX ≈ 24 per sample, 40 per px of length;
        // the split band has 4 edge rows per sample and interior rows 1 px apart.
        let per_px = one_cell as f64 / len;
        assert!(per_px < 26.0, "{per_px} Gaussians per px of length");
        let (_, thin, _) = layout(2.0, 16, 32);
        assert_eq!(thin, 0);
    }

    /// One sharp bend shortens the pitch around the bend only: a hairpin with long straight
    /// arms has about the Gaussians per pixel of length of a straight stroke, not the 2-3×
    /// that one short pitch over the whole stroke gave.
    #[test]
    fn a_bend_shortens_the_pitch_only_around_it() {
        let (k, r) = (0.552_284_749_8, 6.0);
        let p = Point::new;
        let hairpin = vec![
            p(10.0, 64.0 - r),
            p(40.0, 64.0 - r),
            p(70.0, 64.0 - r),
            p(100.0, 64.0 - r),
            p(100.0 + k * r, 64.0 - r),
            p(100.0 + r, 64.0 - k * r),
            p(100.0 + r, 64.0),
            p(100.0 + r, 64.0 + k * r),
            p(100.0 + k * r, 64.0 + r),
            p(100.0, 64.0 + r),
            p(70.0, 64.0 + r),
            p(40.0, 64.0 + r),
            p(10.0, 64.0 + r),
        ];
        let straight = vec![p(10.0, 64.0), p(80.0, 64.0), p(150.0, 64.0), p(199.0, 64.0)];
        let per_px = |pts: Vec<Point>, w: f64| {
            let mut d = Drawing::new(256, 128);
            d.push(Stroke::new(0, pts, w));
            let len = ArcLengthTable::new(&d.strokes[0]).length();
            let sp = expand(&d);
            let cells: f64 = sp.parts[0]
                .samples
                .iter()
                .filter(|s| matches!(s.kind, SampleKind::Body { .. }) && s.band != Band::Interior)
                .map(|s| s.cell)
                .sum();
            (sp.gaussians.len() as f64 / len, cells / len)
        };
        for w in [3.0, 8.0] {
            let (bent, bent_cells) = per_px(hairpin.clone(), w);
            let (flat, flat_cells) = per_px(straight.clone(), w);
            assert!(
                bent < 1.4 * flat,
                "w {w}: {bent:.1} vs {flat:.1} Gaussians per px"
            );
            // The cells still tile the centerline (plus one cell at the ends).
            assert!(
                (bent_cells - flat_cells).abs() < 0.02,
                "{bent_cells} vs {flat_cells}"
            );
        }
    }
}
