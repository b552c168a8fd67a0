//! Adam (Kingma & Ba) over a drawing's parameters, one learning rate per parameter group.
//!
//! The moment estimates are kept per stroke, keyed by stroke id, so topology edits (strokes
//! pruned or added, control points removed) keep the state of every stroke they do not touch;
//! a stroke whose shape changed starts fresh (with its own bias-correction step count).
//! Frozen parameters (per group, per stroke, per control point: [`crate::engine::stroke::Freeze`]
//! and [`crate::engine::stroke::DrawingFreeze`]) and groups the stage does not train are never
//! written, so they stay bit-identical.
//!
//! Limits: plain Adam, no weight decay and no learning-rate schedule beyond what the caller
//! passes per step.

use crate::engine::bernstein;
use crate::engine::splat::{DrawingGrad, StrokeGrad};
use crate::engine::stroke::{Drawing, Stroke, StrokeId, DENSITY_MAX, DENSITY_MIN};
use kurbo::Vec2;
use std::collections::HashMap;

/// First-moment decay.
pub const BETA1: f64 = 0.9;
/// Second-moment decay.
pub const BETA2: f64 = 0.999;
/// Added to the root of the second moment; gradients are pixel sums, so this is tiny.
pub const EPS: f64 = 1e-12;
/// Texture logits are kept in `[-LOGIT_LIMIT, LOGIT_LIMIT]` (opacity 6e-6 to 1 - 6e-6).
pub const LOGIT_LIMIT: f64 = 12.0;
/// Smallest texture scale `k` (texture periods per stroke).
pub const K_MIN: f64 = 0.1;

/// Learning rates (step sizes) per parameter group, in the drawing's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearningRates {
    /// Control points, px per step.
    pub points: f64,
    /// Half-width coefficients, px per step.
    pub width: f64,
    /// Texture logits.
    pub texture: f64,
    /// Texture scale `k` and offset `d`.
    pub kd: f64,
    /// Gaussian density `rho`.
    pub density: f64,
    /// Ink and paper grey levels.
    pub levels: f64,
}

impl Default for LearningRates {
    /// The paper's values (section 5.1) converted to pixel units and tuned on the bench.
    fn default() -> Self {
        LearningRates {
            points: 0.6,
            width: 0.2,
            texture: 0.1,
            kd: 0.02,
            density: 0.01,
            levels: 0.004,
        }
    }
}

impl LearningRates {
    /// Every rate times `f`.
    pub fn scaled(&self, f: f64) -> Self {
        LearningRates {
            points: self.points * f,
            width: self.width * f,
            texture: self.texture * f,
            kd: self.kd * f,
            density: self.density * f,
            levels: self.levels * f,
        }
    }
}

/// Which groups a stage trains (on top of the freeze flags).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Groups {
    pub points: bool,
    pub width: bool,
    pub texture: bool,
    pub density: bool,
    pub levels: bool,
}

#[derive(Clone, Debug)]
struct Moments<T> {
    m: Vec<T>,
    v: Vec<T>,
}

impl<T: Copy + Default> Moments<T> {
    fn new(n: usize) -> Self {
        Moments {
            m: vec![T::default(); n],
            v: vec![T::default(); n],
        }
    }
}

#[derive(Clone, Debug)]
struct StrokeState {
    t: i32,
    points: Moments<Vec2>,
    width: Moments<f64>,
    logits: Moments<f64>,
    kd: Moments<f64>,
}

impl StrokeState {
    fn for_stroke(s: &Stroke) -> Self {
        StrokeState {
            t: 0,
            points: Moments::new(s.points.len()),
            width: Moments::new(s.width.len()),
            logits: Moments::new(s.texture.logits.len()),
            kd: Moments::new(2),
        }
    }
    fn fits(&self, s: &Stroke) -> bool {
        self.points.m.len() == s.points.len()
            && self.width.m.len() == s.width.len()
            && self.logits.m.len() == s.texture.logits.len()
    }
}

/// One Adam update of a scalar; returns the step to subtract.
#[inline]
fn adam1(m: &mut f64, v: &mut f64, g: f64, c1: f64, c2: f64) -> f64 {
    *m = BETA1 * *m + (1.0 - BETA1) * g;
    *v = BETA2 * *v + (1.0 - BETA2) * g * g;
    (*m / c1) / ((*v / c2).sqrt() + EPS)
}

