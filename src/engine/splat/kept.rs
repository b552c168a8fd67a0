//! Kept sample layouts: a stroke keeps its samples for several evaluations, following the
//! stroke as the fit moves it, instead of being laid out anew at each.
//!
//! Owns: what a kept layout must match to be reused ([`LayoutKey`]), which strokes are laid
//! out again ([`relayout_into`]), how a kept layout follows its stroke ([`follow_stroke`]), and
//! the expansions on kept layouts ([`expand_kept_into`], [`expand_samples_kept_into`]).
//!
//! Algorithm: a layout is reused for `every` evaluations of the same stroke (id, parameter
//! counts, closedness). At each, its body samples keep their normalised arc length `T` and go
//! to where that `T` now is on the stroke, their cells scale with the stroke's length, and
//! every sample's rows follow its band extent up to its slots.
//!
//! Behaviour: `every` = 1 lays every stroke out anew (the layout of [`super::expand_into`]);
//! the result does not depend on the thread count.
//!
//! Limits: until the next layout a kept layout fixes the sample counts, the bands, the
//! bend-aware spacing of `T` and the caps (their count and offsets in pixels).
//! `shaders/adam.wgsl` and `shaders/rows.wgsl` do what [`follow_stroke`] does on the device.

use super::layout::{extent_along, rows_at, stroke_samples, SampleKind, LAYOUT_SCRATCH, MIN_CELL};
use super::splats::{LayoutKey, Splats, StrokeLayout};
use crate::engine::stroke::{Drawing, Stroke};
use rayon::prelude::*;

/// Shortest laid-out length a kept layout scales its cells from, px: below it the stroke
/// was laid out as a dot, whose cells do not stand for a length of centerline.
pub const MIN_LAID_LEN: f64 = 1e-6;

/// Makes a kept layout follow its stroke as the fit moves it ([`expand_kept_into`]): each body
/// sample goes to where its normalised arc length `T` now is (its segment and Bézier parameter,
/// from the stroke's arc-length table now), and its cell is scaled by the stroke's length now
/// over its length at the layout, so the samples stay equidistant in arc length and a stroke
/// that grows does not draw too little ink. Every sample's rows follow its band extent now (the
/// layout's rule, [`rows_at`]), up to its [`Sample::slots`](super::layout::Sample::slots): rows
/// kept as laid out would lag a width the fit changes, and cost score (see docs/benchmarks.md).
/// The sample count, the bands and the caps (their offsets, cells and count) stay as laid out;
/// `part.count` is the rows' sum again. `shaders/adam.wgsl` (`write`) does the same with the
/// positions and cells on the device between the iterations of a chain, and `shaders/rows.wgsl`
/// with the rows.
pub(super) fn follow_stroke(stroke: &Stroke, part: &mut StrokeLayout) {
    if part.samples.is_empty() {
        return;
    }
    LAYOUT_SCRATCH.with_borrow_mut(|s| {
        s.table.rebuild(stroke);
        let ratio = if part.laid_len > MIN_LAID_LEN {
            s.table.length() / part.laid_len
        } else {
            1.0
        };
        let extent_at = extent_along(stroke);
        // The body samples and the interior ones are each in increasing `T`: the hint
        // walks each run (`locate_from` bisects where a run starts again).
        let mut hint = 0;
        for smp in &mut part.samples {
            let a = match &mut smp.kind {
                SampleKind::Body { segment, t } => {
                    let pos = s.table.locate_from(smp.t_norm, &mut hint);
                    *segment = pos.segment;
                    *t = pos.t;
                    smp.cell = (smp.laid_cell * ratio).max(MIN_CELL);
                    extent_at(smp.t_norm)
                }
                SampleKind::Cap { u, .. } => {
                    let a_end = extent_at(smp.t_norm);
                    (a_end * a_end - *u * *u).max(0.0).sqrt()
                }
            };
            smp.rows = rows_at(smp.band, a).min(smp.slots);
        }
    });
    part.count = part.samples.iter().map(|s| s.rows).sum();
}

