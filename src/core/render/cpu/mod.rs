//! CPU renderers: a plain f64 [`reference`](mod@reference) that defines the model, and a [`fast`] path
//! (f32, image bands per thread, separable exponentials) held to the reference by tests.
//!
//! Both evaluate each Gaussian over the pixel centres inside its `±3σ` box ([`pixel_range`]):
//! the truncation is part of the model, shared by every backend.

pub mod fast;
pub mod reference;

pub use fast::CpuRenderer;
pub use reference::ReferenceRenderer;

use crate::core::splat::profile::BOX_SIGMAS;

/// Pixel index range `[lo, hi)` whose centres `i + 0.5` lie within `±3σ` of `c`, clipped to
/// `[0, n)`. Empty when the box misses the canvas.
pub fn pixel_range(c: f64, sigma: f64, n: u32) -> (usize, usize) {
    let r = BOX_SIGMAS * sigma;
    let lo = (c - r - 0.5).ceil().max(0.0);
    let hi = ((c + r - 0.5).floor() + 1.0).min(n as f64);
    if lo >= hi || lo.is_nan() || hi.is_nan() {
        return (0, 0);
    }
    (lo as usize, hi as usize)
}
