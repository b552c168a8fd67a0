//! Raster metrics: PSNR, SSIM, the raster Chamfer distance, and grey loading as the benchmark.
//!
//! Owns the benchmark's image definitions (`score.py` `psnr`, `ssim`, `chamfer_raster` and
//! `common.py` `load_gray`), on grey images in [0, 1] (1 = white):
//! * [`psnr`]: `10 log10(1 / MSE)`, 100 dB when `MSE ≤ 1e-10`, capped at 100 dB.
//! * [`ssim`]: scikit-image's `structural_similarity(a, b, data_range=1)` with its defaults:
//!   7×7 uniform window, `K1 = 0.01`, `K2 = 0.03`, sample covariance (`N / (N - 1)` with
//!   `N = 49`), and the mean of the SSIM map with a border of 3 px cropped (so the window never
//!   leaves the image and the filter's border mode does not matter).
//! * [`chamfer_raster`]: DeepSketch-style: pixels darker than 0.75 are ink in both images,
//!   `½ (mean over A of the distance to B + mean over B of the distance to A) / long edge × 1e3`,
//!   distances between pixel centres by an exact Euclidean distance transform (scipy's
//!   `distance_transform_edt`).
//! * [`gray_from_image`]: Pillow's `convert("L")` (`(19595 R + 38470 G + 7471 B + 2^15) >> 16`)
//!   after alpha is composited on white with Pillow's integer `alpha_composite`, then `/ 255` in
//!   `f32`, so the input PNGs get the same values as in Python.
//!
//! Algorithm: SSIM box means come from summed-area tables in `f64`; the transform is the
//! separable squared-distance transform of Felzenszwalb and Huttenlocher in `f64`.
//!
//! Limits: scikit-image computes SSIM in `f32` for `f32` input; we use `f64`, which moves the
//! result by up to 3e-5 (textured bench images; 3e-7 on clean ones). Images smaller than
//! 7 px a side have no SSIM (scikit-image raises).
//! Pillow details outside 8-bit images are not copied: 16-bit images are reduced to 8 bits by
//! rounding `v / 257` (Pillow clips them), and a grey PNG with a transparent colour is
//! composited on white (Pillow ignores that transparency).

use super::MetricsError;
use crate::engine::render::GrayImage;
use image::DynamicImage;

/// Grey level below which a pixel is ink for [`chamfer_raster`].
pub const INK_THRESHOLD: f32 = 0.75;
/// PSNR of identical images (and the cap), in dB.
pub const PSNR_CAP_DB: f64 = 100.0;
/// Side of the SSIM window.
pub const SSIM_WINDOW: usize = 7;

fn check_same_size(a: &GrayImage, b: &GrayImage) -> Result<(), MetricsError> {
    let n = a.width as usize * a.height as usize;
    if a.width != b.width || a.height != b.height || a.data.len() != n || b.data.len() != n {
        return Err(MetricsError::SizeMismatch {
            a: (a.width, a.height),
            b: (b.width, b.height),
        });
    }
    Ok(())
}

/// Mean squared difference of two images of the same size.
pub fn mse(a: &GrayImage, b: &GrayImage) -> Result<f64, MetricsError> {
    check_same_size(a, b)?;
    let n = a.data.len().max(1) as f64;
    let sum: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| {
            let d = f64::from(x) - f64::from(y);
            d * d
        })
        .sum();
    Ok(sum / n)
}

/// PSNR in dB for grey range 1, capped at [`PSNR_CAP_DB`] (the cap also when `MSE ≤ 1e-10`).
pub fn psnr(a: &GrayImage, b: &GrayImage) -> Result<f64, MetricsError> {
    Ok(psnr_from_mse(mse(a, b)?))
}

/// PSNR in dB of a mean squared error (grey range 1), as [`psnr`].
pub fn psnr_from_mse(mse: f64) -> f64 {
    if mse <= 1e-10 {
        PSNR_CAP_DB
    } else {
        (10.0 * (1.0 / mse).log10()).min(PSNR_CAP_DB)
    }
}

