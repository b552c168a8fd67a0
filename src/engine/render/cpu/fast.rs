//! The fast CPU renderer: the reference model in f32, parallel over image bands.
//!
//! The Gaussians are binned into bands of [`BAND_ROWS`] image rows; one rayon task owns a band,
//! so `T *= 1 - α` needs neither logs nor atomics. A Gaussian is separable: `α = o · e_y · e_x`
//! with one exponential per box row and one per box column ([`fast_exp`], a polynomial on the
//! float's bits), and the pixel loop only multiplies. The backward pass gathers per Gaussian
//! into per-column accumulators (element-wise loops the compiler vectorises), writes one
//! partial per (band, Gaussian), and sums the partials in a fixed order, so results are
//! deterministic whatever the thread count. The binning (a counting sort) and that sum run
//! in parallel over chunks of Gaussians too: serial, they become a sizeable share of a call on
//! large canvases. The image-, Gaussian- and item-sized buffers live in a [`Workspace`] reused
//! across iterations; per call only small vectors of slice bounds and cursors (one entry per
//! band or chunk) and the scratch of wide boxes are allocated.
//!
//! The f64 → f32 conversion of the model happens in one place, `box32`. Boxes up to
//! `LANES` columns wide (σ ≤ 0.66 px: the pixel-scale rows) and up to `LANES_WIDE` (σ ≤
//! 1.33 px: the interior rows of split bands) take fixed-width paths whose row loops are
//! single SIMD operations; the box weights are computed on the fly in both passes rather than
//! stored (storing them cost more in memory traffic than it saved).
//! Limits: f32 accumulation; the `fast_path_matches_reference` tests bound the difference.

use crate::engine::render::{check, GrayImage, KeptLayout, LossGrad, RenderError, Renderer};
use crate::engine::splat::profile::BOX_SIGMAS;
use crate::engine::splat::{self, DrawingGrad, Gaussian, GaussianGrad, Splats};
use crate::engine::stroke::Drawing;
use rayon::prelude::*;
use std::sync::Mutex;

/// Width of the fixed-width box path (one SIMD register of f32).
const LANES: usize = 4;
/// Width of the second fixed-width path (boxes of 5-8 columns: σ ≤ 1.33 px, such as the
/// interior rows of split bands).
const LANES_WIDE: usize = 8;

/// Gaussians per parallel task when loading.
const LOAD_CHUNK: usize = 4096;

/// Image rows per band (one band per task).
pub const BAND_ROWS: usize = 32;

/// `e^x` for `x ≤ 0` in f32: relative error below 2e-6 on `[-10, 0]` (the range a 3σ box
/// uses) and 2e-5 down to `-80` (the f32 rounding of `x · log2 e`); clamps below `-80`.
/// Hand-written because no crate offers a branch-free, vectorisable f32 exp.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // Round to nearest with the 1.5·2^23 trick (no `floor`: without SSE4.1 it is a libm call,
    // and no float-to-int cast): the mantissa of `v` then holds 2^22 + n.
    const MAGIC: f32 = 12_582_912.0;
    let t = x.max(-80.0) * LOG2E;
    let v = t + MAGIC;
    let n = v - MAGIC;
    let f = t - n;
    // 2^f on [-1/2, 1/2]: degree-6 Taylor polynomial of e^(f ln 2) (error < 2e-7).
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11 + f * (0.009_618_13 + f * (0.001_333_36 + f * 0.000_154_0)))));
    // 2^n from the bits: n + 127 in the exponent field.
    let n_bits = v.to_bits().wrapping_sub(MAGIC.to_bits());
    f32::from_bits(n_bits.wrapping_add(127) << 23) * p
}

/// Reusable buffers of one render.
#[derive(Debug, Default)]
pub struct Workspace {
    splats: Splats,
    /// Row range of each Gaussian's box.
    yr: Vec<(u32, u32)>,
    /// Per band, the index of its first item in `bin_items` (and the total at the end).
    bin_start: Vec<usize>,
    /// Per (chunk of [`LOAD_CHUNK`] Gaussians, band): how many of the chunk's Gaussians
    /// touch the band, chunk-major.
    chunk_count: Vec<usize>,
    /// Per (band, chunk), band-major: the index of the chunk's first item in the band (and
    /// the total at the end).
    bin_off: Vec<usize>,
    /// Gaussian indices, band after band, each band's in increasing order.
    bin_items: Vec<u32>,
    partial: Vec<[f32; 4]>,
    t: Vec<f32>,
    g: Vec<f32>,
    /// Per band: loss, ∂L/∂ink and ∂L/∂paper partial sums.
    band_sums: Vec<[f64; 3]>,
    gg: Vec<GaussianGrad>,
}

