//! The cross-section of a stroke: how many rows of Gaussians, how far apart, how opaque, and
//! the calibration that makes a band of Gaussians as wide as the stroke it stands for.
//!
//! Pixel-scale rows ([`Band::Full`]). Every Gaussian has a pixel-scale sigma ([`SIGMA_PX`] at
//! density 1), so stroke edges are about one pixel soft at every width (docs/design.md section 3).
//! A band of half-extent `a` is `R` rows over `[-a, a]` (midpoint rule, row pitch
//! `h = 2a/R ≤` [`ROW_PITCH_MAX`]), on samples [`ALONG_PITCH_MAX`] apart along the centerline.
//! Each Gaussian carries the mass of the `Δ × h` cell it stands for, `o = 1 - exp(-m)` with
//! `m · 2πσ² = K Δ h` and optical depth [`DEPTH_K`], so the band is an (almost) uniform ink
//! layer whose edge is the Gaussian's own blur, and the opacity never saturates (the width
//! gradient of thin lines survives). Thin bands use a smaller sigma ([`sigma_for`]), closer to
//! a box-filtered hairline. About 3.3 Gaussians per ink pixel.
//!
//! Split bands. Inside a wide band only the edge needs pixel-scale Gaussians: the middle is
//! opaque and invisible. Bands with `a >` [`EDGE_EXTENT`] (0.6 px: strokes from about 2 px
//! wide) are drawn as
//! - [`Band::Edge`]: [`EDGE_ROWS`] pixel-scale rows on each side over `[a - EDGE_EXTENT, a]`,
//!   at the row pitch [`ROW_PITCH_MAX`], on the pixel-scale samples; they are the edge and
//!   carry its gradient, and they move rigidly with `a`;
//! - [`Band::Interior`]: rows of scale [`INTERIOR_SIGMA`] over `[-b, b]`, `b = a - EDGE_EXTENT`,
//!   at most [`INTERIOR_PITCH`] apart across and along (interior samples of their own,
//!   sparser), with depth coefficient [`INTERIOR_DEPTH`]: the depth of one Gaussian is
//!   `2πσ² Li₂(o)`, sub-linear in its mass, so bigger cells need more of it to stay as dark as
//!   the pixel-scale band (transmittance about 0.005-0.01 in the middle).
//!
//! At `a = EDGE_EXTENT` the split band equals the full one (the edge rows are the full band's
//! rows and the interior has no mass), so the ink is continuous in `a`. Changes of the
//! interior row count happen inside opaque ink and do not show. A wide band has about 3× fewer
//! Gaussians (7 px half-width: about 17 per px of length instead of 48).
//!
//! Because the edge is blurred, the band half-extent `a` that gives a stroke of half-width `w`
//! is not `w`. [`BandCalibration`] holds the ink that a straight band of extent `a` lays across
//! itself (the integral of `1 - T` over a cross-section, with the exact product compositing,
//! the rows, both sample pitches and the 3σ truncation the renderers use: [`band_ink`],
//! tabulated in `calibration_table.rs` because the integral is too slow to compute at start-up,
//! and held to the model by a test), and inverts it so that the ink integral equals `2w` — the
//! area a real rasteriser paints for a stroke of full width `2w`. Past the table
//! ([`TABLE_MAX`]) only the interior widens, and the half-width follows the extent one to one
//! ([`END_SLOPE`]): the edges stay where a rasteriser's are, while the interior's faint grey
//! leaves the ink a little short. The `calibration` and `fidelity` tests hold this against resvg.
//!
//! Limits: the calibration assumes a straight band and uniform (nominal) sampling along it;
//! curvature is handled at draw time, caps by their own (full, pixel-scale) samples. Where the
//! row count steps (every [`ROW_PITCH_MAX`]/2 of extent) the ink of a full band steps by up to
//! 0.04 px of half-width. Textured strokes are split too. Their interior rows read the texture
//! at their own pitch (1 px across and along): across a stroke narrower than the texture has
//! rows (16, so under 16 px) that is coarser than the texture, and a texture value below 1
//! composites slightly differently in the interior (fewer, more opaque Gaussians) than at the
//! edge. The fit learns the texture through these same samples, which keeps the scores of
//! textured fits while the split makes them cheaper (see docs/benchmarks.md). The interior's
//! tail reaches the edge's half-ink point at `(EDGE_EXTENT + 0.66) / INTERIOR_SIGMA ≈ 2.3σ`,
//! which shifts the edge by a few hundredths of a pixel; the calibration absorbs it.

