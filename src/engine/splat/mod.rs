//! Strokes → Gaussians (paper eqs. 5-7), and the adjoint of that map.
//!
//! Each stroke is sampled along its centerline at most [`profile::ALONG_PITCH_MAX`] px apart:
//! equidistantly in normalised arc length `T` where the band does not bend, closer where it
//! does, so the outer rows of a bend stay dense (`along_layout`: the pitch is shortened
//! locally, and each sample carries the length of centerline it stands for). At each sample,
//! `R` rows across the stroke sit at `x = B(t) + s·a(w(T))·n(t)` (eq. 5, with the calibrated
//! band extent `a`, see [`profile`]). Scale `σ = σ_px·f/ρ` with the curvature factor
//! `f = 1 - y·κ` (eq. 7: larger on the outer side of a bend), opacity from the texture at
//! `(2 frac(kT+d) - 1, s)` (eq. 6, bilinear, wrapping along the stroke) times the cell mass,
//! divided by `f` so the ink density stays uniform around bends. Open strokes get round caps:
//! extra samples beyond each end, on the chord `sqrt(w² - u²)` of a half disc. Closed strokes
//! have none.
//!
//! Wide bands are split ([`profile::Band`]): the pixel-scale samples then carry only the
//! edge rows, and a second, sparser set of samples
//! (pitch at most [`profile::INTERIOR_PITCH`], laid out by the same rule, shortened on bends
//! by the interior's own stretch) carries the interior rows. Every sample records its band
//! kind, so the renderers and the adjoint replay the same rows; all rows go through
//! [`profile::row_geom`], the one definition of where a row sits and what cell it stands for.
//!
//! The Bézier parameter `t` of every sample (and its `T`) is held fixed within an iteration
//! (DESIGN.md section 3; [`expand_kept_into`] holds a stroke's layout for several, moving its
//! samples to their `T` on the stroke and their rows to its width at each), so `B`, `n`,
//! `κ` are smooth functions of the control points and the adjoint ([`adjoint`]) needs no derivative
//! of the arc-length table. Row counts, sample counts and cap sample counts are also fixed per
//! evaluation, and so is each sample's band kind (full, edge or interior): where they change the
//! image changes by a fraction of a cell, not by a jump in the stroke. The expansion keeps what the
//! rows of each sample share (frame, band extent, scale, mass coefficient) in [`Splats`], and the
//! adjoint reads it back, so [`adjoint`] must be given the drawing that [`Splats`] was expanded
//! from. The adjoint runs in two halves: each sample's rows are pulled back to what they share
//! ([`SampleGrad`]), then that to the stroke's parameters; [`device`] exposes the split for the GPU
//! backend, which runs both on the device.
//!
//! Limits: the curvature factor is clamped to [[`F_MIN`], [`F_MAX`]] (no gradient there); a
//! zero-length stroke is drawn as a dot with its caps along +x.

pub mod budget;
pub mod device;
pub mod profile;

use crate::engine::stroke::{sigmoid, ArcLengthTable, Drawing, Stroke, Texture};
use kurbo::{Point, Vec2};
use profile::{Band, BandCalibration, ALONG_PITCH_MAX, ALPHA_MAX, INTERIOR_PITCH};
use rayon::prelude::*;

/// Smallest curvature factor `1 - yκ` (past the centre of a bend the band folds: no ink).
pub const F_MIN: f64 = 0.0;
/// Largest curvature factor (outer side of a tight bend); also bounds how much the along
/// pitch is shortened on bends.
pub const F_MAX: f64 = 4.0;
/// Outer rows may be this much sparser than the centerline before the pitch is shortened.
const BEND_STRETCH_OK: f64 = 1.3;
/// Below this speed `|B'|` a sample's frame is taken as fixed (no gradient through it).
pub const MIN_SPEED: f64 = 1e-9;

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

/// Where a centerline sample sits.
#[derive(Clone, Copy, Debug, PartialEq)]
enum SampleKind {
    /// On the centerline at Bézier parameter `t` of `segment`.
    Body { segment: usize, t: f64 },
    /// On a round cap, `u` px beyond the start (`at_end = false`) or the end.
    Cap { at_end: bool, u: f64 },
}

/// A centerline sample and the rows it expands to; kept so the adjoint can replay it.
#[derive(Clone, Copy, Debug)]
struct Sample {
    stroke: usize,
    kind: SampleKind,
    /// Normalised arc length (0 or 1 on caps).
    t_norm: f64,
    rows: usize,
    band: Band,
    /// Length of centerline the sample stands for (its along-pitch), px.
    cell: f64,
    /// `cell` as the layout set it: a kept layout scales it with the stroke's length
    /// ([`follow_stroke`]).
    laid_cell: f64,
    /// The most rows a kept layout lets the sample follow its band to ([`follow_stroke`]),
    /// and so the Gaussian slots a device chain packs it with: `rows` + [`ROW_HEADROOM`]
    /// where the rows follow the width (full bands, interior rows, caps), `rows` on edge
    /// bands (always `2 · EDGE_ROWS`).
    slots: usize,
}

/// Rows a kept layout's sample may gain over its layout's
/// ([`device::SampleView::slots`]): its band follows the stroke's width up to that many
/// rows more (and down to none). On
/// ../shared/bench at `relayout_every` = 4 (clean PSNR, means of six runs over
/// learning-rate jitter; README, "A kept layout's rows follow its width") a trial gave
/// 34.55 dB with one row, 34.61 with two and 34.58 unbounded, all within the spread of
/// 34.57 at `relayout_every` = 1; each row of headroom is a Gaussian slot per sample in a
/// device chain, so one.
pub const ROW_HEADROOM: usize = 1;

/// The slots of a sample laid out with `rows` rows in band `band` ([`Sample::slots`]).
fn slots_for(band: Band, rows: usize) -> usize {
    match band {
        Band::Edge => rows,
        Band::Full | Band::Interior => rows + ROW_HEADROOM,
    }
}

/// The rows a sample of band `band` has at band extent `a` (on caps, the half chord), as
/// the layout gives them: what a kept layout's rows follow ([`follow_stroke`]), and what
/// `shaders/rows.wgsl` computes in a device chain.
fn rows_at(band: Band, a: f64) -> usize {
    match band {
        Band::Full => profile::rows_for(a),
        Band::Edge => 2 * profile::EDGE_ROWS,
        Band::Interior => profile::interior_rows_for(a),
    }
}

/// The Gaussians of a drawing and how they were made.
#[derive(Clone, Debug, Default)]
pub struct Splats {
    /// All Gaussians, stroke after stroke, each sample's rows consecutive.
    pub gaussians: Vec<Gaussian>,
    parts: Vec<StrokeLayout>,
}

/// What of a stroke a kept sample layout must match to be reused for it
/// ([`expand_kept_into`]): the stroke and the lengths of its parameter vectors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct LayoutKey {
    id: crate::engine::stroke::StrokeId,
    points: usize,
    width: usize,
    texture: (usize, usize),
    closed: bool,
}

impl LayoutKey {
    fn of(s: &Stroke) -> Self {
        LayoutKey {
            id: s.id,
            points: s.points.len(),
            width: s.width.len(),
            texture: (s.texture.rows, s.texture.cols),
            closed: s.closed,
        }
    }
}

/// The sample layout of one stroke.
#[derive(Clone, Debug, Default)]
struct StrokeLayout {
    /// The stroke the samples were laid out for, and how many evaluations have used them
    /// since (`None`: not laid out, or for an invalid stroke, which has no samples).
    key: Option<LayoutKey>,
    uses: u32,
    /// The stroke's centerline length when it was laid out, px.
    laid_len: f64,
    samples: Vec<Sample>,
    /// What each sample's rows share, as the last [`reexpand`] computed it; [`adjoint`]
    /// reads it instead of evaluating the frame again (that second evaluation was about a
    /// quarter of the adjoint's time).
    evals: Vec<SampleEval>,
    /// Index of the stroke's first Gaussian in `Splats::gaussians`, and how many it has.
    offset: usize,
    count: usize,
    /// `sigmoid` of each texture logit, filled by [`reexpand`] (a bilinear sample reads four
    /// cells; taking the exponentials once per stroke, not per Gaussian, halves the
    /// expansion time on textured strokes).
    opacity: Vec<f64>,
}