/// Summed-area table with a zero first row and column: `(w + 1) × (h + 1)`.
fn integral(w: usize, h: usize, f: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut s = vec![0.0; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            row += f(y * w + x);
            s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + row;
        }
    }
    s
}

/// Structural similarity with scikit-image's defaults for `data_range = 1` (module doc).
pub fn ssim(a: &GrayImage, b: &GrayImage) -> Result<f64, MetricsError> {
    check_same_size(a, b)?;
    let (w, h) = (a.width as usize, a.height as usize);
    let win = SSIM_WINDOW;
    if w < win || h < win {
        return Err(MetricsError::TooSmall {
            width: a.width,
            height: a.height,
            min: win as u32,
        });
    }
    let (x, y) = (&a.data, &b.data);
    let v = |d: &[f32], i: usize| f64::from(d[i]);
    let sx = integral(w, h, |i| v(x, i));
    let sy = integral(w, h, |i| v(y, i));
    let sxx = integral(w, h, |i| v(x, i) * v(x, i));
    let syy = integral(w, h, |i| v(y, i) * v(y, i));
    let sxy = integral(w, h, |i| v(x, i) * v(y, i));
    let np = (win * win) as f64;
    let cov_norm = np / (np - 1.0);
    let (c1, c2) = ((0.01f64).powi(2), (0.03f64).powi(2));
    let stride = w + 1;
    let box_mean = |s: &[f64], x0: usize, y0: usize| {
        let (x1, y1) = (x0 + win, y0 + win);
        (s[y1 * stride + x1] - s[y0 * stride + x1] - s[y1 * stride + x0] + s[y0 * stride + x0]) / np
    };
    let mut total = 0.0;
    // Centres (cx, cy) with the whole window inside: the map cropped by `pad`.
    for y0 in 0..=(h - win) {
        for x0 in 0..=(w - win) {
            let ux = box_mean(&sx, x0, y0);
            let uy = box_mean(&sy, x0, y0);
            let vx = cov_norm * (box_mean(&sxx, x0, y0) - ux * ux);
            let vy = cov_norm * (box_mean(&syy, x0, y0) - uy * uy);
            let vxy = cov_norm * (box_mean(&sxy, x0, y0) - ux * uy);
            let a1 = 2.0 * ux * uy + c1;
            let a2 = 2.0 * vxy + c2;
            let b1 = ux * ux + uy * uy + c1;
            let b2 = vx + vy + c2;
            total += (a1 * a2) / (b1 * b2);
        }
    }
    let n = ((w - win + 1) * (h - win + 1)) as f64;
    Ok(total / n)
}

/// Ink mask: `true` where the grey level is below [`INK_THRESHOLD`].
pub fn ink_mask(img: &GrayImage) -> Vec<bool> {
    img.data.iter().map(|&v| v < INK_THRESHOLD).collect()
}

/// Euclidean distance from every pixel centre to the nearest `true` pixel of `mask`
/// (`width × height`, row major): 0 on `true` pixels, `+∞` everywhere when there is none.
/// Only pixels inside the image count (scipy's `distance_transform_edt(~mask)`).
pub fn distance_to(mask: &[bool], width: usize, height: usize) -> Vec<f64> {
    let n = width * height;
    if mask.len() != n || n == 0 {
        return Vec::new();
    }
    let mut f = vec![0.0f64; n];
    // Columns, then rows, each a 1-D squared transform of the previous pass.
    let mut col = vec![0.0; height];
    let mut out = vec![0.0; height.max(width)];
    let mut scratch = Scratch::new(height.max(width));
    for x in 0..width {
        for y in 0..height {
            col[y] = if mask[y * width + x] {
                0.0
            } else {
                f64::INFINITY
            };
        }
        dt_1d(&col, &mut out[..height], &mut scratch);
        for y in 0..height {
            f[y * width + x] = out[y];
        }
    }
    let mut row = vec![0.0; width];
    for y in 0..height {
        row.copy_from_slice(&f[y * width..(y + 1) * width]);
        dt_1d(&row, &mut out[..width], &mut scratch);
        for x in 0..width {
            f[y * width + x] = out[x].sqrt();
        }
    }
    f
}

struct Scratch {
    v: Vec<usize>,
    z: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Scratch {
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }
}