use std::sync::OnceLock;

/// Smallest curvature factor `1 - yκ` (past the centre of a bend the band folds: no ink).
pub const F_MIN: f64 = 0.0;
/// Largest curvature factor (outer side of a tight bend); also bounds how much the along
/// pitch is shortened on bends.
pub const F_MAX: f64 = 4.0;

/// Gaussian scale at density 1 for bands of half-extent at least [`SIGMA_RAMP`], in pixels.
pub const SIGMA_PX: f64 = 0.55;
/// Gaussian scale of the thinnest lines: a 1 px line is a box filtered by the pixel, whose
/// profile has a standard deviation near 0.41 px. Smaller aliases under point sampling.
pub const SIGMA_THIN: f64 = 0.42;
/// Band half-extent over which sigma ramps from [`SIGMA_THIN`] to [`SIGMA_PX`].
pub const SIGMA_RAMP: f64 = 1.0;
/// Largest pitch of the rows across a stroke, in pixels.
pub const ROW_PITCH_MAX: f64 = 0.6;
/// Largest pitch of the samples along the centerline, in pixels: the longest (so the fewest
/// Gaussians) at which the ripple of σ 0.55 rows stays below 1e-4 and the ink steps by under
/// 0.04 px of half-width where the row count steps (a longer pitch steps by more).
pub const ALONG_PITCH_MAX: f64 = 0.6;
/// Optical depth of the ink layer (`-ln T` in the middle of a wide stroke, to first order).
pub const DEPTH_K: f64 = 6.0;
/// Gaussians are evaluated over `|dx|, |dy| ≤ BOX_SIGMAS · σ`.
pub const BOX_SIGMAS: f64 = 3.0;
/// Largest opacity of a single Gaussian (alpha is clamped below 1).
pub const ALPHA_MAX: f64 = 0.99;
/// Pixel-scale rows kept on each side of a split band ([`Band::Edge`]). One row carries the
/// edge and its gradient; a second costs Gaussians on every wide stroke without changing the
/// scores past their run-to-run spread (see docs/benchmarks.md).
pub const EDGE_ROWS: usize = 1;
/// Thickness of the pixel-scale edge zone of a split band: `EDGE_ROWS` rows at the largest
/// row pitch. Bands wider than this are split ([`split_band`]).
pub const EDGE_EXTENT: f64 = EDGE_ROWS as f64 * ROW_PITCH_MAX;
/// Gaussian scale (at density 1) of the interior rows of a split band, in pixels. Its tail
/// must stay out of the edge: the interior ends `EDGE_EXTENT` inside the band, `(EDGE_EXTENT
/// + 0.66) / INTERIOR_SIGMA ≥ 2.3` sigmas from the edge's half-ink point.
pub const INTERIOR_SIGMA: f64 = 0.8;
/// Largest pitch of the interior rows, across and along the stroke (σ/pitch ≥ 0.8: no
/// ripple). The calibration integrates over a common period of this and
/// [`ALONG_PITCH_MAX`] (3 px for 1.0 and 0.6).
pub const INTERIOR_PITCH: f64 = 1.0;
/// Optical depth coefficient of the interior rows. Larger than [`DEPTH_K`]: one opacity
/// `1 - e^-m` per larger cell lays less depth than many small ones (the depth of a
/// Gaussian is `2πσ² Li₂(o)`, sub-linear in `m`), and the interior must stay as dark as the
/// pixel-scale band (transmittance ≈ 0.007 in the middle).
pub const INTERIOR_DEPTH: f64 = 8.0;

/// How the rows of one centerline sample are laid out across the stroke.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Band {
    /// `R` pixel-scale rows over `[-a, a]` (midpoint rule): narrow bands and caps.
    Full,
    /// The `2 · EDGE_ROWS` pixel-scale rows of a split band, `EDGE_ROWS` on each side over
    /// `[a - EDGE_EXTENT, a]` and its mirror.
    Edge,
    /// The interior of a split band: rows of scale [`INTERIOR_SIGMA`] over `[-b, b]`,
    /// `b = a - EDGE_EXTENT`, on their own (coarser) samples along the stroke.
    Interior,
}