/// Gradients of the loss with respect to every parameter of a drawing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DrawingGrad {
    pub strokes: Vec<StrokeGrad>,
    pub ink: f64,
    pub paper: f64,
    pub density: f64,
}

/// Gradients for one stroke, laid out like the stroke's parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StrokeGrad {
    pub points: Vec<Vec2>,
    pub width: Vec<f64>,
    pub logits: Vec<f64>,
    pub k: f64,
    pub d: f64,
}

impl DrawingGrad {
    /// Every component times `k` (the fit scales the gradient of the mean over pixels to
    /// that of their sum, so Adam's ε is negligible).
    pub fn scale(&mut self, k: f64) {
        for s in &mut self.strokes {
            s.points.iter_mut().for_each(|p| *p *= k);
            s.width.iter_mut().for_each(|w| *w *= k);
            s.logits.iter_mut().for_each(|l| *l *= k);
            s.k *= k;
            s.d *= k;
        }
        self.ink *= k;
        self.paper *= k;
        self.density *= k;
    }

    /// Zero gradients shaped like `drawing`.
    pub fn zeros(drawing: &Drawing) -> Self {
        DrawingGrad {
            strokes: drawing
                .strokes
                .iter()
                .map(|s| StrokeGrad {
                    points: vec![Vec2::ZERO; s.points.len()],
                    width: vec![0.0; s.width.len()],
                    logits: vec![0.0; s.texture.logits.len()],
                    k: 0.0,
                    d: 0.0,
                })
                .collect(),
            ink: 0.0,
            paper: 0.0,
            density: 0.0,
        }
    }
}

/// Bernstein weights of a cubic and of its first two derivatives at `t`.
fn bernstein(t: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let mt = 1.0 - t;
    let b = [mt * mt * mt, 3.0 * mt * mt * t, 3.0 * mt * t * t, t * t * t];
    let d = [
        -3.0 * mt * mt,
        3.0 * mt * mt - 6.0 * mt * t,
        6.0 * mt * t - 3.0 * t * t,
        3.0 * t * t,
    ];
    let dd = [6.0 * mt, -12.0 * mt + 6.0 * t, 6.0 * mt - 12.0 * t, 6.0 * t];
    (b, d, dd)
}

/// `B`, `B'`, `B''` of segment `seg` at `t`.
fn eval_segment(p: &[Point], seg: usize, t: f64) -> (Vec2, Vec2, Vec2) {
    let (b, d, dd) = bernstein(t);
    let mut out = (Vec2::ZERO, Vec2::ZERO, Vec2::ZERO);
    for k in 0..4 {
        let q = p[3 * seg + k].to_vec2();
        out.0 += q * b[k];
        out.1 += q * d[k];
        out.2 += q * dd[k];
    }
    out
}

/// Unit vector along `v`, or `None` when `v` is too short to have a direction.
fn unit(v: Vec2) -> Option<Vec2> {
    let l = v.hypot();
    (l > MIN_SPEED).then(|| v / l)
}

/// Direction of a stroke at one end (`at_end`: increasing T at T = 1; else at T = 0), taken
/// from the first non-degenerate control-point difference, as a cubic's tangent is.
fn end_tangent(points: &[Point], at_end: bool) -> Option<(Vec2, usize, usize)> {
    let n = points.len();
    if at_end {
        for j in (0..n - 1).rev() {
            if let Some(u) = unit(points[n - 1] - points[j]) {
                return Some((u, j, n - 1));
            }
        }
    } else {
        for j in 1..n {
            if let Some(u) = unit(points[j] - points[0]) {
                return Some((u, 0, j));
            }
        }
    }
    None
}