/// One stroke's (or the drawing's) optimiser state, flat: the step count and both moments in
/// the order of its parameters (control points x, y; width coefficients, in the basis they
/// are stepped in; texture logits; `k`, `d`), for a backend that steps on its own
/// (`render::gpu::adam_pack`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FlatMoments {
    pub t: i32,
    pub m: Vec<f64>,
    pub v: Vec<f64>,
}

/// The optimiser state of one fit.
#[derive(Clone, Debug, Default)]
pub struct Adam {
    strokes: HashMap<StrokeId, StrokeState>,
    t: i32,
    /// ink, paper, density
    global: [(f64, f64); 3],
}

impl Adam {
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the state of one stroke (after its shape was edited).
    pub fn reset_stroke(&mut self, id: StrokeId) {
        self.strokes.remove(&id);
    }

    /// The state of stroke `s`, flat ([`FlatMoments`]): zeros at step 0 where it has none
    /// or its shape changed, as [`Adam::step`] would start it.
    pub fn stroke_moments(&self, s: &Stroke) -> FlatMoments {
        let fresh = StrokeState::for_stroke(s);
        let st = self
            .strokes
            .get(&s.id)
            .filter(|st| st.fits(s))
            .unwrap_or(&fresh);
        let mut f = FlatMoments {
            t: st.t,
            ..FlatMoments::default()
        };
        for (out, pick) in [(&mut f.m, 0), (&mut f.v, 1)] {
            let part = |mo: &Moments<f64>| {
                if pick == 0 {
                    mo.m.clone()
                } else {
                    mo.v.clone()
                }
            };
            let pts = if pick == 0 {
                &st.points.m
            } else {
                &st.points.v
            };
            out.extend(pts.iter().flat_map(|p| [p.x, p.y]));
            out.extend(part(&st.width));
            out.extend(part(&st.logits));
            out.extend(part(&st.kd));
        }
        f
    }

    /// Sets the state of stroke `s` from `f`, laid out as [`Adam::stroke_moments`] lays it
    /// out (a backend that stepped the stroke on its own hands its state back).
    pub fn set_stroke_moments(&mut self, s: &Stroke, f: &FlatMoments) {
        let mut st = StrokeState::for_stroke(s);
        st.t = f.t;
        for (flat, pick) in [(&f.m, 0), (&f.v, 1)] {
            let mut at = flat.iter().copied();
            let mut next = || at.next().unwrap_or(0.0);
            let pts = if pick == 0 {
                &mut st.points.m
            } else {
                &mut st.points.v
            };
            for p in pts.iter_mut() {
                *p = Vec2::new(next(), next());
            }
            for mo in [&mut st.width, &mut st.logits, &mut st.kd] {
                let xs = if pick == 0 { &mut mo.m } else { &mut mo.v };
                xs.iter_mut().for_each(|x| *x = next());
            }
        }
        self.strokes.insert(s.id, st);
    }

    /// The drawing-wide state: the step count, and the moments of ink, paper and density.
    pub fn global_moments(&self) -> FlatMoments {
        FlatMoments {
            t: self.t,
            m: self.global.iter().map(|g| g.0).collect(),
            v: self.global.iter().map(|g| g.1).collect(),
        }
    }

    /// Sets the drawing-wide state from `f` ([`Adam::global_moments`]).
    pub fn set_global_moments(&mut self, f: &FlatMoments) {
        self.t = f.t;
        for (k, g) in self.global.iter_mut().enumerate() {
            *g = (
                f.m.get(k).copied().unwrap_or(0.0),
                f.v.get(k).copied().unwrap_or(0.0),
            );
        }
    }