/// Whether a band of half-extent `a` is drawn split (edge + interior).
pub fn split_band(a: f64) -> bool {
    a > EDGE_EXTENT
}

/// Number of rows for a band of half-extent `a`.
pub fn rows_for(a: f64) -> usize {
    // The small slack keeps `rows_for(EDGE_EXTENT) == 2 · EDGE_ROWS` despite rounding, so a
    // band is continuous where it starts to be split.
    ((2.0 * a / ROW_PITCH_MAX - 1e-9).ceil() as usize).max(1)
}

/// Number of interior rows of a split band of half-extent `a` (0 when it is not split).
pub fn interior_rows_for(a: f64) -> usize {
    let b = a - EDGE_EXTENT;
    if b > 0.0 {
        ((2.0 * b / INTERIOR_PITCH).ceil() as usize).max(1)
    } else {
        0
    }
}

/// Where row `r` of `rows` sits across a band of half-extent `a`, and the cell it stands for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowGeom {
    /// Offset across the stroke, px, and `dy/da`.
    pub y: f64,
    pub dy_da: f64,
    /// Cell height (row pitch), px, and `dh/da`.
    pub h: f64,
    pub dh_da: f64,
    /// Texture coordinate across the stroke, in `[-1, 1]`, and `ds/da`: fixed on full bands,
    /// but the rows of a split band keep their distance from the edge (edge rows) or from
    /// the interior's edge (interior rows) as the band widens, so their `s` moves with `a`.
    pub s: f64,
    pub ds_da: f64,
}

/// Row geometry of every band kind (the one definition both renderers and the calibration use).
pub fn row_geom(band: Band, a: f64, r: usize, rows: usize) -> RowGeom {
    match band {
        Band::Full => {
            let s = row_offset(r, rows);
            RowGeom {
                y: a * s,
                dy_da: s,
                h: 2.0 * a / rows as f64,
                dh_da: 2.0 / rows as f64,
                s,
                ds_da: 0.0,
            }
        }
        Band::Edge => {
            // Rows 0..EDGE_ROWS on the -n side, outermost first; the rest mirrored.
            let side = if r < EDGE_ROWS { -1.0 } else { 1.0 };
            let k = if r < EDGE_ROWS { r } else { r - EDGE_ROWS };
            let h = EDGE_EXTENT / EDGE_ROWS as f64;
            let c = (k as f64 + 0.5) * h;
            let y = side * (a - c);
            // s = y / a = side (1 - c / a).
            let (s, ds_da) = if a > 0.0 {
                (y / a, side * c / (a * a))
            } else {
                (0.0, 0.0)
            };
            RowGeom {
                y,
                dy_da: side,
                h,
                dh_da: 0.0,
                s,
                ds_da,
            }
        }
        Band::Interior => {
            let b = a - EDGE_EXTENT;
            if b <= 0.0 {
                return RowGeom {
                    y: 0.0,
                    dy_da: 0.0,
                    h: 0.0,
                    dh_da: 0.0,
                    s: 0.0,
                    ds_da: 0.0,
                };
            }
            let s = row_offset(r, rows);
            // s_tex = s b / a = s (1 - EDGE_EXTENT / a), with a > b > 0 here.
            RowGeom {
                y: b * s,
                dy_da: s,
                h: 2.0 * b / rows as f64,
                dh_da: 2.0 / rows as f64,
                s: b * s / a,
                ds_da: s * EDGE_EXTENT / (a * a),
            }
        }
    }
}

/// Normalised row offset `s_r = -1 + (2r+1)/R`.
pub fn row_offset(r: usize, rows: usize) -> f64 {
    -1.0 + (2 * r + 1) as f64 / rows as f64
}

/// Gaussian scale (at density 1) for a band of half-extent `a`, and its derivative.
pub fn sigma_for(a: f64) -> (f64, f64) {
    if a >= SIGMA_RAMP {
        (SIGMA_PX, 0.0)
    } else {
        let slope = (SIGMA_PX - SIGMA_THIN) / SIGMA_RAMP;
        (
            SIGMA_THIN + slope * a.max(0.0),
            if a > 0.0 { slope } else { 0.0 },
        )
    }
}