/// Texture opacity at `(T, s)` (eq. 6, bilinear). Returns the value, the cells and weights
/// that made it, `d value / d fu` (fu = frac(kT+d)·cols - 0.5) and `d value / d s` (zero
/// where the row coordinate is clamped at the texture's first or last row).
#[derive(Clone, Copy, Debug)]
struct TexSample {
    value: f64,
    cells: [(usize, f64); 4],
    d_fu: f64,
    d_s: f64,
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
struct TexAlong {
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
fn sample_texture_at(tex: &Texture, opacity: &[f64], along: TexAlong, s: f64) -> TexSample {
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

/// Everything one Gaussian's value depends on, computed once for forward and adjoint.
struct GaussEval {
    g: Gaussian,
    normal: Vec2,
    curvature: f64,
    y: f64,
    /// `dy/da`, `dh/da` and `ds/da` of the row's offset, cell height and texture coordinate.
    dy_da: f64,
    dh_da: f64,
    ds_da: f64,
    f: f64,
    f_clamped: bool,
    tex: TexSample,
    /// Opacity before the clamp at ALPHA_MAX.
    o_raw: f64,
    /// Sigma at density 1, and its derivative in `a`.
    sig_a: f64,
    dsig_da: f64,
    /// Mass per unit row pitch (`m = m1 · h`), and `exp(-m)`.
    m1: f64,
    ext: f64,
    h: f64,
}

/// The part of a texture lookup that every row of a sample shares.
#[derive(Clone, Copy, Debug)]
enum SampleTex {
    /// The whole sample, when it does not depend on the row (a one-row texture).
    Shared(TexSample),
    /// The along-stroke half, otherwise (a texture of several rows).
    Along(TexAlong),
}

/// What every row of one sample shares: frame, band extent, scale, mass coefficient.
#[derive(Clone, Copy, Debug)]
struct SampleEval {
    /// Point the rows are offset from (B, or B + u·e on caps).
    origin: Vec2,
    normal: Vec2,
    curvature: f64,
    /// First and second derivative of the Bézier at the sample (body samples).
    d1: Vec2,
    d2: Vec2,
    a: f64,
    da_dw: f64,
    sig_a: f64,
    dsig_da: f64,
    /// `mass_coeff(pitch, σ_a) · ρ²` (the interior coefficient on interior samples).
    mc: f64,
    /// `exp(-m)` of row `r` as `e0 · q^r`, where the rows are evenly spaced with one cell
    /// height and none has a clamped curvature factor (full and interior bands): the mass
    /// `m = mc · h · (1 - y κ)` is then affine in `r`, and one sample needs two exponentials
    /// instead of one per row (libm's `exp` was 6 % of the expansion and adjoint's time).
    ext_prog: Option<(f64, f64)>,
}

/// Forward computation shared by the rows of sample `smp`.
fn eval_sample(drawing: &Drawing, smp: &Sample) -> SampleEval {
    let stroke = &drawing.strokes[smp.stroke];
    let cal = BandCalibration::get();
    let rho = drawing.density;
    let (origin, tangent, curvature, d1, d2) = match smp.kind {
        SampleKind::Body { segment, t } => {
            let (b, d1, d2) = eval_segment(&stroke.points, segment, t);
            let (tan, kappa) = match unit(d1) {
                Some(u) => (u, d1.cross(d2) / d1.hypot().powi(3)),
                None => (
                    end_tangent(&stroke.points, false).map_or(Vec2::new(1.0, 0.0), |e| e.0),
                    0.0,
                ),
            };
            (b, tan, kappa, d1, d2)
        }
        SampleKind::Cap { at_end, u } => {
            let n = stroke.points.len();
            let p = if at_end {
                stroke.points[n - 1]
            } else {
                stroke.points[0]
            };
            let tan = end_tangent(&stroke.points, at_end).map_or(Vec2::new(1.0, 0.0), |e| e.0);
            let out = if at_end { tan } else { -tan };
            (p.to_vec2() + out * u, tan, 0.0, Vec2::ZERO, Vec2::ZERO)
        }
    };
    let w = stroke.half_width(smp.t_norm);
    let (a_w, da_dw_w) = cal.extent(w);
    // Caps: a half disc of the calibrated radius, so its blurred rim lands where the
    // stroke's edges do.
    let (a, da_dw) = match smp.kind {
        SampleKind::Body { .. } => (a_w, da_dw_w),
        SampleKind::Cap { u, .. } => {
            let c = (a_w * a_w - u * u).max(0.0).sqrt();
            if c > 1e-9 {
                (c, a_w / c * da_dw_w)
            } else {
                (0.0, 0.0)
            }
        }
    };
    let (sig_a, dsig_da, mc) = match smp.band {
        Band::Full | Band::Edge => {
            let (sig, dsig) = profile::sigma_for(a);
            (sig, dsig, profile::mass_coeff(smp.cell, sig))
        }
        Band::Interior => (
            profile::INTERIOR_SIGMA,
            0.0,
            profile::interior_mass_coeff(smp.cell),
        ),
    };
    let mc = mc * rho * rho;
    let ext_prog = ext_progression(smp, a, curvature, mc);
    SampleEval {
        origin,
        normal: Vec2::new(-tangent.y, tangent.x),
        curvature,
        d1,
        d2,
        a,
        da_dw,
        sig_a,
        dsig_da,
        mc,
        ext_prog,
    }
}

/// What of the texture lookup the rows of a sample at `t_norm` share. Not part of
/// [`SampleEval`], so the frames kept for the adjoint stay small (a lookup is cheap).
fn sample_tex(tex: &Texture, opacity: &[f64], t_norm: f64) -> SampleTex {
    // (A validated stroke's texture has at least one row.)
    if tex.rows > 1 {
        SampleTex::Along(texture_along(tex, t_norm))
    } else {
        SampleTex::Shared(sample_texture(tex, opacity, t_norm, 0.0))
    }
}

/// [`SampleEval::ext_prog`] of a sample of band extent `a`, or `None` where the rows are not
/// one arithmetic progression (edge bands) or a row's curvature factor is clamped.
fn ext_progression(smp: &Sample, a: f64, curvature: f64, mc: f64) -> Option<(f64, f64)> {
    if smp.band == Band::Edge || smp.rows == 0 {
        return None;
    }
    // Full and interior rows (`profile::row_geom`) are evenly spaced, one cell height `h`
    // apart, all with that cell height.
    let first = profile::row_geom(smp.band, a, 0, smp.rows);
    let last = profile::row_geom(smp.band, a, smp.rows - 1, smp.rows);
    if first.h <= 0.0 {
        return None;
    }
    let inside = |y: f64| (F_MIN..=F_MAX).contains(&(1.0 - y * curvature));
    if !(inside(first.y) && inside(last.y)) {
        return None;
    }
    let h = first.h;
    let e0 = (-mc * h * (1.0 - first.y * curvature)).exp();
    let q = (mc * h * curvature * h).exp();
    Some((e0, q))
}

/// Row `r` of a sample.
fn eval_row(
    se: &SampleEval,
    tex: &SampleTex,
    stroke: &Stroke,
    opacity: &[f64],
    smp: &Sample,
    rho: f64,
    r: usize,
) -> GaussEval {
    let geom = profile::row_geom(smp.band, se.a, r, smp.rows);
    let (y, s, h) = (geom.y, geom.s, geom.h);
    let f_raw = 1.0 - y * se.curvature;
    let f = f_raw.clamp(F_MIN, F_MAX);
    // Curvature awareness (the intent of eq. 7): the cell at offset y is f times as long as on
    // the centerline, so its Gaussian carries f times the mass. We put that in the opacity,
    // not in sigma: a larger sigma on the outer side of a bend moves the blurred edge outwards
    // (0.3 px at a 9 px bend of a 14 px stroke, in the calibration test) and a smaller one
    // on the inner side aliases. The along pitch is shortened on bends instead (see
    // `stroke_samples`), so the outer rows stay dense.
    let tex = match *tex {
        SampleTex::Shared(t) => t,
        SampleTex::Along(along) => sample_texture_at(&stroke.texture, opacity, along, s),
    };
    let m1 = se.mc * f;
    let ext = match se.ext_prog {
        Some((e0, q)) => e0 * q.powi(r as i32),
        None => (-m1 * h).exp(),
    };
    let o_raw = tex.value * (1.0 - ext);
    let center = se.origin + se.normal * y;
    GaussEval {
        g: Gaussian {
            x: center.x,
            y: center.y,
            sigma: se.sig_a / rho,
            opacity: o_raw.min(ALPHA_MAX),
        },
        normal: se.normal,
        curvature: se.curvature,
        y,
        dy_da: geom.dy_da,
        dh_da: geom.dh_da,
        ds_da: geom.ds_da,
        f,
        f_clamped: f != f_raw,
        tex,
        o_raw,
        sig_a: se.sig_a,
        dsig_da: se.dsig_da,
        m1,
        ext,
        h,
    }
}

/// Reach of the bend window beyond the band's half-extent, px: a sample's pitch is shortened
/// for the largest stretch within `a + BEND_WINDOW_PAD` of it along the centerline, so the
/// pitch changes gradually into and out of a bend.
const BEND_WINDOW_PAD: f64 = 2.0;

/// The along-layout of one set of samples of a stroke: normalised arc lengths `T` and the
/// length of centerline each sample stands for (its cell), px.
#[derive(Default)]
struct AlongLayout {
    t_norm: Vec<f64>,
    cell: Vec<f64>,
}

/// Samples along a stroke of length `len` at most `pitch_max` px apart where the band does
/// not bend, and closer where it does (both ends included on open strokes).
///
/// `stretch[j]` is the stretch `1 + a|κ|` of the band's outer rows at probe `j` of `probes + 1`
/// equidistant probes (`T = j / probes`). Where the largest stretch within `window` probes
/// stays below [`BEND_STRETCH_OK`] the pitch is `pitch_max`; elsewhere it is shortened by
/// `BEND_STRETCH_OK / stretch` (down to `1 / F_MAX` of the stretch). The samples follow the
/// cumulative sample density, so the pitch varies smoothly along the stroke; each sample's
/// cell is half the distance between its neighbours (the full gap at the ends of an open
/// stroke). A stroke that bends nowhere gets exactly the equidistant layout `T = j / n`.
/// Before, one sharp bend shortened the pitch of the whole stroke: 2.7× the Gaussians on the
/// curvy wide strokes of clean_020.
fn along_layout(
    len: f64,
    pitch_max: f64,
    closed: bool,
    stretch: &[f64],
    window: usize,
    out: &mut AlongLayout,
) {
    out.t_norm.clear();
    out.cell.clear();
    let shorten = |s: f64| {
        if s > BEND_STRETCH_OK {
            pitch_max * BEND_STRETCH_OK / s.min(F_MAX)
        } else {
            pitch_max
        }
    };
    let probes = stretch.len().saturating_sub(1);
    let bends = stretch.iter().any(|&s| s > BEND_STRETCH_OK);
    if !bends || probes == 0 || len <= 1e-6 {
        let n = ((len / pitch_max).ceil() as usize).max(1);
        let count = if closed { n } else { n + 1 };
        // A dot (zero length) still needs a positive cell for its mass.
        let pitch = if len / n as f64 > 1e-6 {
            len / n as f64
        } else {
            pitch_max
        };
        let denom = if closed { count } else { count - 1 }.max(1) as f64;
        for j in 0..count {
            out.t_norm
                .push(if count == 1 { 0.0 } else { j as f64 / denom });
            out.cell.push(pitch);
        }
        return;
    }
    // Pitch at each probe: the shortening for the largest stretch within the window (on a
    // closed stroke the window wraps around).
    let pitch: Vec<f64> = (0..=probes)
        .map(|j| {
            let m = if closed {
                // Probe `probes` is probe 0 again.
                let w = window.min(probes / 2);
                (j + probes - w..=j + probes + w)
                    .map(|k| stretch[k % probes])
                    .fold(1.0, f64::max)
            } else {
                stretch[j.saturating_sub(window)..=(j + window).min(probes)]
                    .iter()
                    .fold(1.0, |m: f64, &s| m.max(s))
            };
            shorten(m)
        })
        .collect();
    // Cumulative sample density N(T) over the probe intervals (each at the denser of its
    // two ends), then samples where N takes the values j · N(1) / n.
    let step = len / probes as f64;
    let mut cum = Vec::with_capacity(probes + 1);
    cum.push(0.0);
    for i in 0..probes {
        let rate = 1.0 / pitch[i].min(pitch[i + 1]);
        cum.push(cum[i] + rate * step);
    }
    let total = cum[probes];
    let n = (total.ceil() as usize).max(1);
    let count = if closed { n } else { n + 1 };
    let mut i = 0;
    for j in 0..count {
        let target = total * j as f64 / n as f64;
        while i + 1 < probes && cum[i + 1] <= target {
            i += 1;
        }
        let frac = ((target - cum[i]) / (cum[i + 1] - cum[i])).clamp(0.0, 1.0);
        let t = if !closed && j == n {
            1.0
        } else {
            ((i as f64 + frac) / probes as f64).min(1.0)
        };
        out.t_norm.push(t);
    }
    for j in 0..count {
        let gap = |a: usize, b: usize| {
            let d = out.t_norm[b] - out.t_norm[a];
            (if d < 0.0 { d + 1.0 } else { d }) * len
        };
        let c = if closed {
            if count == 1 {
                len
            } else {
                0.5 * (gap((j + count - 1) % count, j) + gap(j, (j + 1) % count))
            }
        } else if j == 0 {
            gap(0, 1)
        } else if j == count - 1 {
            gap(j - 1, j)
        } else {
            0.5 * gap(j - 1, j + 1)
        };
        out.cell.push(c.max(MIN_CELL));
    }
}

/// What [`stroke_samples`] works in, kept per thread: it runs once per stroke and
/// evaluation, and allocating these vectors each time was about a twentieth of it.
#[derive(Default)]
struct LayoutScratch {
    table: ArcLengthTable,
    /// [`Stroke::curvature_bound`] of each segment.
    kappa_bound: Vec<f64>,
    stretch: Vec<f64>,
    stretch_in: Vec<f64>,
    at_probe: Vec<(crate::engine::stroke::SplinePos, f64)>,
    lay: AlongLayout,
}

thread_local! {
    static LAYOUT_SCRATCH: std::cell::RefCell<LayoutScratch> = std::cell::RefCell::default();
}

/// Lays out the centerline samples of one stroke; returns its length.
fn stroke_samples(stroke: &Stroke, index: usize, out: &mut Vec<Sample>) -> f64 {
    LAYOUT_SCRATCH.with_borrow_mut(|scratch| {
        stroke_samples_in(stroke, index, out, scratch, true);
        scratch.table.length()
    })
}

/// Shortest laid-out length a kept layout scales its cells from, px: below it the stroke
/// was laid out as a dot, whose cells do not stand for a length of centerline.
pub const MIN_LAID_LEN: f64 = 1e-6;
/// Shortest cell a sample stands for, px (a dot's samples still carry mass).
pub const MIN_CELL: f64 = 1e-6;

/// Makes a kept layout follow its stroke as the fit moves it ([`expand_kept_into`]): each
/// body sample goes to where its normalised arc length `T` now is (its segment and Bézier
/// parameter, from the stroke's arc-length table now), and its cell is scaled by the
/// stroke's length now over its length at the layout, so the samples stay equidistant in
/// arc length and a stroke that grows does not draw too little ink. Every sample's rows
/// follow its band extent now (the layout's rule, [`rows_at`]), up to its
/// [`Sample::slots`]: without that, a kept layout cost 0.1 dB of clean PSNR on the bench,
/// with it none past the spread. The sample count, the bands and the caps (their offsets,
/// cells and count) stay as laid out; `part.count` is the rows' sum again.
/// `shaders/adam.wgsl` (`write`) does the same with the positions and cells on the device
/// between the iterations of a chain, and `shaders/rows.wgsl` with the rows.
fn follow_stroke(stroke: &Stroke, part: &mut StrokeLayout) {
    if part.samples.is_empty() {
        return;
    }
    LAYOUT_SCRATCH.with_borrow_mut(|s| {
        s.table.rebuild(stroke);
        let ratio = if part.laid_len > MIN_LAID_LEN {
            s.table.length() / part.laid_len
        } else {
            1.0
        };
        let extent_at = extent_along(stroke);
        // The body samples and the interior ones are each in increasing `T`: the hint
        // walks each run (`locate_from` bisects where a run starts again).
        let mut hint = 0;
        for smp in &mut part.samples {
            let a = match &mut smp.kind {
                SampleKind::Body { segment, t } => {
                    let pos = s.table.locate_from(smp.t_norm, &mut hint);
                    *segment = pos.segment;
                    *t = pos.t;
                    smp.cell = (smp.laid_cell * ratio).max(MIN_CELL);
                    extent_at(smp.t_norm)
                }
                SampleKind::Cap { u, .. } => {
                    let a_end = extent_at(smp.t_norm);
                    (a_end * a_end - *u * *u).max(0.0).sqrt()
                }
            };
            smp.rows = rows_at(smp.band, a).min(smp.slots);
        }
    });
    part.count = part.samples.iter().map(|s| s.rows).sum();
}

/// The band's half-extent at `T` on `stroke`. A constant width (one coefficient: every
/// stroke of a clean fit) has one, found once: `half_width` is then that coefficient at
/// every `T` (`0·T + c`), so this is the same value bit for bit, without a table lookup and
/// a division per probe and sample (a sixth of the layout).
fn extent_along(stroke: &Stroke) -> impl Fn(f64) -> f64 + '_ {
    let cal = BandCalibration::get();
    let constant = (stroke.width.len() == 1).then(|| cal.half_extent(stroke.width[0]));
    move |t_norm: f64| match constant {
        Some(a) => a,
        None => cal.half_extent(stroke.half_width(t_norm)),
    }
}

/// [`stroke_samples`] in `s`; `by_bound`: skip the curvature of probes whose segment's
/// curvature bound keeps the stretch below the threshold (false: every probe's, the
/// reference the tests hold the skipping to).
fn stroke_samples_in(
    stroke: &Stroke,
    index: usize,
    out: &mut Vec<Sample>,
    s: &mut LayoutScratch,
    by_bound: bool,
) {
    s.table.rebuild(stroke);
    let table = &s.table;
    let len = table.length();
    let extent_at = extent_along(stroke);
    // The stretch 1 + a|κ| of the outer rows at equidistant probes (for the interior samples,
    // 1 + b|κ| over the interior), which shortens the pitch on bends so the outer rows stay
    // dense.
    let probes = ((len / ALONG_PITCH_MAX).ceil() as usize).max(1);
    let stretch = &mut s.stretch;
    let stretch_in = &mut s.stretch_in;
    stretch.clear();
    stretch_in.clear();
    // Each probe's spline position and band extent: where the stroke does not bend, the
    // body samples sit exactly on the probes and reuse them.
    let at_probe = &mut s.at_probe;
    at_probe.clear();
    let kappa_bound = &mut s.kappa_bound;
    kappa_bound.clear();
    kappa_bound.extend((0..stroke.segment_count()).map(|i| stroke.curvature_bound(i)));
    let mut any_split = false;
    let mut a_max: f64 = 0.0;
    // The probes and each set of samples are in increasing `T`: the table is walked, not
    // bisected, from one to the next.
    let mut hint = 0;
    for j in 0..=probes {
        let t_norm = j as f64 / probes as f64;
        let pos = table.locate_from(t_norm, &mut hint);
        let a = extent_at(t_norm);
        // A stretch at or below the threshold counts as none (`along_layout`): where the
        // segment's curvature bound keeps it there, the probe's own curvature is not needed
        // (the layout is the same bit for bit; the curvature was a fifth of the layout).
        let bound = kappa_bound
            .get(pos.segment)
            .copied()
            .unwrap_or(f64::INFINITY);
        let curvature = if by_bound && 1.0 + a * bound <= BEND_STRETCH_OK {
            0.0
        } else {
            stroke.curvature_at(pos)
        };
        at_probe.push((pos, a));
        a_max = a_max.max(a);
        let mut s_in = 1.0;
        if profile::split_band(a) {
            any_split = true;
            s_in = 1.0 + (a - profile::EDGE_EXTENT) * curvature.abs();
        }
        stretch_in.push(s_in);
        stretch.push(1.0 + a * curvature.abs());
    }
    let step = len / probes as f64;
    let window = if step > 1e-9 {
        ((a_max + BEND_WINDOW_PAD) / step).ceil() as usize
    } else {
        0
    };
    let lay = &mut s.lay;
    let mut hint = 0;
    along_layout(len, ALONG_PITCH_MAX, stroke.closed, stretch, window, lay);
    for (j, (&t_norm, &cell)) in lay.t_norm.iter().zip(&lay.cell).enumerate() {
        let (pos, a) = match at_probe.get(j) {
            Some(&probe) if j as f64 / probes as f64 == t_norm => probe,
            _ => (table.locate_from(t_norm, &mut hint), extent_at(t_norm)),
        };
        let (band, rows) = if profile::split_band(a) {
            (Band::Edge, 2 * profile::EDGE_ROWS)
        } else {
            (Band::Full, profile::rows_for(a))
        };
        out.push(Sample {
            stroke: index,
            kind: SampleKind::Body {
                segment: pos.segment,
                t: pos.t,
            },
            t_norm,
            rows,
            band,
            cell,
            laid_cell: cell,
            slots: slots_for(band, rows),
        });
    }
    if !stroke.closed {
        let last = lay.cell.len() - 1;
        for (at_end, t_norm, pitch) in [(false, 0.0, lay.cell[0]), (true, 1.0, lay.cell[last])] {
            let a_end = extent_at(t_norm);
            if a_end <= 0.0 {
                continue;
            }
            // Samples on the half disc; the last one appears with a zero chord, so the count
            // changing with w does not make the image jump.
            let caps = (a_end / pitch + 0.5).ceil() as usize;
            for j in 1..=caps {
                let u = j as f64 * pitch;
                let chord = (a_end * a_end - u * u).max(0.0).sqrt();
                out.push(Sample {
                    stroke: index,
                    kind: SampleKind::Cap { at_end, u },
                    t_norm,
                    rows: profile::rows_for(chord),
                    band: Band::Full,
                    cell: pitch,
                    laid_cell: pitch,
                    slots: slots_for(Band::Full, profile::rows_for(chord)),
                });
            }
        }
    }
    // Interior samples: the same rule at the interior pitch, where the band is split.
    if any_split {
        along_layout(len, INTERIOR_PITCH, stroke.closed, stretch_in, window, lay);
        let mut hint = 0;
        for (&t_norm, &cell) in lay.t_norm.iter().zip(&lay.cell) {
            let a = extent_at(t_norm);
            let rows = profile::interior_rows_for(a);
            if rows == 0 {
                continue;
            }
            let pos = table.locate_from(t_norm, &mut hint);
            out.push(Sample {
                stroke: index,
                kind: SampleKind::Body {
                    segment: pos.segment,
                    t: pos.t,
                },
                t_norm,
                rows,
                band: Band::Interior,
                cell,
                laid_cell: cell,
                slots: slots_for(Band::Interior, rows),
            });
        }
    }
}

/// Expands every stroke of `drawing` into Gaussians. Strokes must be valid
/// ([`Drawing::validate`]); invalid ones are skipped.
pub fn expand(drawing: &Drawing) -> Splats {
    let mut sp = Splats::default();
    expand_into(drawing, &mut sp);
    sp
}

/// [`expand`] into reused buffers (no allocation once they are large enough). Strokes are
/// laid out and expanded in parallel; the result does not depend on the thread count.
pub fn expand_into(drawing: &Drawing, sp: &mut Splats) {
    layout_into(drawing, sp);
    reexpand(drawing, sp);
}

/// The part of [`expand_into`] the GPU backend runs on the CPU: the sample layout (where
/// the samples sit, their rows, bands and cells, [`Splats::samples`]) and the texture's
/// opacity, but nothing of a sample that depends on the stroke's parameters (no frames, band
/// extents, masses or texture lookups) and no Gaussians (`sp.gaussians` is left empty;
/// [`Splats::gaussian_count`] says how many the rows make). Its device evaluates all of that
/// (`shaders/expansion.wgsl`) and makes the rows (`shaders/rows.wgsl`). Such splats are not
/// for [`adjoint`], which needs what [`expand_into`] evaluates per sample (and panics
/// without it rather than return a zero gradient).
pub fn expand_samples_into(drawing: &Drawing, sp: &mut Splats) {
    layout_into(drawing, sp);
    prepare(drawing, sp, false);
}

/// [`expand_into`] on the sample layout already in `sp` where it is fresh enough: a stroke
/// keeps its samples (their normalised arc lengths `T`, rows, bands, caps) for `every`
/// evaluations in a row, as long as it is the same stroke (id) with parameter vectors of the
/// same lengths (points, width coefficients, texture cells) and closedness; other strokes
/// are laid out anew. `every` = 1 is [`expand_into`]. A kept layout follows its stroke
/// (`follow_stroke`): at each evaluation its body samples go to where their `T` now is,
/// their cells scale with the stroke's length, and every sample's rows follow its band
/// extent (up to [`ROW_HEADROOM`] more than laid out). The Gaussians are a smooth function
/// of the parameters within an evaluation, and [`adjoint`] its exact derivative (the layout
/// is held fixed within an evaluation either way). What a kept layout still fixes is the
/// sample counts, the bands, the bend-aware spacing of `T`, and the caps (their count and
/// offsets in pixels) until the next layout. On ../shared/bench at `every` = 4 that costs
/// no clean PSNR past the spread (34.58 dB against 34.57 at 1; 34.47 with the rows kept
/// as laid out, 34.34 without following at all) and 0.05 dB of dense (0.25 before the rows
/// followed; README, "A kept layout's rows follow its width"). Laying out is most of
/// the expansion's time (the arc-length table, the probes of the bend-aware pitch; following
/// needs the table again, not the probes; `examples/render_cost.rs` measures both halves).
/// Returns how many strokes were laid out.
pub fn expand_kept_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let n = relayout_into(drawing, sp, every);
    reexpand(drawing, sp);
    n
}

/// [`expand_samples_into`] on a kept layout, as [`expand_kept_into`] keeps it.
pub fn expand_samples_kept_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let n = relayout_into(drawing, sp, every);
    prepare(drawing, sp, false);
    n
}

