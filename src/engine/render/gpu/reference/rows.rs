//! The CPU reference of `shaders/rows.wgsl`: a drawing's Gaussians as the device holds them
//! (f32, with their pixel boxes as u16 pairs), converted from the f64 expansion.
//!
//! Limits: converts a full expansion ([`crate::engine::splat::expand`]) rather than making the
//! rows from the samples as the kernel does, so it is the model of the kernel's output, not of
//! its steps.

use super::super::layout::GpuGaussian;
use crate::engine::render::cpu::pixel_range;
use crate::engine::splat::Splats;
use crate::engine::stroke::Drawing;

/// A drawing's Gaussians as the device holds them, converted on the CPU from the f64
/// expansion (`splats` from [`crate::engine::splat::expand`]), with the reference's pixel boxes:
/// the model the device's rows kernel is held to (tests), and the input of
/// [`super::reference_bins`].
pub fn reference_gaussians(drawing: &Drawing, splats: &Splats) -> Vec<GpuGaussian> {
    let (width, height) = (drawing.width, drawing.height);
    splats
        .gaussians
        .iter()
        .map(|g| {
            let (x0, x1) = pixel_range(g.x, g.sigma, width);
            let (y0, y1) = pixel_range(g.y, g.sigma, height);
            GpuGaussian {
                x: g.x as f32,
                y: g.y as f32,
                sigma: g.sigma as f32,
                opacity: g.opacity as f32,
                xs: GpuGaussian::pair(x0 as u32, x1 as u32),
                ys: GpuGaussian::pair(y0 as u32, y1 as u32),
            }
        })
        .collect()
}
