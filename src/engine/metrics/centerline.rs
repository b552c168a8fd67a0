//! Centerline metrics: arc-length sampling, Chamfer distance, total length, stroke count.
//!
//! Owns the benchmark's centerline definitions (`score.py` `sample_strokes`, `chamfer_points`,
//! and `common.py` `sample_beziers`): each cubic of a stroke is sampled at
//! `n = max(2, ceil(L_poly / step) + 1)` equal steps of its parameter `t`, `L_poly` being the
//! length of its control polygon; the first sample of every cubic after the first is dropped
//! (it repeats the previous end). A stroke's length is the length of that polyline, and the
//! drawing's length the sum over strokes. The Chamfer distance of two point sets is
//! `½ (mean over P of the distance to the nearest G + mean over G of the distance to the
//! nearest P)`, in pixels.
//!
//! Algorithm: nearest points come from an R-tree ([`rstar`], bulk loaded), which answers exact
//! nearest-neighbour queries in logarithmic time whatever the layout (a uniform grid would be
//! slow when one set lies far from the other).
//!
//! Limits: "every 0.5 px" is the benchmark's rule above, so the spacing is in parameter, not
//! exactly in arc length (the control polygon bounds the arc length, so samples are at most
//! `step` apart along the curve). As in the benchmark, consecutive cubics of one stroke are
//! joined by the polyline even if they do not touch, and that jump counts in the length. A
//! cubic gets at most [`MAX_SAMPLES_PER_CUBIC`] samples (the benchmark has no cap); a
//! non-finite control polygon gives two samples.

use kurbo::{CubicBez, Point};
use rstar::RTree;

/// Sampling step of the benchmark, in pixels.
pub const SAMPLE_STEP: f64 = 0.5;

/// Most samples of one cubic (a control polygon of 65 536 px at 0.5 px), so that a cubic with
/// absurd coordinates cannot exhaust memory. Canvases up to 16 384 px a side never reach it.
pub const MAX_SAMPLES_PER_CUBIC: usize = 1 << 17;

/// Samples one stroke (a chain of cubics) as the benchmark does. Returns the samples and the
/// length of the polyline through them (0 for fewer than two samples).
pub fn sample_chain(beziers: &[CubicBez], step: f64) -> (Vec<Point>, f64) {
    let mut pts: Vec<Point> = Vec::new();
    let step = if step > 0.0 && step.is_finite() {
        step
    } else {
        SAMPLE_STEP
    };
    for b in beziers {
        let poly = b.p0.distance(b.p1) + b.p1.distance(b.p2) + b.p2.distance(b.p3);
        // A non-finite or absurd polygon length is clamped (module doc).
        let want = (poly / step).ceil();
        let n = if want.is_finite() {
            (want.clamp(0.0, MAX_SAMPLES_PER_CUBIC as f64) as usize + 1).max(2)
        } else {
            2
        };
        let dt = 1.0 / (n - 1) as f64;
        let first = usize::from(!pts.is_empty());
        for i in first..n {
            let t = if i + 1 == n { 1.0 } else { i as f64 * dt };
            pts.push(eval_cubic(b, t));
        }
    }
    let len = pts.windows(2).map(|w| w[0].distance(w[1])).sum();
    (pts, len)
}

/// The cubic at `t`, in the benchmark's Bernstein form.
fn eval_cubic(b: &CubicBez, t: f64) -> Point {
    let mt = 1.0 - t;
    let (c0, c1, c2, c3) = (mt * mt * mt, 3.0 * mt * mt * t, 3.0 * mt * t * t, t * t * t);
    Point::new(
        c0 * b.p0.x + c1 * b.p1.x + c2 * b.p2.x + c3 * b.p3.x,
        c0 * b.p0.y + c1 * b.p1.y + c2 * b.p2.y + c3 * b.p3.y,
    )
}

/// Samples every stroke ([`sample_chain`]) and returns all samples and the total length.
pub fn sample_strokes(strokes: &[Vec<CubicBez>], step: f64) -> (Vec<Point>, f64) {
    let mut all = Vec::new();
    let mut total = 0.0;
    for s in strokes {
        let (p, len) = sample_chain(s, step);
        all.extend(p);
        total += len;
    }
    (all, total)
}

/// Total centerline length of the strokes, sampled at [`SAMPLE_STEP`].
pub fn total_length(strokes: &[Vec<CubicBez>]) -> f64 {
    sample_strokes(strokes, SAMPLE_STEP).1
}

