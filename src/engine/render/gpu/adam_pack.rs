//! A drawing's trainable parameters packed for the device's Adam step (`shaders/adam.wgsl`,
//! run by [`super::context::GpuContext::adam_steps`] and in the chains of
//! [`super::context::GpuContext::chain`]), and written back from it.
//!
//! The values sit in the layout of the strokes' gradients that `shaders/stroke_grad.wgsl` writes
//! ([`super::layout::grad_len`] floats per stroke: control points, width coefficients, in the
//! Bernstein basis where the step uses it, texture logits, `k`, `d`, the stroke's share of the
//! density gradient), then the drawing's ink, paper and density: so the device can step on the
//! gradient it made without moving it. Which floats are stepped is decided here, once, from the
//! stage's [`Groups`] and the freeze flags, as [`crate::engine::optim::Adam::step`] decides it;
//! [`AdamPack::apply`] writes back exactly those (a frozen parameter stays bit-identical).
//!
//! The optimiser's state goes with the values ([`Adam::stroke_moments`] in,
//! [`AdamPack::finish`] back, from the [`AdamState`] the device's steps leave), so steps on the
//! device continue a fit's [`Adam`] and the CPU can step on after them. This module knows
//! nothing of the device: `context` imports it, never the other way round.
//!
//! Limits: a width polynomial of more than [`BERNSTEIN_MAX_COEFFS`] coefficients that the
//! CPU steps in the Bernstein basis is refused (f32 loses the gradient's change of basis
//! there; the fit then steps on the CPU).

use super::layout::{
    grad_len, GpuAdamEntry, ADAM_BERNSTEIN, ADAM_CLOSED, ADAM_DENSITY, ADAM_GLOBAL, ADAM_LEVELS,
    ADAM_POINTS, ADAM_TEXTURE, ADAM_WIDTH, BERNSTEIN_MAX_COEFFS,
};
use crate::engine::bernstein;
use crate::engine::optim::{Adam, FlatMoments, Groups};
use crate::engine::render::RenderError;
use crate::engine::splat::DrawingGrad;
use crate::engine::stroke::Drawing;

/// What the device's steps leave: the parameters and the two moments, in the layout of
/// [`AdamPack::values`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    pub values: Vec<f32>,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

