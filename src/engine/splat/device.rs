//! The adjoint split for a device: what the GPU backend's kernels read per sample
//! ([`Splats::samples`], [`SampleView`]: what the sample layout fixed, where the sample sits
//! on its stroke, [`SampleShape`], its rows, band and cell) and CPU models of what they
//! compute:
//! [`row_adjoint_reference`] for the row half of `shaders/adjoint.wgsl`, and
//! [`adjoint_from_samples`] for the rest (the per-sample half in adjoint.wgsl and the sums per
//! stroke in `shaders/stroke_grad.wgsl`).
//!
//! The adjoint of the expansion has three steps. Per row, a Gaussian's gradient is pulled
//! back to what the rows of its sample share (frame, band extent, one-row texture value,
//! density): most of the work (a sample has 4-30 rows). Per sample, that is pulled back to
//! control points (Bernstein weights of the sample's segment, or the end point and end
//! tangent on caps) and the width at the sample. Per stroke, those are summed into the
//! control points, width coefficients (times powers of T), texture cells (through the
//! bilinear lookup), k, d and the density. On the device the first two run in one
//! invocation per sample, the third in one per stroke, so only the strokes' gradients come
//! back.
//!
//! Limits: the rows of a texture of several rows read different cells; each such row's
//! texture gradient is kept per Gaussian and looked up again in the per-stroke step.

use super::adjoint::{rows_adjoint, sample_adjoint, SampleGrad};
use super::frame::end_tangent;
use super::gaussian::GaussianGrad;
use super::grad::{DrawingGrad, StrokeGrad};
use super::layout::{Sample, SampleKind};
use super::profile::{self, Band};
use super::splats::{Splats, StrokeLayout};
use super::texture::{sample_tex, sample_texture_at, texture_adjoint, SampleTex};
use crate::engine::stroke::Drawing;
use kurbo::Vec2;
use rayon::prelude::*;

/// Where a sample sits on its stroke: what a device needs to evaluate its frame from the
/// control points (and the frame's derivatives, for the adjoint).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SampleShape {
    /// On segment `segment` at Bézier parameter `t`.
    Body { segment: usize, t: f64 },
    /// On a round cap, `u` px beyond the start or the end (`at_end`); its direction is the
    /// stroke's end tangent (`None` for a stroke of coincident points: fixed along +x).
    Cap {
        at_end: bool,
        u: f64,
        tangent: Option<EndTangent>,
    },
}

/// A stroke's direction at one end: the unit vector from control point `from` to `to`
/// (the first pair that is not coincident), and their distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndTangent {
    pub dir: Vec2,
    pub from: usize,
    pub to: usize,
    pub length: f64,
}

/// One sample as the device's kernels read it: what its layout fixed (where it sits, its
/// rows, band and cell). Everything that depends on the stroke's parameters (the frame, the
/// band extent, the mass, the texture lookup) the device evaluates itself
/// (`shaders/expansion.wgsl`), so [`super::expand_samples_into`] does not.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleView {
    pub stroke: usize,
    /// Index of the sample's first Gaussian in [`Splats::gaussians`]; its rows follow.
    pub first: usize,
    pub rows: usize,
    /// The most rows a kept layout lets the sample follow its band to: the Gaussian slots a
    /// device chain packs it with, whose `shaders/rows.wgsl` makes the rows follow as the
    /// CPU's kept layout does (at least `rows`; more only where the rows follow the width).
    pub slots: usize,
    pub band: Band,
    /// Normalised arc length (0 or 1 on caps).
    pub t_norm: f64,
    pub shape: SampleShape,
    /// Length of centerline the sample stands for (its along pitch), px: what the mass
    /// coefficient is made from ([`profile::mass_coeff`]).
    pub cell: f64,
    /// Its rows look up the texture each at its own place across the stroke (a texture of
    /// several rows); otherwise every row has the value at the centerline.
    pub along: bool,
}

impl SampleView {
    /// The largest Gaussian scale at density 1 the sample's rows can have, whatever the
    /// stroke's width ([`profile::sigma_bound`]): what bounds their tiles before the device
    /// has evaluated them.
    pub fn sigma_bound(&self) -> f64 {
        profile::sigma_bound(self.band)
    }
}

