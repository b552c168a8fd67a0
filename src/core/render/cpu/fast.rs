//! The fast CPU renderer: the reference model in f32, parallel over image bands.
//!
//! The Gaussians are binned into bands of [`BAND_ROWS`] image rows; one rayon task owns a band,
//! so `T *= 1 - α` needs neither logs nor atomics. A Gaussian is separable: `α = o · e_y · e_x`
//! with one exponential per box row and one per box column ([`fast_exp`], a polynomial on the
//! float's bits), and the pixel loop only multiplies. The backward pass gathers per Gaussian
//! into per-column accumulators (element-wise loops the compiler vectorises), writes one
//! partial per (band, Gaussian), and sums the partials in a fixed order, so results are
//! deterministic whatever the thread count. Buffers live in a [`Workspace`] reused across
//! iterations; nothing is allocated per iteration once it has grown.
//!
//! The f64 → f32 conversion of the model happens in one place, [`Workspace::load`].
//! Limits: f32 accumulation; the `fast_path_matches_reference` tests bound the difference.

use super::pixel_range;
use crate::core::render::{check, GrayImage, LossGrad, RenderError, Renderer};
use crate::core::splat::{self, DrawingGrad, GaussianGrad, Splats};
use crate::core::stroke::Drawing;
use rayon::prelude::*;
use std::sync::Mutex;

/// Image rows per band (one band per task).
pub const BAND_ROWS: usize = 32;

/// `e^x` for `x ≤ 0` in f32: relative error below 2e-6 on `[-10, 0]` (the range a 3σ box
/// uses) and 2e-5 down to `-80` (the f32 rounding of `x · log2 e`); clamps below `-80`.
/// Hand-written because no crate offers a branch-free, vectorisable f32 exp.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    let t = x.max(-80.0) * LOG2E;
    let n = (t + 0.5).floor();
    let f = t - n;
    // 2^f on [-1/2, 1/2): degree-6 Taylor polynomial of e^(f ln 2) (error < 2e-7).
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11 + f * (0.009_618_13 + f * (0.001_333_36 + f * 0.000_154_0)))));
    // 2^n from the bits: 8388608 + m has m in its mantissa for 0 <= m < 2^23.
    let m = (n + 127.0 + 8_388_608.0).to_bits() & 0x007f_ffff;
    f32::from_bits(m << 23) * p
}

/// Reusable buffers of one render.
#[derive(Debug, Default)]
pub struct Workspace {
    splats: Splats,
    gx: Vec<f32>,
    gy: Vec<f32>,
    gs: Vec<f32>,
    go: Vec<f32>,
    /// Pixel ranges per Gaussian.
    xr: Vec<(u32, u32)>,
    yr: Vec<(u32, u32)>,
    bin_start: Vec<usize>,
    bin_items: Vec<u32>,
    partial: Vec<[f32; 4]>,
    t: Vec<f32>,
    g: Vec<f32>,
    gg: Vec<GaussianGrad>,
}

impl Workspace {
    /// Expands the drawing and converts its Gaussians to f32 (the one f64 → f32 conversion).
    fn load(&mut self, drawing: &Drawing) {
        splat::expand_into(drawing, &mut self.splats);
        let n = self.splats.gaussians.len();
        for v in [&mut self.gx, &mut self.gy, &mut self.gs, &mut self.go] {
            v.clear();
            v.reserve(n);
        }
        self.xr.clear();
        self.yr.clear();
        for g in &self.splats.gaussians {
            self.gx.push(g.x as f32);
            self.gy.push(g.y as f32);
            self.gs.push(g.sigma as f32);
            self.go.push(g.opacity as f32);
            let (x0, x1) = pixel_range(g.x, g.sigma, drawing.width);
            let (y0, y1) = pixel_range(g.y, g.sigma, drawing.height);
            self.xr.push((x0 as u32, x1 as u32));
            self.yr.push((y0 as u32, y1 as u32));
        }
        // Counting sort of Gaussians into bands.
        let bands = (drawing.height as usize).div_ceil(BAND_ROWS);
        self.bin_start.clear();
        self.bin_start.resize(bands + 1, 0);
        for i in 0..n {
            let (x0, x1) = self.xr[i];
            let (y0, y1) = self.yr[i];
            if x0 >= x1 || y0 >= y1 || self.go[i] <= 0.0 {
                continue;
            }
            for b in y0 as usize / BAND_ROWS..=(y1 as usize - 1) / BAND_ROWS {
                self.bin_start[b + 1] += 1;
            }
        }
        for b in 0..bands {
            self.bin_start[b + 1] += self.bin_start[b];
        }
        let total = self.bin_start[bands];
        self.bin_items.clear();
        self.bin_items.resize(total, 0);
        let mut fill: Vec<usize> = self.bin_start[..bands].to_vec();
        for i in 0..n {
            let (x0, x1) = self.xr[i];
            let (y0, y1) = self.yr[i];
            if x0 >= x1 || y0 >= y1 || self.go[i] <= 0.0 {
                continue;
            }
            let (b0, b1) = (y0 as usize / BAND_ROWS, (y1 as usize - 1) / BAND_ROWS);
            for slot in &mut fill[b0..=b1] {
                self.bin_items[*slot] = i as u32;
                *slot += 1;
            }
        }
    }