/// The sample layout of every stroke (positions along T, rows, bands, pitches).
fn layout_into(drawing: &Drawing, sp: &mut Splats) {
    relayout_into(drawing, sp, 1);
}

/// Lays out the strokes whose layout in `sp` is missing, of another stroke, or was used
/// `every` times (at least once); returns how many.
fn relayout_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let every = every.max(1);
    sp.parts
        .resize_with(drawing.strokes.len(), StrokeLayout::default);
    sp.parts
        .par_iter_mut()
        .zip(drawing.strokes.par_iter())
        .enumerate()
        .map(|(i, (part, stroke))| {
            let key = LayoutKey::of(stroke);
            if part.key == Some(key) && part.uses < every {
                part.uses += 1;
                follow_stroke(stroke, part);
                return 0;
            }
            part.samples.clear();
            part.key = None;
            part.uses = 1;
            if stroke.validate().is_ok() {
                part.laid_len = stroke_samples(stroke, i, &mut part.samples);
                part.key = Some(key);
            }
            part.count = part.samples.iter().map(|s| s.rows).sum();
            1
        })
        .sum()
}

/// Recomputes the Gaussians of `drawing` on the sample layout already in `sp` (same samples,
/// Bézier parameters, row counts and pitches). This is the function whose exact derivative
/// [`adjoint`] computes; finite-difference tests perturb parameters through it.
pub fn reexpand(drawing: &Drawing, sp: &mut Splats) {
    let total = prepare(drawing, sp, true);
    evaluate(drawing, sp, total);
}