/// The largest Gaussian scale (at density 1) of a row in `band`, whatever its extent:
/// [`sigma_for`]'s top, or [`INTERIOR_SIGMA`].
pub fn sigma_bound(band: Band) -> f64 {
    match band {
        Band::Full | Band::Edge => SIGMA_PX,
        Band::Interior => INTERIOR_SIGMA,
    }
}

/// Optical mass per unit row pitch of one Gaussian standing for a cell `along` px long:
/// `m = mass_coeff · h`, and the Gaussian's peak opacity is `1 - exp(-m)` (times texture).
/// For small cells `o · 2πσ² ≈ K · along · h`: the band is an ink layer of optical depth K.
pub fn mass_coeff(along: f64, sigma: f64) -> f64 {
    DEPTH_K * along / (2.0 * std::f64::consts::PI * sigma * sigma)
}

/// [`mass_coeff`] of the interior rows of a split band (scale [`INTERIOR_SIGMA`], depth
/// [`INTERIOR_DEPTH`]).
pub fn interior_mass_coeff(along: f64) -> f64 {
    INTERIOR_DEPTH * along / (2.0 * std::f64::consts::PI * INTERIOR_SIGMA * INTERIOR_SIGMA)
}

/// Step of the calibration table in band half-extent, pixels.
pub const TABLE_STEP: f64 = 1.0 / 32.0;
/// The table covers `a ∈ [0, TABLE_MAX]`; beyond it the edges no longer interact and the band
/// widens by its interior only, so the half-width follows the extent one to one
/// ([`END_SLOPE`]).
pub const TABLE_MAX: f64 = 4.0;
/// `dw/da` past the table. The interior lets a little light through (about `e^-K`), so the ink
/// there grows just under one to one with `a`; matching the ink instead of the edges would move
/// both edges of a wide band out, by 0.15 px on a 40 px stroke, which costs a rasteriser's image
/// far more than the interior's faint grey does (tests/engine/fidelity.rs).
pub const END_SLOPE: f64 = 1.0;

/// [`band_ink`]` / 2` at `a = i · TABLE_STEP` for `i = 0..=128` (index 0: 0): generated by
/// the test `baked_calibration_is_current`.
struct Baked {
    half_ink: [f64; 129],
}

include!("calibration_table.rs");

/// Monotone map from half-width `w` to band half-extent `a`, piecewise linear.
#[derive(Debug)]
pub struct BandCalibration {
    /// Half ink width `ink(a)/2` at `a = i · TABLE_STEP`, made non-decreasing.
    half_ink: Vec<f64>,
    /// dw/da past the table ([`END_SLOPE`]).
    end_slope: f64,
    /// `lookup[j]`: the first table index whose half ink exceeds `j / LOOKUP_SCALE` px, so
    /// [`Self::extent`] starts its search next to the answer (the table is searched for
    /// every sample of every iteration, too often for a binary search).
    lookup: Vec<u16>,
}

/// Buckets of the inverse lookup per pixel of half width.
const LOOKUP_SCALE: f64 = 64.0;