/// A drawing's parameters for the device's Adam step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamPack {
    /// One entry per stroke, in order, then the drawing's globals.
    pub entries: Vec<GpuAdamEntry>,
    /// The parameters in f32 (the layout above).
    pub values: Vec<f32>,
    /// 1 for each control point the step must not move, strokes in order.
    pub point_frozen: Vec<u32>,
    /// The optimiser's moments at the first step, float for float with the values.
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl AdamPack {
    /// Packs `d`'s parameters for steps that train the groups `on`, continuing the state of
    /// `adam` (its moments and step counts; [`Adam::new`] for a fresh optimiser).
    pub fn new(d: &Drawing, on: Groups, adam: &Adam) -> Result<Self, RenderError> {
        let df = &d.freeze;
        let mut p = AdamPack::default();
        for (i, s) in d.strokes.iter().enumerate() {
            let (n, w, c) = (s.points.len(), s.width.len(), s.texture.logits.len());
            let bern = (2..=bernstein::MAX_DEGREE + 1).contains(&w);
            let mut flags = 0;
            if !s.freeze.stroke {
                if on.points && !df.points && !s.freeze.points {
                    flags |= ADAM_POINTS;
                }
                if on.width && !df.width && !s.freeze.width_frozen() {
                    flags |= ADAM_WIDTH;
                    if bern {
                        flags |= ADAM_BERNSTEIN;
                    }
                }
                if on.texture && !df.texture && !s.freeze.texture_frozen() {
                    flags |= ADAM_TEXTURE;
                }
                if s.closed {
                    flags |= ADAM_CLOSED;
                }
            }
            if flags & ADAM_BERNSTEIN != 0 && w > BERNSTEIN_MAX_COEFFS {
                return Err(RenderError::InvalidDrawing(format!(
                    "stroke {i} (id {}): a width polynomial of degree {} is stepped in the \
                     Bernstein basis, which the device does only up to degree {}",
                    s.id,
                    w - 1,
                    BERNSTEIN_MAX_COEFFS - 1
                )));
            }
            let start = index(p.values.len())?;
            let state = adam.stroke_moments(s);
            p.m.extend(state.m.iter().map(|&x| x as f32));
            p.v.extend(state.v.iter().map(|&x| x as f32));
            // The stroke's share of the density gradient has no moments of its own.
            p.m.push(0.0);
            p.v.push(0.0);
            let t = step_count(state.t)?;
            p.entries.push(GpuAdamEntry {
                start,
                grad: start,
                n_points: index(n)?,
                n_widths: index(w)?,
                n_cells: index(c)?,
                flags,
                t,
                first_point: index(p.point_frozen.len())?,
                scale: 1.0,
                owner: index(i)?,
                ..GpuAdamEntry::default()
            });
            for pt in &s.points {
                p.values.extend([pt.x as f32, pt.y as f32]);
            }
            // A width stepped in the Bernstein basis sits there in that basis (changed in
            // f64 here and in `apply`, not in f32 on the device at every step).
            if flags & ADAM_BERNSTEIN != 0 {
                p.values
                    .extend(bernstein::from_monomial(&s.width).iter().map(|&b| b as f32));
            } else {
                p.values.extend(s.width.iter().map(|&a| a as f32));
            }
            p.values.extend(s.texture.logits.iter().map(|&l| l as f32));
            p.values
                .extend([s.texture.k as f32, s.texture.d as f32, 0.0]);
            debug_assert_eq!(
                p.values.len() - p.entries[i].start as usize,
                grad_len(n, w, c)
            );
            p.point_frozen
                .extend((0..n).map(|k| u32::from(s.freeze.point_frozen(k))));
        }
        let mut flags = ADAM_GLOBAL;
        if on.levels && !df.levels {
            flags |= ADAM_LEVELS;
        }
        if on.density && !df.density {
            flags |= ADAM_DENSITY;
        }
        let start = index(p.values.len())?;
        let state = adam.global_moments();
        p.m.extend(state.m.iter().map(|&x| x as f32));
        p.v.extend(state.v.iter().map(|&x| x as f32));
        p.entries.push(GpuAdamEntry {
            start,
            grad: start,
            scale: 1.0,
            flags,
            t: step_count(state.t)?,
            first_point: index(p.point_frozen.len())?,
            ..GpuAdamEntry::default()
        });
        p.values
            .extend([d.ink as f32, d.paper as f32, d.density as f32]);
        Ok(p)
    }

    /// [`Self::apply`], and `adam` set to the device's state after `steps` steps (the
    /// moments of `state`, every stroke that is not frozen `steps` steps further, as
    /// [`Adam::step`] counts them).
    pub fn finish(&self, d: &mut Drawing, adam: &mut Adam, state: &AdamState, steps: u32) {
        self.apply(d, &state.values);
        let take = |e: &GpuAdamEntry, n: usize, t: i32| FlatMoments {
            t: t + steps as i32,
            m: floats(&state.m, e.start as usize, n),
            v: floats(&state.v, e.start as usize, n),
        };
        for (e, s) in self.entries.iter().zip(&d.strokes) {
            if s.freeze.stroke {
                continue;
            }
            let t = adam.stroke_moments(s).t;
            let n = (2 * e.n_points + e.n_widths + e.n_cells + 2) as usize;
            adam.set_stroke_moments(s, &take(e, n, t));
        }
        if let Some(e) = self.entries.last().filter(|e| e.flags & ADAM_GLOBAL != 0) {
            let t = adam.global_moments().t;
            adam.set_global_moments(&take(e, 3, t));
        }
    }

    /// `g` (shaped like the packed drawing) in the layout of [`Self::values`], in f32.
    pub fn grads(&self, g: &DrawingGrad) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.values.len());
        for sg in &g.strokes {
            for v in &sg.points {
                out.extend([v.x as f32, v.y as f32]);
            }
            out.extend(sg.width.iter().map(|&a| a as f32));
            out.extend(sg.logits.iter().map(|&l| l as f32));
            out.extend([sg.k as f32, sg.d as f32, 0.0]);
        }
        out.extend([g.ink as f32, g.paper as f32, g.density as f32]);
        out
    }

    /// Writes `values` (the device's, in the layout of [`Self::values`]) into `d`, which
    /// must be the drawing packed: only the parameters the step trains.
    pub fn apply(&self, d: &mut Drawing, values: &[f32]) {
        let at = |i: u32| values.get(i as usize).map_or(0.0, |&v| v as f64);
        for (e, s) in self.entries.iter().zip(d.strokes.iter_mut()) {
            let mut x = e.start;
            if e.flags & ADAM_POINTS != 0 {
                let n = s.points.len();
                let frozen = |k: usize| self.point_frozen[e.first_point as usize + k] != 0;
                for (k, pt) in s.points.iter_mut().enumerate() {
                    // As the device steps them: a closed stroke's last point is never stepped
                    // but follows a free first point.
                    let moved = if s.closed && k == n - 1 {
                        n > 1 && !frozen(0)
                    } else {
                        !frozen(k)
                    };
                    if moved {
                        *pt = kurbo::Point::new(at(x), at(x + 1));
                    }
                    x += 2;
                }
            }
            x = e.start + 2 * e.n_points;
            if e.flags & ADAM_WIDTH != 0 {
                let w: Vec<f64> = (0..e.n_widths).map(|k| at(x + k)).collect();
                s.width = if e.flags & ADAM_BERNSTEIN != 0 {
                    bernstein::to_monomial(&w)
                } else {
                    w
                };
            }
            x += e.n_widths;
            if e.flags & ADAM_TEXTURE != 0 {
                for (k, l) in s.texture.logits.iter_mut().enumerate() {
                    *l = at(x + k as u32);
                }
                x += e.n_cells;
                s.texture.k = at(x);
                s.texture.d = at(x + 1);
            }
        }
        if let Some(e) = self.entries.last().filter(|e| e.flags & ADAM_GLOBAL != 0) {
            if e.flags & ADAM_LEVELS != 0 {
                d.ink = at(e.start);
                d.paper = at(e.start + 1);
            }
            if e.flags & ADAM_DENSITY != 0 {
                d.density = at(e.start + 2);
            }
        }
    }
}

