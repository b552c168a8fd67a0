//! Carrying strokes from one frame to the next: a geometric tracker, coarse to fine. First the
//! shift of the whole drawing that puts its samples best on the next frame's ink (searched
//! over ±[`GLOBAL_SEARCH`] px on a [`Centreness`] field), then each stroke's own shift near
//! that (±[`STROKE_SEARCH`] px, with a prior for the drawing's motion), then rotation and
//! scale: each stroke's samples are matched to the nearest ink and the stroke is moved by the
//! similarity that best maps them, the match radius halving. The fit that follows (topology
//! frozen) refines the shape.
//!
//! Why this tracker: the paper's DOT is a learned tracker with weights that cannot be fetched
//! offline; optical flow (Lucas-Kanade, DIS) on thin line art has almost no texture to lock on
//! outside the lines and needs an image pyramid and a dense solve, while matching stroke samples
//! to ink uses what line art does have, the ink itself, and costs one distance sweep a frame.
//! Its simplest alternative, starting each frame from the last one unmoved, is measured
//! against it in docs/benchmarks.md.
//!
//! Limits: a similarity per stroke follows rotation, drift and smooth deformation of a stroke
//! as a whole; bending within a stroke is left to the fit. A drawing that moves by more than
//! [`GLOBAL_SEARCH`] px between two frames, or a stroke that moves by more than
//! [`STROKE_SEARCH`] px against the rest, is lost to this tracker.

use crate::engine::render::GrayImage;
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::{ParamCurve, ParamCurveArclen, Point, Vec2};

/// Match radii, coarse to fine, px: a sample farther than this from any ink is not matched.
pub const RADII: [f64; 4] = [32.0, 16.0, 8.0, 4.0];
/// Iterations of matching and moving per radius.
pub const ROUNDS: usize = 3;
/// Least and most scale of one frame step: line art moves and bends far more than it
/// resizes between two frames, and nearest-ink matches of a stroke's samples pull outwards
/// (its ends match ink beyond them), which a free scale turns into growth frame after frame.
pub const SCALE_RANGE: (f64, f64) = (0.98, 1.02);
/// Spacing of a stroke's samples, px.
pub const SAMPLE_SPACING: f64 = 2.0;
/// Grey level below which a pixel is ink (paper is 1, ink 0).
pub const INK_LEVEL: f32 = 0.5;
/// Fewest matched samples a per-stroke motion needs; a stroke with fewer moves with the
/// drawing.
pub const MIN_MATCHES: usize = 4;

/// For every pixel, the index of the nearest ink pixel (`u32::MAX` where there is no ink),
/// by two raster sweeps that carry nearest sites (8SSEDT): exact to within a fraction of a
/// pixel, which is all the matching needs. No crate offers a nearest-site transform on a bare
/// mask.
pub fn nearest_ink(img: &GrayImage) -> Vec<u32> {
    nearest_where(img, |v| v < INK_LEVEL)
}

/// [`nearest_ink`] for the pixels whose grey level passes `is_site`.
pub fn nearest_where(img: &GrayImage, is_site: impl Fn(f32) -> bool) -> Vec<u32> {
    let (w, h) = (img.width as i64, img.height as i64);
    let mut site: Vec<u32> = img
        .data
        .iter()
        .enumerate()
        .map(|(i, &v)| if is_site(v) { i as u32 } else { u32::MAX })
        .collect();
    let d2 = |i: i64, s: u32| -> i64 {
        if s == u32::MAX {
            return i64::MAX;
        }
        let (x, y) = (i % w, i / w);
        let (sx, sy) = (s as i64 % w, s as i64 / w);
        (x - sx).pow(2) + (y - sy).pow(2)
    };
    let relax = |site: &mut Vec<u32>, x: i64, y: i64, nb: &[(i64, i64)]| {
        let i = y * w + x;
        let mut best = site[i as usize];
        let mut bd = d2(i, best);
        for &(dx, dy) in nb {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let s = site[(ny * w + nx) as usize];
            let d = d2(i, s);
            if d < bd {
                bd = d;
                best = s;
            }
        }
        site[i as usize] = best;
    };
    const FWD: [(i64, i64); 4] = [(-1, 0), (-1, -1), (0, -1), (1, -1)];
    const BWD: [(i64, i64); 4] = [(1, 0), (1, 1), (0, 1), (-1, 1)];
    for y in 0..h {
        for x in 0..w {
            relax(&mut site, x, y, &FWD);
        }
        for x in (0..w).rev() {
            relax(&mut site, x, y, &[(1, 0)]);
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            relax(&mut site, x, y, &BWD);
        }
        for x in 0..w {
            relax(&mut site, x, y, &[(-1, 0)]);
        }
    }
    site
}