impl BandCalibration {
    /// The process-wide table, computed on first use from the baked one, in microseconds.
    pub fn get() -> &'static BandCalibration {
        static TABLE: OnceLock<BandCalibration> = OnceLock::new();
        TABLE.get_or_init(BandCalibration::compute)
    }

    /// The half ink of [`band_ink`] at `a = i · TABLE_STEP`, `i = 0..=TABLE_MAX / TABLE_STEP`.
    /// It is slow (the integral reads every row of every sample at 64 heights per pixel), and
    /// every CLI run would pay it before its first render, so the
    /// process uses the copy baked into `calibration_table.rs` ([`BAKED`]); the test
    /// `baked_calibration_is_current` recomputes it and says how to regenerate it.
    #[cfg(test)]
    fn exact_half_ink() -> Vec<f64> {
        let n = (TABLE_MAX / TABLE_STEP).round() as usize;
        (0..=n)
            .map(|i| {
                if i == 0 {
                    0.0
                } else {
                    band_ink(i as f64 * TABLE_STEP) / 2.0
                }
            })
            .collect()
    }

    fn compute() -> BandCalibration {
        let raw: &[f64] = &BAKED.half_ink;
        let n = (TABLE_MAX / TABLE_STEP).round() as usize;
        debug_assert_eq!(raw.len(), n + 1);
        let mut half_ink = Vec::with_capacity(n + 1);
        let mut last: f64 = 0.0;
        for &v in raw {
            last = last.max(v);
            half_ink.push(last);
        }
        let end_slope = END_SLOPE;
        let buckets = (half_ink[n] * LOOKUP_SCALE).ceil() as usize + 1;
        let lookup = (0..buckets)
            .map(|j| {
                let w = j as f64 / LOOKUP_SCALE;
                half_ink.partition_point(|&v| v <= w) as u16
            })
            .collect();
        BandCalibration {
            half_ink,
            end_slope,
            lookup,
        }
    }

    /// The half ink at `a = i · `[`TABLE_STEP`]` (non-decreasing; index 0: 0), which
    /// [`Self::extent`] inverts piecewise linearly (the GPU backend's kernels carry a copy).
    pub fn half_ink(&self) -> &[f64] {
        &self.half_ink
    }

    /// dw/da past the table ([`END_SLOPE`]), which [`Self::extent`] extends it with.
    pub fn end_slope(&self) -> f64 {
        self.end_slope
    }

    /// Band half-extent `a` for half-width `w`, and `da/dw`. `w ≤ 0` gives an invisible band.
    pub fn extent(&self, w: f64) -> (f64, f64) {
        match self.bracket(w) {
            Bracket::Zero => (0.0, 0.0),
            Bracket::Beyond(top) => (TABLE_MAX + (w - top) / self.end_slope, 1.0 / self.end_slope),
            Bracket::Within(i, w0, w1) => (
                ((i - 1) as f64 + (w - w0) / (w1 - w0)) * TABLE_STEP,
                TABLE_STEP / (w1 - w0),
            ),
        }
    }

    /// [`Self::extent`]'s `a` alone (the sample layout's, which needs no slope: one division
    /// less per sample).
    #[inline]
    pub fn half_extent(&self, w: f64) -> f64 {
        match self.bracket(w) {
            Bracket::Zero => 0.0,
            Bracket::Beyond(top) => TABLE_MAX + (w - top) / self.end_slope,
            Bracket::Within(i, w0, w1) => ((i - 1) as f64 + (w - w0) / (w1 - w0)) * TABLE_STEP,
        }
    }

    /// Where `w` falls in the table.
    #[inline]
    fn bracket(&self, w: f64) -> Bracket {
        if w <= 0.0 {
            return Bracket::Zero;
        }
        let hi = &self.half_ink;
        let top = *hi.last().unwrap_or(&0.0);
        if w >= top {
            return Bracket::Beyond(top);
        }
        // The first index with hi[i] > w: from the bucket of w (whose start is ≤ w, so its
        // index is ≤ the answer), step up; the same index a binary search finds.
        let bucket = ((w * LOOKUP_SCALE) as usize).min(self.lookup.len() - 1);
        let mut i = self.lookup[bucket] as usize;
        while hi[i] <= w {
            i += 1;
        }
        let i = i.max(1);
        Bracket::Within(i, hi[i - 1], hi[i])
    }
}

/// Where a half-width falls in the calibration table ([`BandCalibration::bracket`]): at or
/// below zero, past the table's top (the top), or between `half_ink[i - 1]` and `half_ink[i]`.
enum Bracket {
    Zero,
    Beyond(f64),
    Within(usize, f64, f64),
}

/// One row of a straight band in [`band_ink`]: offset, scale, peak opacity, along pitch and
/// the along position of its first sample.
struct InkRow {
    y: f64,
    sigma: f64,
    o: f64,
    along: f64,
    phase: f64,
}

