//! The reference renderer: plain f64 loops that define what every backend must compute.
//!
//! Forward: transmittance `T(x) = Π_g (1 - α_g(x))` with `α_g = o_g exp(-|x-μ_g|²/2σ_g²)` over
//! each Gaussian's box, image `I = ink + (paper - ink) T`. Backward: with
//! `G(x) = ∂L/∂I · (paper - ink) · T(x)`, each Gaussian gathers `∂L/∂α = -G/(1-α)` over its box
//! (no atomics, no sort), then [`splat::adjoint`] carries the result to the stroke parameters.
//!
//! Limits: slow by design (one scalar pass per Gaussian, no threads); use it for tests.

use super::pixel_range;
use crate::engine::render::{check, GrayImage, KeptLayout, LossGrad, RenderError, Renderer};
use crate::engine::splat::{self, DrawingGrad, GaussianGrad, Splats};
use crate::engine::stroke::Drawing;

/// The f64 reference renderer.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceRenderer;

/// Transmittance image of a set of splats.
pub fn transmittance(sp: &Splats, width: u32, height: u32) -> Vec<f64> {
    let w = width as usize;
    let mut t = vec![1.0f64; w * height as usize];
    for g in &sp.gaussians {
        let (x0, x1) = pixel_range(g.x, g.sigma, width);
        let (y0, y1) = pixel_range(g.y, g.sigma, height);
        let inv = 1.0 / (2.0 * g.sigma * g.sigma);
        for py in y0..y1 {
            let dy = py as f64 + 0.5 - g.y;
            for px in x0..x1 {
                let dx = px as f64 + 0.5 - g.x;
                let a = g.opacity * (-(dx * dx + dy * dy) * inv).exp();
                t[py * w + px] *= 1.0 - a;
            }
        }
    }
    t
}

impl ReferenceRenderer {
    /// The rendered image in f64.
    pub fn render_f64(&self, drawing: &Drawing) -> Vec<f64> {
        let sp = splat::expand(drawing);
        let t = transmittance(&sp, drawing.width, drawing.height);
        t.iter()
            .map(|&t| drawing.ink + (drawing.paper - drawing.ink) * t)
            .collect()
    }

    /// MSE loss against `target` in f64, on the sample layout of `layout` (an earlier
    /// [`splat::expand`] of the same drawing): the function the gradients differentiate.
    pub fn loss_f64_on_layout(&self, drawing: &Drawing, target: &[f64], layout: &Splats) -> f64 {
        let mut sp = layout.clone();
        splat::reexpand(drawing, &mut sp);
        let t = transmittance(&sp, drawing.width, drawing.height);
        t.iter()
            .map(|&t| drawing.ink + (drawing.paper - drawing.ink) * t)
            .zip(target)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / t.len().max(1) as f64
    }

    /// MSE loss against `target` in f64.
    pub fn loss_f64(&self, drawing: &Drawing, target: &[f64]) -> f64 {
        let img = self.render_f64(drawing);
        img.iter()
            .zip(target)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / img.len().max(1) as f64
    }

    /// Loss and gradient against an f64 target.
    pub fn loss_grad_f64(&self, drawing: &Drawing, target: &[f64]) -> LossGrad {
        loss_grad_expanded(drawing, target, &splat::expand(drawing))
    }

    /// Loss and gradient against an f64 target on the sample layout of `layout` (an earlier
    /// expansion of the same strokes), the derivative of [`Self::loss_f64_on_layout`].
    pub fn loss_grad_f64_on_layout(
        &self,
        drawing: &Drawing,
        target: &[f64],
        layout: &Splats,
    ) -> LossGrad {
        let mut sp = layout.clone();
        splat::reexpand(drawing, &mut sp);
        loss_grad_expanded(drawing, target, &sp)
    }
}

/// Loss and gradient of `drawing`, expanded into `sp`, against an f64 target.
fn loss_grad_expanded(drawing: &Drawing, target: &[f64], sp: &Splats) -> LossGrad {
    let (width, height) = (drawing.width, drawing.height);
    let w = width as usize;
    let t = transmittance(sp, width, height);
    let n = t.len().max(1) as f64;
    let span = drawing.paper - drawing.ink;
    let mut grad = DrawingGrad::zeros(drawing);
    let mut loss = 0.0;
    let mut gimg = vec![0.0f64; t.len()];
    for i in 0..t.len() {
        let img = drawing.ink + span * t[i];
        let r = img - target[i];
        loss += r * r;
        let di = 2.0 * r / n;
        grad.ink += di * (1.0 - t[i]);
        grad.paper += di * t[i];
        gimg[i] = di * span * t[i];
    }
    loss /= n;
    let mut gg = vec![GaussianGrad::default(); sp.gaussians.len()];
    for (g, out) in sp.gaussians.iter().zip(gg.iter_mut()) {
        let (x0, x1) = pixel_range(g.x, g.sigma, width);
        let (y0, y1) = pixel_range(g.y, g.sigma, height);
        let s2 = g.sigma * g.sigma;
        let inv = 1.0 / (2.0 * s2);
        for py in y0..y1 {
            let dy = py as f64 + 0.5 - g.y;
            for px in x0..x1 {
                let dx = px as f64 + 0.5 - g.x;
                let r2 = dx * dx + dy * dy;
                let e = (-r2 * inv).exp();
                let a = g.opacity * e;
                let dl_da = -gimg[py * w + px] / (1.0 - a);
                out.opacity += dl_da * e;
                out.x += dl_da * a * dx / s2;
                out.y += dl_da * a * dy / s2;
                out.sigma += dl_da * a * r2 / (s2 * g.sigma);
            }
        }
    }
    splat::adjoint(drawing, sp, &gg, &mut grad);
    LossGrad { loss, grad }
}

impl Renderer for ReferenceRenderer {
    fn name(&self) -> &'static str {
        "cpu-reference"
    }

    fn render(&self, drawing: &Drawing) -> Result<GrayImage, RenderError> {
        check(drawing, None)?;
        Ok(GrayImage {
            width: drawing.width,
            height: drawing.height,
            data: self.render_f64(drawing).iter().map(|&v| v as f32).collect(),
        })
    }

    fn loss_grad(&self, drawing: &Drawing, target: &GrayImage) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        let t: Vec<f64> = target.data.iter().map(|&v| v as f64).collect();
        Ok(self.loss_grad_f64(drawing, &t))
    }

    fn loss_grad_kept(
        &self,
        drawing: &Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
    ) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        let t: Vec<f64> = target.data.iter().map(|&v| v as f64).collect();
        let every = kept.every();
        splat::expand_kept_into(drawing, &mut kept.splats, every);
        Ok(loss_grad_expanded(drawing, &t, &kept.splats))
    }
}