/// 1-D squared distance transform `d(q) = min_p (q - p)² + f(p)` (Felzenszwalb-Huttenlocher),
/// over the finite entries of `f`; all `+∞` when none is finite.
fn dt_1d(f: &[f64], d: &mut [f64], s: &mut Scratch) {
    let n = f.len();
    let mut k: usize = 0;
    let mut any = false;
    for q in 0..n {
        if !f[q].is_finite() {
            continue;
        }
        if !any {
            any = true;
            s.v[0] = q;
            s.z[0] = f64::NEG_INFINITY;
            s.z[1] = f64::INFINITY;
            continue;
        }
        let qf = q as f64;
        loop {
            let p = s.v[k];
            let pf = p as f64;
            let inter = ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf));
            if inter <= s.z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if inter <= s.z[k] {
                // k == 0 and z[0] is -inf: cannot happen, kept for safety.
                s.v[0] = q;
                s.z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            s.v[k] = q;
            s.z[k] = inter;
            s.z[k + 1] = f64::INFINITY;
            break;
        }
    }
    if !any {
        d.iter_mut().for_each(|x| *x = f64::INFINITY);
        return;
    }
    let mut j = 0;
    for (q, out) in d.iter_mut().enumerate().take(n) {
        let qf = q as f64;
        while s.z[j + 1] < qf {
            j += 1;
        }
        let p = s.v[j];
        let dq = qf - p as f64;
        *out = dq * dq + f[p];
    }
}

/// DeepSketch-style raster Chamfer distance ×1e3 (module doc). `None` when either image has no
/// ink; the long edge is that of `gt`.
pub fn chamfer_raster(pred: &GrayImage, gt: &GrayImage) -> Result<Option<f64>, MetricsError> {
    check_same_size(pred, gt)?;
    let (w, h) = (gt.width as usize, gt.height as usize);
    let a = ink_mask(pred);
    let b = ink_mask(gt);
    if !a.iter().any(|&v| v) || !b.iter().any(|&v| v) {
        return Ok(None);
    }
    let dt_b = distance_to(&b, w, h);
    let dt_a = distance_to(&a, w, h);
    let mean_over = |mask: &[bool], dt: &[f64]| {
        let (mut s, mut n) = (0.0, 0usize);
        for (m, d) in mask.iter().zip(dt) {
            if *m {
                s += d;
                n += 1;
            }
        }
        s / n as f64
    };
    let long_edge = w.max(h) as f64;
    Ok(Some(
        0.5 * (mean_over(&a, &dt_b) + mean_over(&b, &dt_a)) / long_edge * 1e3,
    ))
}

/// Pillow's luma of 8-bit RGB: `(19595 R + 38470 G + 7471 B + 0x8000) >> 16`.
pub fn pil_luma(r: u8, g: u8, b: u8) -> u8 {
    ((u32::from(r) * 19595 + u32::from(g) * 38470 + u32::from(b) * 7471 + 0x8000) >> 16) as u8
}

/// Pillow's `alpha_composite` of one 8-bit channel `c` with alpha `a` over opaque white.
pub fn pil_over_white(c: u8, a: u8) -> u8 {
    const PB: u32 = 7;
    let (c, a) = (u32::from(c), u32::from(a));
    let blend = 255 * (255 - a);
    let outa255 = a * 255 + blend; // = 255 * 255: the destination is opaque
    let coef1 = a * 255 * 255 * (1 << PB) / outa255;
    let coef2 = 255 * (1 << PB) - coef1;
    let tmp = c * coef1 + 255 * coef2 + (0x80 << PB);
    ((((tmp >> 8) + tmp) >> 8) >> PB) as u8
}