    /// Applies one step: `param -= lr * m̂ / (√v̂ + ε)` for every trainable, unfrozen
    /// parameter. `grad` must be shaped like `d` (from the same render). Closed strokes keep
    /// their first and last control points equal.
    pub fn step(&mut self, d: &mut Drawing, grad: &DrawingGrad, lr: &LearningRates, on: Groups) {
        self.t += 1;
        let df = d.freeze.clone();
        self.strokes
            .retain(|id, _| d.strokes.iter().any(|s| s.id == *id));
        for (s, g) in d.strokes.iter_mut().zip(&grad.strokes) {
            if s.freeze.stroke {
                continue;
            }
            let st = self
                .strokes
                .entry(s.id)
                .or_insert_with(|| StrokeState::for_stroke(s));
            if !st.fits(s) {
                *st = StrokeState::for_stroke(s);
            }
            st.t += 1;
            let c1 = 1.0 - BETA1.powi(st.t);
            let c2 = 1.0 - BETA2.powi(st.t);
            step_stroke(s, g, st, lr, on, &df, c1, c2);
        }
        let c1 = 1.0 - BETA1.powi(self.t);
        let c2 = 1.0 - BETA2.powi(self.t);
        if on.levels && !df.levels {
            let [ink, paper, _] = &mut self.global;
            d.ink -= lr.levels * adam1(&mut ink.0, &mut ink.1, grad.ink, c1, c2);
            d.paper -= lr.levels * adam1(&mut paper.0, &mut paper.1, grad.paper, c1, c2);
            d.ink = d.ink.clamp(0.0, 1.0);
            d.paper = d.paper.clamp(0.0, 1.0);
        }
        if on.density && !df.density {
            let dens = &mut self.global[2];
            d.density -= lr.density * adam1(&mut dens.0, &mut dens.1, grad.density, c1, c2);
            d.density = d.density.clamp(DENSITY_MIN, DENSITY_MAX);
        }
    }
}

/// Smallest half-width a fitted stroke keeps, anywhere along it (every Bernstein coefficient
/// of its width polynomial).
pub const MIN_HALF_WIDTH: f64 = 0.3;