/// What every evaluation on the layout in `sp` starts with: each stroke's texture opacity and
/// where its Gaussians start; empties `sp.gaussians` and, without `evals`, what each sample's
/// rows share (so nothing stale is left for [`adjoint`]). Returns the Gaussian count.
fn prepare(drawing: &Drawing, sp: &mut Splats, evals: bool) -> usize {
    sp.parts
        .par_iter_mut()
        .zip(drawing.strokes.par_iter())
        .for_each(|(part, stroke)| {
            part.opacity.clear();
            part.opacity
                .extend(stroke.texture.logits.iter().map(|&l| sigmoid(l)));
            if !evals {
                part.evals.clear();
            }
        });
    let mut total = 0;
    for part in &mut sp.parts {
        part.offset = total;
        total += part.count;
    }
    sp.gaussians.clear();
    total
}

/// What the rows of each sample on the layout in `sp` share (kept for the adjoint) and its
/// rows' Gaussians (`total` of them, from [`prepare`]).
fn evaluate(drawing: &Drawing, sp: &mut Splats, total: usize) {
    sp.gaussians.resize(total, Gaussian::default());
    let mut slices: Vec<&mut [Gaussian]> = Vec::with_capacity(sp.parts.len());
    let mut rest: &mut [Gaussian] = &mut sp.gaussians;
    for part in &sp.parts {
        let (head, tail) = rest.split_at_mut(part.count);
        slices.push(head);
        rest = tail;
    }
    slices
        .into_par_iter()
        .zip(sp.parts.par_iter_mut())
        .for_each(|(out, part)| {
            let StrokeLayout {
                samples,
                evals,
                opacity,
                ..
            } = part;
            evals.clear();
            let mut k = 0;
            for smp in samples.iter() {
                let se = eval_sample(drawing, smp);
                let stroke = &drawing.strokes[smp.stroke];
                let tex = sample_tex(&stroke.texture, opacity, smp.t_norm);
                for r in 0..smp.rows {
                    out[k] = eval_row(&se, &tex, stroke, opacity, smp, drawing.density, r).g;
                    k += 1;
                }
                evals.push(se);
            }
        });
}