/// Pixel index range `[lo, hi)` of centres within `±r` of `c`, clipped to `[0, n)`, in f32
/// (the same rule as [`super::pixel_range`], without libm calls).
#[inline(always)]
fn range_f32(c: f32, r: f32, n: u32) -> (u32, u32) {
    let lo = c - r - 0.5;
    let hi = c + r - 0.5;
    if hi.is_nan() || lo.is_nan() || hi < 0.0 || lo >= n as f32 {
        return (0, 0);
    }
    // ceil(lo) for lo > -1, and floor(hi) + 1, with truncating casts of non-negative values.
    let lo_c = if lo <= 0.0 {
        0
    } else {
        let t = lo as u32;
        t + u32::from((t as f32) < lo)
    };
    // (hi ≥ n compared first: a cast of a huge hi saturates, and + 1 would overflow.)
    let hi_f = if hi >= n as f32 { n } else { hi as u32 + 1 };
    if lo_c >= hi_f {
        (0, 0)
    } else {
        (lo_c, hi_f)
    }
}

/// One Gaussian in f32 with its box, as the band loops use it. This is the one place the
/// model's f64 values become f32.
#[derive(Clone, Copy)]
struct Box32 {
    x: f32,
    y: f32,
    o: f32,
    /// `-1 / (2σ²)`.
    inv: f32,
    sigma: f32,
    x0: usize,
    x1: usize,
}

#[inline(always)]
fn box32(g: &Gaussian, width: u32) -> Box32 {
    let (x, y, sigma) = (g.x as f32, g.y as f32, g.sigma as f32);
    let (x0, x1) = range_f32(x, BOX_SIGMAS as f32 * sigma, width);
    Box32 {
        x,
        y,
        o: g.opacity as f32,
        inv: -0.5 / (sigma * sigma),
        sigma,
        x0: x0 as usize,
        x1: x1 as usize,
    }
}

/// Column weights of a box on the fixed-width path: `exp(-dx²/2σ²)` for the first `x1 - x0`
/// lanes, 0 beyond; and the offsets `dx`.
#[inline(always)]
fn lane_weights<const N: usize>(b: &Box32) -> ([f32; N], [f32; N]) {
    let mut dx = [0.0f32; N];
    let mut e = [0.0f32; N];
    let n = b.x1 - b.x0;
    for k in 0..N {
        dx[k] = (b.x0 + k) as f32 + 0.5 - b.x;
        let v = fast_exp(dx[k] * dx[k] * b.inv);
        e[k] = if k < n { v } else { 0.0 };
    }
    (dx, e)
}

/// Most rows a box on a fixed-width path has (its row weights are computed in one batch).
const ROWS_BATCH: usize = 8;

/// Row weights `exp(-dy²/2σ²)` of rows `y0, y0 + 1, ...` ([`ROWS_BATCH`] of them, whether
/// the box has that many or not), and the offsets `dy`: one batch of exponentials the
/// compiler vectorises, rather than one scalar exponential per row.
#[inline(always)]
fn row_weights(b: &Box32, y0: usize) -> ([f32; ROWS_BATCH], [f32; ROWS_BATCH]) {
    let mut dy = [0.0f32; ROWS_BATCH];
    let mut e = [0.0f32; ROWS_BATCH];
    for k in 0..ROWS_BATCH {
        dy[k] = (y0 + k) as f32 + 0.5 - b.y;
        e[k] = fast_exp(dy[k] * dy[k] * b.inv);
    }
    (dy, e)
}

/// The loss sums `[Σ r², Σ ∂/∂ink, Σ ∂/∂paper]` of a band without Gaussians, whose every
/// pixel draws `paper` (`T` = 1): `r = paper - target`, no ink term. The same float
/// operations, in the same order, as the general loop with `T` = 1, so the sums are
/// bit-identical to it.
fn empty_band_sums(tgt: &[f32], w: usize, paper: f32, inv_n: f32) -> [f64; 3] {
    let (mut l, mut gp) = (0.0f64, 0.0f64);
    for row in tgt.chunks_exact(w.max(1)) {
        let (mut lr, mut gpr) = (0.0f32, 0.0f32);
        for &tv in row {
            let r = paper - tv;
            lr += r * r;
            gpr += 2.0 * r * inv_n;
        }
        l += lr as f64;
        gp += gpr as f64;
    }
    [l, 0.0, gp]
}

