//! Strokes → Gaussians (paper eqs. 5-7), and the adjoint of that map.
//!
//! Each stroke is sampled along its centerline at most [`profile::ALONG_PITCH_MAX`] px apart:
//! equidistantly in normalised arc length `T` where the band does not bend, closer where it
//! does, so the outer rows of a bend stay dense (`along_layout`: the pitch is shortened
//! locally, and each sample carries the length of centerline it stands for). At each sample,
//! `R` rows across the stroke sit at `x = B(t) + s·a(w(T))·n(t)` (eq. 5, with the calibrated
//! band extent `a`, see [`profile`]). Scale `σ = σ_a/ρ` (the band's scale, [`profile::sigma_for`]),
//! opacity from the texture at `(2 frac(kT+d) - 1, s)` (eq. 6, bilinear, wrapping along the
//! stroke) times the cell mass, which the curvature factor `f = 1 - y·κ` (eq. 7: larger on the
//! outer side of a bend) multiplies, so the ink density stays uniform around bends. Open
//! strokes get round caps: extra samples beyond each end, on the chord `sqrt(a² - u²)` of a
//! half disc. Closed strokes have none.
//!
//! Wide bands are split ([`profile::Band`]): the pixel-scale samples then carry only the
//! edge rows, and a second, sparser set of samples
//! (pitch at most [`profile::INTERIOR_PITCH`], laid out by the same rule, shortened on bends
//! by the interior's own stretch) carries the interior rows. Every sample records its band
//! kind, so the renderers and the adjoint replay the same rows; all rows go through
//! [`profile::row_geom`], the one definition of where a row sits and what cell it stands for.
//!
//! The Bézier parameter `t` of every sample (and its `T`) is held fixed within an iteration
//! (docs/design.md section 3; [`expand_kept_into`] holds a stroke's layout for several, moving its
//! samples to their `T` on the stroke and their rows to its width at each), so `B`, `n`, `κ`
//! are smooth functions of the control points and the adjoint ([`adjoint()`]) needs no
//! derivative of the arc-length table. Row counts, sample counts and cap sample counts are also
//! fixed per evaluation, and so is each sample's band kind (full, edge or interior): where they
//! change the image changes by a fraction of a cell, not by a jump in the stroke. The expansion
//! keeps what the rows of each sample share (frame, band extent, scale, mass coefficient) in
//! [`Splats`], and the adjoint reads it back, so [`adjoint()`] must be given the drawing that
//! [`Splats`] was expanded from. The adjoint runs in two halves: each sample's rows are pulled
//! back to what they share ([`SampleGrad`]), then that to the stroke's parameters; [`device`]
//! exposes the split for the GPU backend, which runs both on the device.
//!
//! Limits: the curvature factor is clamped to [[`F_MIN`], [`F_MAX`]] (no gradient there); a
//! zero-length stroke is drawn as a dot with its caps along +x.
//!
//! Files: `gaussian` the Gaussians and their gradients; `frame` a segment's
//! `B`, `B'`, `B''` and the end tangents; `layout` the sample layout of one stroke; `kept`
//! kept layouts that follow their strokes; `eval` a sample's shared frame and its rows'
//! Gaussians; `texture` the texture lookup and its adjoint; `splats` [`Splats`], what an expansion keeps;
//! `expansion` the expansions; `grad` a drawing's gradient; `adjoint` the adjoint; [`device`] its split for the GPU backend; [`profile`] the
//! cross-section and its calibration; [`budget`] the size limit of an expansion.

pub mod budget;
pub mod device;
pub mod profile;

mod adjoint;
mod eval;
mod expansion;
mod frame;
mod gaussian;
mod grad;
mod kept;
mod layout;
mod splats;
#[cfg(test)]
mod test_drawings;
mod texture;

pub use adjoint::{adjoint, SampleGrad};
pub use expansion::{
    expand, expand_into, expand_kept_into, expand_samples_into, expand_samples_kept_into, reexpand,
};
pub use frame::MIN_SPEED;
pub use gaussian::{bounds, Gaussian, GaussianGrad};
pub use grad::{DrawingGrad, StrokeGrad};
pub use kept::MIN_LAID_LEN;
pub use layout::{MIN_CELL, ROW_HEADROOM};
pub use profile::{F_MAX, F_MIN};
pub use splats::Splats;
