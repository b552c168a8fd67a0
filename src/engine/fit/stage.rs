//! The stages of a fit ([`Stage`]) and what each starts from: the clean geometry stage's
//! width degree ([`to_width_degree`], or constant widths, [`to_constant_width`]), the texture
//! stage's layout of texture logits and width polynomial ([`to_texture_stage`]), and the
//! half-resolution copies of the input and the drawing that the coarse stage runs on
//! ([`downsample2`], [`scale_drawing`]).
//!
//! Behaviour: frozen widths and textures (the stroke's or the drawing's) are left as they are;
//! a stroke that already has a texture keeps it; scaling by a power of two and back is exact.
//! Limits: the half-resolution copy averages 2×2 blocks (a box filter), so thin lines lose
//! contrast at half resolution.

use crate::engine::render::GrayImage;
use crate::engine::stroke::{Drawing, Texture};

/// A stage of the fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The initialisation is done (reported once, before the first iteration).
    Init,
    /// The geometry stage at half resolution (coarse to fine).
    Coarse,
    /// Control points, width, ink/paper levels.
    Geometry,
    /// Texture, width polynomial, density (textured input only).
    Texture,
    /// Full resolution after a fit at a working resolution, with the topology frozen
    /// ([`super::refine`]): clean input's control points, width and levels; textured input's
    /// texture, width, density and levels.
    Refine,
}

impl Stage {
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Init => "init",
            Stage::Coarse => "coarse",
            Stage::Geometry => "geometry",
            Stage::Texture => "texture",
            Stage::Refine => "refine",
        }
    }
}

/// Texture rows (across the stroke) and columns (along it) in the texture stage.
pub const TEXTURE_ROWS: usize = 16;
pub const TEXTURE_COLS: usize = 32;
/// Length of one texture period along a stroke, px (sets the initial `k`).
pub const TEXTURE_PERIOD_PX: f64 = 96.0;
/// Highest degree of the width polynomial in the texture stage.
pub const TEXTURE_WIDTH_DEGREE: usize = 8;

/// Highest degree of the width polynomial in the clean geometry stage (pen pressure tapers and
/// swells along a stroke; [`super::width_model`] lowers the degree again where the fit found
/// no such change).
pub const CLEAN_WIDTH_DEGREE: usize = 5;

/// Prepares the strokes for the clean geometry stage: widths of degree `degree` (the
/// polynomial of a lower degree padded with zero coefficients, so it draws the same; a higher
/// one kept), or a constant width for degree 0.
pub fn to_width_degree(d: &mut Drawing, degree: usize) {
    if degree == 0 {
        to_constant_width(d);
        return;
    }
    if d.freeze.width {
        return;
    }
    for s in &mut d.strokes {
        if !s.freeze.width_frozen() && s.width.len() < degree + 1 {
            s.width.resize(degree + 1, 0.0);
        }
    }
}

/// Prepares the strokes for a constant-width geometry stage.
pub fn to_constant_width(d: &mut Drawing) {
    for s in &mut d.strokes {
        if s.width.len() > 1 && !s.freeze.width_frozen() && !d.freeze.width {
            let w = s.mean_full_width() / 2.0;
            s.width = vec![w.max(crate::engine::optim::MIN_HALF_WIDTH)];
        }
    }
}

/// Prepares the strokes for the texture stage: 16×32 logits (from the current opacity, with a
/// small seeded jitter), `k` from the stroke length, width polynomial of degree 8.
pub fn to_texture_stage(d: &mut Drawing, seed: u64) {
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut jitter = move || {
        // SplitMix64: a handful of numbers, no need for a generator crate here.
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for s in &mut d.strokes {
        if !s.freeze.texture_frozen() && !d.freeze.texture && s.texture.logits.len() == 1 {
            let base = s.texture.logits[0].min(3.0);
            let len: f64 = s
                .segments()
                .map(|c| kurbo::ParamCurveArclen::arclen(&c, 0.05))
                .sum();
            s.texture = Texture {
                rows: TEXTURE_ROWS,
                cols: TEXTURE_COLS,
                logits: (0..TEXTURE_ROWS * TEXTURE_COLS)
                    .map(|_| base + 0.2 * jitter())
                    .collect(),
                k: (len / TEXTURE_PERIOD_PX).max(1.0),
                d: 0.0,
            };
        }
        if !s.freeze.width_frozen() && !d.freeze.width && s.width.len() < TEXTURE_WIDTH_DEGREE + 1 {
            s.width.resize(TEXTURE_WIDTH_DEGREE + 1, 0.0);
        }
    }
}

/// Half-resolution copy of an image: each pixel the mean of a 2×2 block (edge blocks of odd
/// sizes average what they hold). Pixel `i` covers `[i, i+1)`, so coordinates scale by ½ exactly.
pub fn downsample2(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let (sw, sh) = (w.div_ceil(2), h.div_ceil(2));
    let mut data = vec![0.0f32; sw * sh];
    for (sy, row) in data.chunks_mut(sw).enumerate() {
        for (sx, v) in row.iter_mut().enumerate() {
            let (mut sum, mut n) = (0.0f32, 0.0f32);
            for y in 2 * sy..(2 * sy + 2).min(h) {
                for x in 2 * sx..(2 * sx + 2).min(w) {
                    sum += img.data[y * w + x];
                    n += 1.0;
                }
            }
            *v = sum / n;
        }
    }
    GrayImage {
        width: sw as u32,
        height: sh as u32,
        data,
    }
}

/// The drawing scaled by `f` (a power of two, so scaling there and back is exact) onto a
/// canvas of `width × height`.
pub fn scale_drawing(d: &Drawing, f: f64, width: u32, height: u32) -> Drawing {
    let mut out = d.clone();
    out.width = width;
    out.height = height;
    for s in &mut out.strokes {
        for p in &mut s.points {
            p.x *= f;
            p.y *= f;
        }
        for a in &mut s.width {
            *a *= f;
        }
    }
    out
}