/// Forward over one box on the fixed-width path: the box padded to `N` columns with zero
/// weight, so each row is one SIMD operation.
#[inline(always)]
fn splat_fixed<const N: usize>(
    band: &mut [f32],
    bx: &Box32,
    rows: std::ops::Range<usize>,
    row0: usize,
    w: usize,
) {
    let (_, e4) = lane_weights::<N>(bx);
    let batch = rows.len() <= ROWS_BATCH;
    let (_, ey) = row_weights(bx, rows.start);
    for (j, py) in rows.enumerate() {
        let e_y = if batch {
            ey[j]
        } else {
            let dy = py as f32 + 0.5 - bx.y;
            fast_exp(dy * dy * bx.inv)
        };
        let oy = bx.o * e_y;
        let off = (py - row0) * w + bx.x0;
        let row: &mut [f32; N] = (&mut band[off..off + N]).try_into().unwrap();
        for k in 0..N {
            row[k] *= 1.0 - oy * e4[k];
        }
    }
}

/// Backward gather over one box on the fixed-width path (see [`splat_fixed`]): sums of
/// `q·e, q·α·dx, q·α·dy, q·α·(dx² + dy²)`, with `q = ∂L/∂α`; padded columns weigh zero.
#[inline(always)]
fn gather_fixed<const N: usize>(
    gimg: &[f32],
    bx: &Box32,
    rows: std::ops::Range<usize>,
    w: usize,
) -> [f32; 4] {
    let (d4, e4) = lane_weights::<N>(bx);
    let o = bx.o;
    let mut acc = [[0.0f32; N]; 4];
    let batch = rows.len() <= ROWS_BATCH;
    let (dys, eys) = row_weights(bx, rows.start);
    for (j, py) in rows.enumerate() {
        let (dy, e_y) = if batch {
            (dys[j], eys[j])
        } else {
            let dy = py as f32 + 0.5 - bx.y;
            (dy, fast_exp(dy * dy * bx.inv))
        };
        let off = py * w + bx.x0;
        let grow: &[f32; N] = (&gimg[off..off + N]).try_into().unwrap();
        for k in 0..N {
            let e = e_y * e4[k];
            let a = o * e;
            let q = grow[k] / (a - 1.0);
            let qa = q * a;
            acc[0][k] += q * e;
            acc[1][k] += qa;
            acc[2][k] += qa * dy;
            acc[3][k] += qa * dy * dy;
        }
    }
    let mut s = [0.0f32; 4];
    for k in 0..N {
        s[0] += acc[0][k];
        s[1] += acc[1][k] * d4[k];
        s[2] += acc[2][k];
        s[3] += acc[1][k] * d4[k] * d4[k] + acc[3][k];
    }
    s
}

impl Workspace {
    /// Expands the drawing and bins its Gaussians into bands of rows.
    ///
    /// The binning is a counting sort run in parallel over chunks of [`LOAD_CHUNK`]
    /// Gaussians: each chunk counts its Gaussians per band, the counts are turned into one
    /// offset per (band, chunk), and each chunk fills its own slices. A band's items stay in
    /// Gaussian order, so the result is the serial sort's, whatever the thread count.
    fn load(&mut self, drawing: &Drawing) {
        splat::expand_into(drawing, &mut self.splats);
        self.bin(drawing);
    }

    /// [`Workspace::load`] on the sample layout of `kept` (refreshed where stale), which
    /// the workspace holds until [`Workspace::give_back`].
    fn load_kept(&mut self, drawing: &Drawing, kept: &mut KeptLayout) {
        std::mem::swap(&mut self.splats, &mut kept.splats);
        splat::expand_kept_into(drawing, &mut self.splats, kept.every());
        self.bin(drawing);
    }

    /// Hands the layout taken by [`Workspace::load_kept`] back.
    fn give_back(&mut self, kept: &mut KeptLayout) {
        std::mem::swap(&mut self.splats, &mut kept.splats);
    }