#[allow(clippy::too_many_arguments)]
fn step_stroke(
    s: &mut Stroke,
    g: &StrokeGrad,
    st: &mut StrokeState,
    lr: &LearningRates,
    on: Groups,
    df: &crate::engine::stroke::DrawingFreeze,
    c1: f64,
    c2: f64,
) {
    if on.points && !df.points && !s.freeze.points {
        let n = s.points.len();
        let mut gp = g.points.clone();
        if s.closed && n > 1 {
            let sum = gp[0] + gp[n - 1];
            gp[0] = sum;
            gp[n - 1] = sum;
        }
        for (i, g) in gp.iter().enumerate() {
            if s.freeze.point_frozen(i) || (s.closed && i == n - 1) {
                continue;
            }
            let (m, v) = (&mut st.points.m[i], &mut st.points.v[i]);
            let dx = adam1(&mut m.x, &mut v.x, g.x, c1, c2);
            let dy = adam1(&mut m.y, &mut v.y, g.y, c1, c2);
            s.points[i].x -= lr.points * dx;
            s.points[i].y -= lr.points * dy;
        }
        if s.closed && n > 1 && !s.freeze.point_frozen(0) {
            s.points[n - 1] = s.points[0];
        }
    }
    if on.width && !df.width && !s.freeze.width_frozen() {
        if s.width.len() <= 1 || s.width.len() > bernstein::MAX_DEGREE + 1 {
            // A constant width (the basis change is the identity there: the same step, with
            // no conversion), or too high a degree for the basis change (an imported
            // polynomial): the monomials as they are, the constant one kept at
            // MIN_HALF_WIDTH or more.
            for (k, a) in s.width.iter_mut().enumerate() {
                let (m, v) = (&mut st.width.m[k], &mut st.width.v[k]);
                *a -= lr.width * adam1(m, v, g.width[k], c1, c2);
            }
            if let Some(a0) = s.width.first_mut() {
                *a0 = a0.max(MIN_HALF_WIDTH);
            }
        } else {
            // Stepped in the Bernstein basis of the polynomial's degree (see `bernstein`),
            // each coefficient kept at MIN_HALF_WIDTH or more: the width then stays at least
            // that everywhere along the stroke.
            let mut b = bernstein::from_monomial(&s.width);
            let gb = bernstein::pull_gradient(&g.width);
            for (k, c) in b.iter_mut().enumerate() {
                let (m, v) = (&mut st.width.m[k], &mut st.width.v[k]);
                *c -= lr.width * adam1(m, v, gb[k], c1, c2);
                *c = c.max(MIN_HALF_WIDTH);
            }
            s.width = bernstein::to_monomial(&b);
        }
    }
    if on.texture && !df.texture && !s.freeze.texture_frozen() {
        for (i, l) in s.texture.logits.iter_mut().enumerate() {
            let (m, v) = (&mut st.logits.m[i], &mut st.logits.v[i]);
            *l -= lr.texture * adam1(m, v, g.logits[i], c1, c2);
            *l = l.clamp(-LOGIT_LIMIT, LOGIT_LIMIT);
        }
        let dk = adam1(&mut st.kd.m[0], &mut st.kd.v[0], g.k, c1, c2);
        let dd = adam1(&mut st.kd.m[1], &mut st.kd.v[1], g.d, c1, c2);
        s.texture.k = (s.texture.k - lr.kd * dk).max(K_MIN);
        s.texture.d -= lr.kd * dd;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kurbo::Point;

    fn drawing() -> Drawing {
        let mut d = Drawing::new(32, 32);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(4.0, 4.0),
                Point::new(10.0, 4.0),
                Point::new(20.0, 4.0),
                Point::new(28.0, 4.0),
            ],
            3.0,
        ));
        d
    }

    /// A state taken out flat and put back is the same state: the next step moves the
    /// drawing as it would have without the round trip.
    #[test]
    fn flat_moments_round_trip() {
        let mut d = drawing();
        d.strokes[0].width = vec![1.5, 0.2, -0.1];
        let on = Groups {
            points: true,
            width: true,
            levels: true,
            ..Groups::default()
        };
        let lr = LearningRates::default();
        let mut g = DrawingGrad::zeros(&d);
        g.strokes[0].points[1] = Vec2::new(2.0, -1.0);
        g.strokes[0].width = vec![0.5, -0.25, 1.0];
        g.ink = 0.3;
        let mut adam = Adam::new();
        adam.step(&mut d, &g, &lr, on);
        let mut copy = Adam::new();
        let s = &d.strokes[0];
        let f = adam.stroke_moments(s);
        assert_eq!(f.t, 1);
        assert_eq!(f.m.len(), 2 * 4 + 3 + 1 + 2);
        copy.set_stroke_moments(s, &f);
        copy.set_global_moments(&adam.global_moments());
        let (mut a, mut b) = (d.clone(), d.clone());
        g.strokes[0].points[1] = Vec2::new(-1.0, 0.5);
        adam.step(&mut a, &g, &lr, on);
        copy.step(&mut b, &g, &lr, on);
        assert_eq!(a.strokes[0].points, b.strokes[0].points);
        assert_eq!(a.strokes[0].width, b.strokes[0].width);
        assert_eq!(a.ink, b.ink);
        // A stroke without a state reads as a fresh one.
        assert_eq!(Adam::new().stroke_moments(s).t, 0);
    }

    #[test]
    fn first_step_moves_each_parameter_by_the_learning_rate() {
        let mut d = drawing();
        let mut g = DrawingGrad::zeros(&d);
        g.strokes[0].points[1] = Vec2::new(5.0, -0.001);
        g.strokes[0].width[0] = -2.0;
        let lr = LearningRates::default();
        let mut adam = Adam::new();
        let on = Groups {
            points: true,
            width: true,
            ..Groups::default()
        };
        adam.step(&mut d, &g, &lr, on);
        let p = d.strokes[0].points[1];
        assert!((p.x - (10.0 - lr.points)).abs() < 1e-9, "{p:?}");
        assert!((p.y - (4.0 + lr.points)).abs() < 1e-9, "{p:?}");
        assert_eq!(
            d.strokes[0].points[0],
            Point::new(4.0, 4.0),
            "zero gradient"
        );
        assert!((d.strokes[0].width[0] - (1.5 + lr.width)).abs() < 1e-9);
    }

    /// A gradient that thins the stroke's end (L = w(1)) moves the width there only, and the
    /// width stays at MIN_HALF_WIDTH or more everywhere. Stepped in the monomial basis, every
    /// coefficient took the same step: the start thinned too and the end went below zero.
    #[test]
    fn thinning_one_end_leaves_the_other_and_never_goes_below_the_floor() {
        let mut d = drawing();
        d.strokes[0].width = vec![2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let w_at = |a: &[f64], t: f64| a.iter().rev().fold(0.0, |acc, &c| acc * t + c);
        let lr = LearningRates::default();
        let on = Groups {
            width: true,
            ..Groups::default()
        };
        let mut adam = Adam::new();
        for _ in 0..100 {
            let mut g = DrawingGrad::zeros(&d);
            // ∂w(1)/∂a_k = 1 for every k.
            g.strokes[0].width = vec![1.0; 9];
            adam.step(&mut d, &g, &lr, on);
        }
        let a = &d.strokes[0].width;
        assert!((w_at(a, 0.0) - 2.0).abs() < 1e-9, "start {}", w_at(a, 0.0));
        assert!(
            (w_at(a, 1.0) - MIN_HALF_WIDTH).abs() < 1e-9,
            "end {}",
            w_at(a, 1.0)
        );
        let lowest = (0..=200)
            .map(|j| w_at(a, j as f64 / 200.0))
            .fold(f64::INFINITY, f64::min);
        assert!(lowest >= MIN_HALF_WIDTH - 1e-9, "lowest {lowest}: {a:?}");
    }

    /// A polynomial of a degree above `bernstein::MAX_DEGREE` is stepped as it is: a zero
    /// gradient leaves it bit-identical (a round trip through the basis loses precision there).
    #[test]
    fn a_very_high_degree_width_is_stepped_as_monomials() {
        let mut d = drawing();
        let a: Vec<f64> = (0..31)
            .map(|k| if k == 0 { 2.0 } else { 0.1 / k as f64 })
            .collect();
        d.strokes[0].width = a.clone();
        let g = DrawingGrad::zeros(&d);
        let on = Groups {
            width: true,
            ..Groups::default()
        };
        Adam::new().step(&mut d, &g, &LearningRates::default(), on);
        assert_eq!(d.strokes[0].width, a);
    }

    #[test]
    fn frozen_parameters_stay_bit_identical() {
        let mut d = drawing();
        d.strokes[0].freeze.control_points.insert(2);
        d.freeze.levels = true;
        let before = d.clone();
        let mut g = DrawingGrad::zeros(&d);
        for p in &mut g.strokes[0].points {
            *p = Vec2::new(1.0, 1.0);
        }
        g.ink = 1.0;
        g.strokes[0].width[0] = 1.0;
        let mut adam = Adam::new();
        let on = Groups {
            points: true,
            width: false,
            levels: true,
            ..Groups::default()
        };
        for _ in 0..5 {
            adam.step(&mut d, &g, &LearningRates::default(), on);
        }
        let (s, b) = (&d.strokes[0], &before.strokes[0]);
        assert_eq!(s.points[2], b.points[2]);
        assert_ne!(s.points[1], b.points[1]);
        assert_eq!(s.width, b.width, "group not trained");
        assert_eq!(d.ink.to_bits(), before.ink.to_bits());
    }

    #[test]
    fn closed_strokes_stay_closed() {
        let mut d = drawing();
        let s = &mut d.strokes[0];
        s.closed = true;
        s.points[3] = s.points[0];
        let mut g = DrawingGrad::zeros(&d);
        g.strokes[0].points[0] = Vec2::new(1.0, 0.0);
        g.strokes[0].points[3] = Vec2::new(0.0, 1.0);
        let mut adam = Adam::new();
        let on = Groups {
            points: true,
            ..Groups::default()
        };
        adam.step(&mut d, &g, &LearningRates::default(), on);
        let s = &d.strokes[0];
        assert_eq!(s.points[0], s.points[3]);
        assert!(s.points[0].x < 4.0 && s.points[0].y < 4.0);
    }

    #[test]
    fn minimises_a_quadratic() {
        // One width coefficient pulled towards 3.0 by g = 2 (a - 3).
        let mut d = drawing();
        let mut adam = Adam::new();
        let lr = LearningRates {
            width: 0.05,
            ..LearningRates::default()
        };
        let on = Groups {
            width: true,
            ..Groups::default()
        };
        for _ in 0..400 {
            let mut g = DrawingGrad::zeros(&d);
            g.strokes[0].width[0] = 2.0 * (d.strokes[0].width[0] - 3.0);
            adam.step(&mut d, &g, &lr, on);
        }
        assert!(
            (d.strokes[0].width[0] - 3.0).abs() < 0.05,
            "{:?}",
            d.strokes[0].width
        );
    }
}
