//! Joining: two strokes whose ends continue each other become one (geometry stage, when
//! [`super::EditOptions::join`]). Textured input breaks strokes at dry gaps and grain, which
//! this repairs.
//!
//! Owns [`join_ends`] and its thresholds (`JOIN_*`).
//!
//! Algorithm: every pair of ends of two joinable strokes is a candidate when the gap is within
//! [`JOIN_GAP_WIDTHS`] mean half-widths (at least [`JOIN_MAX_GAP_PX`]), the two directions face
//! each other within [`JOIN_MAX_ANGLE_DEG`] (and, across a gap of more than a pixel, both point
//! along it), the widths are within [`JOIN_WIDTH_RATIO`], and a gap longer than
//! [`JOIN_FREE_GAP_PX`] runs over ink. Candidates are taken best first (gap in half-widths plus
//! the bend), each end once and never closing a loop; each chain of strokes is walked from a
//! free end into one stroke, bridged across each gap by a cubic along both end tangents (ends
//! under half a pixel apart meet at their midpoint), with the width polynomial refitted over
//! the joined length and the solid texture's logit averaged by length. The joined stroke keeps
//! the id of the chain's longest stroke and is appended.
//!
//! Limits: only open strokes of the geometry stage (width degree at most
//! [`JOIN_MAX_WIDTH_DEGREE`], a solid texture) with nothing frozen are joined; ends are compared
//! pairwise, so the cost is quadratic in the number of strokes.

use super::stroke_length;
use crate::engine::init::spline_fit::weighted_poly_fit;
use crate::engine::render::GrayImage;
use crate::engine::stroke::{Drawing, StrokeId};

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

#[cfg(test)]
mod tests {
    use super::super::test_util::{drawing, line};
    use super::*;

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
}