    /// Transmittance into `self.t`.
    fn forward(&mut self, width: u32, height: u32) {
        let w = width as usize;
        self.t.clear();
        self.t.resize(w * height as usize, 1.0);
        let (gx, gy, gs, go) = (&self.gx, &self.gy, &self.gs, &self.go);
        let (xr, yr) = (&self.xr, &self.yr);
        let (starts, items) = (&self.bin_start, &self.bin_items);
        self.t
            .par_chunks_mut(BAND_ROWS * w)
            .enumerate()
            .for_each(|(b, band)| {
                let row0 = b * BAND_ROWS;
                let rows = band.len() / w;
                let mut ex = Vec::with_capacity(64);
                for &gi in &items[starts[b]..starts[b + 1]] {
                    let i = gi as usize;
                    let (x0, x1) = (xr[i].0 as usize, xr[i].1 as usize);
                    let y0 = (yr[i].0 as usize).max(row0);
                    let y1 = (yr[i].1 as usize).min(row0 + rows);
                    let inv = -0.5 / (gs[i] * gs[i]);
                    ex.clear();
                    ex.extend((x0..x1).map(|px| {
                        let dx = px as f32 + 0.5 - gx[i];
                        fast_exp(dx * dx * inv)
                    }));
                    for py in y0..y1 {
                        let dy = py as f32 + 0.5 - gy[i];
                        let oy = go[i] * fast_exp(dy * dy * inv);
                        let row = &mut band[(py - row0) * w + x0..(py - row0) * w + x1];
                        for (t, &e) in row.iter_mut().zip(ex.iter()) {
                            *t *= 1.0 - oy * e;
                        }
                    }
                }
            });
    }

    /// Per-Gaussian gradients from the per-pixel `G` image in `self.g`, into `self.gg`.
    fn backward(&mut self, width: u32) {
        let w = width as usize;
        let (gx, gy, gs, go) = (&self.gx, &self.gy, &self.gs, &self.go);
        let (xr, yr) = (&self.xr, &self.yr);
        let (starts, items) = (&self.bin_start, &self.bin_items);
        self.partial.clear();
        self.partial.resize(items.len(), [0.0; 4]);
        // Split the partials by band so each task owns its slice.
        let mut parts: Vec<(usize, &mut [[f32; 4]])> = Vec::with_capacity(starts.len());
        let mut rest: &mut [[f32; 4]] = &mut self.partial;
        for b in 0..starts.len().saturating_sub(1) {
            let (head, tail) = rest.split_at_mut(starts[b + 1] - starts[b]);
            parts.push((b, head));
            rest = tail;
        }
        let gimg = &self.g;
        let height = gimg.len() / w.max(1);
        parts.into_par_iter().for_each(|(b, out)| {
            let row0 = b * BAND_ROWS;
            let row1 = (row0 + BAND_ROWS).min(height);
            let mut ex: Vec<f32> = Vec::with_capacity(64);
            let mut dxs: Vec<f32> = Vec::with_capacity(64);
            let mut acc: Vec<[f32; 4]> = Vec::with_capacity(64);
            for (slot, &gi) in out.iter_mut().zip(&items[starts[b]..starts[b + 1]]) {
                let i = gi as usize;
                let (x0, x1) = (xr[i].0 as usize, xr[i].1 as usize);
                let y0 = (yr[i].0 as usize).max(row0);
                let y1 = (yr[i].1 as usize).min(row1);
                let s2 = gs[i] * gs[i];
                let inv = -0.5 / s2;
                let o = go[i];
                dxs.clear();
                dxs.extend((x0..x1).map(|px| px as f32 + 0.5 - gx[i]));
                ex.clear();
                ex.extend(dxs.iter().map(|&dx| fast_exp(dx * dx * inv)));
                acc.clear();
                acc.resize(x1 - x0, [0.0; 4]);
                for py in y0..y1 {
                    let dy = py as f32 + 0.5 - gy[i];
                    let ey = fast_exp(dy * dy * inv);
                    let grow = &gimg[py * w + x0..py * w + x1];
                    for ((c, &e), &g) in acc.iter_mut().zip(ex.iter()).zip(grow) {
                        let e = ey * e;
                        let a = o * e;
                        let q = g / (a - 1.0);
                        let qa = q * a;
                        c[0] += q * e;
                        c[1] += qa;
                        c[2] += qa * dy;
                        c[3] += qa * dy * dy;
                    }
                }
                let mut s = [0.0f32; 4];
                for (c, &dx) in acc.iter().zip(dxs.iter()) {
                    s[0] += c[0];
                    s[1] += c[1] * dx;
                    s[2] += c[2];
                    s[3] += c[1] * dx * dx + c[3];
                }
                // opacity, x, y, sigma
                *slot = [s[0], s[1] / s2, s[2] / s2, s[3] / (s2 * gs[i])];
            }
        });
        self.gg.clear();
        self.gg
            .resize(self.splats.gaussians.len(), GaussianGrad::default());
        for (p, &gi) in self.partial.iter().zip(items.iter()) {
            let g = &mut self.gg[gi as usize];
            g.opacity += p[0] as f64;
            g.x += p[1] as f64;
            g.y += p[2] as f64;
            g.sigma += p[3] as f64;
        }
    }
}

