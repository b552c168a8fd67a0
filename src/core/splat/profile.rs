//! The cross-section of a stroke: how many rows of Gaussians, how far apart, how opaque, and
//! the calibration that makes a band of Gaussians as wide as the stroke it stands for.
//!
//! Every Gaussian has a pixel-scale sigma ([`SIGMA_PX`] at density 1), so stroke edges are about
//! one pixel soft at every width (DESIGN.md section 3). A stroke of half-width `w` is drawn as
//! `R` rows spread over a band `[-a, a]` (midpoint rule, row pitch `h = 2a/R ≤` [`ROW_PITCH_MAX`]),
//! and samples [`ALONG_PITCH_MAX`] apart along the centerline. Each Gaussian carries the mass of
//! the `Δ × h` cell it stands for, `o = 1 - exp(-m)` with `m · 2πσ² = K Δ h` and optical depth
//! [`DEPTH_K`], so the band is an (almost) uniform ink layer whose edge is the Gaussian's own
//! blur, and the opacity never saturates (the width gradient of thin lines survives). Thin
//! bands use a smaller sigma ([`sigma_for`]), closer to a box-filtered hairline.
//!
//! Because the edge is blurred, the band half-extent `a` that gives a stroke of half-width `w`
//! is not `w`. [`BandCalibration`] computes, once per process, the ink that a straight band of
//! extent `a` lays across itself (the integral of `1 - T` over a cross-section, with the exact
//! product compositing, the rows and the 3σ truncation the renderers use), and inverts it so
//! that the ink integral equals `2w` — the area a real rasteriser paints for a stroke of full
//! width `2w`. The `calibration` test holds this against resvg.
//!
//! Limits: the calibration assumes a straight band and uniform sampling along it; curvature is
//! handled at draw time, caps by their own samples. Where the row count steps (every
//! [`ROW_PITCH_MAX`]/2 of extent) the ink of a band steps by up to 0.04 px of half-width.

use std::sync::OnceLock;

/// Gaussian scale at density 1 for bands of half-extent at least [`SIGMA_RAMP`], in pixels.
pub const SIGMA_PX: f64 = 0.55;
/// Gaussian scale of the thinnest lines: a 1 px line is a box filtered by the pixel, whose
/// profile has a standard deviation near 0.41 px. Smaller aliases under point sampling.
pub const SIGMA_THIN: f64 = 0.42;
/// Band half-extent over which sigma ramps from [`SIGMA_THIN`] to [`SIGMA_PX`].
pub const SIGMA_RAMP: f64 = 1.0;
/// Largest pitch of the rows across a stroke, in pixels.
pub const ROW_PITCH_MAX: f64 = 0.6;
/// Largest pitch of the samples along the centerline, in pixels.
pub const ALONG_PITCH_MAX: f64 = 0.5;
/// Optical depth of the ink layer (`-ln T` in the middle of a wide stroke, to first order).
pub const DEPTH_K: f64 = 6.0;
/// Gaussians are evaluated over `|dx|, |dy| ≤ BOX_SIGMAS · σ`.
pub const BOX_SIGMAS: f64 = 3.0;
/// Largest opacity of a single Gaussian (alpha is clamped below 1).
pub const ALPHA_MAX: f64 = 0.99;