/// The rows of a straight band of half-extent `a`, as the renderers lay them out with the
/// nominal pitches.
fn band_rows(a: f64) -> Vec<InkRow> {
    let mut out = Vec::new();
    let sigma = sigma_for(a).0;
    let fine = |band: Band, rows: usize, out: &mut Vec<InkRow>| {
        for r in 0..rows {
            let g = row_geom(band, a, r, rows);
            let o = (1.0 - (-mass_coeff(ALONG_PITCH_MAX, sigma) * g.h).exp()).min(ALPHA_MAX);
            out.push(InkRow {
                y: g.y,
                sigma,
                o,
                along: ALONG_PITCH_MAX,
                phase: 0.0,
            });
        }
    };
    if split_band(a) {
        fine(Band::Edge, 2 * EDGE_ROWS, &mut out);
        let rows = interior_rows_for(a);
        for r in 0..rows {
            let g = row_geom(Band::Interior, a, r, rows);
            let o = (1.0 - (-interior_mass_coeff(INTERIOR_PITCH) * g.h).exp()).min(ALPHA_MAX);
            out.push(InkRow {
                y: g.y,
                sigma: INTERIOR_SIGMA,
                o,
                along: INTERIOR_PITCH,
                phase: 0.5 * INTERIOR_PITCH,
            });
        }
    } else {
        fine(Band::Full, rows_for(a), &mut out);
    }
    out
}