impl Splats {
    /// Number of Gaussians the rows of the samples make (also after
    /// [`super::expand_samples_into`], which makes none).
    pub fn gaussian_count(&self) -> usize {
        self.parts.iter().map(|p| p.count).sum()
    }

    /// Number of centerline samples.
    pub fn sample_count(&self) -> usize {
        self.parts.iter().map(|p| p.samples.len()).sum()
    }

    /// Every sample, stroke after stroke (the order of [`Self::gaussians`]), after
    /// [`super::expand_into`] or [`super::expand_samples_into`]. `drawing` must be the one
    /// these splats were expanded from.
    pub fn samples<'a>(&'a self, drawing: &'a Drawing) -> impl Iterator<Item = SampleView> + 'a {
        self.parts.iter().flat_map(move |part| {
            let mut first = part.offset;
            part.samples.iter().map(move |smp| {
                let v = view(drawing, smp, first);
                first += smp.rows;
                v
            })
        })
    }

    /// [`Self::samples`], handed to `f` one by one: what the GPU backend's packing uses (an
    /// iterator of views moves each one through an `Option`, a copy per view that the
    /// packing's loop over every sample does without).
    pub fn for_each_sample(&self, drawing: &Drawing, mut f: impl FnMut(&SampleView)) {
        for part in &self.parts {
            let mut first = part.offset;
            for smp in &part.samples {
                f(&view(drawing, smp, first));
                first += smp.rows;
            }
        }
    }

    /// The opacity (`sigmoid` of the logits) of stroke `stroke`'s texture cells, row-major, as
    /// the last expansion computed it.
    pub fn texture_opacity(&self, stroke: usize) -> &[f64] {
        self.parts.get(stroke).map_or(&[], |p| &p.opacity)
    }
}

/// The view of sample `smp` whose first Gaussian is `first`.
fn view(drawing: &Drawing, smp: &Sample, first: usize) -> SampleView {
    let stroke = &drawing.strokes[smp.stroke];
    let shape = match smp.kind {
        SampleKind::Body { segment, t } => SampleShape::Body { segment, t },
        SampleKind::Cap { at_end, u } => SampleShape::Cap {
            at_end,
            u,
            tangent: end_tangent(&stroke.points, at_end).map(|(dir, from, to)| EndTangent {
                dir,
                from,
                to,
                length: (stroke.points[to] - stroke.points[from]).hypot(),
            }),
        },
    };
    SampleView {
        stroke: smp.stroke,
        first,
        rows: smp.rows,
        slots: smp.slots.max(smp.rows),
        band: smp.band,
        t_norm: smp.t_norm,
        shape,
        cell: smp.cell,
        along: stroke.texture.rows > 1,
    }
}

/// What the device's row adjoint computes (the first half of `shaders/adjoint.wgsl`), on the
/// CPU in f64: one [`SampleGrad`] per sample
/// (order of [`Splats::samples`]) and, per Gaussian, the texture-value gradient of rows of
/// textures of several rows (zero elsewhere). The reference the kernel is held to.
pub fn row_adjoint_reference(
    drawing: &Drawing,
    sp: &Splats,
    gg: &[GaussianGrad],
) -> (Vec<SampleGrad>, Vec<f64>) {
    let mut grads = Vec::with_capacity(sp.sample_count());
    let mut row_tex = vec![0.0; gg.len()];
    for part in &sp.parts {
        let mut first = part.offset;
        for (smp, se) in part.samples.iter().zip(&part.evals) {
            let stroke = &drawing.strokes[smp.stroke];
            let tex = sample_tex(&stroke.texture, &part.opacity, smp.t_norm);
            let rows = &gg[first..first + smp.rows];
            let out = &mut row_tex[first..first + smp.rows];
            let g = rows_adjoint(
                se,
                &tex,
                stroke,
                &part.opacity,
                smp,
                drawing.density,
                rows,
                |r, _, g| out[r] = g,
            );
            grads.push(g);
            first += smp.rows;
        }
    }
    (grads, row_tex)
}