/// Number of rows for a band of half-extent `a`.
pub fn rows_for(a: f64) -> usize {
    ((2.0 * a / ROW_PITCH_MAX).ceil() as usize).max(1)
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

/// Optical mass per unit row pitch of one Gaussian standing for a cell `along` px long:
/// `m = mass_coeff · h`, and the Gaussian's peak opacity is `1 - exp(-m)` (times texture).
/// For small cells `o · 2πσ² ≈ K · along · h`: the band is an ink layer of optical depth K.
pub fn mass_coeff(along: f64, sigma: f64) -> f64 {
    DEPTH_K * along / (2.0 * std::f64::consts::PI * sigma * sigma)
}

/// Step of the calibration table in band half-extent, pixels.
const TABLE_STEP: f64 = 1.0 / 32.0;
/// The table covers `a ∈ [0, TABLE_MAX]`; beyond it the ink grows linearly with `a` (the edges
/// no longer interact), at the slope of the table's last pixel (just under 1: the middle of the
/// band lets `e^-K` of the light through).
const TABLE_MAX: f64 = 4.0;

/// Monotone map from half-width `w` to band half-extent `a`, piecewise linear.
#[derive(Debug)]
pub struct BandCalibration {
    /// Half ink width `ink(a)/2` at `a = i · TABLE_STEP`, made non-decreasing.
    half_ink: Vec<f64>,
    /// d(half ink)/da past the table.
    end_slope: f64,
}

impl BandCalibration {
    /// The process-wide table (computed on first use, a few milliseconds).
    pub fn get() -> &'static BandCalibration {
        static CAL: OnceLock<BandCalibration> = OnceLock::new();
        CAL.get_or_init(BandCalibration::compute)
    }

    fn compute() -> BandCalibration {
        let n = (TABLE_MAX / TABLE_STEP).round() as usize;
        let mut half_ink = Vec::with_capacity(n + 1);
        let mut last: f64 = 0.0;
        for i in 0..=n {
            let a = i as f64 * TABLE_STEP;
            let v = if i == 0 { 0.0 } else { band_ink(a) / 2.0 };
            last = last.max(v);
            half_ink.push(last);
        }
        let back = (1.0 / TABLE_STEP).round() as usize;
        let end_slope = (half_ink[n] - half_ink[n - back]) / (back as f64 * TABLE_STEP);
        BandCalibration {
            half_ink,
            end_slope,
        }
    }

    /// Band half-extent `a` for half-width `w`, and `da/dw`. `w ≤ 0` gives an invisible band.
    pub fn extent(&self, w: f64) -> (f64, f64) {
        if w <= 0.0 {
            return (0.0, 0.0);
        }
        let hi = &self.half_ink;
        let top = *hi.last().unwrap_or(&0.0);
        if w >= top {
            return (TABLE_MAX + (w - top) / self.end_slope, 1.0 / self.end_slope);
        }
        let i = hi.partition_point(|&v| v <= w).max(1);
        let (w0, w1) = (hi[i - 1], hi[i]);
        let slope = TABLE_STEP / (w1 - w0);
        (((i - 1) as f64 + (w - w0) / (w1 - w0)) * TABLE_STEP, slope)
    }
}

/// Ink laid across a straight horizontal band of half-extent `a`: `∫ (1 - T(y)) dy`, with
/// `T` averaged along the band over one sample period. Uses the renderers' exact model.
pub fn band_ink(a: f64) -> f64 {
    let rows = rows_for(a);
    let h = 2.0 * a / rows as f64;
    let along = ALONG_PITCH_MAX;
    let sigma = sigma_for(a).0;
    let o = (1.0 - (-mass_coeff(along, sigma) * h).exp()).min(ALPHA_MAX);
    let reach = BOX_SIGMAS * sigma;
    let inv2s2 = 1.0 / (2.0 * sigma * sigma);
    // Neighbouring samples along the band that can reach a point.
    let k_max = (reach / along).ceil() as i64 + 1;
    const X_STEPS: usize = 8;
    let dy = 1.0 / 64.0;
    let y_max = a + reach + dy;
    let ny = (y_max / dy).ceil() as usize;
    let mut total = 0.0;
    // The band is symmetric about its centre line: integrate y ≥ 0 and double.
    for iy in 0..ny {
        let y = (iy as f64 + 0.5) * dy;
        let mut t_mean = 0.0;
        for ix in 0..X_STEPS {
            let x = (ix as f64 + 0.5) / X_STEPS as f64 * along;
            let mut t = 1.0;
            for r in 0..rows {
                let yr = a * row_offset(r, rows);
                let ddy = y - yr;
                if ddy.abs() > reach {
                    continue;
                }
                let ey = (-ddy * ddy * inv2s2).exp();
                for k in -k_max..=k_max {
                    let ddx = x - k as f64 * along;
                    if ddx.abs() > reach {
                        continue;
                    }
                    t *= 1.0 - o * ey * (-ddx * ddx * inv2s2).exp();
                }
            }
            t_mean += t;
        }
        total += (1.0 - t_mean / X_STEPS as f64) * dy;
    }
    2.0 * total
}

#[cfg(test)]
mod tests {
    use super::*;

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
        // Wide strokes: the band stops short of the edge by a constant amount.
        let (a9, _) = cal.extent(9.0);
        let (a12, s12) = cal.extent(12.0);
        assert!((a12 - a9 - 3.0 * s12).abs() < 1e-9 && (s12 - 1.0).abs() < 0.01);
        assert_eq!(cal.extent(0.0), (0.0, 0.0));
    }
}
