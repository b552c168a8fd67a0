//! The stroke model: what a vectorized drawing *is*, independent of how it is rendered or stored.
//!
//! A [`Stroke`] is an n-segment cubic Bézier centerline (3n+1 control points, pixel units, y down),
//! a half-width polynomial `w(T) = Σ a_k T^k` over normalised arc length `T ∈ [0, 1]`, an opacity
//! texture of H×W logits (opacity = sigmoid) with scale `k` and offset `d`, and freeze flags.
//! A [`Drawing`] holds the canvas, the strokes (with stable ids), the ink and paper grey levels and
//! the Gaussian density `rho` (docs/design.md section 2).
//!
//! Geometry queries (point, tangent, normal, curvature at `T`) go through an [`ArcLengthTable`]
//! built from kurbo's cubic evaluation. Everything here is f64; the fast renderer converts to f32
//! in one place (`render::cpu::fast`).
//!
//! Limits: the arc-length table is a piecewise-linear map sampled [`ARC_SAMPLES_PER_SEGMENT`]
//! times per segment, so `T → t` is exact to about 1e-4 of a segment's length for ordinary
//! curves; degenerate segments (all control points equal) get length zero and are skipped.

use kurbo::{CubicBez, ParamCurve, ParamCurveDeriv, Point, Vec2};
use std::collections::BTreeSet;

/// Number of chords per Bézier segment in the arc-length lookup table.
pub const ARC_SAMPLES_PER_SEGMENT: usize = 64;

/// Stable identifier of a stroke within a drawing. Ids survive export, import and editing.
pub type StrokeId = u64;

/// Which parameter groups of a stroke are held fixed during fitting.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Freeze {
    /// The whole stroke is frozen (every group below, and it is never pruned).
    pub stroke: bool,
    /// Control points.
    pub points: bool,
    /// Width coefficients.
    pub width: bool,
    /// Texture logits, scale `k` and offset `d`.
    pub texture: bool,
    /// Individual frozen control points (indices into `Stroke::points`).
    pub control_points: BTreeSet<usize>,
}

impl Freeze {
    /// True when control point `i` must not move.
    pub fn point_frozen(&self, i: usize) -> bool {
        self.stroke || self.points || self.control_points.contains(&i)
    }
    /// True when the width coefficients must not change.
    pub fn width_frozen(&self) -> bool {
        self.stroke || self.width
    }
    /// True when the texture, `k` and `d` must not change.
    pub fn texture_frozen(&self) -> bool {
        self.stroke || self.texture
    }
}

/// Opacity texture in local stroke coordinates: `rows` cells across the stroke (v = s),
/// `cols` cells along it (u = 2 frac(kT + d) - 1). Stored as logits, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub rows: usize,
    pub cols: usize,
    /// `rows * cols` logits; opacity = sigmoid(logit).
    pub logits: Vec<f64>,
    /// Repetitions of the texture along the stroke.
    pub k: f64,
    /// Offset of the texture along the stroke, in texture periods.
    pub d: f64,
}

/// Intervals of the trapezoid rule in [`Stroke::drawn_mean_full_width`].
pub const DRAWN_WIDTH_SAMPLES: usize = 256;

/// Logit given to a fresh, fully inked texture cell (sigmoid = 0.9975).
pub const OPAQUE_LOGIT: f64 = 6.0;

/// Densities a drawing may have (1 is the calibrated default; the fit keeps its density
/// within these). The scale is `σ = σ_px·f/ρ`, so a density far below them gives Gaussians
/// hundreds of pixels wide that each cover the canvas (a render then takes minutes), and one
/// far above gives Gaussians thinner than the pixel grid samples.
pub const DENSITY_MIN: f64 = 0.25;
pub const DENSITY_MAX: f64 = 4.0;

impl Texture {
    /// A 1×1 texture of the given opacity logit (the clean-ink case).
    pub fn solid(logit: f64) -> Self {
        Texture {
            rows: 1,
            cols: 1,
            logits: vec![logit],
            k: 1.0,
            d: 0.0,
        }
    }
    /// Opacity of cell (r, c).
    pub fn opacity(&self, r: usize, c: usize) -> f64 {
        sigmoid(self.logits[r * self.cols + c])
    }
    /// Mean opacity over all cells.
    pub fn mean_opacity(&self) -> f64 {
        if self.logits.is_empty() {
            return 0.0;
        }
        self.logits.iter().map(|&l| sigmoid(l)).sum::<f64>() / self.logits.len() as f64
    }
}

