//! Splitting doubled lines (clean input, geometry stage): where a constant-width stroke covers
//! two parallel lines with a light gap between them (pen-plotter fonts draw the thick parts of
//! a letter so), it is rerouted onto one line and a new stroke follows the other.
//!
//! Owns [`split_doubled`] and its thresholds (`SPLIT_*`, [`PROFILE_MARGIN_PX`]); the profiles
//! across the stroke are read by [`super::profile`].
//!
//! Algorithm: the stroke is sampled every pixel of arc length; at each sample the darkness
//! profile across it is read, and a run of doubled samples long enough (see
//! [`split_doubled`]) is followed past its ends while the ink stays two lines wide, and
//! median-filtered. The stroke takes the first line's offsets, a new stroke the second's, both
//! ramping back to the centerline over one full width; both are refitted by the spline
//! fitter.
//!
//! Limits: see [`split_doubled`]: one split per stroke and round, caps not read, closed strokes
//! read as open at their seam; not run on textured input (grain lightens the centres of
//! strokes).

use super::profile::{band, bilinear, doubled_lines, Line, PROFILE_STEP_PX};
use super::EditOptions;
use crate::engine::init::spline_fit;
use crate::engine::render::GrayImage;
use crate::engine::stroke::{ArcLengthTable, Drawing, StrokeId};

/// Strokes narrower than this (full width, px) are never split.
pub const SPLIT_MIN_WIDTH: f64 = 2.5;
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
/// Narrowest line (full width, px) a split makes.
pub const SPLIT_MIN_LINE_WIDTH: f64 = 0.8;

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
        if full < SPLIT_MIN_WIDTH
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
        let frames: Vec<_> = (0..=n)
            .map(|i| s.frame_at_t(&table, i as f64 / n as f64))
            .collect();
        let mut found: Vec<Option<(Line, Line)>> = vec![None; n + 1];
        let mut bands: Vec<Option<(f64, f64)>> = vec![None; n + 1];
        let mut profile = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            let arc = len * i as f64 / n as f64;
            // The stroke's own half-width here: a variable-width stroke that swells over two
            // lines is read across its swell.
            let local = s.half_width(i as f64 / n as f64).max(0.0);
            if !s.closed && (arc < local || arc > len - local) {
                continue;
            }
            let m = ((local + PROFILE_MARGIN_PX) / PROFILE_STEP_PX).floor() as i64;
            profile.clear();
            profile.extend((-m..=m).map(|j| {
                let u = j as f64 * PROFILE_STEP_PX;
                dark(f.point.x + f.normal.x * u, f.point.y + f.normal.y * u)
            }));
            found[i] = doubled_lines(&profile, local);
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
    use super::super::test_util::{drawing, line};
    use super::super::{sample_centerline, stroke_length};
    use super::*;
    use crate::engine::stroke::Stroke;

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
    fn a_variable_width_stroke_that_swells_over_two_lines_is_split() {
        // The same two lines, under a stroke 3 px wide at its ends that swells to 6 px over
        // the doubled stretch in its middle (the lines meet at its ends).
        let mut t = GrayImage::filled(120, 40, 1.0);
        for x in 0..120u32 {
            let rows: &[u32] = if (25..95).contains(&x) {
                &[17, 18, 20, 21]
            } else {
                &[18, 19, 20]
            };
            for &y in rows {
                t.data[(y * 120 + x) as usize] = 0.0;
            }
        }
        let mut s = line(1, (10.0, 19.5), (110.0, 19.5), 3.0);
        // Half-width 1.5 at the ends, 3 in the middle.
        s.width = vec![1.5, 6.0, -6.0];
        let mut d = drawing(vec![s]);
        let ids = split_doubled(&mut d, &t, &EditOptions::default());
        assert_eq!(d.strokes.len(), 2, "{:?}", d.strokes);
        assert_eq!(ids.len(), 2);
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