/// The per-sample rest of [`super::adjoint`](fn@super::adjoint) (what the rest of
/// `shaders/adjoint.wgsl` and `shaders/stroke_grad.wgsl` compute on the device), given what the
/// rows pulled back: `sample_grads` in the order of [`Splats::samples`] and `row_tex` (per
/// Gaussian, the texture-value gradient of rows of textures of several rows; may be empty when
/// the drawing has none). Adds into `grad`, which must be shaped like `drawing`
/// ([`DrawingGrad::zeros`]).
pub fn adjoint_from_samples(
    drawing: &Drawing,
    sp: &Splats,
    sample_grads: &[SampleGrad],
    row_tex: &[f32],
    grad: &mut DrawingGrad,
) {
    let mut starts = Vec::with_capacity(sp.parts.len());
    let mut n = 0;
    for p in &sp.parts {
        starts.push(n);
        n += p.samples.len();
    }
    debug_assert_eq!(n, sample_grads.len());
    let densities: Vec<f64> = grad
        .strokes
        .par_iter_mut()
        .zip(sp.parts.par_iter().zip(starts))
        .map(|(sg, (part, start))| {
            let grads = sample_grads.get(start..start + part.samples.len());
            grads.map_or(0.0, |g| stroke_from_samples(drawing, part, g, row_tex, sg))
        })
        .collect();
    grad.density += densities.iter().sum::<f64>();
}