/// Exact nearest-point distances to a fixed point set.
pub struct NearestPoints {
    tree: RTree<[f64; 2]>,
}

impl NearestPoints {
    /// Indexes `points` (non-finite points are left out).
    pub fn new(points: &[Point]) -> Self {
        let pts: Vec<[f64; 2]> = points
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .map(|p| [p.x, p.y])
            .collect();
        NearestPoints {
            tree: RTree::bulk_load(pts),
        }
    }

    /// Distance from `p` to the nearest indexed point; `None` when the set is empty or `p` is
    /// not finite.
    pub fn distance(&self, p: Point) -> Option<f64> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return None;
        }
        self.tree.nearest_neighbor([p.x, p.y]).map(|q| {
            let (dx, dy) = (q[0] - p.x, q[1] - p.y);
            (dx * dx + dy * dy).sqrt() // as scipy's cKDTree
        })
    }

    /// Mean over `points` of [`Self::distance`]; `None` when either set is empty.
    pub fn mean_distance(&self, points: &[Point]) -> Option<f64> {
        let mut sum = 0.0;
        let mut n = 0usize;
        for &p in points {
            sum += self.distance(p)?;
            n += 1;
        }
        (n > 0).then(|| sum / n as f64)
    }
}

/// Symmetric Chamfer distance `½ (mean_a d(a, B) + mean_b d(b, A))`; `None` when a set is
/// empty (the benchmark's NaN).
pub fn chamfer_points(a: &[Point], b: &[Point]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let da = NearestPoints::new(b).mean_distance(a)?;
    let db = NearestPoints::new(a).mean_distance(b)?;
    Some(0.5 * (da + db))
}

/// Centerline Chamfer distance between predicted and ground-truth strokes, both sampled at
/// [`SAMPLE_STEP`]: the benchmark's `cd_px`.
pub fn chamfer_strokes(pred: &[Vec<CubicBez>], gt: &[Vec<CubicBez>]) -> Option<f64> {
    let (p, _) = sample_strokes(pred, SAMPLE_STEP);
    let (g, _) = sample_strokes(gt, SAMPLE_STEP);
    chamfer_points(&p, &g)
}

/// All centerline metrics of one prediction against its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct CenterlineScore {
    /// `cd_px`: centerline Chamfer distance in pixels (`None` when a side has no samples).
    pub cd_px: Option<f64>,
    /// Total predicted length `L_pred` (px).
    pub len_pred: f64,
    /// Total ground-truth length `L_gt` (px), sampled the same way.
    pub len_gt: f64,
    /// `len_diff_pct`: `|L_pred - L_gt| / L_gt × 100` (`None` when `L_gt` is 0).
    pub len_diff_pct: Option<f64>,
    /// `n_strokes`: number of predicted strokes.
    pub n_strokes: usize,
    /// `n_strokes_gt`: number of ground-truth strokes.
    pub n_strokes_gt: usize,
}

impl CenterlineScore {
    /// Predicted stroke count over ground-truth stroke count (`None` for an empty ground truth).
    pub fn stroke_ratio(&self) -> Option<f64> {
        (self.n_strokes_gt > 0).then(|| self.n_strokes as f64 / self.n_strokes_gt as f64)
    }
}

