//! The half-width polynomial of an initial stroke: half-width samples over normalised arc
//! length become the coefficients of [`crate::engine::stroke::Stroke::width`].
//!
//! Owns [`fit_width`] and the weighted least-squares polynomial behind it (`weighted_poly_fit`,
//! which the stroke joins of `crate::engine::fit::edit` use too). Both are re-exported from
//! [`super::spline_fit`].
//!
//! Algorithm. The median is the constant fit, and the answer when the samples are nearly
//! constant ([`WIDTH_CONSTANT_SPREAD`]). Otherwise every degree up to the cap is fitted by
//! iteratively reweighted least squares (plain, then Huber, then Tukey bisquare weights, on a
//! robust scale from the median absolute residual), each solve a Householder QR of the
//! weighted Vandermonde matrix, and the lowest degree whose trimmed RMS residual is within
//! [`WIDTH_FIT_TOLERANCE_PX`] of the best degree's wins: a few outliers, such as junction blobs
//! at the ends, do not bend it.
//!
//! Limits. No degree above [`MAX_WIDTH_DEGREE`] or at or above the number of distinct abscissae
//! is fitted, and a degree whose system is singular ends the search there. The abscissae are
//! those of the path the samples were taken on (normally
//! [`super::spline_fit::polyline_arclen`] of the skeleton path), not of the fitted spline.

/// Half-width (px) returned by [`fit_width`] when it has no finite sample.
pub const FALLBACK_HALF_WIDTH_PX: f64 = 0.5;

/// [`fit_width`] returns the median when (q90 − q10) / median of the samples is below this.
pub const WIDTH_CONSTANT_SPREAD: f64 = 0.25;

/// [`fit_width`] takes the lowest degree whose trimmed RMS residual is within this many px of
/// the best residual over all degrees up to the maximum.
pub const WIDTH_FIT_TOLERANCE_PX: f64 = 0.1;

/// Highest polynomial degree [`fit_width`] will fit, whatever is asked.
pub const MAX_WIDTH_DEGREE: usize = 8;

/// Fraction of the largest residuals ignored by the width-fit quality measure.
const WIDTH_TRIM_FRACTION: f64 = 0.1;

/// Floor (px) on the robust residual scale of the width fit.
const WIDTH_SCALE_FLOOR_PX: f64 = 0.05;

/// Huber IRLS rounds, then Tukey bisquare rounds, of the width fit.
const HUBER_ITERATIONS: usize = 10;
const BISQUARE_ITERATIONS: usize = 4;

/// Huber and Tukey bisquare tuning constants (in robust standard deviations).
const HUBER_K: f64 = 1.345;
const BISQUARE_C: f64 = 4.685;

/// Least-squares polynomial `Σ a_k T^k` of half-width over normalised arc length.
///
/// `arclen_t[i]` (normally from [`super::spline_fit::polyline_arclen`]) and `half_widths[i]`
/// are one sample; pairs with a non-finite member are skipped and the longer slice is cut to
/// the shorter. Returns the median (degree 0) when `max_degree` is 0 or the samples are nearly
/// constant (relative spread below [`WIDTH_CONSTANT_SPREAD`]); otherwise the lowest degree ≤
/// `max_degree` (and ≤ [`MAX_WIDTH_DEGREE`], and below the number of distinct abscissae) whose
/// trimmed RMS residual is within [`WIDTH_FIT_TOLERANCE_PX`] of the best degree's, fitted
/// robustly (Huber then Tukey bisquare reweighting) so that a few outliers, such as junction
/// blobs at the ends, do not bend it. Never empty, always finite; [`FALLBACK_HALF_WIDTH_PX`]
/// without samples.
pub fn fit_width(arclen_t: &[f64], half_widths: &[f64], max_degree: usize) -> Vec<f64> {
    let (ts, ws): (Vec<f64>, Vec<f64>) = arclen_t
        .iter()
        .zip(half_widths)
        .filter(|(t, w)| t.is_finite() && w.is_finite())
        .map(|(&t, &w)| (t, w))
        .unzip();
    if ws.is_empty() {
        return vec![FALLBACK_HALF_WIDTH_PX];
    }
    let med = median(&ws);
    if !med.is_finite() {
        return vec![FALLBACK_HALF_WIDTH_PX];
    }
    if max_degree == 0 {
        return vec![med];
    }
    let spread = quantile(&ws, 0.9) - quantile(&ws, 0.1);
    if spread / med.abs().max(WIDTH_SCALE_FLOOR_PX) < WIDTH_CONSTANT_SPREAD {
        return vec![med];
    }
    let max_deg = max_degree
        .min(MAX_WIDTH_DEGREE)
        .min(distinct_count(&ts).saturating_sub(1));
    let mut fits: Vec<(Vec<f64>, f64)> = vec![(vec![med], trimmed_rms(&ts, &ws, &[med]))];
    for deg in 1..=max_deg {
        match robust_poly_fit(&ts, &ws, deg) {
            Some(c) => {
                let q = trimmed_rms(&ts, &ws, &c);
                if q.is_finite() {
                    fits.push((c, q));
                }
            }
            None => break,
        }
    }
    let best = fits.iter().map(|f| f.1).fold(f64::INFINITY, f64::min);
    fits.into_iter()
        .find(|f| f.1 <= best + WIDTH_FIT_TOLERANCE_PX)
        .map(|f| f.0)
        .unwrap_or_else(|| vec![med])
}