    /// Each Gaussian's box and the bands it touches (after the expansion).
    fn bin(&mut self, drawing: &Drawing) {
        let n = self.splats.gaussians.len();
        let h = drawing.height;
        let bands = (h as usize).div_ceil(BAND_ROWS).max(1);
        let chunks = n.div_ceil(LOAD_CHUNK);
        self.yr.clear();
        self.yr.resize(n, (0, 0));
        self.chunk_count.clear();
        self.chunk_count.resize(chunks * bands, 0);
        let gauss = &self.splats.gaussians;
        let w = drawing.width as f32;
        self.yr
            .par_chunks_mut(LOAD_CHUNK)
            .zip(self.chunk_count.par_chunks_mut(bands))
            .enumerate()
            .for_each(|(c, (yr, count))| {
                let src = &gauss[c * LOAD_CHUNK..c * LOAD_CHUNK + yr.len()];
                for (out, g) in yr.iter_mut().zip(src) {
                    let (x, y, s) = (g.x as f32, g.y as f32, g.sigma as f32);
                    let r = BOX_SIGMAS as f32 * s;
                    // Boxes off the canvas sideways, or without ink, get an empty range.
                    let visible = g.opacity > 0.0 && x + r - 0.5 >= 0.0 && x - r - 0.5 < w;
                    *out = if visible { range_f32(y, r, h) } else { (0, 0) };
                    let (y0, y1) = *out;
                    if y0 < y1 {
                        for k in &mut count[y0 as usize / BAND_ROWS..=(y1 as usize - 1) / BAND_ROWS]
                        {
                            *k += 1;
                        }
                    }
                }
            });
        // Offsets, band after band and within a band chunk after chunk.
        self.bin_off.clear();
        self.bin_start.clear();
        let mut total = 0;
        for b in 0..bands {
            self.bin_start.push(total);
            for c in 0..chunks {
                self.bin_off.push(total);
                total += self.chunk_count[c * bands + b];
            }
        }
        self.bin_off.push(total);
        self.bin_start.push(total);
        self.bin_items.clear();
        self.bin_items.resize(total, 0);
        // Each chunk's slice of each band.
        let mut slices: Vec<Vec<&mut [u32]>> =
            (0..chunks).map(|_| Vec::with_capacity(bands)).collect();
        let mut rest: &mut [u32] = &mut self.bin_items;
        for b in 0..bands {
            for (c, per_chunk) in slices.iter_mut().enumerate() {
                let k = b * chunks + c;
                let (head, tail) = rest.split_at_mut(self.bin_off[k + 1] - self.bin_off[k]);
                per_chunk.push(head);
                rest = tail;
            }
        }
        let yr = &self.yr;
        slices.into_par_iter().enumerate().for_each(|(c, mut out)| {
            let first = c * LOAD_CHUNK;
            let end = (first + LOAD_CHUNK).min(n);
            for (i, &(y0, y1)) in yr[first..end].iter().enumerate() {
                if y0 < y1 {
                    for slot in &mut out[y0 as usize / BAND_ROWS..=(y1 as usize - 1) / BAND_ROWS] {
                        let (head, tail) = std::mem::take(slot).split_at_mut(1);
                        head[0] = (first + i) as u32;
                        *slot = tail;
                    }
                }
            }
        });
    }