/// Samples along a stroke, about every [`SAMPLE_SPACING`] px.
pub fn samples(s: &Stroke) -> Vec<Point> {
    let mut out = Vec::new();
    for seg in s.segments() {
        let n = (seg.arclen(0.1) / SAMPLE_SPACING).ceil().max(1.0) as usize;
        for k in 0..n {
            out.push(seg.eval(k as f64 / n as f64));
        }
    }
    if let Some(seg) = s.segments().last() {
        out.push(seg.eval(1.0));
    }
    out
}

/// The ink nearest to `p`, if within `radius`.
fn matched(site: &[u32], w: u32, h: u32, p: Point, radius: f64) -> Option<Point> {
    let (x, y) = (p.x.floor(), p.y.floor());
    if x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
        return None;
    }
    let s = site[(y as usize) * w as usize + x as usize];
    if s == u32::MAX {
        return None;
    }
    let q = Point::new((s % w) as f64 + 0.5, (s / w) as f64 + 0.5);
    (q.distance(p) <= radius).then_some(q)
}

/// A similarity transform `p ↦ s·R(θ)·(p − c) + c + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub center: Point,
    pub scale: f64,
    pub angle: f64,
    pub shift: Vec2,
}

impl Similarity {
    pub fn apply(&self, p: Point) -> Point {
        let v = p - self.center;
        let (sn, cs) = self.angle.sin_cos();
        let r = Vec2::new(cs * v.x - sn * v.y, sn * v.x + cs * v.y) * self.scale;
        self.center + r + self.shift
    }
}

/// The least-squares similarity mapping `from[i]` to `to[i]` (Umeyama), with outliers past
/// twice the median residual dropped once; the scale is kept within [`SCALE_RANGE`]. `None` for fewer than [`MIN_MATCHES`].
pub fn fit_similarity(from: &[Point], to: &[Point]) -> Option<Similarity> {
    let solve = |idx: &[usize]| -> Option<Similarity> {
        if idx.len() < MIN_MATCHES {
            return None;
        }
        let n = idx.len() as f64;
        let cf = idx.iter().fold(Vec2::ZERO, |a, &i| a + from[i].to_vec2()) / n;
        let ct = idx.iter().fold(Vec2::ZERO, |a, &i| a + to[i].to_vec2()) / n;
        let (mut sxx, mut sxy, mut var) = (0.0, 0.0, 0.0);
        for &i in idx {
            let a = from[i].to_vec2() - cf;
            let b = to[i].to_vec2() - ct;
            sxx += a.dot(b);
            sxy += a.cross(b);
            var += a.hypot2();
        }
        let angle = sxy.atan2(sxx);
        let scale = if var > 1e-9 {
            ((sxx * sxx + sxy * sxy).sqrt() / var).clamp(SCALE_RANGE.0, SCALE_RANGE.1)
        } else {
            1.0
        };
        Some(Similarity {
            center: cf.to_point(),
            scale,
            angle,
            shift: ct - cf,
        })
    };
    let all: Vec<usize> = (0..from.len()).collect();
    let first = solve(&all)?;
    let mut res: Vec<f64> = all
        .iter()
        .map(|&i| first.apply(from[i]).distance(to[i]))
        .collect();
    let mut sorted = res.clone();
    sorted.sort_by(f64::total_cmp);
    let cut = 2.0 * sorted[sorted.len() / 2] + 0.5;
    let kept: Vec<usize> = all.into_iter().filter(|&i| res[i] <= cut).collect();
    res.clear();
    solve(&kept).or(Some(first))
}