impl Default for Texture {
    fn default() -> Self {
        Texture::solid(OPAQUE_LOGIT)
    }
}

/// The logistic function.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// One stroke: centerline, width, texture, freeze flags.
#[derive(Clone, Debug, PartialEq)]
pub struct Stroke {
    pub id: StrokeId,
    /// 3n+1 control points (n ≥ 1 segments), pixel units, y down.
    pub points: Vec<Point>,
    /// Closed strokes (loops) end where they start and are drawn without caps.
    pub closed: bool,
    /// Half-width polynomial coefficients `a_0..a_m` in pixels over normalised arc length.
    pub width: Vec<f64>,
    pub texture: Texture,
    pub freeze: Freeze,
}

impl Stroke {
    /// A constant-width stroke with a solid texture.
    pub fn new(id: StrokeId, points: Vec<Point>, full_width: f64) -> Self {
        Stroke {
            id,
            points,
            closed: false,
            width: vec![full_width / 2.0],
            texture: Texture::default(),
            freeze: Freeze::default(),
        }
    }

    /// Number of cubic segments.
    pub fn segment_count(&self) -> usize {
        self.points.len().saturating_sub(1) / 3
    }

    /// Segment `i` as a kurbo cubic.
    pub fn segment(&self, i: usize) -> CubicBez {
        let p = &self.points[3 * i..3 * i + 4];
        CubicBez::new(p[0], p[1], p[2], p[3])
    }

    /// Iterator over the segments.
    pub fn segments(&self) -> impl Iterator<Item = CubicBez> + '_ {
        (0..self.segment_count()).map(|i| self.segment(i))
    }

    /// Half-width `w(T)` in pixels (not clamped).
    pub fn half_width(&self, t_norm: f64) -> f64 {
        poly_eval(&self.width, t_norm)
    }

    /// Mean full width as drawn, `2 max(w(T), 0)` over `T ∈ [0,1]`: the renderer and the SVG
    /// outline draw nothing where `w` is negative. Equal to [`Self::mean_full_width`] when `w`
    /// stays non-negative; otherwise the trapezoid rule on [`DRAWN_WIDTH_SAMPLES`] intervals.
    pub fn drawn_mean_full_width(&self) -> f64 {
        let n = DRAWN_WIDTH_SAMPLES;
        let w: Vec<f64> = (0..=n)
            .map(|k| self.half_width(k as f64 / n as f64))
            .collect();
        if self.width.len() < 2 || w.iter().all(|&v| v >= 0.0) {
            return self.mean_full_width();
        }
        let sum: f64 = w.windows(2).map(|p| p[0].max(0.0) + p[1].max(0.0)).sum();
        sum / n as f64
    }

    /// Mean full width `2 w(T)` over `T ∈ [0,1]` (exact for the polynomial: Σ 2 a_k / (k+1)).
    pub fn mean_full_width(&self) -> f64 {
        self.width
            .iter()
            .enumerate()
            .map(|(k, a)| 2.0 * a / (k as f64 + 1.0))
            .sum()
    }

    /// Checks the structural invariants; returns a message naming the broken one.
    pub fn validate(&self) -> Result<(), String> {
        if self.points.len() < 4 || !(self.points.len() - 1).is_multiple_of(3) {
            return Err(format!(
                "stroke {} has {} control points; a cubic spline needs 3n+1 (n >= 1)",
                self.id,
                self.points.len()
            ));
        }
        if self
            .points
            .iter()
            .any(|p| !p.x.is_finite() || !p.y.is_finite())
        {
            return Err(format!("stroke {} has a non-finite control point", self.id));
        }
        if self.width.is_empty() || self.width.iter().any(|a| !a.is_finite()) {
            return Err(format!(
                "stroke {} needs at least one finite width coefficient",
                self.id
            ));
        }
        let t = &self.texture;
        if t.rows == 0 || t.cols == 0 || t.logits.len() != t.rows * t.cols {
            return Err(format!(
                "stroke {} texture is {}x{} but has {} logits",
                self.id,
                t.rows,
                t.cols,
                t.logits.len()
            ));
        }
        if t.logits.iter().any(|l| !l.is_finite()) || !t.k.is_finite() || !t.d.is_finite() {
            return Err(format!("stroke {} texture has a non-finite value", self.id));
        }
        if let Some(&i) = self.freeze.control_points.iter().next_back() {
            if i >= self.points.len() {
                return Err(format!(
                    "stroke {} freezes control point {i} but has {} points",
                    self.id,
                    self.points.len()
                ));
            }
        }
        Ok(())
    }
}