/// Ink laid across a straight horizontal band of half-extent `a`: `∫ (1 - T(y)) dy`, with
/// `T` averaged along the band over one period of its samples. Uses the renderers' exact
/// model (rows, product compositing, 3σ boxes).
pub fn band_ink(a: f64) -> f64 {
    let rows = band_rows(a);
    // One common period of all the rows' along pitches (the edge rows of a split band and its
    // interior rows have different ones): the smallest multiple of the longest pitch that
    // the others divide, within a few periods.
    let longest = rows.iter().map(|r| r.along).fold(0.0, f64::max);
    let divides = |p: f64| {
        rows.iter().all(|r| {
            let k = p / r.along;
            (k - k.round()).abs() < 1e-6
        })
    };
    let period = (1..=8)
        .map(|m| m as f64 * longest)
        .find(|&p| divides(p))
        .unwrap_or(longest);
    let x_steps = (8.0 * period / ALONG_PITCH_MAX).round() as usize;
    let dy = 1.0 / 64.0;
    let y_max = rows
        .iter()
        .map(|r| r.y.abs() + BOX_SIGMAS * r.sigma)
        .fold(0.0, f64::max)
        + dy;
    let ny = (y_max / dy).ceil() as usize;
    let mut total = 0.0;
    // The band is symmetric about its centre line: integrate y ≥ 0 and double.
    for iy in 0..ny {
        let y = (iy as f64 + 0.5) * dy;
        let mut t_mean = 0.0;
        for ix in 0..x_steps {
            let x = (ix as f64 + 0.5) / x_steps as f64 * period;
            let mut t = 1.0;
            for row in &rows {
                let reach = BOX_SIGMAS * row.sigma;
                let ddy = y - row.y;
                if ddy.abs() > reach {
                    continue;
                }
                let inv2s2 = 1.0 / (2.0 * row.sigma * row.sigma);
                let ey = (-ddy * ddy * inv2s2).exp();
                // Samples along the band that can reach x.
                let k0 = ((x - row.phase - reach) / row.along).ceil() as i64;
                let k1 = ((x - row.phase + reach) / row.along).floor() as i64;
                for k in k0..=k1 {
                    let ddx = x - row.phase - k as f64 * row.along;
                    t *= 1.0 - row.o * ey * (-ddx * ddx * inv2s2).exp();
                }
            }
            t_mean += t;
        }
        total += (1.0 - t_mean / x_steps as f64) * dy;
    }
    2.0 * total
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound of full and edge bands is reached, and no extent's scale exceeds it
    /// (interior rows: `splat::device`'s `every_gaussian_is_within_its_samples_sigma_bound`,
    /// on the scales an expansion gives).
    #[test]
    fn sigma_bound_bounds_every_extent() {
        let mut top: f64 = 0.0;
        for j in 0..=4000 {
            let a = j as f64 * 0.005;
            let s = sigma_for(a).0;
            assert!(s <= sigma_bound(Band::Full), "a = {a}: {s}");
            top = top.max(s);
        }
        assert_eq!(top, sigma_bound(Band::Edge));
    }

    /// `half_extent` is `extent`'s first half, below, within and past the table.
    #[test]
    fn half_extent_is_the_extent_without_its_slope() {
        let cal = BandCalibration::get();
        let top = *cal.half_ink.last().unwrap();
        for w in [-1.0, 0.0, 1e-9, 0.3, 0.55, 1.0, 2.5, top, 1.5 * top, 40.0] {
            assert_eq!(
                cal.half_extent(w).to_bits(),
                cal.extent(w).0.to_bits(),
                "w = {w}"
            );
        }
    }

    #[test]
    fn extent_lookup_finds_the_binary_search_index() {
        let cal = BandCalibration::get();
        let hi = &cal.half_ink;
        let top = *hi.last().unwrap();
        for j in 1..20_000 {
            let w = j as f64 * top / 20_000.0;
            let i = hi.partition_point(|&v| v <= w).max(1);
            let (w0, w1) = (hi[i - 1], hi[i]);
            let a = ((i - 1) as f64 + (w - w0) / (w1 - w0)) * TABLE_STEP;
            assert_eq!(cal.extent(w).0, a, "w = {w}");
            assert_eq!(cal.half_extent(w), a, "w = {w}");
        }
        // Bucket edges exactly.
        for j in 0..cal.lookup.len() {
            let w = j as f64 / LOOKUP_SCALE;
            if w > 0.0 && w < top {
                let i = hi.partition_point(|&v| v <= w).max(1);
                assert_eq!(cal.extent(w).1, TABLE_STEP / (hi[i] - hi[i - 1]));
            }
        }
    }

    #[test]
    fn calibration_inverts_the_band_ink() {
        let cal = BandCalibration::get();
        for &w in &[0.5, 0.75, 1.0, 2.0, 3.5, 5.0, 7.0] {
            let (a, slope) = cal.extent(w);
            let ink = band_ink(a) / 2.0;
            // Where the row count steps the band's ink steps too (by < 0.04 px of half-width).
            assert!((ink - w).abs() < 0.04, "w {w}: a {a} gives half ink {ink}");
            assert!(slope > 0.0 && slope < 4.0, "w {w}: slope {slope}");
        }
        // Wide strokes: the band stops short of the edge by a constant amount, so the edges
        // follow the half-width one to one (not the ink, which the interior's faint grey
        // makes grow a little slower).
        let (a9, _) = cal.extent(9.0);
        let (a12, s12) = cal.extent(12.0);
        assert_eq!(s12, 1.0);
        assert!((a12 - a9 - 3.0).abs() < 1e-9, "{a9} {a12}");
        let (a40, _) = cal.extent(40.0);
        assert!((a40 - a9 - 31.0).abs() < 1e-9, "{a9} {a40}");
        assert_eq!(cal.extent(0.0), (0.0, 0.0));
    }

    /// The baked table equals the integral of the current model. After a change to the rows,
    /// sigmas, pitches or depths, regenerate it with
    /// `LINESPLAT_BAKE_CALIBRATION=1 cargo test --release --lib baked_calibration_is_current`.
    #[test]
    fn baked_calibration_is_current() {
        let exact = BandCalibration::exact_half_ink();
        if std::env::var_os("LINESPLAT_BAKE_CALIBRATION").is_some() {
            let row = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("        {x:?},\n"))
                    .collect::<String>()
            };
            let text = format!(
                "// Generated by `LINESPLAT_BAKE_CALIBRATION=1 cargo test --release --lib \\\n\
                 // baked_calibration_is_current` from `band_ink` (profile.rs); do not edit.\n\
                 const BAKED: Baked = Baked {{\n    half_ink: [\n{}    ],\n}};\n",
                row(&exact)
            );
            let path = concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/src/engine/splat/calibration_table.rs"
            );
            std::fs::write(path, text).expect("write the baked table");
            return;
        }
        let baked = &BAKED.half_ink;
        assert_eq!(exact.len(), baked.len());
        for (i, (e, b)) in exact.iter().zip(baked.iter()).enumerate() {
            // libm's exp may differ by an ulp between platforms.
            assert!(
                (e - b).abs() <= 1e-12 * e.abs().max(1.0),
                "entry {i}: band_ink gives {e}, the baked table {b}; regenerate it \
                 (LINESPLAT_BAKE_CALIBRATION=1 cargo test --release --lib \
                 baked_calibration_is_current)"
            );
        }
    }
}