/// A decoded image as the benchmark's `load_gray` sees it (module doc).
pub fn gray_from_image(img: &DynamicImage) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    let to_f = |v: u8| f32::from(v) / 255.0;
    let data: Vec<f32> = match img {
        DynamicImage::ImageLuma8(g) => g.as_raw().iter().map(|&v| to_f(v)).collect(),
        DynamicImage::ImageRgb8(rgb) => rgb
            .pixels()
            .map(|p| to_f(pil_luma(p[0], p[1], p[2])))
            .collect(),
        DynamicImage::ImageLumaA8(la) => la
            .pixels()
            .map(|p| to_f(pil_over_white(p[0], p[1])))
            .collect(),
        DynamicImage::ImageRgba8(rgba) => rgba.pixels().map(|p| to_f(rgba_gray(p.0))).collect(),
        other => {
            // 16-bit and float images: reduce to 8-bit RGBA first (v / 257, rounded).
            let rgba = other.to_rgba8();
            rgba.pixels().map(|p| to_f(rgba_gray(p.0))).collect()
        }
    };
    GrayImage {
        width: w,
        height: h,
        data,
    }
}

fn rgba_gray([r, g, b, a]: [u8; 4]) -> u8 {
    if a == 255 {
        pil_luma(r, g, b)
    } else {
        pil_luma(
            pil_over_white(r, a),
            pil_over_white(g, a),
            pil_over_white(b, a),
        )
    }
}

