//! Euclidean distance transform of an ink [`Mask`], and bilinear sampling of it.
//!
//! Owns the exact distance from every ink pixel to the background, which the later stages read
//! as the local stroke half-width (on the skeleton) and as a ridge to follow.
//!
//! Algorithm: the separable squared Euclidean distance transform of Felzenszwalb and
//! Huttenlocher. A column pass finds each pixel's vertical distance to the nearest background
//! pixel of its column (two sweeps over the rows); a row pass takes, for each pixel, the lower
//! envelope of the parabolas `g(x')² + (x - x')²` of its row. Both passes are O(n); all
//! arithmetic is on integers (envelope breakpoints are compared as exact fractions), so the
//! squared distances are exact.
//!
//! Conventions and limits: distances are between pixel centres, pixels outside the image count
//! as background, and background pixels get 0. So an isolated ink pixel has distance 1, and for
//! a clean stroke whose mask is `W` px wide the maximum on its centreline is about `W/2 + 0.5`:
//! the stroke's half-width is about `dt - 0.5`. The transform is a pixel-grid measure: on a
//! diagonal or curved stroke it is only as accurate as the mask's staircase edge (about ±0.5 px).

use super::Mask;

/// The distance from each pixel centre of `mask` to the nearest background pixel centre, row
/// major (`width * height` values): 0 on background, at least 1 on ink. Pixels outside the
/// image count as background, so ink touching the border is at most 1 from the background
/// there.
///
/// For a clean stroke of full width `W` (its mask about `W` px wide) the maximum on the
/// centreline is about `W/2 + 0.5` (centre-to-centre distance), so the half-width is about
/// `dt - 0.5`.
///
/// A mask whose `data` does not hold `width * height` entries gives an empty vector.
pub fn distance_transform(mask: &Mask) -> Vec<f32> {
    squared_distance_transform(mask)
        .into_iter()
        .map(|d2| (d2 as f64).sqrt() as f32)
        .collect()
}

/// Samples `dt` (a row-major `width × height` field such as [`distance_transform`]'s output)
/// bilinearly at the real position `(x, y)`, with pixel centres at `i + 0.5`. Positions outside
/// the image are clamped to the nearest border pixel centre. Returns 0 when the field is empty
/// or shorter than `width * height`, or when `x` or `y` is NaN.
pub fn dt_at(dt: &[f32], width: u32, height: u32, x: f64, y: f64) -> f32 {
    let (w, h) = (width as usize, height as usize);
    let Some(n) = w.checked_mul(h) else {
        return 0.0;
    };
    if n == 0 || dt.len() < n || x.is_nan() || y.is_nan() {
        return 0.0;
    }
    let axis = |p: f64, len: usize| -> (usize, usize, f64) {
        let f = (p - 0.5).clamp(0.0, (len - 1) as f64);
        let i0 = (f.floor() as usize).min(len - 1);
        let i1 = (i0 + 1).min(len - 1);
        (i0, i1, f - i0 as f64)
    };
    let (x0, x1, tx) = axis(x, w);
    let (y0, y1, ty) = axis(y, h);
    let at = |xi: usize, yi: usize| dt[yi * w + xi] as f64;
    let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    (top * (1.0 - ty) + bottom * ty) as f32
}

/// The exact squared distances behind [`distance_transform`] (same layout and conventions).
fn squared_distance_transform(mask: &Mask) -> Vec<u64> {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let Some(n) = w.checked_mul(h) else {
        return Vec::new();
    };
    if n == 0 || mask.data.len() != n {
        return Vec::new();
    }

    // Column pass (done row by row, cache friendly): distance to the nearest background pixel
    // of the column, with background at y = -1 and y = h (outside the image).
    let mut g = vec![0u64; n];
    for y in 0..h {
        let (done, rest) = g.split_at_mut(y * w);
        let above = if y > 0 { &done[(y - 1) * w..] } else { &[][..] };
        for (x, (out, &ink)) in rest[..w]
            .iter_mut()
            .zip(&mask.data[y * w..(y + 1) * w])
            .enumerate()
        {
            *out = if ink {
                above.get(x).copied().unwrap_or(0) + 1
            } else {
                0
            };
        }
    }
    for y in (0..h).rev() {
        let (row, below) = g.split_at_mut((y + 1) * w);
        let row = &mut row[y * w..];
        for (x, out) in row.iter_mut().enumerate() {
            let down = if y + 1 < h { below[x] + 1 } else { 1 };
            *out = (*out).min(down);
        }
    }
    for d in g.iter_mut() {
        *d *= *d;
    }

    // Row pass: lower envelope of parabolas over the row padded with background at x = -1 and
    // x = w (their column-pass value is 0).
    let mut f = vec![0u64; w + 2];
    let mut env = vec![0u64; w + 2];
    let mut v = Vec::with_capacity(w + 2);
    let mut z = Vec::with_capacity(w + 2);
    for row in g.chunks_exact_mut(w) {
        f[1..=w].copy_from_slice(row);
        lower_envelope(&f, &mut env, &mut v, &mut z);
        row.copy_from_slice(&env[1..=w]);
    }
    g
}

