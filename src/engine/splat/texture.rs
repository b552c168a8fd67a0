//! A stroke texture's lookup (paper eq. 6) and its adjoint.
//!
//! Owns: the bilinear lookup of a stroke's texture opacity at `(2 frac(kT+d) - 1, s)`
//! ([`sample_texture`]), split into the half that every row of a sample shares
//! ([`texture_along`], [`SampleTex`]) and the half per row ([`sample_texture_at`]); and the
//! pullback of a looked-up value's gradient to the texture's logits, `k` and `d`
//! ([`texture_adjoint`]).
//!
//! Algorithm: `fu = frac(kT+d)·cols - 0.5` along the stroke and `fv = (s+1)/2·rows - 0.5`
//! across it; the four cells around `(fu, fv)` are weighted bilinearly, the columns wrapping
//! around the stroke, the rows clamped to the texture. A lookup returns the cells and weights
//! it used and its derivatives in `fu` and `s`, so the adjoint needs no second lookup.
//!
//! Limits: no gradient in `s` where the row coordinate is clamped (outside the first and last
//! rows' centres). `opacity` is the `sigmoid` of the logits, row-major, as the expansion keeps
//! it per stroke.

use super::grad::StrokeGrad;
use crate::engine::stroke::Texture;

/// Texture opacity at `(T, s)` (eq. 6, bilinear). Returns the value, the cells and weights
/// that made it, `d value / d fu` (fu = frac(kT+d)·cols - 0.5) and `d value / d s` (zero
/// where the row coordinate is clamped at the texture's first or last row).
#[derive(Clone, Copy, Debug)]
pub(super) struct TexSample {
    pub(super) value: f64,
    cells: [(usize, f64); 4],
    d_fu: f64,
    pub(super) d_s: f64,
}

fn sample_texture(tex: &Texture, opacity: &[f64], t_norm: f64, s: f64) -> TexSample {
    let (rows, cols) = (tex.rows, tex.cols);
    if rows * cols == 1 {
        // One cell: the bilinear weights sum to one and the value does not vary along T.
        return TexSample {
            value: opacity[0],
            cells: [(0, 1.0), (0, 0.0), (0, 0.0), (0, 0.0)],
            d_fu: 0.0,
            d_s: 0.0,
        };
    }
    sample_texture_at(tex, opacity, texture_along(tex, t_norm), s)
}

/// The along-stroke half of a bilinear texture lookup at `T`: the two columns and the weight
/// of the second. The same for every row of a sample, so it is computed once per sample.
#[derive(Clone, Copy, Debug)]
pub(super) struct TexAlong {
    j0: usize,
    j1: usize,
    wu: f64,
}

fn texture_along(tex: &Texture, t_norm: f64) -> TexAlong {
    let cols = tex.cols;
    let x = tex.k * t_norm + tex.d;
    let fu = (x - x.floor()) * cols as f64 - 0.5;
    let j0f = fu.floor();
    let wu = fu - j0f;
    let j0 = (j0f as i64).rem_euclid(cols as i64) as usize;
    let j1 = (j0 + 1) % cols;
    TexAlong { j0, j1, wu }
}

/// [`sample_texture`] of a texture of more than one cell, with its along-stroke half given.
pub(super) fn sample_texture_at(
    tex: &Texture,
    opacity: &[f64],
    along: TexAlong,
    s: f64,
) -> TexSample {
    let (rows, cols) = (tex.rows, tex.cols);
    let TexAlong { j0, j1, wu } = along;
    let fv_raw = (s + 1.0) * 0.5 * rows as f64 - 0.5;
    let fv = fv_raw.clamp(0.0, (rows - 1) as f64);
    // `fv ≥ 0`, so truncation is its floor (and no libm call: x86-64's baseline has no
    // rounding instruction).
    let i0 = (fv as usize).min(rows - 1);
    let i1 = (i0 + 1).min(rows - 1);
    let wv = fv - i0 as f64;
    let o = |i: usize, j: usize| opacity[i * cols + j];
    let cells = [
        (i0 * cols + j0, (1.0 - wv) * (1.0 - wu)),
        (i0 * cols + j1, (1.0 - wv) * wu),
        (i1 * cols + j0, wv * (1.0 - wu)),
        (i1 * cols + j1, wv * wu),
    ];
    let value = cells.iter().map(|&(c, w)| w * opacity[c]).sum();
    let d_fu = (1.0 - wv) * (o(i0, j1) - o(i0, j0)) + wv * (o(i1, j1) - o(i1, j0));
    let d_s = if fv == fv_raw {
        ((1.0 - wu) * (o(i1, j0) - o(i0, j0)) + wu * (o(i1, j1) - o(i0, j1))) * 0.5 * rows as f64
    } else {
        0.0
    };
    TexSample {
        value,
        cells,
        d_fu,
        d_s,
    }
}

/// The part of a texture lookup that every row of a sample shares.
#[derive(Clone, Copy, Debug)]
pub(super) enum SampleTex {
    /// The whole sample, when it does not depend on the row (a one-row texture).
    Shared(TexSample),
    /// The along-stroke half, otherwise (a texture of several rows).
    Along(TexAlong),
}

/// What of the texture lookup the rows of a sample at `t_norm` share. Not part of
/// [`SampleEval`](super::eval::SampleEval), so the frames kept for the adjoint stay small (a
/// lookup is cheap).
pub(super) fn sample_tex(tex: &Texture, opacity: &[f64], t_norm: f64) -> SampleTex {
    // (A validated stroke's texture has at least one row.)
    if tex.rows > 1 {
        SampleTex::Along(texture_along(tex, t_norm))
    } else {
        SampleTex::Shared(sample_texture(tex, opacity, t_norm, 0.0))
    }
}

/// Adds the adjoint of one texture sample (value gradient `g_tex`) to the stroke's texture
/// logits, `k` and `d`.
pub(super) fn texture_adjoint(
    tex: &Texture,
    opacity: &[f64],
    ts: &TexSample,
    t_norm: f64,
    g_tex: f64,
    sg: &mut StrokeGrad,
) {
    for &(c, wgt) in &ts.cells {
        let o = opacity[c];
        sg.logits[c] += g_tex * wgt * o * (1.0 - o);
    }
    let g_fu = g_tex * ts.d_fu * tex.cols as f64;
    sg.k += g_fu * t_norm;
    sg.d += g_fu;
}