    /// Transmittance into `self.t`; with a target, also the residual image `G` into `self.g`
    /// and the per-band loss sums (fused into the same band pass, while it is in cache). With
    /// a target, a band without Gaussians only reads the target ([`empty_band_sums`]): its
    /// `T` and `G` rows are left unwritten, since the backward pass reads no pixel outside
    /// the Gaussians' boxes.
    fn forward(&mut self, drawing: &Drawing, target: Option<&GrayImage>) {
        let (width, height) = (drawing.width, drawing.height);
        let w = width as usize;
        let npix = w * height as usize;
        // Each band task initialises its own rows: a band without Gaussians is left as it was
        // when a target is given (its `T` is 1 and nothing reads it or its `G`), so empty
        // paper costs one read of the target.
        self.t.resize(npix, 1.0);
        self.g.resize(if target.is_some() { npix } else { 0 }, 0.0);
        let bands = self.bin_start.len().saturating_sub(1);
        self.band_sums.clear();
        self.band_sums.resize(bands, [0.0; 3]);
        let gauss = &self.splats.gaussians;
        let yr = &self.yr;
        let (starts, items) = (&self.bin_start, &self.bin_items);
        let (ink, span) = (drawing.ink as f32, (drawing.paper - drawing.ink) as f32);
        let inv_n = 1.0 / npix.max(1) as f32;
        let band_px = BAND_ROWS * w;
        let mut gchunks: Vec<&mut [f32]> = self.g.chunks_mut(band_px.max(1)).collect();
        gchunks.resize_with(bands, || &mut []);
        self.t
            .par_chunks_mut(band_px.max(1))
            .zip(gchunks.into_par_iter())
            .zip(self.band_sums.par_iter_mut())
            .enumerate()
            .for_each(|(b, ((band, gband), sums))| {
                let row0 = b * BAND_ROWS;
                let rows = band.len() / w;
                let band_items = &items[starts[b]..starts[b + 1]];
                if band_items.is_empty() {
                    if let Some(tg) = target {
                        *sums = empty_band_sums(
                            &tg.data[row0 * w..row0 * w + band.len()],
                            w,
                            ink + span,
                            inv_n,
                        );
                        return;
                    }
                }
                band.fill(1.0);
                let mut ex = Vec::new();
                for &gi in band_items {
                    let i = gi as usize;
                    let bx = box32(&gauss[i], width);
                    let (x0, x1) = (bx.x0, bx.x1);
                    let y0 = (yr[i].0 as usize).max(row0);
                    let y1 = (yr[i].1 as usize).min(row0 + rows);
                    if x1 - x0 <= LANES && x0 + LANES <= w {
                        splat_fixed::<LANES>(band, &bx, y0..y1, row0, w);
                    } else if x1 - x0 <= LANES_WIDE && x0 + LANES_WIDE <= w {
                        splat_fixed::<LANES_WIDE>(band, &bx, y0..y1, row0, w);
                    } else {
                        ex.clear();
                        ex.extend((x0..x1).map(|px| {
                            let dx = px as f32 + 0.5 - bx.x;
                            fast_exp(dx * dx * bx.inv)
                        }));
                        for py in y0..y1 {
                            let dy = py as f32 + 0.5 - bx.y;
                            let oy = bx.o * fast_exp(dy * dy * bx.inv);
                            let off = (py - row0) * w;
                            for (t, &e) in band[off + x0..off + x1].iter_mut().zip(&ex) {
                                *t *= 1.0 - oy * e;
                            }
                        }
                    }
                }
                if let Some(tg) = target {
                    let tgt = &tg.data[row0 * w..row0 * w + band.len()];
                    let (mut l, mut gi_, mut gp) = (0.0f64, 0.0f64, 0.0f64);
                    for y in 0..rows {
                        let (mut lr, mut gir, mut gpr) = (0.0f32, 0.0f32, 0.0f32);
                        let r0 = y * w;
                        for ((gv, &t), &tv) in gband[r0..r0 + w]
                            .iter_mut()
                            .zip(&band[r0..r0 + w])
                            .zip(&tgt[r0..r0 + w])
                        {
                            let r = ink + span * t - tv;
                            let di = 2.0 * r * inv_n;
                            lr += r * r;
                            gir += di * (1.0 - t);
                            gpr += di * t;
                            *gv = di * span * t;
                        }
                        l += lr as f64;
                        gi_ += gir as f64;
                        gp += gpr as f64;
                    }
                    *sums = [l, gi_, gp];
                }
            });
    }