/// Scores predicted centerlines against ground-truth ones (see [`CenterlineScore`]).
pub fn centerline_score(pred: &[Vec<CubicBez>], gt: &[Vec<CubicBez>]) -> CenterlineScore {
    let (p, len_pred) = sample_strokes(pred, SAMPLE_STEP);
    let (g, len_gt) = sample_strokes(gt, SAMPLE_STEP);
    let len_diff_pct = (len_gt > 0.0).then(|| (len_pred - len_gt).abs() / len_gt * 100.0);
    CenterlineScore {
        cd_px: chamfer_points(&p, &g),
        len_pred,
        len_gt,
        len_diff_pct,
        n_strokes: pred.len(),
        n_strokes_gt: gt.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(x0: f64, y0: f64, x1: f64, y1: f64) -> CubicBez {
        let (a, b) = (Point::new(x0, y0), Point::new(x1, y1));
        CubicBez::new(a, a.lerp(b, 1.0 / 3.0), a.lerp(b, 2.0 / 3.0), b)
    }

    #[test]
    fn sampling_follows_the_benchmark_rule() {
        // A 10 px line: polygon length 10 -> ceil(10 / 0.5) + 1 = 21 samples, 0.5 px apart.
        let (p, len) = sample_chain(&[line(0.0, 0.0, 10.0, 0.0)], 0.5);
        assert_eq!(p.len(), 21);
        assert!((len - 10.0).abs() < 1e-12);
        assert!((p[1].x - 0.5).abs() < 1e-12);
        assert_eq!(p[20], Point::new(10.0, 0.0));
        // Two joined cubics: the shared end point is not repeated.
        let (p, len) = sample_chain(
            &[line(0.0, 0.0, 10.0, 0.0), line(10.0, 0.0, 10.0, 5.0)],
            0.5,
        );
        assert_eq!(p.len(), 21 + 10);
        assert!((len - 15.0).abs() < 1e-12);
        // A degenerate cubic still gives two samples.
        assert_eq!(sample_chain(&[line(3.0, 3.0, 3.0, 3.0)], 0.5).0.len(), 2);
        assert!(sample_chain(&[], 0.5).0.is_empty());
    }

    #[test]
    fn quarter_circle_length_is_close_to_exact() {
        // The standard cubic approximation of a quarter circle of radius 100 (kappa 0.5523).
        let k = 0.552_284_749_831 * 100.0;
        let b = CubicBez::new((100.0, 0.0), (100.0, k), (k, 100.0), (0.0, 100.0));
        let len = total_length(&[vec![b]]);
        let exact = std::f64::consts::FRAC_PI_2 * 100.0;
        assert!((len - exact).abs() < 0.05, "{len} vs {exact}");
    }

    #[test]
    fn parallel_segments_two_px_apart_have_chamfer_two() {
        let a = vec![vec![line(0.0, 0.0, 20.0, 0.0)]];
        let b = vec![vec![line(0.0, 2.0, 20.0, 2.0)]];
        let cd = chamfer_strokes(&a, &b).unwrap();
        assert!((cd - 2.0).abs() < 1e-12, "{cd}");
        assert_eq!(chamfer_strokes(&a, &a), Some(0.0));
    }

    #[test]
    fn chamfer_is_asymmetric_per_side_and_averaged() {
        // G: one point at the origin; P: points at x = 0 and x = 4.
        // mean_P d(P, G) = (0 + 4) / 2 = 2, mean_G d(G, P) = 0, so cd = 1.
        let g = [Point::new(0.0, 0.0)];
        let p = [Point::new(0.0, 0.0), Point::new(4.0, 0.0)];
        assert_eq!(chamfer_points(&p, &g), Some(1.0));
        assert_eq!(chamfer_points(&g, &p), Some(1.0));
        assert_eq!(chamfer_points(&[], &g), None);
        // Far apart sets: a 3-4-5 offset.
        assert_eq!(
            chamfer_points(&[Point::new(3.0, 4.0)], &[Point::new(0.0, 0.0)]),
            Some(5.0)
        );
    }

    #[test]
    fn nearest_matches_brute_force() {
        // A pseudo-random cloud (fixed LCG) against brute force.
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 100.0
        };
        let a: Vec<Point> = (0..300).map(|_| Point::new(next(), next())).collect();
        let q: Vec<Point> = (0..100).map(|_| Point::new(next(), next())).collect();
        let idx = NearestPoints::new(&a);
        for p in q {
            let brute = a
                .iter()
                .map(|x| ((x.x - p.x).powi(2) + (x.y - p.y).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert_eq!(idx.distance(p), Some(brute));
        }
        assert_eq!(NearestPoints::new(&[]).distance(Point::ORIGIN), None);
    }

    #[test]
    fn score_fields() {
        let gt = vec![
            vec![line(0.0, 0.0, 40.0, 0.0)],
            vec![line(0.0, 10.0, 40.0, 10.0)],
        ];
        let pred = vec![vec![line(0.0, 0.0, 30.0, 0.0)]];
        let s = centerline_score(&pred, &gt);
        assert!((s.len_gt - 80.0).abs() < 1e-9);
        assert!((s.len_pred - 30.0).abs() < 1e-9);
        assert!((s.len_diff_pct.unwrap() - 62.5).abs() < 1e-9);
        assert_eq!((s.n_strokes, s.n_strokes_gt), (1, 2));
        assert_eq!(s.stroke_ratio(), Some(0.5));
        // Every P sample lies on G: mean_P = 0; so cd = mean_G / 2 > 0.
        let cd = s.cd_px.unwrap();
        assert!(cd > 2.0 && cd < 5.0, "{cd}");
        let empty = centerline_score(&pred, &[]);
        assert_eq!((empty.cd_px, empty.len_diff_pct), (None, None));
    }
}