/// The sample layout of every stroke (positions along T, rows, bands, pitches).
pub(super) fn layout_into(drawing: &Drawing, sp: &mut Splats) {
    relayout_into(drawing, sp, 1);
}

/// Lays out the strokes whose layout in `sp` is missing, of another stroke, or was used
/// `every` times (at least once); returns how many.
pub(super) fn relayout_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let every = every.max(1);
    sp.parts
        .resize_with(drawing.strokes.len(), StrokeLayout::default);
    sp.parts
        .par_iter_mut()
        .zip(drawing.strokes.par_iter())
        .enumerate()
        .map(|(i, (part, stroke))| {
            let key = LayoutKey::of(stroke);
            if part.key == Some(key) && part.uses < every {
                part.uses += 1;
                follow_stroke(stroke, part);
                return 0;
            }
            part.samples.clear();
            part.key = None;
            part.uses = 1;
            if stroke.validate().is_ok() {
                part.laid_len = stroke_samples(stroke, i, &mut part.samples);
                part.key = Some(key);
            }
            part.count = part.samples.iter().map(|s| s.rows).sum();
            1
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::layout::{Sample, ROW_HEADROOM};
    use crate::engine::splat::profile::{self, Band, BandCalibration, ALONG_PITCH_MAX};
    use crate::engine::splat::test_drawings::two_strokes;
    use crate::engine::splat::{expand, expand_kept_into, expand_samples_kept_into, reexpand};
    use crate::engine::stroke::ArcLengthTable;
    use kurbo::Point;

    /// A kept layout follows its stroke: after the stroke grew, each body sample sits where
    /// its `T` now is and stands for a cell scaled by the growth, so where the growth leaves
    /// the sample count as it was, the body samples are those of a fresh layout; the caps
    /// stay as laid out.
    #[test]
    fn a_kept_layout_follows_its_stroke() {
        use crate::engine::stroke::SplinePos;
        let mut d0 = Drawing::new(128, 64);
        let pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point::new(x, y)).collect();
        // Gently curved: equidistant samples (no bend shortens the pitch).
        d0.push(Stroke::new(
            0,
            pts(&[(10., 30.), (40., 33.), (70., 33.), (100., 30.)]),
            1.5,
        ));
        let len0 = ArcLengthTable::new(&d0.strokes[0]).length();
        let n0 = (len0 / ALONG_PITCH_MAX).ceil();
        // Grown along x by half the way to the next sample count.
        let grow = 1.0 + 0.5 * (n0 * ALONG_PITCH_MAX - len0) / len0;
        assert!(
            grow > 1.0 + 1e-4,
            "{len0} px is nearly a whole number of pitches"
        );
        let mut d1 = d0.clone();
        for p in &mut d1.strokes[0].points {
            p.x = 10.0 + (p.x - 10.0) * grow;
        }
        let mut kept = Splats::default();
        expand_kept_into(&d0, &mut kept, 4);
        let laid = kept.parts[0].samples.clone();
        expand_kept_into(&d1, &mut kept, 4);
        let fresh = expand(&d1);
        let (followed, fresh) = (&kept.parts[0].samples, &fresh.parts[0].samples);
        let body = |v: &[Sample]| -> Vec<Sample> {
            v.iter()
                .filter(|s| matches!(s.kind, SampleKind::Body { .. }))
                .copied()
                .collect()
        };
        let (fb, nb) = (body(followed), body(fresh));
        assert_eq!(fb.len(), nb.len(), "the growth kept the sample count");
        let table = ArcLengthTable::new(&d1.strokes[0]);
        let ratio = table.length() / len0;
        for ((f, n), l) in fb.iter().zip(&nb).zip(body(&laid)) {
            let (SampleKind::Body { segment: sf, t: tf }, SampleKind::Body { segment: sn, t: tn }) =
                (f.kind, n.kind)
            else {
                unreachable!()
            };
            assert_eq!(f.t_norm, l.t_norm, "a kept sample keeps its T");
            assert_eq!(table.locate(f.t_norm), SplinePos { segment: sf, t: tf });
            assert!(sf == sn && (tf - tn).abs() < 1e-12, "{tf} vs fresh {tn}");
            assert!((f.cell - l.cell * ratio).abs() < 1e-12);
            assert!(
                (f.cell - n.cell).abs() < 1e-9,
                "{} vs fresh {}",
                f.cell,
                n.cell
            );
        }
        // The laid cells were shorter than the grown stroke's: following changed them.
        assert!(body(&laid)[0].cell < fb[0].cell - 1e-4);
        let caps = |v: &[Sample]| -> Vec<String> {
            v.iter()
                .filter(|s| matches!(s.kind, SampleKind::Cap { .. }))
                .map(|s| format!("{s:?}"))
                .collect()
        };
        assert!(!caps(&laid).is_empty());
        assert_eq!(caps(followed), caps(&laid));
    }

    /// A kept layout's rows follow the stroke's width (the layout's rule, as a fresh layout
    /// of the same samples gives them) up to `ROW_HEADROOM` rows more than laid out, and
    /// down; its Gaussians are those rows.
    #[test]
    fn a_kept_layouts_rows_follow_its_width() {
        let mut d0 = Drawing::new(128, 64);
        d0.push(Stroke::new(
            0,
            vec![
                Point::new(10., 30.),
                Point::new(40., 30.),
                Point::new(70., 30.),
                Point::new(100., 30.),
            ],
            4.0,
        ));
        let interior = |v: &[Sample]| -> Vec<usize> {
            v.iter()
                .filter(|s| s.band == Band::Interior)
                .map(|s| s.rows)
                .collect()
        };
        let mut kept = Splats::default();
        expand_kept_into(&d0, &mut kept, 100);
        let laid = kept.parts[0].samples.clone();
        let laid_rows = interior(&laid)[0];
        assert!(laid_rows >= 2 && interior(&laid).iter().all(|&r| r == laid_rows));
        let with_width = |w: f64| {
            let mut d = d0.clone();
            d.strokes[0].width[0] = w;
            d
        };
        // The smallest widths that give the fresh layout one, three and minus one interior
        // rows more than laid out.
        let width_for = |rows: usize| {
            let w0 = d0.strokes[0].width[0];
            (1..4000)
                .map(|k| w0 + if rows > laid_rows { 1e-3 } else { -1e-3 } * k as f64)
                .find(|&w| interior(&expand(&with_width(w)).parts[0].samples)[0] == rows)
                .expect("a width of those rows")
        };
        for (rows, want) in [
            (laid_rows + 1, laid_rows + 1),
            (laid_rows + 3, laid_rows + ROW_HEADROOM),
            (laid_rows - 1, laid_rows - 1),
        ] {
            let d = with_width(width_for(rows));
            expand_kept_into(&d, &mut kept, 100);
            let part = &kept.parts[0];
            let fresh = expand(&d);
            let fresh = &fresh.parts[0].samples;
            assert_eq!(part.samples.len(), laid.len(), "the layout was kept");
            assert!(
                interior(&part.samples).iter().all(|&r| r == want),
                "{rows} rows"
            );
            for (f, l) in part.samples.iter().zip(&laid) {
                match (f.band, f.kind) {
                    (Band::Edge, _) => assert_eq!(f.rows, l.rows),
                    (_, SampleKind::Cap { at_end, u }) => {
                        let a =
                            BandCalibration::get().half_extent(d.strokes[0].half_width(f.t_norm));
                        let chord = (a * a - u * u).max(0.0).sqrt();
                        let want = profile::rows_for(chord).min(l.rows + ROW_HEADROOM);
                        assert_eq!(f.rows, want, "cap at end {at_end}, u {u}");
                    }
                    _ => assert!(f.rows <= l.rows + ROW_HEADROOM),
                }
            }
            if want == rows {
                // Within the headroom the body rows are the fresh layout's (its body and
                // interior samples are the kept ones: the width does not move them).
                let body = |v: &[Sample]| -> Vec<(Band, usize)> {
                    v.iter()
                        .filter(|s| matches!(s.kind, SampleKind::Body { .. }))
                        .map(|s| (s.band, s.rows))
                        .collect()
                };
                assert_eq!(body(&part.samples), body(fresh));
            }
            let rows_sum: usize = part.samples.iter().map(|s| s.rows).sum();
            assert_eq!(part.count, rows_sum);
            assert_eq!(kept.gaussians.len(), rows_sum);
        }
    }

    /// A kept layout is reused for `every` evaluations, then laid out again; a stroke whose
    /// id or parameter counts changed is laid out at once, the others keep theirs.
    #[test]
    fn kept_layouts_are_reused_then_refreshed() {
        let d0 = two_strokes();
        // Stretched along x by 5 %: a fresh layout has more samples.
        let mut d1 = d0.clone();
        for s in &mut d1.strokes {
            for p in &mut s.points {
                p.x = 8.0 + (p.x - 8.0) * 1.05;
            }
        }
        let gaussians = |sp: &Splats| sp.gaussians.clone();
        let mut kept = Splats::default();
        assert_eq!(expand_kept_into(&d0, &mut kept, 3), 2, "first use lays out");
        let fresh0 = expand(&d0);
        assert_eq!(gaussians(&kept), gaussians(&fresh0));
        // Uses 2 and 3: the layout of d0, evaluated at d1.
        let mut on_old = fresh0.clone();
        reexpand(&d1, &mut on_old);
        let fresh1 = expand(&d1);
        assert_ne!(
            fresh1.gaussians.len(),
            on_old.gaussians.len(),
            "the stretch changes a fresh layout"
        );
        // (It follows d1's arc length, [`follow_stroke`]: as many Gaussians, moved.)
        let mut second = None;
        for _ in 0..2 {
            assert_eq!(expand_kept_into(&d1, &mut kept, 3), 0);
            assert_eq!(kept.gaussians.len(), on_old.gaussians.len());
            assert_ne!(gaussians(&kept), gaussians(&on_old));
            // Following the same drawing twice lands on the same samples.
            let g = gaussians(&kept);
            assert!(second.as_ref().is_none_or(|s| *s == g));
            second = Some(g);
        }
        // Use 4: laid out anew.
        assert_eq!(expand_kept_into(&d1, &mut kept, 3), 2);
        assert_eq!(gaussians(&kept), gaussians(&fresh1));
        // A control point more on the second stroke: that stroke alone is laid out.
        let mut d2 = d1.clone();
        let p = d2.strokes[1].points.clone();
        let mid = |a: Point, b: Point| a.midpoint(b);
        d2.strokes[1].points = vec![
            p[0],
            mid(p[0], p[1]),
            p[1],
            mid(p[1], p[2]),
            p[2],
            mid(p[2], p[3]),
            p[3],
        ];
        assert!(d2.validate().is_ok());
        assert_eq!(expand_kept_into(&d2, &mut kept, 3), 1);
        // Another stroke in the first place (new id): laid out, the second kept.
        let mut d3 = d2.clone();
        d3.strokes[0].id = 77;
        assert_eq!(expand_kept_into(&d3, &mut kept, 3), 1);
        // every = 1 is a fresh layout each time, as expand_into.
        let mut once = Splats::default();
        for _ in 0..2 {
            assert_eq!(expand_kept_into(&d1, &mut once, 1), 2);
            assert_eq!(gaussians(&once), gaussians(&fresh1));
        }
        // The GPU's share keeps it alike.
        let mut samples = Splats::default();
        assert_eq!(expand_samples_kept_into(&d0, &mut samples, 2), 2);
        assert_eq!(expand_samples_kept_into(&d1, &mut samples, 2), 0);
        assert_eq!(samples.gaussian_count(), fresh0.gaussians.len());
        assert_eq!(expand_samples_kept_into(&d1, &mut samples, 2), 2);
        assert_eq!(samples.gaussian_count(), fresh1.gaussians.len());
    }
}
