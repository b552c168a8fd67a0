//! The adjoint of the expansion: the gradients of the loss with respect to the Gaussians
//! pulled back to the drawing's parameters ([`DrawingGrad`]).
//!
//! Owns: [`adjoint`], the gradient of a sample's shared values ([`SampleGrad`]) and
//! its two halves, which [`super::device`] exposes for the GPU backend: the row half
//! ([`rows_adjoint`]: each sample's rows to what they share) and the sample half
//! ([`sample_adjoint`]: that to the stroke's control points, width coefficients and texture).
//!
//! Algorithm: reverse-mode differentiation of [`super::reexpand`] with the layout held fixed:
//! each row is evaluated again from what its sample shares (kept by the expansion, so the
//! frames are not recomputed), and the chain rule runs back through the row's opacity, scale
//! and centre, the curvature factor, the band extent `a(w)` and the frame `B`, `n`, `κ` of
//! the sample's Bézier.
//!
//! Behaviour: strokes are processed in parallel, each into its own [`StrokeGrad`]; the density
//! gradient is summed in stroke order, so the result does not depend on the thread count.
//!
//! Limits: the exact derivative of the expansion on a fixed layout, not of the layout itself;
//! no gradient through a clamped opacity or curvature factor. The splats must be a full
//! expansion of the same drawing ([`adjoint`] panics on a sample layout alone).

use super::eval::{eval_row, SampleEval};
use super::frame::{bernstein, end_tangent, unit};
use super::gaussian::GaussianGrad;
use super::grad::{DrawingGrad, StrokeGrad};
use super::layout::{Sample, SampleKind};
use super::profile::ALPHA_MAX;
use super::splats::{Splats, StrokeLayout};
use super::texture::{sample_tex, texture_adjoint, SampleTex, TexSample};
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::Vec2;
use rayon::prelude::*;

/// Pulls per-Gaussian gradients back to the drawing's parameters (the exact adjoint of
/// [`expand`](super::expand) with sample positions held fixed). `sp` must be the expansion of
/// `drawing` (its per-sample frames are reused, not recomputed). Adds into `grad`, which must
/// be shaped like `drawing` ([`DrawingGrad::zeros`]); ink and paper are left to the rasteriser.
/// Strokes are processed in parallel; the density gradient is summed in stroke order.
///
/// Panics where `sp` is a sample layout without its evaluations
/// ([`expand_samples_into`](super::expand_samples_into), the GPU backend's half): the adjoint
/// would sum nothing and return a zero gradient as if it were one.
pub fn adjoint(drawing: &Drawing, sp: &Splats, gg: &[GaussianGrad], grad: &mut DrawingGrad) {
    assert!(
        sp.parts.iter().all(|p| p.evals.len() == p.samples.len()),
        "splat::adjoint needs a full expansion (expand, expand_into, expand_kept_into), \
         not a sample layout alone (expand_samples_into): its samples are not evaluated"
    );
    let densities: Vec<f64> = grad
        .strokes
        .par_iter_mut()
        .zip(sp.parts.par_iter())
        .map(|(sg, part)| {
            stroke_adjoint(
                drawing,
                part,
                &gg[part.offset..part.offset + part.count],
                sg,
            )
        })
        .collect();
    grad.density += densities.iter().sum::<f64>();
}

/// The adjoint for one stroke's Gaussians; returns its share of the density gradient.
fn stroke_adjoint(
    drawing: &Drawing,
    part: &StrokeLayout,
    gg: &[GaussianGrad],
    sg: &mut StrokeGrad,
) -> f64 {
    let rho = drawing.density;
    let mut g_density = 0.0;
    let mut first = 0;
    debug_assert_eq!(part.samples.len(), part.evals.len());
    for (smp, se) in part.samples.iter().zip(&part.evals) {
        let stroke = &drawing.strokes[smp.stroke];
        let rows = &gg[first..first + smp.rows];
        first += smp.rows;
        if rows.iter().all(|g| *g == GaussianGrad::default()) {
            continue;
        }
        let tex = sample_tex(&stroke.texture, &part.opacity, smp.t_norm);
        let sgr = rows_adjoint(
            se,
            &tex,
            stroke,
            &part.opacity,
            smp,
            rho,
            rows,
            |_, ts, g| texture_adjoint(&stroke.texture, &part.opacity, ts, smp.t_norm, g, sg),
        );
        g_density += sgr.density;
        sample_adjoint(stroke, &part.opacity, smp, se, &tex, &sgr, sg);
    }
    g_density
}

/// What the rows of one sample pull back to what they share: the frame (origin, normal,
/// curvature), the band extent, a one-row texture's value and the density. The per-row half
/// of the adjoint, which the GPU backend runs on the device (`shaders/adjoint.wgsl`, and
/// [`super::device`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleGrad {
    pub origin: Vec2,
    pub normal: Vec2,
    pub curvature: f64,
    pub extent: f64,
    /// Gradient of the shared texture value of a one-row texture (zero otherwise: the rows of
    /// a texture of several rows read different cells and are pulled back one by one).
    pub tex_shared: f64,
    pub density: f64,
}