/// Median (mean of the two middle values for an even count). `xs` must be non-empty.
fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Linearly interpolated quantile `q ∈ [0, 1]`. `xs` must be non-empty.
fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = (x.floor() as usize).min(v.len() - 1);
    let j = (i + 1).min(v.len() - 1);
    v[i] + (x - i as f64) * (v[j] - v[i])
}

/// Number of distinct values.
fn distinct_count(xs: &[f64]) -> usize {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v.len()
}

fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &a| acc * x + a)
}

/// RMS residual after dropping the largest [`WIDTH_TRIM_FRACTION`] of the residuals.
fn trimmed_rms(ts: &[f64], ws: &[f64], c: &[f64]) -> f64 {
    let mut r2: Vec<f64> = ts
        .iter()
        .zip(ws)
        .map(|(&t, &w)| (poly(c, t) - w).powi(2))
        .collect();
    r2.sort_by(f64::total_cmp);
    let keep = ((r2.len() as f64 * (1.0 - WIDTH_TRIM_FRACTION)).ceil() as usize).clamp(1, r2.len());
    (r2[..keep].iter().sum::<f64>() / keep as f64).sqrt()
}

/// Robust scale of residuals: 1.4826 × median absolute residual, floored.
fn robust_scale(res: &[f64]) -> f64 {
    let abs: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    (1.4826 * median(&abs)).max(WIDTH_SCALE_FLOOR_PX)
}

/// Degree-`deg` polynomial by iteratively reweighted least squares: plain, then Huber, then
/// Tukey bisquare weights. `None` when the system is singular from the start.
fn robust_poly_fit(ts: &[f64], ws: &[f64], deg: usize) -> Option<Vec<f64>> {
    let mut weights = vec![1.0; ts.len()];
    let mut c = weighted_poly_fit(ts, ws, &weights, deg)?;
    for it in 0..HUBER_ITERATIONS + BISQUARE_ITERATIONS {
        let res: Vec<f64> = ts.iter().zip(ws).map(|(&t, &w)| w - poly(&c, t)).collect();
        let s = robust_scale(&res);
        for (wt, r) in weights.iter_mut().zip(&res) {
            *wt = if it < HUBER_ITERATIONS {
                let k = HUBER_K * s;
                if r.abs() <= k {
                    1.0
                } else {
                    k / r.abs()
                }
            } else {
                let u = r / (BISQUARE_C * s);
                if u.abs() < 1.0 {
                    (1.0 - u * u).powi(2)
                } else {
                    0.0
                }
            };
        }
        match weighted_poly_fit(ts, ws, &weights, deg) {
            Some(next) => c = next,
            None => break,
        }
    }
    Some(c)
}