/// Global freeze flags of a drawing (apply to every stroke, plus the drawing-level parameters).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DrawingFreeze {
    pub points: bool,
    pub width: bool,
    pub texture: bool,
    /// Ink and paper levels.
    pub levels: bool,
    pub density: bool,
}

/// A vectorized drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Drawing {
    /// Canvas width in pixels.
    pub width: u32,
    /// Canvas height in pixels.
    pub height: u32,
    pub strokes: Vec<Stroke>,
    /// Grey level of ink, 0 = black.
    pub ink: f64,
    /// Grey level of paper, 1 = white.
    pub paper: f64,
    /// Gaussian density `rho` (paper eq. 7); 1 is the calibrated default.
    pub density: f64,
    pub freeze: DrawingFreeze,
}

impl Drawing {
    /// An empty drawing: black ink on white paper, density 1.
    pub fn new(width: u32, height: u32) -> Self {
        Drawing {
            width,
            height,
            strokes: Vec::new(),
            ink: 0.0,
            paper: 1.0,
            density: 1.0,
            freeze: DrawingFreeze::default(),
        }
    }

    /// The smallest id not used by any stroke.
    pub fn next_id(&self) -> StrokeId {
        self.strokes.iter().map(|s| s.id + 1).max().unwrap_or(1)
    }

    /// Adds a stroke with a fresh id and returns the id.
    pub fn push(&mut self, mut stroke: Stroke) -> StrokeId {
        stroke.id = self.next_id();
        let id = stroke.id;
        self.strokes.push(stroke);
        id
    }

    /// Checks every invariant of the drawing; the message names the offending part.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "canvas is {}x{}; both sides must be positive",
                self.width, self.height
            ));
        }
        for (name, v) in [
            ("ink", self.ink),
            ("paper", self.paper),
            ("density", self.density),
        ] {
            if !v.is_finite() {
                return Err(format!("{name} is not finite"));
            }
        }
        if !(DENSITY_MIN..=DENSITY_MAX).contains(&self.density) {
            return Err(format!(
                "density must be within [{DENSITY_MIN}, {DENSITY_MAX}], got {}",
                self.density
            ));
        }
        let mut ids = BTreeSet::new();
        for s in &self.strokes {
            s.validate()?;
            if !ids.insert(s.id) {
                return Err(format!("stroke id {} is used twice", s.id));
            }
        }
        Ok(())
    }
}

/// Evaluates `Σ c_k x^k` by Horner's rule.
pub fn poly_eval(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &a| acc * x + a)
}

/// Relative padding of [`Stroke::curvature_bound`] for the rounding of it and of the
/// curvature it bounds (both are a few operations on f64: errors of order 1e-15).
pub const CURVATURE_BOUND_PAD: f64 = 1e-9;