/// Decodes image bytes (PNG, JPEG, ...; the format from the content) as [`gray_from_image`].
pub fn load_gray(bytes: &[u8]) -> Result<GrayImage, MetricsError> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| MetricsError::Image(e.to_string()))?;
    let img = reader
        .decode()
        .map_err(|e| MetricsError::Image(e.to_string()))?;
    Ok(gray_from_image(&img))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> f32) -> GrayImage {
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                data.push(f(x, y));
            }
        }
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn psnr_of_known_mse() {
        let a = GrayImage::filled(10, 10, 1.0);
        // Every pixel off by 0.1: MSE 0.01 -> 20 dB.
        let b = GrayImage::filled(10, 10, 0.9);
        let p = psnr(&a, &b).unwrap();
        assert!((p - 20.0).abs() < 1e-5, "{p}");
        // One pixel of 100 fully wrong: MSE 0.01 -> 20 dB as well.
        let c = img(10, 10, |x, y| if (x, y) == (3, 4) { 0.0 } else { 1.0 });
        assert!((psnr(&a, &c).unwrap() - 20.0).abs() < 1e-9);
        assert_eq!(psnr(&a, &a).unwrap(), 100.0);
        assert_eq!(psnr_from_mse(1e-12), 100.0);
        assert!(matches!(
            psnr(&a, &GrayImage::filled(9, 10, 1.0)),
            Err(MetricsError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn ssim_identical_is_one_and_drops_with_noise() {
        let a = img(32, 24, |x, y| ((x * 7 + y * 13) % 17) as f32 / 16.0);
        assert!((ssim(&a, &a).unwrap() - 1.0).abs() < 1e-12);
        let b = img(32, 24, |x, y| {
            let v = ((x * 7 + y * 13) % 17) as f32 / 16.0;
            if (x + y) % 3 == 0 {
                1.0 - v
            } else {
                v
            }
        });
        let s = ssim(&a, &b).unwrap();
        assert!(s < 0.9 && s > -1.0, "{s}");
        assert!(matches!(
            ssim(
                &GrayImage::filled(6, 20, 1.0),
                &GrayImage::filled(6, 20, 1.0)
            ),
            Err(MetricsError::TooSmall { .. })
        ));
    }

    #[test]
    fn ssim_of_constant_images_by_hand() {
        // Constant images u and v: variances 0, SSIM = (2uv + C1) / (u² + v² + C1) · C2 / C2.
        let (u, v) = (1.0f32, 0.5f32);
        let s = ssim(&GrayImage::filled(9, 9, u), &GrayImage::filled(9, 9, v)).unwrap();
        let c1 = 1e-4;
        let want = (2.0 * 0.5 + c1) / (1.0 + 0.25 + c1);
        assert!((s - want).abs() < 1e-12, "{s} vs {want}");
    }

    #[test]
    fn ssim_matches_a_direct_window_sum() {
        // Brute-force the definition on a small image (sample covariance, cropped mean).
        let a = img(11, 9, |x, y| ((x * x + 3 * y) % 5) as f32 / 4.0);
        let b = img(11, 9, |x, y| ((x + 2 * y * y) % 7) as f32 / 6.0);
        let (w, h) = (11usize, 9usize);
        let mut total = 0.0;
        let mut n = 0.0;
        for cy in 3..h - 3 {
            for cx in 3..w - 3 {
                let mut px = Vec::new();
                for y in cy - 3..=cy + 3 {
                    for x in cx - 3..=cx + 3 {
                        px.push((f64::from(a.data[y * w + x]), f64::from(b.data[y * w + x])));
                    }
                }
                let m = px.len() as f64;
                let ux = px.iter().map(|p| p.0).sum::<f64>() / m;
                let uy = px.iter().map(|p| p.1).sum::<f64>() / m;
                let vx = px.iter().map(|p| (p.0 - ux).powi(2)).sum::<f64>() / (m - 1.0);
                let vy = px.iter().map(|p| (p.1 - uy).powi(2)).sum::<f64>() / (m - 1.0);
                let vxy = px.iter().map(|p| (p.0 - ux) * (p.1 - uy)).sum::<f64>() / (m - 1.0);
                let (c1, c2) = (1e-4, 9e-4);
                total += (2.0 * ux * uy + c1) * (2.0 * vxy + c2)
                    / ((ux * ux + uy * uy + c1) * (vx + vy + c2));
                n += 1.0;
            }
        }
        let s = ssim(&a, &b).unwrap();
        assert!((s - total / n).abs() < 1e-9, "{s} vs {}", total / n);
    }

    #[test]
    fn distance_transform_is_exact() {
        let (w, h) = (9usize, 7usize);
        let mut m = vec![false; w * h];
        m[2 * w + 1] = true;
        m[6 * w + 8] = true;
        let d = distance_to(&m, w, h);
        for y in 0..h {
            for x in 0..w {
                let d1 = ((x as f64 - 1.0).powi(2) + (y as f64 - 2.0).powi(2)).sqrt();
                let d2 = ((x as f64 - 8.0).powi(2) + (y as f64 - 6.0).powi(2)).sqrt();
                assert_eq!(d[y * w + x], d1.min(d2), "at ({x}, {y})");
            }
        }
        assert!(distance_to(&[false; 4], 2, 2)
            .iter()
            .all(|v| v.is_infinite()));
    }

    #[test]
    fn raster_chamfer_of_shifted_lines() {
        // A vertical ink line at x = 10 and one at x = 13 on 50×40: every ink pixel is 3 px from
        // the other line: cd = 3 / 50 × 1e3 = 60.
        let a = img(50, 40, |x, _| if x == 10 { 0.0 } else { 1.0 });
        let b = img(50, 40, |x, _| if x == 13 { 0.2 } else { 1.0 });
        let cd = chamfer_raster(&a, &b).unwrap().unwrap();
        assert!((cd - 60.0).abs() < 1e-9, "{cd}");
        assert_eq!(chamfer_raster(&a, &a).unwrap(), Some(0.0));
        // 0.75 is not ink (strictly darker counts).
        let light = img(50, 40, |x, _| if x == 13 { 0.75 } else { 1.0 });
        assert_eq!(chamfer_raster(&a, &light).unwrap(), None);
    }

    #[test]
    fn pillow_conversions() {
        // Values checked against Pillow 13 (convert("L"), alpha_composite over white).
        assert_eq!(pil_luma(255, 255, 255), 255);
        assert_eq!(pil_luma(255, 0, 0), 76);
        assert_eq!(pil_luma(0, 255, 0), 150);
        assert_eq!(pil_luma(0, 0, 255), 29);
        for v in 0..=255u8 {
            assert_eq!(pil_luma(v, v, v), v);
            assert_eq!(pil_over_white(v, 255), v);
            assert_eq!(pil_over_white(v, 0), 255);
        }
        assert_eq!(pil_over_white(0, 128), 127);
        assert_eq!(pil_over_white(0, 1), 254);
        let la = DynamicImage::ImageLumaA8(
            image::ImageBuffer::from_raw(2, 1, vec![0, 255, 0, 0]).unwrap(),
        );
        assert_eq!(gray_from_image(&la).data, vec![0.0, 1.0]);
    }
}