    /// Per-Gaussian gradients from the per-pixel `G` image in `self.g`, into `self.gg`.
    fn backward(&mut self, width: u32) {
        let w = width as usize;
        let gauss = &self.splats.gaussians;
        let yr = &self.yr;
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
            let mut ex = Vec::new();
            for (slot, &gi) in out.iter_mut().zip(&items[starts[b]..starts[b + 1]]) {
                let i = gi as usize;
                let bx = box32(&gauss[i], width);
                let (x0, x1) = (bx.x0, bx.x1);
                let y0 = (yr[i].0 as usize).max(row0);
                let y1 = (yr[i].1 as usize).min(row1);
                let o = bx.o;
                // Sums of q·e, q·α·dx, q·α·dy, q·α·(dx² + dy²), with q = ∂L/∂α = -G / (1 - α).
                let mut s = [0.0f32; 4];
                if x1 - x0 <= LANES && x0 + LANES <= w {
                    s = gather_fixed::<LANES>(gimg, &bx, y0..y1, w);
                } else if x1 - x0 <= LANES_WIDE && x0 + LANES_WIDE <= w {
                    s = gather_fixed::<LANES_WIDE>(gimg, &bx, y0..y1, w);
                } else {
                    ex.clear();
                    ex.extend((x0..x1).map(|px| {
                        let dx = px as f32 + 0.5 - bx.x;
                        (dx, fast_exp(dx * dx * bx.inv))
                    }));
                    for py in y0..y1 {
                        let dy = py as f32 + 0.5 - bx.y;
                        let e_y = fast_exp(dy * dy * bx.inv);
                        let grow = &gimg[py * w + x0..py * w + x1];
                        let (mut re, mut ra, mut rax, mut rax2) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
                        for (&(dx, e_x), &g) in ex.iter().zip(grow) {
                            let e = e_y * e_x;
                            let a = o * e;
                            let q = g / (a - 1.0);
                            let qa = q * a;
                            re += q * e;
                            ra += qa;
                            rax += qa * dx;
                            rax2 += qa * dx * dx;
                        }
                        s[0] += re;
                        s[1] += rax;
                        s[2] += ra * dy;
                        s[3] += rax2 + ra * dy * dy;
                    }
                }
                let s2 = bx.sigma * bx.sigma;
                // opacity, x, y, sigma
                *slot = [s[0], s[1] / s2, s[2] / s2, s[3] / (s2 * bx.sigma)];
            }
        });
        // Sum each Gaussian's partials, band after band, in parallel over the chunks of the
        // binning: within a chunk, a band's items are its Gaussians in order, so one cursor
        // per band finds them.
        let n = gauss.len();
        let chunks = n.div_ceil(LOAD_CHUNK);
        let bands = starts.len().saturating_sub(1);
        let (off, partial) = (&self.bin_off, &self.partial);
        self.gg.resize(n, GaussianGrad::default());
        self.gg
            .par_chunks_mut(LOAD_CHUNK)
            .enumerate()
            .for_each(|(c, gg)| {
                let mut cursor: Vec<usize> = (0..bands).map(|b| off[b * chunks + c]).collect();
                for (g, &(y0, y1)) in gg.iter_mut().zip(&yr[c * LOAD_CHUNK..]) {
                    *g = GaussianGrad::default();
                    if y0 < y1 {
                        for at in
                            &mut cursor[y0 as usize / BAND_ROWS..=(y1 as usize - 1) / BAND_ROWS]
                        {
                            let p = partial[*at];
                            *at += 1;
                            g.opacity += p[0] as f64;
                            g.x += p[1] as f64;
                            g.y += p[2] as f64;
                            g.sigma += p[3] as f64;
                        }
                    }
                }
            });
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
            ws.forward(drawing, None);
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
            ws.loss_grad(drawing, target)
        }))
    }

    fn loss_grad_kept(
        &self,
        drawing: &Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
    ) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        Ok(self.with_workspace(|ws| {
            ws.load_kept(drawing, kept);
            let lg = ws.loss_grad(drawing, target);
            ws.give_back(kept);
            lg
        }))
    }
}

impl Workspace {
    /// Loss and gradient of the loaded drawing.
    fn loss_grad(&mut self, drawing: &Drawing, target: &GrayImage) -> LossGrad {
        self.forward(drawing, Some(target));
        let n = self.t.len().max(1) as f64;
        let sums = self
            .band_sums
            .iter()
            .fold([0.0f64; 3], |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2]]);
        let (loss, g_ink, g_paper) = (sums[0], sums[1], sums[2]);
        self.backward(drawing.width);
        let mut grad = DrawingGrad::zeros(drawing);
        grad.ink = g_ink;
        grad.paper = g_paper;
        splat::adjoint(drawing, &self.splats, &self.gg, &mut grad);
        LossGrad {
            loss: loss / n,
            grad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{fast_exp, range_f32};

    #[test]
    fn range_f32_clips_huge_and_empty_boxes() {
        assert_eq!(
            range_f32(10.0, 1e12, 512),
            (0, 512),
            "a box past u32 covers the canvas"
        );
        assert_eq!(range_f32(10.0, f32::INFINITY, 512), (0, 512));
        assert_eq!(range_f32(10.0, 1.0, 0), (0, 0), "no pixels");
        assert_eq!(range_f32(f32::NAN, 1.0, 512), (0, 0));
        assert_eq!(range_f32(-5.0, 1.0, 512), (0, 0), "left of the canvas");
        // Centres 9.5 and 10.5 lie within 1 of 10.2 (9.2 ..= 11.2 minus 0.5: 8.7 ..= 10.7).
        assert_eq!(range_f32(10.2, 1.0, 512), (9, 11));
    }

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