/// Distance from the origin to the triangle `q` (0 where it contains the origin; a
/// triangle of collinear corners is the segment they span).
fn origin_to_triangle(q: [Vec2; 3]) -> f64 {
    let edge = |a: Vec2, b: Vec2| {
        let ab = b - a;
        let l2 = ab.hypot2();
        let t = if l2 > 0.0 {
            (-a.dot(ab) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (a + ab * t).hypot()
    };
    let dist = edge(q[0], q[1]).min(edge(q[1], q[2])).min(edge(q[2], q[0]));
    // Inside (or on an edge): the three cross products do not differ in sign (all zero:
    // collinear corners, whose segment `dist` measures).
    let c = [q[0].cross(q[1]), q[1].cross(q[2]), q[2].cross(q[0])];
    let flat = c.iter().all(|&v| v == 0.0);
    let inside = !flat && (c.iter().all(|&v| v >= 0.0) || c.iter().all(|&v| v <= 0.0));
    if inside {
        0.0
    } else {
        dist
    }
}

/// A position on a stroke: segment index and Bézier parameter within it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplinePos {
    pub segment: usize,
    pub t: f64,
}

/// Cumulative arc length of a stroke's centerline, for mapping normalised arc length `T` to
/// Bézier parameters. Rebuilt whenever the control points change (once per fitting iteration).
#[derive(Clone, Debug, Default)]
pub struct ArcLengthTable {
    /// `cum[i * (N+1) + j]` = arc length from the stroke start to segment i at t = j/N.
    cum: Vec<f64>,
    segments: usize,
}

impl ArcLengthTable {
    /// Builds the table with [`ARC_SAMPLES_PER_SEGMENT`] chords per segment.
    pub fn new(stroke: &Stroke) -> Self {
        let mut t = ArcLengthTable {
            cum: Vec::new(),
            segments: 0,
        };
        t.rebuild(stroke);
        t
    }

    /// [`Self::new`] into this table's memory (the sample layout builds one per stroke and
    /// evaluation).
    pub fn rebuild(&mut self, stroke: &Stroke) {
        let n = ARC_SAMPLES_PER_SEGMENT;
        let segs = stroke.segment_count();
        self.cum.clear();
        self.cum.reserve(segs * (n + 1));
        let mut acc = 0.0;
        for seg in stroke.segments() {
            let mut prev = seg.p0;
            for j in 0..=n {
                let p = seg.eval(j as f64 / n as f64);
                acc += (p - prev).hypot();
                prev = p;
                self.cum.push(acc);
            }
        }
        self.segments = segs;
    }

    /// Total centerline length in pixels.
    pub fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// Length of segment `i` in pixels (0 past the last segment).
    pub fn segment_length(&self, i: usize) -> f64 {
        let n = ARC_SAMPLES_PER_SEGMENT + 1;
        match (self.cum.get(i * n), self.cum.get(i * n + n - 1)) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Normalised arc length `T` at parameter `t` of segment `i`: the inverse of
    /// [`Self::locate`] (both interpolate the same chords linearly).
    pub fn t_norm(&self, i: usize, t: f64) -> f64 {
        let total = self.length();
        if total <= 0.0 || !total.is_finite() || i >= self.segments {
            return 0.0;
        }
        let n = ARC_SAMPLES_PER_SEGMENT;
        let x = t.clamp(0.0, 1.0) * n as f64;
        let j = (x.floor() as usize).min(n - 1);
        let f = x - j as f64;
        let base = i * (n + 1) + j;
        let (c0, c1) = (self.cum[base], self.cum[base + 1]);
        ((c0 + f * (c1 - c0)) / total).clamp(0.0, 1.0)
    }

    /// Maps normalised arc length `T ∈ [0,1]` to a segment and Bézier parameter.
    pub fn locate(&self, t_norm: f64) -> SplinePos {
        let total = self.length();
        if self.segments == 0 {
            return SplinePos { segment: 0, t: 0.0 };
        }
        if total <= 0.0 {
            return SplinePos {
                segment: 0,
                t: t_norm.clamp(0.0, 1.0),
            };
        }
        let target = t_norm.clamp(0.0, 1.0) * total;
        // First index whose cumulative length reaches the target.
        let idx = self.cum.partition_point(|&c| c < target);
        self.pos_at(idx, target)
    }

    /// [`Self::locate`] for targets taken in increasing order: `hint` is the table index
    /// the previous call found (0 to start), and the search walks forward from it instead
    /// of bisecting the whole table. The result is the same as `locate`'s for any hint (a
    /// hint past the target falls back to the bisection).
    pub fn locate_from(&self, t_norm: f64, hint: &mut usize) -> SplinePos {
        let total = self.length();
        if self.segments == 0 || total <= 0.0 {
            return self.locate(t_norm);
        }
        let target = t_norm.clamp(0.0, 1.0) * total;
        let mut idx = (*hint).min(self.cum.len());
        if idx > 0 && self.cum[idx - 1] >= target {
            idx = self.cum.partition_point(|&c| c < target);
        } else {
            while idx < self.cum.len() && self.cum[idx] < target {
                idx += 1;
            }
        }
        *hint = idx;
        self.pos_at(idx, target)
    }

    /// The position at table index `idx` (the first whose cumulative length reaches
    /// `target`, or the table's length) and arc length `target`.
    fn pos_at(&self, idx: usize, target: f64) -> SplinePos {
        let n = ARC_SAMPLES_PER_SEGMENT;
        let idx = idx.min(self.cum.len() - 1);
        let seg = idx / (n + 1);
        let j = idx % (n + 1);
        if j == 0 {
            return SplinePos {
                segment: seg,
                t: 0.0,
            };
        }
        let (c0, c1) = (self.cum[idx - 1], self.cum[idx]);
        let frac = if c1 > c0 {
            (target - c0) / (c1 - c0)
        } else {
            0.0
        };
        SplinePos {
            segment: seg,
            t: ((j - 1) as f64 + frac) / n as f64,
        }
    }
}

/// Local frame of the centerline at one position.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub point: Point,
    /// Unit tangent (direction of increasing T).
    pub tangent: Vec2,
    /// Unit normal: the tangent turned by +90° in the (x right, y down) frame, `(-t_y, t_x)`.
    pub normal: Vec2,
    /// Signed curvature `(B' × B'') / |B'|³`; positive when the curve turns towards `normal`.
    pub curvature: f64,
}

impl Stroke {
    /// Frame at a spline position (tangent falls back to +x on a degenerate point).
    pub fn frame_at(&self, pos: SplinePos) -> Frame {
        let seg = self.segment(pos.segment);
        let p = seg.eval(pos.t);
        let d1 = seg.deriv().eval(pos.t).to_vec2();
        let d2 = seg.deriv().deriv().eval(pos.t).to_vec2();
        let len = d1.hypot();
        let tangent = if len > 1e-12 {
            d1 / len
        } else {
            Vec2::new(1.0, 0.0)
        };
        let curvature = if len > 1e-12 {
            d1.cross(d2) / (len * len * len)
        } else {
            0.0
        };
        Frame {
            point: p,
            tangent,
            normal: Vec2::new(-tangent.y, tangent.x),
            curvature,
        }
    }

    /// The signed curvature of [`Self::frame_at`] alone (the same value, without the point and
    /// the unit vectors).
    pub fn curvature_at(&self, pos: SplinePos) -> f64 {
        let seg = self.segment(pos.segment);
        let d1 = seg.deriv().eval(pos.t).to_vec2();
        let len = d1.hypot();
        if len > 1e-12 {
            let d2 = seg.deriv().deriv().eval(pos.t).to_vec2();
            d1.cross(d2) / (len * len * len)
        } else {
            0.0
        }
    }

    /// An upper bound of `|κ|` over segment `i` (infinite where the bound says nothing): `B'`
    /// is a convex combination of `qₖ = 3(pₖ₊₁ - pₖ)`, so `|B'|` is at least the distance
    /// from the origin to their triangle, and `B''` is linear in `t` from `2(q₁ - q₀)` to
    /// `2(q₂ - q₁)`, so `|B''|` is at most the larger end; `|κ| ≤ |B''| / |B'|²`. Padded by
    /// [`CURVATURE_BOUND_PAD`] for rounding. The sample layout skips the curvature of probes
    /// where this bound already keeps the band's stretch below its threshold.
    pub fn curvature_bound(&self, i: usize) -> f64 {
        let p = &self.points[3 * i..3 * i + 4];
        let q = [
            3.0 * (p[1] - p[0]),
            3.0 * (p[2] - p[1]),
            3.0 * (p[3] - p[2]),
        ];
        let d2 = 2.0 * (q[1] - q[0]).hypot().max((q[2] - q[1]).hypot());
        let d1 = origin_to_triangle(q);
        if d1 <= 0.0 || !d1.is_finite() || !d2.is_finite() {
            return f64::INFINITY;
        }
        d2 / (d1 * d1) * (1.0 + CURVATURE_BOUND_PAD)
    }

    /// Frame at normalised arc length `T` using a table built for this stroke.
    pub fn frame_at_t(&self, table: &ArcLengthTable, t_norm: f64) -> Frame {
        self.frame_at(table.locate(t_norm))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(len: f64) -> Stroke {
        Stroke::new(
            1,
            vec![
                Point::new(0.0, 0.0),
                Point::new(len / 3.0, 0.0),
                Point::new(2.0 * len / 3.0, 0.0),
                Point::new(len, 0.0),
            ],
            2.0,
        )
    }

    #[test]
    fn locate_from_finds_what_locate_finds_whatever_the_hint() {
        let s = Stroke::new(
            1,
            vec![
                Point::new(0.0, 0.0),
                Point::new(30.0, 0.0),
                Point::new(30.0, 40.0),
                Point::new(60.0, 40.0),
                Point::new(61.0, 40.0),
                Point::new(62.0, 40.0),
                Point::new(90.0, 90.0),
            ],
            2.0,
        );
        let tab = ArcLengthTable::new(&s);
        let same = |a: SplinePos, b: SplinePos| a.segment == b.segment && a.t == b.t;
        // Increasing targets, one hint carried along (the renderer's use).
        let mut hint = 0;
        for j in 0..=500 {
            let t = j as f64 / 500.0;
            assert!(
                same(tab.locate_from(t, &mut hint), tab.locate(t)),
                "T = {t}"
            );
        }
        // Any hint: before, at or past the target, and past the table's end.
        for h in [0, 1, 7, 64, 65, 66, 100, 129, 130, 1000] {
            for &t in &[0.0, 1e-9, 0.2, 0.5, 0.51, 0.99, 1.0] {
                let mut hint = h;
                assert!(
                    same(tab.locate_from(t, &mut hint), tab.locate(t)),
                    "T {t} hint {h}"
                );
            }
        }
    }

    #[test]
    fn arc_length_of_a_line_and_a_quarter_circle() {
        let s = line(30.0);
        let tab = ArcLengthTable::new(&s);
        assert!((tab.length() - 30.0).abs() < 1e-9);
        let f = s.frame_at_t(&tab, 0.5);
        assert!((f.point.x - 15.0).abs() < 1e-6);
        // Quarter circle of radius 10 by the usual cubic approximation (arc length 5π).
        let k = 0.552_284_749_8 * 10.0;
        let q = Stroke::new(
            2,
            vec![
                Point::new(10.0, 0.0),
                Point::new(10.0, k),
                Point::new(k, 10.0),
                Point::new(0.0, 10.0),
            ],
            2.0,
        );
        let tab = ArcLengthTable::new(&q);
        assert!((tab.length() - 5.0 * std::f64::consts::PI).abs() < 2e-3);
        let f = q.frame_at_t(&tab, 0.5);
        let r = (f.point.x * f.point.x + f.point.y * f.point.y).sqrt();
        assert!((r - 10.0).abs() < 0.01);
        // Turning from +y towards -x: counter-clockwise on screen is a turn towards the normal.
        assert!((f.curvature.abs() - 0.1).abs() < 2e-3, "{}", f.curvature);
        assert!(f.curvature > 0.0);
    }

    /// `curvature_at` is `frame_at`'s curvature bit for bit, on a degenerate point too, and
    /// a rebuilt table is the new table of its stroke (nothing of the last one left).
    #[test]
    fn curvature_alone_and_rebuilt_tables_match() {
        let mut s = line(30.0);
        s.points.extend([
            Point::new(40.0, 0.0),
            Point::new(50.0, 10.0),
            Point::new(60.0, 30.0),
        ]);
        // A degenerate last segment: its last three control points coincide.
        s.points.push(Point::new(61.0, 30.0));
        s.points.push(Point::new(61.0, 30.0));
        s.points.push(Point::new(61.0, 30.0));
        let mut tab = ArcLengthTable::new(&line(90.0));
        tab.rebuild(&s);
        let fresh = ArcLengthTable::new(&s);
        assert_eq!((&tab.cum, tab.segments), (&fresh.cum, fresh.segments));
        for i in 0..=400 {
            let pos = tab.locate(i as f64 / 400.0);
            let f = s.frame_at(pos);
            assert_eq!(
                s.curvature_at(pos).to_bits(),
                f.curvature.to_bits(),
                "{pos:?}"
            );
        }
        let end = SplinePos { segment: 2, t: 1.0 };
        assert_eq!(s.curvature_at(end), 0.0);
        assert!(s.curvature_at(SplinePos { segment: 1, t: 0.5 }).abs() > 1e-3);
    }

    /// The curvature bound holds at every `t` of random segments (and of a straight and a
    /// cusped one), and is not vacuous on gentle ones.
    #[test]
    fn the_curvature_bound_bounds_the_curvature() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut finite = 0;
        for k in 0..400 {
            let spread = if k % 2 == 0 { 40.0 } else { 4.0 };
            let mut pts = vec![Point::new(50.0, 50.0)];
            for _ in 0..3 {
                let last = pts[pts.len() - 1];
                pts.push(Point::new(
                    last.x + 20.0 + rng.random_range(-spread..spread),
                    last.y + rng.random_range(-spread..spread),
                ));
            }
            let s = Stroke::new(1, pts, 2.0);
            let b = s.curvature_bound(0);
            if b.is_finite() {
                finite += 1;
            }
            for j in 0..=200 {
                let pos = SplinePos {
                    segment: 0,
                    t: j as f64 / 200.0,
                };
                let c = s.curvature_at(pos).abs();
                assert!(c <= b, "segment {k}, t = {}: |κ| {c} > bound {b}", pos.t);
            }
        }
        assert!(finite > 300, "{finite} of 400 bounds finite");
        assert_eq!(line(30.0).curvature_bound(0), 0.0);
        // A cusp: B' passes through zero, and the bound says nothing.
        let cusp = Stroke::new(
            1,
            vec![
                Point::new(0.0, 0.0),
                Point::new(10.0, 10.0),
                Point::new(0.0, 10.0),
                Point::new(10.0, 0.0),
            ],
            2.0,
        );
        assert!(cusp.curvature_bound(0).is_infinite());
    }

    #[test]
    fn locate_is_monotone_and_covers_segments() {
        let mut s = line(30.0);
        s.points.extend([
            Point::new(40.0, 0.0),
            Point::new(50.0, 10.0),
            Point::new(60.0, 10.0),
        ]);
        let tab = ArcLengthTable::new(&s);
        for &tn in &[0.0, 0.2, 0.5, 0.77, 1.0] {
            let p = tab.locate(tn);
            assert!((tab.t_norm(p.segment, p.t) - tn).abs() < 1e-12);
        }
        assert!((tab.segment_length(0) - 30.0).abs() < 1e-9);
        assert_eq!(tab.segment_length(5), 0.0);
        let mut last = (0usize, -1.0);
        for i in 0..=100 {
            let p = tab.locate(i as f64 / 100.0);
            assert!((p.segment, p.t) > last || i == 0);
            last = (p.segment, p.t);
        }
        assert_eq!(tab.locate(1.0).segment, 1);
        assert!((tab.locate(1.0).t - 1.0).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_problem() {
        let mut s = line(10.0);
        s.points.pop();
        assert!(s.validate().unwrap_err().contains("3n+1"));
        let mut d = Drawing::new(10, 10);
        d.push(line(5.0));
        d.push(line(6.0));
        assert!(d.validate().is_ok());
        d.strokes[1].id = d.strokes[0].id;
        assert!(d.validate().unwrap_err().contains("used twice"));
        assert_eq!(line(1.0).mean_full_width(), 2.0);
    }

    #[test]
    fn drawn_mean_width_leaves_out_negative_spans() {
        let mut s = line(10.0);
        s.width = vec![1.0, 2.0];
        assert_eq!(s.drawn_mean_full_width(), s.mean_full_width());
        // w(T) = 4 - 8T: 2·∫ max(w, 0) = 2 · (4 · 0.5 / 2) = 2; the plain mean is 0.
        s.width = vec![4.0, -8.0];
        assert!(s.mean_full_width().abs() < 1e-12);
        assert!((s.drawn_mean_full_width() - 2.0).abs() < 1e-3);
    }
}