/// The device's count at the first step of a state at step `t`.
fn step_count(t: i32) -> Result<u32, RenderError> {
    u32::try_from(t + 1).map_err(|_| RenderError::Backend(format!("Adam step count {t}")))
}

/// `n` floats of `xs` from `at`, in f64 (zeros past its end).
fn floats(xs: &[f32], at: usize, n: usize) -> Vec<f64> {
    (at..at + n)
        .map(|i| xs.get(i).map_or(0.0, |&x| x as f64))
        .collect()
}

/// `n` as a u32 device index.
fn index(n: usize) -> Result<u32, RenderError> {
    u32::try_from(n).map_err(|_| {
        RenderError::Backend(format!("{n} parameters exceed the device's u32 indices"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::Stroke;
    use kurbo::Point;

    fn drawing(widths: usize) -> Drawing {
        let mut d = Drawing::new(32, 32);
        let mut s = Stroke::new(0, vec![Point::new(2.0, 2.0), Point::new(30.0, 20.0)], 2.0);
        s.width = vec![1.0; widths];
        d.push(s);
        d
    }

    /// The device steps widths in the Bernstein basis up to degree 8; a higher degree that
    /// the CPU steps there is refused by name, one it steps as monomials is packed.
    #[test]
    fn a_width_of_too_high_a_degree_is_refused_by_name() {
        let on = Groups {
            width: true,
            ..Groups::default()
        };
        for ok in [1, BERNSTEIN_MAX_COEFFS, bernstein::MAX_DEGREE + 2] {
            assert!(
                AdamPack::new(&drawing(ok), on, &Adam::new()).is_ok(),
                "{ok} coefficients"
            );
        }
        let err = AdamPack::new(&drawing(BERNSTEIN_MAX_COEFFS + 1), on, &Adam::new())
            .expect_err("degree 9")
            .to_string();
        assert!(
            err.contains("degree 9") && err.contains("up to degree 8"),
            "{err}"
        );
        // Not trained: nothing to step, nothing refused.
        assert!(AdamPack::new(&drawing(12), Groups::default(), &Adam::new()).is_ok());
    }

    /// The values sit in the device gradient's layout, and writing back what was packed
    /// leaves the drawing as it was up to f32.
    #[test]
    fn packed_values_follow_the_gradient_layout_and_come_back() {
        let mut d = drawing(BERNSTEIN_MAX_COEFFS);
        d.strokes[0].width = vec![1.5, 0.25, -0.125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let on = Groups {
            points: true,
            width: true,
            levels: true,
            ..Groups::default()
        };
        let p = AdamPack::new(&d, on, &Adam::new()).expect("packs");
        let s = &d.strokes[0];
        let len = grad_len(s.points.len(), s.width.len(), s.texture.logits.len());
        assert_eq!(p.values.len(), len + 3);
        assert_eq!(p.entries.len(), 2);
        assert_eq!(p.entries[1].start as usize, len);
        assert_eq!(p.grads(&DrawingGrad::zeros(&d)).len(), p.values.len());
        let mut back = d.clone();
        p.apply(&mut back, &p.values);
        // The width as drawn (its monomials move by up to 3e-5 from the f32 of the Bernstein
        // coefficients, the width itself by their rounding).
        for k in 0..=20 {
            let t = k as f64 / 20.0;
            let (a, b) = (back.strokes[0].half_width(t), d.strokes[0].half_width(t));
            assert!((a - b).abs() < 1e-6, "T = {t}: {a} vs {b}");
        }
        assert_eq!(back.strokes[0].points, d.strokes[0].points);
    }
}