/// The fast CPU renderer. Cheap to share: workspaces are pooled per concurrent caller.
#[derive(Debug, Default)]
pub struct CpuRenderer {
    pool: Mutex<Vec<Workspace>>,
}

impl CpuRenderer {
    pub fn new() -> Self {
        Self::default()
    }

    fn with_workspace<R>(&self, f: impl FnOnce(&mut Workspace) -> R) -> R {
        let mut ws = self
            .pool
            .lock()
            .map(|mut p| p.pop())
            .ok()
            .flatten()
            .unwrap_or_default();
        let r = f(&mut ws);
        if let Ok(mut p) = self.pool.lock() {
            p.push(ws);
        }
        r
    }
}

impl Renderer for CpuRenderer {
    fn name(&self) -> &'static str {
        "cpu"
    }

    fn render(&self, drawing: &Drawing) -> Result<GrayImage, RenderError> {
        check(drawing, None)?;
        Ok(self.with_workspace(|ws| {
            ws.load(drawing);
            ws.forward(drawing.width, drawing.height);
            let (ink, span) = (drawing.ink as f32, (drawing.paper - drawing.ink) as f32);
            GrayImage {
                width: drawing.width,
                height: drawing.height,
                data: ws.t.iter().map(|&t| ink + span * t).collect(),
            }
        }))
    }

    fn loss_grad(&self, drawing: &Drawing, target: &GrayImage) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        Ok(self.with_workspace(|ws| {
            ws.load(drawing);
            ws.forward(drawing.width, drawing.height);
            let n = ws.t.len().max(1) as f32;
            let (ink, span) = (drawing.ink as f32, (drawing.paper - drawing.ink) as f32);
            ws.g.clear();
            ws.g.resize(ws.t.len(), 0.0);
            // Per-pixel residual: loss, ∂L/∂ink, ∂L/∂paper and G, in f64 sums per band row.
            let (mut loss, mut g_ink, mut g_paper) = (0.0f64, 0.0f64, 0.0f64);
            for ((gv, &t), &tg) in ws.g.iter_mut().zip(ws.t.iter()).zip(target.data.iter()) {
                let r = ink + span * t - tg;
                let di = 2.0 * r / n;
                loss += (r * r) as f64;
                g_ink += (di * (1.0 - t)) as f64;
                g_paper += (di * t) as f64;
                *gv = di * span * t;
            }
            ws.backward(drawing.width);
            let mut grad = DrawingGrad::zeros(drawing);
            grad.ink = g_ink;
            grad.paper = g_paper;
            splat::adjoint(drawing, &ws.splats, &ws.gg, &mut grad);
            LossGrad {
                loss: loss / n as f64,
                grad,
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::fast_exp;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut worst_box = 0.0f64;
        for i in 0..=80_000 {
            let x = -(i as f32) * 1e-3;
            let e = (x as f64).exp();
            let rel = ((fast_exp(x) as f64 - e) / e).abs();
            worst = worst.max(rel);
            if x >= -10.0 {
                worst_box = worst_box.max(rel);
            }
        }
        assert!(
            worst_box < 2e-6,
            "worst relative error on [-10, 0]: {worst_box}"
        );
        assert!(worst < 2e-5, "worst relative error on [-80, 0]: {worst}");
    }
}