/// [`adjoint_from_samples`] for one stroke; returns its share of the density gradient.
fn stroke_from_samples(
    drawing: &Drawing,
    part: &StrokeLayout,
    grads: &[SampleGrad],
    row_tex: &[f32],
    sg: &mut StrokeGrad,
) -> f64 {
    let mut g_density = 0.0;
    let mut first = part.offset;
    for ((smp, se), sgr) in part.samples.iter().zip(&part.evals).zip(grads) {
        let stroke = &drawing.strokes[smp.stroke];
        let rows = first..first + smp.rows;
        first += smp.rows;
        let tex = sample_tex(&stroke.texture, &part.opacity, smp.t_norm);
        if let (SampleTex::Along(along), Some(gt)) = (tex, row_tex.get(rows)) {
            for (r, &g) in gt.iter().enumerate() {
                if g != 0.0 {
                    let s = profile::row_geom(smp.band, se.a, r, smp.rows).s;
                    let ts = sample_texture_at(&stroke.texture, &part.opacity, along, s);
                    texture_adjoint(
                        &stroke.texture,
                        &part.opacity,
                        &ts,
                        smp.t_norm,
                        g as f64,
                        sg,
                    );
                }
            }
        }
        if *sgr == SampleGrad::default() {
            continue;
        }
        g_density += sgr.density;
        sample_adjoint(stroke, &part.opacity, smp, se, &tex, sgr, sg);
    }
    g_density
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::{adjoint, expand};
    use crate::engine::stroke::{Stroke, Texture};
    use kurbo::Point;

    /// Every band kind, caps, a texture of several rows and one-row textures.
    fn drawing() -> Drawing {
        let mut d = Drawing::new(96, 80);
        d.density = 1.07;
        let mut s = Stroke::new(
            0,
            vec![
                Point::new(12.0, 60.0),
                Point::new(20.0, 17.0),
                Point::new(41.0, 14.0),
                Point::new(48.0, 36.0),
            ],
            6.0,
        );
        s.width = vec![2.9, 0.7, -0.9];
        s.texture = Texture {
            rows: 4,
            cols: 6,
            logits: (0..24)
                .map(|i| 1.5 + ((i * 7 % 11) as f64 - 5.0) * 0.3)
                .collect(),
            k: 1.7,
            d: 0.23,
        };
        d.push(s);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(8.0, 12.0),
                Point::new(30.0, 29.0),
                Point::new(58.0, 44.0),
                Point::new(87.0, 67.0),
            ],
            1.6,
        ));
        d.push(Stroke::new(
            0,
            vec![
                Point::new(60.0, 10.0),
                Point::new(90.0, 20.0),
                Point::new(70.0, 60.0),
                Point::new(50.0, 70.0),
            ],
            9.0,
        ));
        d
    }

    fn grads(n: usize) -> Vec<GaussianGrad> {
        (0..n)
            .map(|i| {
                let f = |k: usize| (((i * 31 + k * 17) % 97) as f64 / 48.5 - 1.0) * 1e-3;
                // Every seventh Gaussian gets no gradient (the skipped rows).
                if i % 7 == 3 {
                    GaussianGrad::default()
                } else {
                    GaussianGrad {
                        x: f(0),
                        y: f(1),
                        sigma: f(2),
                        opacity: f(3),
                    }
                }
            })
            .collect()
    }

    /// The row half (as the device computes it) followed by the sample half gives the
    /// adjoint: every gradient within a relative 1e-6 (the row texture gradients pass through
    /// f32, as from the device).
    #[test]
    fn row_and_sample_halves_give_the_adjoint() {
        let d = drawing();
        let sp = expand(&d);
        let gg = grads(sp.gaussians.len());
        let mut want = DrawingGrad::zeros(&d);
        adjoint(&d, &sp, &gg, &mut want);
        let (sample_grads, row_tex) = row_adjoint_reference(&d, &sp, &gg);
        assert_eq!(sample_grads.len(), sp.sample_count());
        assert_eq!(sp.samples(&d).count(), sp.sample_count());
        // The case covers what it should: rows of a texture of several rows, split bands.
        assert!(row_tex.iter().filter(|&&g| g != 0.0).count() > 100);
        let bands: Vec<Band> = sp.samples(&d).map(|v| v.band).collect();
        for b in [Band::Full, Band::Edge, Band::Interior] {
            assert!(bands.contains(&b), "{b:?} missing");
        }
        let row_tex32: Vec<f32> = row_tex.iter().map(|&g| g as f32).collect();
        let mut got = DrawingGrad::zeros(&d);
        adjoint_from_samples(&d, &sp, &sample_grads, &row_tex32, &mut got);
        let flat = |g: &DrawingGrad| {
            let mut v = vec![g.density];
            for s in &g.strokes {
                v.extend(s.points.iter().flat_map(|p| [p.x, p.y]));
                v.extend(&s.width);
                v.extend(&s.logits);
                v.extend([s.k, s.d]);
            }
            v
        };
        let (a, b) = (flat(&want), flat(&got));
        let scale = a.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(scale > 0.0);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() <= 1e-6 * scale, "entry {i}: {x} vs {y}");
        }
    }

    /// The views list each sample's rows where the Gaussians are.
    #[test]
    fn views_cover_the_gaussians_in_order() {
        let d = drawing();
        let sp = expand(&d);
        let mut next = 0;
        for v in sp.samples(&d) {
            assert_eq!(v.first, next);
            next += v.rows;
        }
        assert_eq!(next, sp.gaussians.len());
        let along = sp.samples(&d).filter(|v| v.along).count();
        assert!(along > 0);
        assert_eq!(sp.texture_opacity(0).len(), 24);
        assert!(sp.texture_opacity(7).is_empty());
    }

    /// No Gaussian of the expansion is wider than its sample's bound (what the GPU pack sizes
    /// the tile entries by before the device evaluates the samples), in every band kind, and
    /// each kind reaches its bound within a few percent (so the bound is not loose).
    #[test]
    fn every_gaussian_is_within_its_samples_sigma_bound() {
        use crate::engine::splat::profile::Band;
        let d = drawing();
        let sp = expand(&d);
        // Per band kind: the largest ratio of a Gaussian's scale (at density 1) to the bound.
        let mut top = [0.0f64; 3];
        for v in sp.samples(&d) {
            let bound = v.sigma_bound();
            for g in &sp.gaussians[v.first..v.first + v.rows] {
                let s = g.sigma * d.density;
                assert!(s <= bound * (1.0 + 1e-12), "{:?}: {s} > {bound}", v.band);
                let k = match v.band {
                    Band::Full => 0,
                    Band::Edge => 1,
                    Band::Interior => 2,
                };
                top[k] = top[k].max(s / bound);
            }
        }
        assert!(top.iter().all(|&r| r > 0.95), "{top:?}");
    }
}