/// The 1-D squared distance transform of a sampled function `f` (Felzenszwalb-Huttenlocher):
/// `out[q] = min_p f[p] + (q - p)²`. `v` and `z` are scratch buffers: the envelope's parabola
/// apexes and the breakpoints between consecutive parabolas, kept as exact fractions
/// `(numerator, positive denominator)`.
fn lower_envelope(f: &[u64], out: &mut [u64], v: &mut Vec<usize>, z: &mut Vec<(i128, i128)>) {
    let n = f.len();
    v.clear();
    z.clear();
    if n == 0 {
        return;
    }
    v.push(0);
    for q in 1..n {
        let fq = f[q] as i128 + (q as i128) * (q as i128);
        loop {
            let p = v[v.len() - 1];
            let num = fq - (f[p] as i128 + (p as i128) * (p as i128));
            let den = 2 * (q as i128 - p as i128);
            // The new parabola overtakes v.last at num/den; if that is at or before where
            // v.last itself took over, v.last is never the minimum.
            if let Some(&(zn, zd)) = z.last() {
                if num * zd <= zn * den {
                    v.pop();
                    z.pop();
                    continue;
                }
            }
            v.push(q);
            z.push((num, den));
            break;
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate().take(n) {
        let qi = q as i128;
        while k < z.len() && z[k].0 < qi * z[k].1 {
            k += 1;
        }
        let p = v[k];
        let d = qi - p as i128;
        *o = (f[p] as i128 + d * d) as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::engine::init::test_rng::Rng;

    fn random_mask(w: u32, h: u32, density: f64, rng: &mut Rng) -> Mask {
        let mut m = Mask::new(w, h);
        for v in m.data.iter_mut() {
            *v = rng.unit() < density;
        }
        m
    }

    /// Brute force: min over background pixels inside, and over the nearest outside pixel.
    fn brute_force(mask: &Mask) -> Vec<u64> {
        let (w, h) = (mask.width as i64, mask.height as i64);
        let mut out = vec![0u64; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                if !mask.get(x, y) {
                    continue;
                }
                let mut best = [(x + 1), (w - x), (y + 1), (h - y)]
                    .iter()
                    .map(|d| (d * d) as u64)
                    .min()
                    .unwrap();
                for yy in 0..h {
                    for xx in 0..w {
                        if !mask.get(xx, yy) {
                            let d = ((xx - x) * (xx - x) + (yy - y) * (yy - y)) as u64;
                            best = best.min(d);
                        }
                    }
                }
                out[(y * w + x) as usize] = best;
            }
        }
        out
    }

    #[test]
    fn matches_brute_force_on_random_masks() {
        let mut rng = Rng::new(7);
        let sizes = [
            (1, 1),
            (1, 9),
            (9, 1),
            (2, 2),
            (13, 9),
            (32, 17),
            (17, 40),
            (40, 40),
        ];
        for &(w, h) in &sizes {
            for &density in &[0.3, 0.7, 0.9, 0.97, 1.0] {
                let m = random_mask(w, h, density, &mut rng);
                let fast = squared_distance_transform(&m);
                let slow = brute_force(&m);
                assert_eq!(fast, slow, "{w}x{h} density {density}");
                let dt = distance_transform(&m);
                for (d, s) in dt.iter().zip(&slow) {
                    assert_eq!((*d as f64 * *d as f64).round() as u64, *s);
                }
            }
        }
    }

    #[test]
    fn clean_stroke_centreline_is_half_width_plus_half() {
        // A horizontal band 5 px tall, long: centreline distance is 3 = 5/2 + 0.5.
        let mut m = Mask::new(60, 20);
        for y in 8..13 {
            for x in 0..60 {
                m.set(x, y, true);
            }
        }
        let dt = distance_transform(&m);
        let max = dt.iter().cloned().fold(0.0f32, f32::max);
        assert_eq!(max, 3.0);
        assert_eq!(dt[10 * 60 + 30], 3.0);
        assert_eq!(dt[8 * 60 + 30], 1.0);
        assert_eq!(dt[7 * 60 + 30], 0.0);
    }

    #[test]
    fn edge_cases_do_not_panic() {
        assert!(distance_transform(&Mask::new(0, 0)).is_empty());
        assert!(distance_transform(&Mask::new(0, 5)).is_empty());
        assert!(distance_transform(&Mask::new(5, 0)).is_empty());
        let mut one = Mask::new(1, 1);
        assert_eq!(distance_transform(&one), vec![0.0]);
        one.set(0, 0, true);
        assert_eq!(distance_transform(&one), vec![1.0]);
        // All ink: the distance to the outside.
        let mut all = Mask::new(7, 5);
        all.data.iter_mut().for_each(|v| *v = true);
        let dt = distance_transform(&all);
        assert_eq!(dt[2 * 7 + 3], 3.0);
        assert_eq!(dt[0], 1.0);
        assert_eq!(squared_distance_transform(&all), brute_force(&all));
        // Inconsistent data length.
        let bad = Mask {
            width: 4,
            height: 4,
            data: vec![true; 3],
        };
        assert!(distance_transform(&bad).is_empty());
    }

    #[test]
    fn bilinear_sampling() {
        let dt = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]; // 3 x 2
        assert_eq!(dt_at(&dt, 3, 2, 0.5, 0.5), 0.0);
        assert_eq!(dt_at(&dt, 3, 2, 1.5, 1.5), 4.0);
        assert_eq!(dt_at(&dt, 3, 2, 1.0, 0.5), 0.5);
        assert_eq!(dt_at(&dt, 3, 2, 1.0, 1.0), 2.0);
        // Clamped outside.
        assert_eq!(dt_at(&dt, 3, 2, -10.0, -10.0), 0.0);
        assert_eq!(dt_at(&dt, 3, 2, 100.0, 100.0), 5.0);
        assert_eq!(dt_at(&dt, 3, 2, f64::INFINITY, f64::NEG_INFINITY), 2.0);
        // Degenerate inputs.
        assert_eq!(dt_at(&dt, 3, 2, f64::NAN, 1.0), 0.0);
        assert_eq!(dt_at(&[], 0, 0, 1.0, 1.0), 0.0);
        assert_eq!(dt_at(&dt, 4, 4, 1.0, 1.0), 0.0);
        assert_eq!(dt_at(&[2.5], 1, 1, 7.0, -3.0), 2.5);
    }
}