/// How far outside the ink the [`Centreness`] field goes down to, px.
pub const FIELD_FLOOR: f32 = 4.0;
/// Search radius of the whole drawing's shift, px.
pub const GLOBAL_SEARCH: i32 = 24;
/// Search radius of one stroke's shift after the drawing's, px.
pub const STROKE_SEARCH: i32 = 8;
/// Cost of a stroke's own shift, per sample and px², against the field's gain: strokes keep
/// to the drawing's motion unless their ink clearly says otherwise.
pub const SHIFT_PRIOR: f64 = 0.005;
/// Most samples the whole drawing's search scores.
pub const GLOBAL_SAMPLES: usize = 2000;

/// A signed centreness field of a frame's ink: inside the ink, the distance to the paper
/// (highest on the ink's centreline); outside, minus the distance to the ink, floored at
/// [`FIELD_FLOOR`]. Summed over a stroke's samples it scores how well the stroke sits on ink.
pub struct Centreness {
    w: u32,
    h: u32,
    v: Vec<f32>,
}

impl Centreness {
    pub fn new(img: &GrayImage) -> Self {
        let ink = nearest_ink(img);
        let paper = nearest_where(img, |v| v >= INK_LEVEL);
        let w = img.width;
        let dist = |i: usize, s: u32| -> f32 {
            if s == u32::MAX {
                return f32::INFINITY;
            }
            let (x, y) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
            let (sx, sy) = ((s % w) as f32, (s / w) as f32);
            (x - sx).hypot(y - sy)
        };
        let v = (0..img.data.len())
            .map(|i| {
                if img.data[i] < INK_LEVEL {
                    dist(i, paper[i]).min(64.0)
                } else {
                    -dist(i, ink[i]).min(FIELD_FLOOR)
                }
            })
            .collect();
        Centreness {
            w,
            h: img.height,
            v,
        }
    }

    fn at(&self, p: Point) -> f64 {
        let (x, y) = (p.x.floor(), p.y.floor());
        if x < 0.0 || y < 0.0 || x >= self.w as f64 || y >= self.h as f64 {
            return -(FIELD_FLOOR as f64);
        }
        self.v[y as usize * self.w as usize + x as usize] as f64
    }

    /// The integer shift within `radius` of `around` that puts `pts` best on the ink, less
    /// `prior` per sample and px² of the shift from `around`.
    pub fn best_shift(&self, pts: &[Point], around: Vec2, radius: i32, prior: f64) -> Vec2 {
        let mut best = (f64::NEG_INFINITY, around);
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                let off = Vec2::new(dx as f64, dy as f64);
                let shift = around + off;
                let gain: f64 = pts.iter().map(|&p| self.at(p + shift)).sum();
                let score = gain - prior * pts.len() as f64 * off.hypot2();
                if score > best.0 {
                    best = (score, shift);
                }
            }
        }
        best.1
    }
}

/// Moves every stroke of `d` onto the ink of `next` (see the module doc).
pub fn carry(d: &Drawing, next: &GrayImage) -> Drawing {
    let site = nearest_ink(next);
    let (w, h) = (next.width, next.height);
    let mut out = d.clone();
    let moved = |s: &Stroke, t: &Similarity| -> Vec<Point> {
        s.points.iter().map(|&p| t.apply(p)).collect()
    };
    let movable = |s: &Stroke| !s.freeze.stroke && !s.freeze.points;
    // The whole drawing's shift, searched: nearest-ink matching alone locks onto the
    // neighbouring line of a dense drawing once the motion nears the lines' spacing.
    let field = Centreness::new(next);
    let all: Vec<Point> = out
        .strokes
        .iter()
        .filter(|s| movable(s))
        .flat_map(samples)
        .collect();
    let step = (all.len() / GLOBAL_SAMPLES).max(1);
    let some: Vec<Point> = all.into_iter().step_by(step).collect();
    let shift = field.best_shift(&some, Vec2::ZERO, GLOBAL_SEARCH, 0.0);
    for s in out.strokes.iter_mut().filter(|s| movable(s)) {
        for p in &mut s.points {
            *p += shift;
        }
    }
    // Each stroke's own shift near it.
    for s in out.strokes.iter_mut().filter(|s| movable(s)) {
        let ps = samples(s);
        let own = field.best_shift(&ps, Vec2::ZERO, STROKE_SEARCH, SHIFT_PRIOR);
        for p in &mut s.points {
            *p += own;
        }
    }
    // Then rotation and scale, the whole drawing and each stroke, by matching.
    for &r in &RADII[2..3] {
        for _ in 0..ROUNDS {
            let (mut from, mut to) = (Vec::new(), Vec::new());
            for s in &out.strokes {
                for p in samples(s) {
                    if let Some(q) = matched(&site, w, h, p, r) {
                        from.push(p);
                        to.push(q);
                    }
                }
            }
            let Some(t) = fit_similarity(&from, &to) else {
                return out;
            };
            for s in &mut out.strokes {
                if movable(s) {
                    s.points = moved(s, &t);
                }
            }
        }
    }
    for s in &mut out.strokes {
        if !movable(s) {
            continue;
        }
        for &r in &RADII[2..] {
            for _ in 0..ROUNDS {
                let (mut from, mut to) = (Vec::new(), Vec::new());
                for p in samples(s) {
                    if let Some(q) = matched(&site, w, h, p, r) {
                        from.push(p);
                        to.push(q);
                    }
                }
                match fit_similarity(&from, &to) {
                    Some(t) => s.points = moved(s, &t),
                    None => break,
                }
            }
        }
    }
    out
}

