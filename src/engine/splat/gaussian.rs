//! The Gaussians an expansion makes, and the gradient a renderer hands back for each.
//!
//! Owns: [`Gaussian`] (one isotropic Gaussian in image space: centre, scale, peak opacity),
//! [`GaussianGrad`] (the loss's gradient with respect to one) and [`bounds`], the box a
//! renderer evaluates a Gaussian over.
//!
//! Limits: isotropic Gaussians only; the box reaches [`profile::BOX_SIGMAS`] scales from the
//! centre, and nothing of a Gaussian is drawn outside it.

use super::profile;

/// One isotropic Gaussian in image space.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Gaussian {
    pub x: f64,
    pub y: f64,
    pub sigma: f64,
    /// Peak opacity, in `[0, ALPHA_MAX]`.
    pub opacity: f64,
}

/// Gradient of the loss with respect to one Gaussian.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GaussianGrad {
    pub x: f64,
    pub y: f64,
    pub sigma: f64,
    pub opacity: f64,
}

/// The Gaussians' bounding box in pixels `(x0, y0, x1, y1)`, for binning and tests.
pub fn bounds(g: &Gaussian) -> (f64, f64, f64, f64) {
    let r = profile::BOX_SIGMAS * g.sigma;
    (g.x - r, g.y - r, g.x + r, g.y + r)
}