/// The row loop of the adjoint of one sample: sums what the rows share into a
/// [`SampleGrad`], and hands each row's texture gradient of a texture of several rows to
/// `on_row_tex` (row index, the lookup that made it, gradient).
#[allow(clippy::too_many_arguments)]
pub(super) fn rows_adjoint(
    se: &SampleEval,
    tex: &SampleTex,
    stroke: &Stroke,
    opacity: &[f64],
    smp: &Sample,
    rho: f64,
    rows: &[GaussianGrad],
    mut on_row_tex: impl FnMut(usize, &TexSample, f64),
) -> SampleGrad {
    let mut out = SampleGrad::default();
    for (r, &dg) in rows.iter().enumerate() {
        if dg == GaussianGrad::default() {
            continue;
        }
        let e = eval_row(se, tex, stroke, opacity, smp, rho, r);
        // opacity = tex (1 - exp(-m)), m = m1 h, m1 ∝ ρ² f / σ_a²  (unless clamped)
        let go = if e.o_raw < ALPHA_MAX { dg.opacity } else { 0.0 };
        let m = e.m1 * e.h;
        let g_tex = go * (1.0 - e.ext);
        let g_m = go * e.tex.value * e.ext;
        out.extent += g_m * e.m1 * e.dh_da;
        let mut g_y = 0.0;
        let mut g_sig = -g_m * 2.0 * m / e.sig_a;
        let g_f = if e.f > 0.0 {
            g_m * m / e.f
        } else {
            g_m * e.h * se.mc
        };
        out.density += g_m * 2.0 * m / rho;
        // sigma = σ_a / ρ
        g_sig += dg.sigma / rho;
        out.density -= dg.sigma * e.g.sigma / rho;
        out.extent += g_sig * e.dsig_da;
        if !e.f_clamped {
            g_y -= g_f * e.curvature;
            out.curvature -= g_f * e.y;
        }
        // centre = origin + y n
        let gm = Vec2::new(dg.x, dg.y);
        out.origin += gm;
        g_y += gm.dot(e.normal);
        out.normal += gm * e.y;
        // y(a), and the texture coordinate s(a) of split rows
        out.extent += g_y * e.dy_da + g_tex * e.tex.d_s * e.ds_da;
        if g_tex != 0.0 {
            if matches!(tex, SampleTex::Shared(_)) {
                out.tex_shared += g_tex;
            } else {
                on_row_tex(r, &e.tex, g_tex);
            }
        }
    }
    out
}

/// The per-sample half of the adjoint: a [`SampleGrad`] to the stroke's control points,
/// width coefficients and (one-row textures) texture.
pub(super) fn sample_adjoint(
    stroke: &Stroke,
    opacity: &[f64],
    smp: &Sample,
    se: &SampleEval,
    tex: &SampleTex,
    sgr: &SampleGrad,
    sg: &mut StrokeGrad,
) {
    if sgr.tex_shared != 0.0 {
        if let SampleTex::Shared(t) = tex {
            texture_adjoint(&stroke.texture, opacity, t, smp.t_norm, sgr.tex_shared, sg);
        }
    }
    let g_w = sgr.extent * se.da_dw;
    if g_w != 0.0 {
        let mut p = 1.0;
        for c in sg.width.iter_mut() {
            *c += g_w * p;
            p *= smp.t_norm;
        }
    }
    let (g_origin, g_n, g_kappa) = (sgr.origin, sgr.normal, sgr.curvature);
    // tangent from normal n = (-t_y, t_x)
    let mut g_t = Vec2::new(g_n.y, -g_n.x);
    match smp.kind {
        SampleKind::Body { segment, t } => {
            let (b, d, dd) = bernstein(t);
            let (d1, d2) = (se.d1, se.d2);
            let mut g_d1 = Vec2::ZERO;
            let mut g_d2 = Vec2::ZERO;
            if let Some(tan) = unit(d1) {
                let len = d1.hypot();
                g_d1 += (g_t - tan * tan.dot(g_t)) / len;
                let c = d1.cross(d2);
                let l3 = len * len * len;
                g_d1 += (Vec2::new(d2.y, -d2.x) / l3 - d1 * (3.0 * c / (l3 * len * len))) * g_kappa;
                g_d2 += Vec2::new(-d1.y, d1.x) / l3 * g_kappa;
            }
            for q in 0..4 {
                sg.points[3 * segment + q] += g_origin * b[q] + g_d1 * d[q] + g_d2 * dd[q];
            }
        }
        SampleKind::Cap { at_end, u } => {
            let n = stroke.points.len();
            let end = if at_end { n - 1 } else { 0 };
            sg.points[end] += g_origin;
            // origin = end ± tan · u
            g_t += g_origin * if at_end { u } else { -u };
            if let Some((tan, i0, i1)) = end_tangent(&stroke.points, at_end) {
                let diff = stroke.points[i1] - stroke.points[i0];
                let g_diff = (g_t - tan * tan.dot(g_t)) / diff.hypot();
                sg.points[i1] += g_diff;
                sg.points[i0] -= g_diff;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::expand_samples_into;
    use crate::engine::splat::test_drawings::two_strokes;

    /// A sample layout alone has nothing for the adjoint to pull back through: refused.
    #[test]
    #[should_panic(expected = "needs a full expansion")]
    fn the_adjoint_refuses_a_sample_layout_alone() {
        let d = two_strokes();
        let mut sp = Splats::default();
        expand_samples_into(&d, &mut sp);
        let gg = vec![GaussianGrad::default(); sp.gaussian_count()];
        adjoint(&d, &sp, &gg, &mut DrawingGrad::zeros(&d));
    }
}