/// Weighted least-squares polynomial by Householder QR of the Vandermonde matrix.
pub(crate) fn weighted_poly_fit(
    ts: &[f64],
    ws: &[f64],
    weights: &[f64],
    deg: usize,
) -> Option<Vec<f64>> {
    let m = ts.len();
    let n = deg + 1;
    if m < n {
        return None;
    }
    // Column-major matrix of sqrt(w) * t^k, right-hand side sqrt(w) * y.
    let mut a: Vec<Vec<f64>> = (0..n)
        .map(|k| {
            ts.iter()
                .zip(weights)
                .map(|(&t, &w)| w.sqrt() * t.powi(k as i32))
                .collect()
        })
        .collect();
    let mut b: Vec<f64> = ws
        .iter()
        .zip(weights)
        .map(|(&y, &w)| w.sqrt() * y)
        .collect();
    for k in 0..n {
        let norm = a[k][k..].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 1e-300 {
            return None;
        }
        let alpha = if a[k][k] > 0.0 { -norm } else { norm };
        let mut v: Vec<f64> = a[k][k..].to_vec();
        v[0] -= alpha;
        let vn2: f64 = v.iter().map(|x| x * x).sum();
        if vn2 > 0.0 {
            for col in a.iter_mut().skip(k) {
                let s: f64 = v.iter().zip(&col[k..]).map(|(x, y)| x * y).sum();
                let f = 2.0 * s / vn2;
                for (cv, vv) in col[k..].iter_mut().zip(&v) {
                    *cv -= f * vv;
                }
            }
            let s: f64 = v.iter().zip(&b[k..]).map(|(x, y)| x * y).sum();
            let f = 2.0 * s / vn2;
            for (bv, vv) in b[k..].iter_mut().zip(&v) {
                *bv -= f * vv;
            }
        }
    }
    let rmax = (0..n).map(|k| a[k][k].abs()).fold(0.0, f64::max);
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let diag = a[row][row].abs();
        if diag.is_nan() || diag <= 1e-10 * rmax {
            return None;
        }
        let mut s = b[row];
        for col in row + 1..n {
            s -= a[col][row] * x[col];
        }
        x[row] = s / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic uniform noise in [-1, 1].
    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn max_err(c: &[f64], f: impl Fn(f64) -> f64) -> f64 {
        (0..=100)
            .map(|k| k as f64 / 100.0)
            .map(|t| (poly(c, t) - f(t)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn fit_width_recovers_a_constant() {
        let mut seed = 7;
        let n = 120;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let mut w: Vec<f64> = (0..n).map(|_| 2.5 + 0.3 * noise(&mut seed)).collect();
        // Junction blobs at both ends.
        for i in [0, 1, 2, n - 3, n - 2, n - 1] {
            w[i] = 6.0;
        }
        let c = fit_width(&t, &w, 3);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(max_err(&c, |_| 2.5) <= 0.2, "{c:?}");
        // Thin strokes: the same absolute noise is a large relative spread.
        let w: Vec<f64> = (0..n).map(|_| 0.8 + 0.3 * noise(&mut seed)).collect();
        let c = fit_width(&t, &w, 3);
        assert!(max_err(&c, |_| 0.8) <= 0.2, "{c:?}");
    }

    #[test]
    fn fit_width_recovers_a_taper() {
        let mut seed = 11;
        let n = 150;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let mut w: Vec<f64> = t
            .iter()
            .map(|&x| 1.0 + 3.0 * x + 0.3 * noise(&mut seed))
            .collect();
        for i in [0, 1, 2, n - 3, n - 2, n - 1] {
            w[i] += 3.0;
        }
        let c = fit_width(&t, &w, 4);
        assert!(c.len() >= 2, "{c:?}");
        assert!(max_err(&c, |x| 1.0 + 3.0 * x) <= 0.2, "{c:?}");
        // Exact samples give the exact line.
        let exact: Vec<f64> = t.iter().map(|&x| 1.0 + 3.0 * x).collect();
        let c = fit_width(&t, &exact, 4);
        assert_eq!(c.len(), 2, "{c:?}");
        assert!(max_err(&c, |x| 1.0 + 3.0 * x) <= 1e-9, "{c:?}");
    }

    #[test]
    fn fit_width_degenerate_inputs() {
        assert_eq!(fit_width(&[], &[], 3), vec![FALLBACK_HALF_WIDTH_PX]);
        assert_eq!(
            fit_width(&[f64::NAN], &[1.0], 3),
            vec![FALLBACK_HALF_WIDTH_PX]
        );
        assert_eq!(fit_width(&[0.0, 1.0, 0.5], &[1.0, 3.0, 2.0], 0), vec![2.0]);
        assert_eq!(fit_width(&[0.5, 0.5, 0.5], &[1.0, 3.0, 2.0], 4), vec![2.0]);
        for c in [
            fit_width(&[0.0, 1.0], &[1.0, 3.0, 9.0], 5),
            fit_width(&[0.0, 1.0, f64::INFINITY], &[1.0, 3.0, 2.0], 5),
            fit_width(&[0.0, 0.5, 1.0], &[1e300, -1e300, 1e300], 5),
            fit_width(&[0.0, 0.0, 1.0, 1.0], &[0.0, 0.0, 0.0, 0.0], 5),
        ] {
            assert!(!c.is_empty() && c.iter().all(|v| v.is_finite()), "{c:?}");
        }
    }
}