/// Pulls per-Gaussian gradients back to the drawing's parameters (the exact adjoint of
/// [`expand`] with sample positions held fixed). `sp` must be the expansion of `drawing`
/// (its per-sample frames are reused, not recomputed). Adds into `grad`, which must be shaped like
/// `drawing` ([`DrawingGrad::zeros`]); ink and paper are left to the rasteriser. Strokes are
/// processed in parallel; the density gradient is summed in stroke order.
///
/// Panics where `sp` is a sample layout without its evaluations
/// ([`expand_samples_into`], the GPU backend's half): the adjoint would sum nothing and
/// return a zero gradient as if it were one.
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
/// [`device`]).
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
fn rows_adjoint(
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
fn sample_adjoint(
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

/// Adds the adjoint of one texture sample (value gradient `g_tex`) to the stroke's texture
/// logits, `k` and `d`.
fn texture_adjoint(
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

/// The Gaussians' bounding box in pixels `(x0, y0, x1, y1)`, for binning and tests.
pub fn bounds(g: &Gaussian) -> (f64, f64, f64, f64) {
    let r = profile::BOX_SIGMAS * g.sigma;
    (g.x - r, g.y - r, g.x + r, g.y + r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_strokes() -> Drawing {
        let mut d = Drawing::new(96, 64);
        let pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point::new(x, y)).collect();
        d.push(Stroke::new(
            0,
            pts(&[(8., 10.), (30., 4.), (60., 30.), (88., 12.)]),
            3.0,
        ));
        d.push(Stroke::new(
            0,
            pts(&[(10., 50.), (30., 56.), (50., 40.), (80., 52.)]),
            2.0,
        ));
        d
    }

    /// Skipping the probes' curvature where the segment's bound allows changes no sample:
    /// the layouts of curvy strokes of every width equal those from every probe's curvature.
    #[test]
    fn skipping_bounded_curvature_leaves_the_layout_as_it_is() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (mut skipped, mut bends) = (0, 0);
        for k in 0..120 {
            let mut pts = vec![Point::new(100.0, 100.0)];
            let spread = [3.0, 15.0, 40.0][k % 3];
            for _ in 0..3 * (1 + k % 4) {
                let last = pts[pts.len() - 1];
                pts.push(Point::new(
                    last.x + rng.random_range(-spread..spread) + 6.0,
                    last.y + rng.random_range(-spread..spread),
                ));
            }
            let mut stroke = Stroke::new(1, pts, 0.5 + (k % 10) as f64 * 1.2);
            stroke.width.push(rng.random_range(-0.5..0.5));
            let (mut a, mut b) = (LayoutScratch::default(), LayoutScratch::default());
            let (mut fast, mut exact) = (Vec::new(), Vec::new());
            stroke_samples_in(&stroke, 0, &mut fast, &mut a, true);
            stroke_samples_in(&stroke, 0, &mut exact, &mut b, false);
            assert_eq!(format!("{fast:?}"), format!("{exact:?}"), "stroke {k}");
            let probes = a.stretch.len();
            skipped += a
                .stretch
                .iter()
                .zip(&b.stretch)
                .filter(|(x, y)| x != y)
                .count();
            bends += b.stretch.iter().filter(|&&v| v > BEND_STRETCH_OK).count();
            assert_eq!(probes, b.stretch.len());
        }
        // Both kinds occur: probes skipped, and bends that shorten the pitch.
        assert!(
            skipped > 1000 && bends > 100,
            "{skipped} skipped, {bends} bends"
        );
    }

    /// A constant width's extent, found once per stroke, lays out the same samples as the
    /// general path, which evaluates it per probe and sample (the same width written with a
    /// zero slope takes that path), for widths below, within and past the band table.
    #[test]
    fn a_constant_width_lays_out_as_the_general_path_does() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        for k in 0..60 {
            let mut pts = vec![Point::new(100.0, 100.0)];
            for _ in 0..3 * (1 + k % 3) {
                let last = pts[pts.len() - 1];
                pts.push(Point::new(
                    last.x + rng.random_range(-20.0..20.0) + 8.0,
                    last.y + rng.random_range(-20.0..20.0),
                ));
            }
            let w = [0.0, 0.2, 0.5, 1.3, 3.0, 7.5, 40.0][k % 7] + rng.random_range(0.0..0.1);
            let constant = Stroke::new(1, pts, 2.0 * w);
            let mut sloped = constant.clone();
            sloped.width.push(0.0);
            let (mut a, mut b) = (LayoutScratch::default(), LayoutScratch::default());
            let (mut once, mut each) = (Vec::new(), Vec::new());
            stroke_samples_in(&constant, 0, &mut once, &mut a, true);
            stroke_samples_in(&sloped, 0, &mut each, &mut b, true);
            assert_eq!(
                format!("{once:?}"),
                format!("{each:?}"),
                "stroke {k}, w {w}"
            );
            assert!(w < 0.1 || !once.is_empty());
        }
    }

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

    /// A kept layout follows its stroke: after the stroke grew, each body sample sits where
    /// its `T` now is and stands for a cell scaled by the growth, so where the growth leaves
    /// the sample count as it was, the body samples are those of a fresh layout; the caps
    /// stay as laid out.
    #[test]
    fn a_kept_layout_follows_its_stroke() {
        use crate::engine::stroke::SplinePos;
        let mut d0 = Drawing::new(128, 64);
        let pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point::new(x, y)).collect();
        // Gently curved: equidistant samples (no bend shortens the pitch).
        d0.push(Stroke::new(
            0,
            pts(&[(10., 30.), (40., 33.), (70., 33.), (100., 30.)]),
            1.5,
        ));
        let len0 = ArcLengthTable::new(&d0.strokes[0]).length();
        let n0 = (len0 / ALONG_PITCH_MAX).ceil();
        // Grown along x by half the way to the next sample count.
        let grow = 1.0 + 0.5 * (n0 * ALONG_PITCH_MAX - len0) / len0;
        assert!(
            grow > 1.0 + 1e-4,
            "{len0} px is nearly a whole number of pitches"
        );
        let mut d1 = d0.clone();
        for p in &mut d1.strokes[0].points {
            p.x = 10.0 + (p.x - 10.0) * grow;
        }
        let mut kept = Splats::default();
        expand_kept_into(&d0, &mut kept, 4);
        let laid = kept.parts[0].samples.clone();
        expand_kept_into(&d1, &mut kept, 4);
        let fresh = expand(&d1);
        let (followed, fresh) = (&kept.parts[0].samples, &fresh.parts[0].samples);
        let body = |v: &[Sample]| -> Vec<Sample> {
            v.iter()
                .filter(|s| matches!(s.kind, SampleKind::Body { .. }))
                .copied()
                .collect()
        };
        let (fb, nb) = (body(followed), body(fresh));
        assert_eq!(fb.len(), nb.len(), "the growth kept the sample count");
        let table = ArcLengthTable::new(&d1.strokes[0]);
        let ratio = table.length() / len0;
        for ((f, n), l) in fb.iter().zip(&nb).zip(body(&laid)) {
            let (SampleKind::Body { segment: sf, t: tf }, SampleKind::Body { segment: sn, t: tn }) =
                (f.kind, n.kind)
            else {
                unreachable!()
            };
            assert_eq!(f.t_norm, l.t_norm, "a kept sample keeps its T");
            assert_eq!(table.locate(f.t_norm), SplinePos { segment: sf, t: tf });
            assert!(sf == sn && (tf - tn).abs() < 1e-12, "{tf} vs fresh {tn}");
            assert!((f.cell - l.cell * ratio).abs() < 1e-12);
            assert!(
                (f.cell - n.cell).abs() < 1e-9,
                "{} vs fresh {}",
                f.cell,
                n.cell
            );
        }
        // The laid cells were shorter than the grown stroke's: following changed them.
        assert!(body(&laid)[0].cell < fb[0].cell - 1e-4);
        let caps = |v: &[Sample]| -> Vec<String> {
            v.iter()
                .filter(|s| matches!(s.kind, SampleKind::Cap { .. }))
                .map(|s| format!("{s:?}"))
                .collect()
        };
        assert!(!caps(&laid).is_empty());
        assert_eq!(caps(followed), caps(&laid));
    }

    /// A kept layout's rows follow the stroke's width (the layout's rule, as a fresh layout
    /// of the same samples gives them) up to `ROW_HEADROOM` rows more than laid out, and
    /// down; its Gaussians are those rows.
    #[test]
    fn a_kept_layouts_rows_follow_its_width() {
        let mut d0 = Drawing::new(128, 64);
        d0.push(Stroke::new(
            0,
            vec![
                Point::new(10., 30.),
                Point::new(40., 30.),
                Point::new(70., 30.),
                Point::new(100., 30.),
            ],
            4.0,
        ));
        let interior = |v: &[Sample]| -> Vec<usize> {
            v.iter()
                .filter(|s| s.band == Band::Interior)
                .map(|s| s.rows)
                .collect()
        };
        let mut kept = Splats::default();
        expand_kept_into(&d0, &mut kept, 100);
        let laid = kept.parts[0].samples.clone();
        let laid_rows = interior(&laid)[0];
        assert!(laid_rows >= 2 && interior(&laid).iter().all(|&r| r == laid_rows));
        let with_width = |w: f64| {
            let mut d = d0.clone();
            d.strokes[0].width[0] = w;
            d
        };
        // The smallest widths that give the fresh layout one, three and minus one interior
        // rows more than laid out.
        let width_for = |rows: usize| {
            let w0 = d0.strokes[0].width[0];
            (1..4000)
                .map(|k| w0 + if rows > laid_rows { 1e-3 } else { -1e-3 } * k as f64)
                .find(|&w| interior(&expand(&with_width(w)).parts[0].samples)[0] == rows)
                .expect("a width of those rows")
        };
        for (rows, want) in [
            (laid_rows + 1, laid_rows + 1),
            (laid_rows + 3, laid_rows + ROW_HEADROOM),
            (laid_rows - 1, laid_rows - 1),
        ] {
            let d = with_width(width_for(rows));
            expand_kept_into(&d, &mut kept, 100);
            let part = &kept.parts[0];
            let fresh = expand(&d);
            let fresh = &fresh.parts[0].samples;
            assert_eq!(part.samples.len(), laid.len(), "the layout was kept");
            assert!(
                interior(&part.samples).iter().all(|&r| r == want),
                "{rows} rows"
            );
            for (f, l) in part.samples.iter().zip(&laid) {
                match (f.band, f.kind) {
                    (Band::Edge, _) => assert_eq!(f.rows, l.rows),
                    (_, SampleKind::Cap { at_end, u }) => {
                        let a =
                            BandCalibration::get().half_extent(d.strokes[0].half_width(f.t_norm));
                        let chord = (a * a - u * u).max(0.0).sqrt();
                        let want = profile::rows_for(chord).min(l.rows + ROW_HEADROOM);
                        assert_eq!(f.rows, want, "cap at end {at_end}, u {u}");
                    }
                    _ => assert!(f.rows <= l.rows + ROW_HEADROOM),
                }
            }
            if want == rows {
                // Within the headroom the body rows are the fresh layout's (its body and
                // interior samples are the kept ones: the width does not move them).
                let body = |v: &[Sample]| -> Vec<(Band, usize)> {
                    v.iter()
                        .filter(|s| matches!(s.kind, SampleKind::Body { .. }))
                        .map(|s| (s.band, s.rows))
                        .collect()
                };
                assert_eq!(body(&part.samples), body(fresh));
            }
            let rows_sum: usize = part.samples.iter().map(|s| s.rows).sum();
            assert_eq!(part.count, rows_sum);
            assert_eq!(kept.gaussians.len(), rows_sum);
        }
    }

    /// A kept layout is reused for `every` evaluations, then laid out again; a stroke whose
    /// id or parameter counts changed is laid out at once, the others keep theirs.
    #[test]
    fn kept_layouts_are_reused_then_refreshed() {
        let d0 = two_strokes();
        // Stretched along x by 5 %: a fresh layout has more samples.
        let mut d1 = d0.clone();
        for s in &mut d1.strokes {
            for p in &mut s.points {
                p.x = 8.0 + (p.x - 8.0) * 1.05;
            }
        }
        let gaussians = |sp: &Splats| sp.gaussians.clone();
        let mut kept = Splats::default();
        assert_eq!(expand_kept_into(&d0, &mut kept, 3), 2, "first use lays out");
        let fresh0 = expand(&d0);
        assert_eq!(gaussians(&kept), gaussians(&fresh0));
        // Uses 2 and 3: the layout of d0, evaluated at d1.
        let mut on_old = fresh0.clone();
        reexpand(&d1, &mut on_old);
        let fresh1 = expand(&d1);
        assert_ne!(
            fresh1.gaussians.len(),
            on_old.gaussians.len(),
            "the stretch changes a fresh layout"
        );
        // (It follows d1's arc length, [`follow_stroke`]: as many Gaussians, moved.)
        let mut second = None;
        for _ in 0..2 {
            assert_eq!(expand_kept_into(&d1, &mut kept, 3), 0);
            assert_eq!(kept.gaussians.len(), on_old.gaussians.len());
            assert_ne!(gaussians(&kept), gaussians(&on_old));
            // Following the same drawing twice lands on the same samples.
            let g = gaussians(&kept);
            assert!(second.as_ref().is_none_or(|s| *s == g));
            second = Some(g);
        }
        // Use 4: laid out anew.
        assert_eq!(expand_kept_into(&d1, &mut kept, 3), 2);
        assert_eq!(gaussians(&kept), gaussians(&fresh1));
        // A control point more on the second stroke: that stroke alone is laid out.
        let mut d2 = d1.clone();
        let p = d2.strokes[1].points.clone();
        let mid = |a: Point, b: Point| a.midpoint(b);
        d2.strokes[1].points = vec![
            p[0],
            mid(p[0], p[1]),
            p[1],
            mid(p[1], p[2]),
            p[2],
            mid(p[2], p[3]),
            p[3],
        ];
        assert!(d2.validate().is_ok());
        assert_eq!(expand_kept_into(&d2, &mut kept, 3), 1);
        // Another stroke in the first place (new id): laid out, the second kept.
        let mut d3 = d2.clone();
        d3.strokes[0].id = 77;
        assert_eq!(expand_kept_into(&d3, &mut kept, 3), 1);
        // every = 1 is a fresh layout each time, as expand_into.
        let mut once = Splats::default();
        for _ in 0..2 {
            assert_eq!(expand_kept_into(&d1, &mut once, 1), 2);
            assert_eq!(gaussians(&once), gaussians(&fresh1));
        }
        // The GPU's share keeps it alike.
        let mut samples = Splats::default();
        assert_eq!(expand_samples_kept_into(&d0, &mut samples, 2), 2);
        assert_eq!(expand_samples_kept_into(&d1, &mut samples, 2), 0);
        assert_eq!(samples.gaussian_count(), fresh0.gaussians.len());
        assert_eq!(expand_samples_kept_into(&d1, &mut samples, 2), 2);
        assert_eq!(samples.gaussian_count(), fresh1.gaussians.len());
    }

    /// A wide stroke is split (interior samples, about 2× fewer Gaussians than full-band
    /// rows), with a one-cell texture or a textured one alike; a narrow one is not.
    #[test]
    fn wide_strokes_are_split_whatever_their_texture() {
        let pts = vec![
            Point::new(10.0, 50.0),
            Point::new(40.0, 20.0),
            Point::new(70.0, 80.0),
            Point::new(100.0, 50.0),
        ];
        let layout = |w: f64, rows: usize, cols: usize| {
            let mut d = Drawing::new(128, 128);
            let mut s = Stroke::new(0, pts.clone(), w);
            s.texture = Texture {
                rows,
                cols,
                logits: vec![1.5; rows * cols],
                k: 1.0,
                d: 0.0,
            };
            d.push(s);
            let sp = expand(&d);
            let interior = sp.parts[0]
                .samples
                .iter()
                .filter(|s| s.band == Band::Interior)
                .count();
            let len = ArcLengthTable::new(&d.strokes[0]).length();
            (sp.gaussians.len(), interior, len)
        };
        let (one_cell, interior, len) = layout(14.0, 1, 1);
        let (textured, interior_tex, _) = layout(14.0, 16, 32);
        assert!(interior > 0 && interior_tex == interior);
        assert_eq!(textured, one_cell);
        // Full-band rows would be 2a / ROW_PITCH_MAX ≈ 24 per sample, 40 per px of length;
        // the split band has 4 edge rows per sample and interior rows 1 px apart.
        let per_px = one_cell as f64 / len;
        assert!(per_px < 26.0, "{per_px} Gaussians per px of length");
        let (_, thin, _) = layout(2.0, 16, 32);
        assert_eq!(thin, 0);
    }

    /// One sharp bend shortens the pitch around the bend only: a hairpin with long straight
    /// arms has about the Gaussians per pixel of length of a straight stroke, not the 2-3×
    /// that one short pitch over the whole stroke gave.
    #[test]
    fn a_bend_shortens_the_pitch_only_around_it() {
        let (k, r) = (0.552_284_749_8, 6.0);
        let p = Point::new;
        let hairpin = vec![
            p(10.0, 64.0 - r),
            p(40.0, 64.0 - r),
            p(70.0, 64.0 - r),
            p(100.0, 64.0 - r),
            p(100.0 + k * r, 64.0 - r),
            p(100.0 + r, 64.0 - k * r),
            p(100.0 + r, 64.0),
            p(100.0 + r, 64.0 + k * r),
            p(100.0 + k * r, 64.0 + r),
            p(100.0, 64.0 + r),
            p(70.0, 64.0 + r),
            p(40.0, 64.0 + r),
            p(10.0, 64.0 + r),
        ];
        let straight = vec![p(10.0, 64.0), p(80.0, 64.0), p(150.0, 64.0), p(199.0, 64.0)];
        let per_px = |pts: Vec<Point>, w: f64| {
            let mut d = Drawing::new(256, 128);
            d.push(Stroke::new(0, pts, w));
            let len = ArcLengthTable::new(&d.strokes[0]).length();
            let sp = expand(&d);
            let cells: f64 = sp.parts[0]
                .samples
                .iter()
                .filter(|s| matches!(s.kind, SampleKind::Body { .. }) && s.band != Band::Interior)
                .map(|s| s.cell)
                .sum();
            (sp.gaussians.len() as f64 / len, cells / len)
        };
        for w in [3.0, 8.0] {
            let (bent, bent_cells) = per_px(hairpin.clone(), w);
            let (flat, flat_cells) = per_px(straight.clone(), w);
            assert!(
                bent < 1.4 * flat,
                "w {w}: {bent:.1} vs {flat:.1} Gaussians per px"
            );
            // The cells still tile the centerline (plus one cell at the ends).
            assert!(
                (bent_cells - flat_cells).abs() < 0.02,
                "{bent_cells} vs {flat_cells}"
            );
        }
    }

    /// The rows' `exp(-m)` by progression equals the direct exponential, on full bands (a
    /// narrow stroke) and interior bands (a wide one), through a tight bend.
    #[test]
    fn row_mass_progression_matches_the_direct_exponential() {
        let pts = vec![
            Point::new(10.0, 60.0),
            Point::new(30.0, 10.0),
            Point::new(40.0, 90.0),
            Point::new(70.0, 40.0),
        ];
        let mut checked = [0, 0];
        for width in [0.8, 1.1, 12.0] {
            let mut d = Drawing::new(128, 128);
            d.push(Stroke::new(0, pts.clone(), width));
            let sp = expand(&d);
            let part = &sp.parts[0];
            for smp in &part.samples {
                let se = eval_sample(&d, smp);
                if se.ext_prog.is_none() {
                    continue;
                }
                let tex = sample_tex(&d.strokes[0].texture, &part.opacity, smp.t_norm);
                for r in 0..smp.rows {
                    let e = eval_row(&se, &tex, &d.strokes[0], &part.opacity, smp, d.density, r);
                    let direct = (-e.m1 * e.h).exp();
                    assert!(
                        (e.ext - direct).abs() <= 1e-12 * direct,
                        "{} vs {direct}",
                        e.ext
                    );
                    checked[usize::from(smp.band == Band::Interior)] += 1;
                }
            }
        }
        assert!(
            checked[0] > 500 && checked[1] > 500,
            "{checked:?} full and interior rows checked"
        );
    }
}
