//! The working resolution of a large drawing: how many times to halve a scan before it is
//! initialised and fitted ([`working_levels`]), from its size and the width of its thin strokes
//! ([`thin_width`]).
//!
//! A scan at 300-600 dpi draws the same strokes with more pixels. Halving it until it holds
//! about [`WORK_PIXELS`] makes the initialisation and the fit see about what they see in a
//! drawing of ordinary size, so a higher resolution neither multiplies the strokes nor the time;
//! the pipeline then refines the strokes at full resolution with their topology frozen. A scan
//! whose thin strokes would fall under [`MIN_WORK_WIDTH_PX`] is halved less, so no stroke
//! vanishes from the working image.
//!
//! Limits: levels are powers of two (the drawing scales back exactly), at most [`MAX_LEVELS`];
//! the width estimate reads axis runs of ink, which overstates diagonal strokes by up to √2 and
//! understates broken (dry-brush) ink, so it errs towards halving less.

use super::binarize::Levels;
use crate::engine::render::GrayImage;

/// Pixels a drawing may keep without being halved (1024 × 1024).
pub const WORK_PIXELS: u64 = 1 << 20;

/// Thinnest stroke width, px, that halving may leave at [`THIN_QUANTILE`] of the ink.
pub const MIN_WORK_WIDTH_PX: f64 = 2.0;

/// Share of the ink pixels that lie in strokes thinner than [`thin_width`].
pub const THIN_QUANTILE: f64 = 0.1;

/// Most halvings (a 16 384 px side becomes 1024).
pub const MAX_LEVELS: u32 = 4;

/// Darkness above which a pixel counts as ink for the width estimate (the 50 % contour, where a
/// rasteriser's anti-aliased edge crosses).
const INK_DARKNESS: f64 = 0.5;

/// Runs longer than this, px, count as this long (the histogram's last bin).
const MAX_RUN_PX: usize = 4096;

/// The width, px, of the thin strokes: at [`THIN_QUANTILE`] of the ink pixels, each pixel's
/// shorter ink run, across its row or its column. `None` without ink.
pub fn thin_width(img: &GrayImage, levels: &Levels) -> Option<f64> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 {
        return None;
    }
    let ink: Vec<bool> = img
        .data
        .iter()
        .map(|&v| levels.darkness(v as f64) > INK_DARKNESS)
        .collect();
    // Each ink pixel's vertical run length, column by column.
    let mut vrun = vec![0u16; w * h];
    for x in 0..w {
        let mut y = 0;
        while y < h {
            if !ink[y * w + x] {
                y += 1;
                continue;
            }
            let start = y;
            while y < h && ink[y * w + x] {
                y += 1;
            }
            let len = (y - start).min(MAX_RUN_PX) as u16;
            for yy in start..y {
                vrun[yy * w + x] = len;
            }
        }
    }
    let mut hist = vec![0u64; MAX_RUN_PX + 1];
    let mut total = 0u64;
    for y in 0..h {
        let row = &ink[y * w..(y + 1) * w];
        let mut x = 0;
        while x < w {
            if !row[x] {
                x += 1;
                continue;
            }
            let start = x;
            while x < w && row[x] {
                x += 1;
            }
            let len = (x - start).min(MAX_RUN_PX);
            for xx in start..x {
                let run = len.min(vrun[y * w + xx] as usize);
                hist[run] += 1;
            }
            total += (x - start) as u64;
        }
    }
    if total == 0 {
        return None;
    }
    let want = (total as f64 * THIN_QUANTILE).ceil().max(1.0) as u64;
    let mut seen = 0u64;
    for (len, &n) in hist.iter().enumerate() {
        seen += n;
        if seen >= want {
            return Some(len as f64);
        }
    }
    Some(MAX_RUN_PX as f64)
}

/// Halvings of a `width × height` drawing whose thin strokes are `thin` px wide: the fewest
/// that bring it to [`WORK_PIXELS`], but none that would make `thin` narrower than
/// [`MIN_WORK_WIDTH_PX`]. 0 for drawings of ordinary size and for blank ones.
pub fn levels_for(width: u32, height: u32, thin: Option<f64>) -> u32 {
    let Some(thin) = thin else { return 0 };
    let mut pixels = width as u64 * height as u64;
    let mut levels = 0;
    while pixels > WORK_PIXELS
        && levels < MAX_LEVELS
        && thin / f64::from(1u32 << (levels + 1)) >= MIN_WORK_WIDTH_PX
    {
        pixels /= 4;
        levels += 1;
    }
    levels
}

/// [`levels_for`] of an image at its levels.
pub fn working_levels(img: &GrayImage, levels: &Levels) -> u32 {
    if (img.width as u64) * (img.height as u64) <= WORK_PIXELS {
        return 0;
    }
    levels_for(img.width, img.height, thin_width(img, levels))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bars(w: u32, h: u32, widths: &[usize]) -> GrayImage {
        let mut data = vec![1.0f32; (w * h) as usize];
        // Vertical bars, one per width, 40 px apart from the left.
        let mut x0 = 20;
        for &bw in widths {
            for y in 10..h as usize - 10 {
                for x in x0..x0 + bw {
                    data[y * w as usize + x] = 0.0;
                }
            }
            x0 += bw + 40;
        }
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }

    const LEVELS: Levels = Levels {
        ink: 0.0,
        paper: 1.0,
    };

    #[test]
    fn thin_width_reads_the_bars() {
        assert_eq!(thin_width(&bars(200, 200, &[6]), &LEVELS), Some(6.0));
        // Equal lengths: a 2 px bar holds 1/6 of the ink beside a 10 px one, above the quantile.
        assert_eq!(thin_width(&bars(200, 200, &[2, 10]), &LEVELS), Some(2.0));
        let blank = GrayImage {
            width: 10,
            height: 10,
            data: vec![1.0; 100],
        };
        assert_eq!(thin_width(&blank, &LEVELS), None);
    }

    #[test]
    fn large_drawings_halve_until_they_fit_unless_strokes_get_too_thin() {
        assert_eq!(levels_for(1024, 1024, Some(20.0)), 0);
        assert_eq!(levels_for(2048, 2048, Some(20.0)), 1);
        assert_eq!(levels_for(2480, 3508, Some(20.0)), 2);
        // Thin strokes limit the halving.
        assert_eq!(levels_for(2480, 3508, Some(5.0)), 1);
        assert_eq!(levels_for(2480, 3508, Some(3.0)), 0);
        assert_eq!(levels_for(100_000, 100_000, Some(1e4)), MAX_LEVELS);
        assert_eq!(levels_for(4096, 4096, None), 0);
    }
}