/// Share of a stroke's samples that lie on ink of `img` (within `reach` px): whether the
/// stroke is visible in that frame.
pub fn ink_coverage(s: &Stroke, site: &[u32], img: &GrayImage, reach: f64) -> f64 {
    let ps = samples(s);
    if ps.is_empty() {
        return 0.0;
    }
    let on = ps
        .iter()
        .filter(|&&p| matched(site, img.width, img.height, p, reach).is_some())
        .count();
    on as f64 / ps.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::Drawing;

    fn ink_line(w: u32, h: u32, y: u32, x0: u32, x1: u32) -> GrayImage {
        let mut g = GrayImage::filled(w, h, 1.0);
        for x in x0..x1 {
            g.data[(y * w + x) as usize] = 0.0;
        }
        g
    }

    #[test]
    fn nearest_ink_is_the_nearest_ink_pixel() {
        let g = ink_line(40, 30, 10, 5, 35);
        let site = nearest_ink(&g);
        for (x, y) in [(0u32, 0u32), (20, 29), (39, 10), (10, 10)] {
            let s = site[(y * 40 + x) as usize];
            let (sx, sy) = (s % 40, s / 40);
            assert_eq!(sy, 10, "({x},{y})");
            assert_eq!(sx, x.clamp(5, 34), "({x},{y})");
        }
        assert!(nearest_ink(&GrayImage::filled(4, 4, 1.0))
            .iter()
            .all(|&s| s == u32::MAX));
    }

    #[test]
    fn a_similarity_is_recovered_from_its_matches() {
        let t = Similarity {
            center: Point::new(10.0, 5.0),
            scale: 1.02,
            angle: 0.2,
            shift: Vec2::new(3.0, -2.0),
        };
        let from: Vec<Point> = (0..20)
            .map(|i| Point::new(i as f64, (i * i % 7) as f64))
            .collect();
        let to: Vec<Point> = from.iter().map(|&p| t.apply(p)).collect();
        let f = fit_similarity(&from, &to).unwrap();
        for &p in &from {
            assert!(f.apply(p).distance(t.apply(p)) < 1e-9);
        }
    }

    #[test]
    fn a_stroke_follows_its_ink_eight_pixels_away() {
        let mut d = Drawing::new(64, 48);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(10.5, 20.5),
                Point::new(20.0, 20.5),
                Point::new(40.0, 20.5),
                Point::new(50.5, 20.5),
            ],
            2.0,
        ));
        let next = ink_line(64, 48, 28, 10, 51);
        let c = carry(&d, &next);
        for p in samples(&c.strokes[0]) {
            assert!((p.y - 28.5).abs() < 0.75, "{p:?}");
        }
        let site = nearest_ink(&next);
        assert!(ink_coverage(&c.strokes[0], &site, &next, 1.5) > 0.9);
        assert!(ink_coverage(&d.strokes[0], &site, &next, 1.5) < 0.1);
    }
}
