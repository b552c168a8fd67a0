//! Raster → clean binary ink mask: the first stage of stroke initialisation.
//!
//! Owns the ink/paper grey levels of a scan ([`estimate_levels`]), the thresholding of a grey
//! image into a solid ink [`Mask`] ([`binarize`]) and the removal of specks from it
//! ([`remove_specks`]). The skeletoniser that follows needs strokes that are solid (no holes)
//! and a background without specks.
//!
//! Algorithm: the paper grey is the brightest substantial peak of a 256-bin histogram; a local
//! paper level (a high percentile per 16 px block, max-filtered over neighbouring blocks and
//! interpolated) follows tint gradients and vignetting, and every pixel gets a normalised
//! darkness `(paper - v) / (paper - ink)` against it (ink scaled with the local paper, as
//! under an illumination change). Hysteresis keeps the pixels connected (8-neighbours) through
//! darkness ≥ `low` to a seed of darkness ≥ `high`, of which a pixel counts as ink when it
//! reaches half the local peak darkness (so a clean stroke of width W gives a mask W px
//! wide); a morphological closing and the filling of small holes then make grainy and
//! dry-brush strokes solid.
//!
//! Limits: grey images only; the ink must be clearly darker than the paper (contrast at least
//! 0.15 for the ink level to be found); solid fills much larger than the local paper window are
//! found through a clamp on the local paper, not measured; the closing merges strokes closer
//! than about 2 px and fills holes up to 2 px across (a loop's counter that small is lost);
//! a grey wash connected to a stroke becomes ink away from the stroke; an image of one flat
//! grey (all ink, no paper) is read as paper and gives an empty mask. NaN grey values count as
//! paper, out-of-range ones are clamped to [0, 1].

use super::Mask;
use crate::engine::render::GrayImage;

/// Bins of the grey-level histogram.
const HISTOGRAM_BINS: usize = 256;
/// Half-width (in bins) of the box filter that smooths the histogram before peak finding.
const PAPER_SMOOTH_BINS: usize = 4;
/// A histogram peak counts as paper candidate when it holds at least this fraction of the
/// highest peak; the brightest such peak is the paper.
const PAPER_PEAK_FRACTION: f64 = 0.3;
/// The paper level is the median of the pixels within this grey distance of the paper peak.
const PAPER_BAND: f64 = 0.1;
/// Paper level of an image with no finite pixel.
const DEFAULT_PAPER: f64 = 1.0;
/// Ink level when no pixel is clearly darker than the paper: black, the largest contrast, so
/// that nothing faint becomes ink.
const NO_INK_LEVEL: f64 = 0.0;
/// A pixel is "clearly darker" than the paper (an ink sample) when it is at least this much
/// darker than the local paper level.
const INK_MIN_CONTRAST: f64 = 0.15;
/// The first ink estimate is this quantile of the clearly-dark pixels (after normalising the
/// local paper to the global one): low, to reach the stroke cores past anti-aliased edges.
const INK_QUANTILE: f64 = 0.2;
/// The ink level is refined to the median of the clearly-dark pixels within this fraction of
/// the paper-ink contrast above the first (low-quantile) estimate: the stroke cores.
const INK_CORE_BAND: f64 = 0.25;
/// Levels with a paper-ink contrast below this give an empty mask.
const MIN_LEVEL_CONTRAST: f64 = 0.05;
/// The local paper level of a block is this quantile of its pixels (a block may be three
/// quarters ink and still show its paper).
const BLOCK_PAPER_QUANTILE: f64 = 0.75;
/// The local paper level never drops more than this fraction of the paper-ink contrast below
/// the global paper level (inside a large solid fill the blocks only see ink).
const MAX_PAPER_DROP: f64 = 0.5;
/// Block size (px) of the local paper estimate used by [`estimate_levels`] and
/// [`remove_specks`] (the default of [`BinarizeOptions::background_block`]).
const DEFAULT_BACKGROUND_BLOCK: u32 = 16;
/// Max-filter radius (in blocks) of the local paper estimate (the default of
/// [`BinarizeOptions::background_radius`]).
const DEFAULT_BACKGROUND_RADIUS: u32 = 2;
/// A small component is kept as a genuine dot when its darkest pixel reaches this darkness.
const DOT_MIN_DARKNESS: f64 = 0.8;
/// ... and it has at least this many pixels,
const DOT_MIN_AREA: usize = 3;
/// ... or a bounding box at least this many pixels on both sides,
const DOT_MIN_SIDE: usize = 2;
/// ... and it is compact: it fills at least this fraction of its bounding box,
const DOT_MIN_FILL: f64 = 0.5;
/// ... whose long side is at most this many times its short side.
const DOT_MAX_ASPECT: usize = 3;
/// The smallest speck threshold of [`speck_area_for_width`].
const MIN_SPECK_AREA: usize = 2;
/// Stroke widths beyond this are clamped in [`speck_area_for_width`].
const MAX_SPECK_WIDTH: f64 = 1.0e4;

/// The grey levels of the paper and of the ink, in [0, 1] (0 black).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Levels {
    /// Grey of the ink (the cores of the strokes).
    pub ink: f64,
    /// Grey of the paper.
    pub paper: f64,
}

impl Levels {
    /// The normalised darkness `(paper - v) / (paper - ink)` of the grey `v` against the global
    /// levels: 0 on paper, 1 on ink (not clamped). 0 when the levels have no contrast.
    pub fn darkness(&self, v: f64) -> f64 {
        let contrast = self.paper - self.ink;
        if contrast.is_finite() && contrast > 0.0 && v.is_finite() {
            (self.paper - v) / contrast
        } else {
            0.0
        }
    }
}

/// Tuning of [`binarize`]. Darknesses are normalised: 0 paper, 1 ink.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BinarizeOptions {
    /// Hysteresis seed threshold: a component is ink only if it holds a pixel at least this
    /// dark. Default 0.5.
    pub high: f64,
    /// Hysteresis growth threshold: seeds grow (8-connected) through pixels at least this dark.
    /// Should be in (0, `high`]; a larger value is lowered to `high`. Default 0.25.
    pub low: f64,
    /// A grown pixel counts as ink when its darkness is at least this fraction of the peak
    /// darkness (clamped to 1) within `peak_radius`, and at least `low`. For clean strokes the
    /// cut is then darkness 0.5, so a stroke of width W gives a mask about W px wide; a faint
    /// stroke is cut at its half maximum. Default 0.5.
    pub edge_fraction: f64,
    /// Radius (px) of the square window of the local peak darkness. Default 2.
    pub peak_radius: u32,
    /// Block size (px) of the local paper level. Default 16.
    pub background_block: u32,
    /// Max-filter radius (in blocks) of the local paper level: strokes up to about
    /// `background_block · (2 · background_radius + 1)` px wide keep the true paper level.
    /// Default 2.
    pub background_radius: u32,
    /// Radius (px) of the square structuring element of the morphological closing that fills
    /// gaps inside strokes (0: no closing). Default 1 (3×3: fills gaps up to 2 px).
    pub close_radius: u32,
    /// Holes (background components enclosed by ink, 4-connected) of at most this many pixels
    /// are filled. Default 8.
    pub max_hole_area: usize,
}

impl Default for BinarizeOptions {
    fn default() -> Self {
        BinarizeOptions {
            high: 0.5,
            low: 0.25,
            edge_fraction: 0.5,
            peak_radius: 2,
            background_block: DEFAULT_BACKGROUND_BLOCK,
            background_radius: DEFAULT_BACKGROUND_RADIUS,
            close_radius: 1,
            max_hole_area: 8,
        }
    }
}

/// Estimates the paper and ink grey levels of a line-art image.
///
/// The paper is the brightest peak of the (smoothed) grey histogram that holds at least 30% of
/// the highest peak, refined to the median of the pixels within 0.1 of it. The ink comes from
/// the pixels at least 0.15 darker than the local paper level (their grey rescaled so that the
/// local paper matches the global one): a low quantile (20%) of them, refined to the median of
/// those within a quarter of the contrast above it (the stroke cores). So it works for black
/// or grey ink, tinted paper, grain and vignetting; on strokes too thin to have a fully
/// covered pixel it reads the darkest anti-aliased grey.
///
/// An image with no clearly-dark pixel has no ink: `ink` is then 0 (black, the largest
/// contrast), so that [`binarize`] finds nothing. An image with no finite pixel (empty, all
/// NaN, or `data` not `width * height` long) gives paper 1, ink 0. An image that is all one
/// dark grey is taken as paper.
pub fn estimate_levels(img: &GrayImage) -> Levels {
    let Some(n) = grid_len(img) else {
        return Levels {
            ink: NO_INK_LEVEL,
            paper: DEFAULT_PAPER,
        };
    };
    let mut hist = [0u64; HISTOGRAM_BINS];
    let mut total = 0u64;
    for i in 0..n {
        if let Some(v) = pixel(img, i) {
            hist[bin_of(v)] += 1;
            total += 1;
        }
    }
    if total == 0 {
        return Levels {
            ink: NO_INK_LEVEL,
            paper: DEFAULT_PAPER,
        };
    }
    let paper = paper_from_histogram(&hist);
    let mut background = background_map(
        img,
        DEFAULT_BACKGROUND_BLOCK,
        DEFAULT_BACKGROUND_RADIUS,
        paper,
    );
    // The ink is unknown yet: clamp as if it were black.
    clamp_background(&mut background, paper, paper);
    let mut dark: Vec<f64> = Vec::new();
    for (i, &lp) in background.iter().enumerate() {
        if let Some(v) = pixel(img, i) {
            let lp = lp as f64;
            if lp - v >= INK_MIN_CONTRAST {
                dark.push(v * paper / lp);
            }
        }
    }
    let ink = if dark.is_empty() {
        NO_INK_LEVEL
    } else {
        let k = ((dark.len() - 1) as f64 * INK_QUANTILE) as usize;
        let (_, &mut first, _) = dark.select_nth_unstable_by(k, f64::total_cmp);
        // Refine: the median of the stroke cores (pixels near the first estimate), which
        // removes the low quantile's bias under grain.
        let cut = first + INK_CORE_BAND * (paper - first);
        let mut core: Vec<f64> = dark.into_iter().filter(|&v| v <= cut).collect();
        let median = if core.is_empty() {
            first
        } else {
            let m = core.len() / 2;
            *core.select_nth_unstable_by(m, f64::total_cmp).1
        };
        median.clamp(0.0, paper)
    };
    Levels { ink, paper }
}

/// Thresholds `img` into a clean ink mask (`true` = ink), see the module docs.
///
/// Darkness is measured against a local paper level so that tint gradients and vignetting do
/// not become ink; hysteresis (seeds ≥ `opts.high`, grown 8-connected through ≥ `opts.low`)
/// keeps faint parts attached to real strokes; a grown pixel is ink at half the local peak
/// darkness (0.5 on clean strokes); a closing of radius `opts.close_radius` and the filling of
/// holes up to `opts.max_hole_area` px make strokes solid.
///
/// Returns an all-background mask of the image's size when the levels have no usable contrast
/// (`paper - ink` below 0.05, or NaN), and a 0×0 mask when `img.data` does not hold
/// `width * height` values. NaN pixels count as paper.
pub fn binarize(img: &GrayImage, levels: &Levels, opts: &BinarizeOptions) -> Mask {
    let Some(n) = grid_len(img) else {
        return Mask::new(0, 0);
    };
    let (w, h) = (img.width as usize, img.height as usize);
    let mut mask = Mask::new(img.width, img.height);
    let Some(dark) = darkness_map(img, levels, opts.background_block, opts.background_radius)
    else {
        return mask;
    };
    if n == 0 || !(opts.high.is_finite() && opts.low.is_finite()) {
        return mask;
    }
    let high = opts.high as f32;
    let low = opts.low.min(opts.high) as f32;
    let edge_fraction = if opts.edge_fraction.is_finite() {
        opts.edge_fraction as f32
    } else {
        0.0
    };

    // Hysteresis: flood from the seeds through the pixels above `low`.
    let mut grown = vec![false; n];
    let mut stack: Vec<usize> = Vec::new();
    for (i, &d) in dark.iter().enumerate() {
        if d >= high && d >= low {
            grown[i] = true;
            stack.push(i);
        }
    }
    while let Some(i) = stack.pop() {
        for_each_neighbour8(i, w, h, |j| {
            if !grown[j] && dark[j] >= low {
                grown[j] = true;
                stack.push(j);
            }
        });
    }

    // Half of the local peak darkness.
    let clamped: Vec<f32> = dark.iter().map(|&d| d.clamp(0.0, 1.0)).collect();
    let peak = max_filter(&clamped, w, h, opts.peak_radius as usize);
    for i in 0..n {
        mask.data[i] = grown[i] && dark[i] >= low.max(edge_fraction * peak[i]);
    }

    close(&mut mask, opts.close_radius as usize);
    fill_holes(&mut mask, opts.max_hole_area);
    mask
}

/// Removes the 8-connected ink components of `mask` with fewer than `min_area` pixels, except
/// genuine dots: a compact component (filling at least half its bounding box, aspect at most
/// 3) whose darkest pixel in `img` reaches darkness 0.8 (against the local paper level and
/// `levels`) and that is at least 2×2 or at least 3 px in area. Returns the number of
/// components removed.
///
/// A mask whose `data` does not hold `width * height` entries is left alone (returns 0); if
/// `img` is not the mask's size, no component is a dot.
pub fn remove_specks(mask: &mut Mask, img: &GrayImage, levels: &Levels, min_area: usize) -> usize {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let Some(n) = w.checked_mul(h) else {
        return 0;
    };
    if mask.data.len() != n || n == 0 || min_area <= 1 {
        return 0;
    }
    let same_size = img.width == mask.width && img.height == mask.height && grid_len(img).is_some();
    let mut dark: Option<Option<Vec<f32>>> = None;
    let mut seen = vec![false; n];
    let mut comp: Vec<usize> = Vec::new();
    let mut removed = 0;
    for start in 0..n {
        if !mask.data[start] || seen[start] {
            continue;
        }
        comp.clear();
        seen[start] = true;
        comp.push(start);
        let mut head = 0;
        while head < comp.len() {
            let i = comp[head];
            head += 1;
            for_each_neighbour8(i, w, h, |j| {
                if mask.data[j] && !seen[j] {
                    seen[j] = true;
                    comp.push(j);
                }
            });
        }
        if comp.len() >= min_area {
            continue;
        }
        let dark = dark.get_or_insert_with(|| {
            if same_size {
                darkness_map(
                    img,
                    levels,
                    DEFAULT_BACKGROUND_BLOCK,
                    DEFAULT_BACKGROUND_RADIUS,
                )
            } else {
                None
            }
        });
        if !is_dot(&comp, w, dark.as_deref()) {
            for &i in &comp {
                mask.data[i] = false;
            }
            removed += 1;
        }
    }
    removed
}

/// The speck threshold for strokes of typical full width `full_width` (px): about
/// `(full_width / 2)²` (a square of half the stroke width), at least 2. NaN or
/// negative widths give 2.
pub fn speck_area_for_width(full_width: f64) -> usize {
    if full_width.is_nan() || full_width <= 0.0 {
        return MIN_SPECK_AREA;
    }
    let half = full_width.min(MAX_SPECK_WIDTH) / 2.0;
    ((half * half).round() as usize).max(MIN_SPECK_AREA)
}

/// Whether a small component (pixel indices, image width `w`) is a genuine dot.
fn is_dot(comp: &[usize], w: usize, dark: Option<&[f32]>) -> bool {
    let Some(dark) = dark else {
        return false;
    };
    let darkest = comp
        .iter()
        .map(|&i| dark[i])
        .fold(f32::NEG_INFINITY, f32::max);
    if darkest.is_nan() || (darkest as f64) < DOT_MIN_DARKNESS {
        return false;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &i in comp {
        let (x, y) = (i % w, i / w);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let big_enough = comp.len() >= DOT_MIN_AREA || (bw >= DOT_MIN_SIDE && bh >= DOT_MIN_SIDE);
    let compact = comp.len() as f64 >= DOT_MIN_FILL * (bw * bh) as f64
        && bw.max(bh) <= DOT_MAX_ASPECT * bw.min(bh);
    big_enough && compact
}

/// `width * height` when `img.data` holds exactly that many values.
fn grid_len(img: &GrayImage) -> Option<usize> {
    let n = (img.width as usize).checked_mul(img.height as usize)?;
    (img.data.len() == n).then_some(n)
}

/// Pixel `i` clamped to [0, 1]; `None` when it is NaN or missing.
fn pixel(img: &GrayImage, i: usize) -> Option<f64> {
    let v = *img.data.get(i)?;
    if v.is_nan() {
        None
    } else {
        Some((v as f64).clamp(0.0, 1.0))
    }
}

fn bin_of(v: f64) -> usize {
    ((v * HISTOGRAM_BINS as f64) as usize).min(HISTOGRAM_BINS - 1)
}

/// The paper grey from a non-empty histogram (see [`estimate_levels`]).
fn paper_from_histogram(hist: &[u64; HISTOGRAM_BINS]) -> f64 {
    let mut smooth = [0u64; HISTOGRAM_BINS];
    for (i, s) in smooth.iter_mut().enumerate() {
        let lo = i.saturating_sub(PAPER_SMOOTH_BINS);
        let hi = (i + PAPER_SMOOTH_BINS).min(HISTOGRAM_BINS - 1);
        *s = hist[lo..=hi].iter().sum();
    }
    let top = smooth.iter().copied().max().unwrap_or(0);
    let mut peak = smooth.iter().position(|&s| s == top).unwrap_or(0);
    for i in (0..HISTOGRAM_BINS).rev() {
        let left = if i > 0 { smooth[i - 1] } else { 0 };
        let right = if i + 1 < HISTOGRAM_BINS {
            smooth[i + 1]
        } else {
            0
        };
        let s = smooth[i];
        if s > 0 && s >= left && s >= right && s as f64 >= PAPER_PEAK_FRACTION * top as f64 {
            peak = i;
            break;
        }
    }
    let centre = (peak as f64 + 0.5) / HISTOGRAM_BINS as f64;
    let lo = bin_of((centre - PAPER_BAND).max(0.0));
    let hi = bin_of((centre + PAPER_BAND).min(1.0));
    histogram_median(&hist[lo..=hi], lo).unwrap_or(centre)
}

/// The median grey of the histogram slice `hist` (its first bin is bin `first`), interpolated
/// within the bin; `None` when the slice is empty.
fn histogram_median(hist: &[u64], first: usize) -> Option<f64> {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return None;
    }
    let half = total as f64 / 2.0;
    let mut acc = 0.0;
    for (k, &c) in hist.iter().enumerate() {
        let c = c as f64;
        if c > 0.0 && acc + c >= half {
            let t = (half - acc) / c;
            return Some(((first + k) as f64 + t) / HISTOGRAM_BINS as f64);
        }
        acc += c;
    }
    None
}

/// The local paper level of every pixel (row major): per block of `block` px the
/// [`BLOCK_PAPER_QUANTILE`] of its finite pixels, max-filtered over `radius` blocks, bilinear
/// between block centres. Blocks with no finite pixel in reach take `fallback`. `img` must be
/// consistent ([`grid_len`]).
fn background_map(img: &GrayImage, block: u32, radius: u32, fallback: f64) -> Vec<f32> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 {
        return Vec::new();
    }
    let block = (block.max(1) as usize).min(w.max(h));
    let (nbx, nby) = (w.div_ceil(block), h.div_ceil(block));
    let mut blocks = vec![f32::NEG_INFINITY; nbx * nby];
    let mut buf: Vec<f32> = Vec::with_capacity(block * block);
    for by in 0..nby {
        for bx in 0..nbx {
            buf.clear();
            for y in by * block..((by + 1) * block).min(h) {
                for x in bx * block..((bx + 1) * block).min(w) {
                    if let Some(v) = pixel(img, y * w + x) {
                        buf.push(v as f32);
                    }
                }
            }
            if !buf.is_empty() {
                let k = ((buf.len() - 1) as f64 * BLOCK_PAPER_QUANTILE).round() as usize;
                let (_, &mut q, _) = buf.select_nth_unstable_by(k, f32::total_cmp);
                blocks[by * nbx + bx] = q;
            }
        }
    }
    let mut blocks = max_filter(&blocks, nbx, nby, radius as usize);
    for b in blocks.iter_mut() {
        if *b == f32::NEG_INFINITY {
            *b = fallback as f32;
        }
    }
    // Bilinear between block centres ((b + 0.5) · block), clamped at the borders.
    let axis = |len: usize, nb: usize| -> Vec<(usize, usize, f32)> {
        (0..len)
            .map(|p| {
                let f = ((p as f64 + 0.5) / block as f64 - 0.5).clamp(0.0, (nb - 1) as f64);
                let i0 = (f.floor() as usize).min(nb - 1);
                (i0, (i0 + 1).min(nb - 1), (f - i0 as f64) as f32)
            })
            .collect()
    };
    let (ax, ay) = (axis(w, nbx), axis(h, nby));
    let mut out = vec![0.0f32; w * h];
    for (y, &(y0, y1, ty)) in ay.iter().enumerate() {
        for (x, &(x0, x1, tx)) in ax.iter().enumerate() {
            let at = |bx: usize, by: usize| blocks[by * nbx + bx];
            let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
            let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
            out[y * w + x] = top * (1.0 - ty) + bottom * ty;
        }
    }
    out
}

/// Keeps the local paper level at least `paper - MAX_PAPER_DROP · contrast`.
fn clamp_background(background: &mut [f32], paper: f64, contrast: f64) {
    let floor = (paper - MAX_PAPER_DROP * contrast) as f32;
    for b in background.iter_mut() {
        *b = b.max(floor);
    }
}

/// The normalised darkness of every pixel against the local paper level (NaN pixels: 0), or
/// `None` when the levels have no usable contrast. `img` must be consistent ([`grid_len`]).
fn darkness_map(img: &GrayImage, levels: &Levels, block: u32, radius: u32) -> Option<Vec<f32>> {
    let (paper, ink) = (levels.paper, levels.ink);
    let contrast = paper - ink;
    if !(paper.is_finite() && ink.is_finite() && contrast >= MIN_LEVEL_CONTRAST) {
        return None;
    }
    let mut background = background_map(img, block, radius, paper);
    clamp_background(&mut background, paper, contrast);
    let out = background
        .iter()
        .enumerate()
        .map(|(i, &lp)| match pixel(img, i) {
            Some(v) => {
                let lp = lp as f64;
                // Ink scales with the local paper (an illumination change).
                let local_contrast = (lp * contrast / paper).max(MIN_LEVEL_CONTRAST);
                ((lp - v) / local_contrast) as f32
            }
            None => 0.0,
        })
        .collect();
    Some(out)
}

/// Calls `f` with the index of every 8-neighbour of pixel `i` inside a `w × h` grid.
fn for_each_neighbour8(i: usize, w: usize, h: usize, mut f: impl FnMut(usize)) {
    let (x, y) = (i % w, i / w);
    for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
        for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
            if nx != x || ny != y {
                f(ny * w + nx);
            }
        }
    }
}

/// Max over the square window of radius `r` (clamped to the grid), separable, O(n).
fn max_filter(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    square_filter(src, w, h, r, f32::max)
}

/// Dilation by the square of radius `r` (outside the grid is background), separable, O(n).
fn dilate(src: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    square_filter(src, w, h, r, |a, b| a | b)
}

/// `op` (associative, commutative, idempotent: max, or) over the square window of radius `r`
/// around every cell of the row-major `w × h` grid `src`, clipped to the grid. Separable, with
/// the van Herk / Gil-Werman block prefix and suffix scans over blocks of `2r + 1` (see
/// [`Span`] for windows clipped by the border): O(n) for any `r`, and the vertical pass works
/// on whole rows (cache friendly).
fn square_filter<T: Copy>(src: &[T], w: usize, h: usize, r: usize, op: fn(T, T) -> T) -> Vec<T> {
    if src.is_empty() || w == 0 || h == 0 || r == 0 || src.len() != w * h {
        return src.to_vec();
    }
    // Horizontal pass, row by row.
    let rx = r.min(w);
    let mut tmp = src.to_vec();
    let mut pre = src[..w].to_vec();
    let mut suf = src[..w].to_vec();
    for (row, out) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        filter_line(row, rx, &mut pre, &mut suf, out, op);
    }
    // Vertical pass, on whole rows.
    let ry = r.min(h);
    let ky = 2 * ry + 1;
    let mut pre = tmp.clone();
    let mut suf = tmp.clone();
    for y in 1..h {
        if y % ky != 0 {
            let (done, cur) = pre.split_at_mut(y * w);
            for (c, &p) in cur[..w].iter_mut().zip(&done[(y - 1) * w..]) {
                *c = op(p, *c);
            }
        }
    }
    for y in (0..h.saturating_sub(1)).rev() {
        if (y + 1) % ky != 0 {
            let (cur, done) = suf.split_at_mut((y + 1) * w);
            for (c, &s) in cur[y * w..].iter_mut().zip(&done[..w]) {
                *c = op(s, *c);
            }
        }
    }
    let mut dst = tmp;
    for (y, out) in dst.chunks_exact_mut(w).enumerate() {
        let (a, b) = window(y, ry, h);
        if a + 2 * ry == b {
            // A full window: always across two blocks (or one block twice).
            let s_row = &suf[a * w..(a + 1) * w];
            let p_row = &pre[b * w..(b + 1) * w];
            for ((o, &s), &p) in out.iter_mut().zip(s_row).zip(p_row) {
                *o = op(s, p);
            }
            continue;
        }
        let s_row = &suf[a * w..(a + 1) * w];
        let p_row = &pre[b * w..(b + 1) * w];
        match split(a, b, ky) {
            Span::Prefix => out.copy_from_slice(p_row),
            Span::Suffix => out.copy_from_slice(s_row),
            Span::Both => {
                for ((o, &s), &p) in out.iter_mut().zip(s_row).zip(p_row) {
                    *o = op(s, p);
                }
            }
        }
    }
    dst
}

/// One line of [`square_filter`]: `out[i] = op(row[i - r ..= i + r])` (clipped), with the
/// block prefix and suffix scans in `pre` and `suf` (scratch, as long as `row`).
fn filter_line<T: Copy>(
    row: &[T],
    r: usize,
    pre: &mut [T],
    suf: &mut [T],
    out: &mut [T],
    op: fn(T, T) -> T,
) {
    let n = row.len();
    let k = 2 * r + 1;
    for ((src, p), s) in row.chunks(k).zip(pre.chunks_mut(k)).zip(suf.chunks_mut(k)) {
        let mut acc = src[0];
        for (pi, &v) in p.iter_mut().zip(src) {
            acc = op(acc, v);
            *pi = acc;
        }
        let mut acc = src[src.len() - 1];
        for (si, &v) in s.iter_mut().zip(src).rev() {
            acc = op(acc, v);
            *si = acc;
        }
    }
    // Full windows: suffix at the start, prefix at the end.
    if n > 2 * r {
        for ((o, &s), &p) in out[r..n - r]
            .iter_mut()
            .zip(&suf[..n - 2 * r])
            .zip(&pre[2 * r..])
        {
            *o = op(s, p);
        }
    }
    // Windows clipped by the ends.
    for i in (0..r.min(n)).chain(r.max(n.saturating_sub(r))..n) {
        let (a, b) = window(i, r, n);
        out[i] = match split(a, b, k) {
            Span::Prefix => pre[b],
            Span::Suffix => suf[a],
            Span::Both => op(suf[a], pre[b]),
        };
    }
}

/// The window `[i - r, i + r]` clipped to `[0, n - 1]`.
fn window(i: usize, r: usize, n: usize) -> (usize, usize) {
    (i.saturating_sub(r), i.saturating_add(r).min(n - 1))
}

/// How a window `[a, b]` (at most `k` long) is covered by the block scans of [`square_filter`].
enum Span {
    /// Inside one block, from its start: the prefix scan at `b`.
    Prefix,
    /// Inside one block, up to its end (or the line's end): the suffix scan at `a`.
    Suffix,
    /// Across two consecutive blocks: suffix at `a` and prefix at `b`.
    Both,
}

fn split(a: usize, b: usize, k: usize) -> Span {
    if a / k != b / k {
        Span::Both
    } else if a.is_multiple_of(k) {
        Span::Prefix
    } else {
        Span::Suffix
    }
}

/// Morphological closing by the square of radius `r`, computed on a grid padded by `r` so that
/// ink at the border is kept (the result contains the input).
fn close(mask: &mut Mask, r: usize) {
    let (w, h) = (mask.width as usize, mask.height as usize);
    if r == 0 || w == 0 || h == 0 {
        return;
    }
    let r = r.min(w.max(h));
    let (pw, ph) = (w + 2 * r, h + 2 * r);
    let mut padded = vec![false; pw * ph];
    for y in 0..h {
        padded[(y + r) * pw + r..(y + r) * pw + r + w]
            .copy_from_slice(&mask.data[y * w..(y + 1) * w]);
    }
    let dilated = dilate(&padded, pw, ph, r);
    let complement: Vec<bool> = dilated.iter().map(|&v| !v).collect();
    let eroded_complement = dilate(&complement, pw, ph, r);
    for y in 0..h {
        for x in 0..w {
            mask.data[y * w + x] = !eroded_complement[(y + r) * pw + x + r];
        }
    }
}

/// Fills the background components (4-connected) that do not touch the border and have at
/// most `max_area` pixels. A depth-first flood whose stack holds only the frontier; the pixels
/// of a component are listed only while it is small enough to be a hole.
fn fill_holes(mask: &mut Mask, max_area: usize) {
    let (w, h) = (mask.width as usize, mask.height as usize);
    if max_area == 0 || w == 0 || h == 0 {
        return;
    }
    let mut seen = vec![false; w * h];
    let mut stack: Vec<(u32, u32)> = Vec::new();
    let mut small: Vec<usize> = Vec::new();
    for sy in 0..h {
        for sx in 0..w {
            let start = sy * w + sx;
            if mask.data[start] || seen[start] {
                continue;
            }
            small.clear();
            let mut area = 0usize;
            let mut touches_border = false;
            seen[start] = true;
            stack.push((sx as u32, sy as u32));
            while let Some((x, y)) = stack.pop() {
                let (x, y) = (x as usize, y as usize);
                let i = y * w + x;
                area += 1;
                if area <= max_area {
                    small.push(i);
                }
                touches_border |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                let mut visit = |j: usize, nx: usize, ny: usize| {
                    if !mask.data[j] && !seen[j] {
                        seen[j] = true;
                        stack.push((nx as u32, ny as u32));
                    }
                };
                if x > 0 {
                    visit(i - 1, x - 1, y);
                }
                if x + 1 < w {
                    visit(i + 1, x + 1, y);
                }
                if y > 0 {
                    visit(i - w, x, y - 1);
                }
                if y + 1 < h {
                    visit(i + w, x, y + 1);
                }
            }
            if !touches_border && area <= max_area {
                for &i in &small {
                    mask.data[i] = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::engine::init::test_rng::Rng;

    fn canvas(w: u32, h: u32, paper: f32) -> GrayImage {
        GrayImage::filled(w, h, paper)
    }

    fn dist_to_segment(px: f64, py: f64, a: (f64, f64), b: (f64, f64)) -> f64 {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 {
            (((px - a.0) * dx + (py - a.1) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (cx, cy) = (a.0 + t * dx, a.1 + t * dy);
        ((px - cx).powi(2) + (py - cy).powi(2)).sqrt()
    }

    /// Coverage (4×4 supersampling) of pixel (x, y) by the capsule of `width` around a-b.
    fn coverage(x: u32, y: u32, a: (f64, f64), b: (f64, f64), width: f64) -> f64 {
        let mut inside = 0;
        for sy in 0..4 {
            for sx in 0..4 {
                let px = x as f64 + (sx as f64 + 0.5) / 4.0;
                let py = y as f64 + (sy as f64 + 0.5) / 4.0;
                if dist_to_segment(px, py, a, b) <= width / 2.0 {
                    inside += 1;
                }
            }
        }
        inside as f64 / 16.0
    }

    /// Composites an anti-aliased capsule (a disc when a == b) of grey `ink` over `img`.
    fn draw_segment(img: &mut GrayImage, a: (f64, f64), b: (f64, f64), width: f64, ink: f32) {
        for y in 0..img.height {
            for x in 0..img.width {
                let c = coverage(x, y, a, b, width) as f32;
                if c > 0.0 {
                    let i = (y * img.width + x) as usize;
                    img.data[i] = img.data[i] * (1.0 - c) + ink * c;
                }
            }
        }
    }

    fn add_grain(img: &mut GrayImage, amplitude: f64, rng: &mut Rng) {
        for v in img.data.iter_mut() {
            *v = (*v as f64 + amplitude * (2.0 * rng.unit() - 1.0)).clamp(0.0, 1.0) as f32;
        }
    }

    fn pipeline(img: &GrayImage) -> Mask {
        let levels = estimate_levels(img);
        binarize(img, &levels, &BinarizeOptions::default())
    }

    /// Background components (4-connected) not touching the border.
    fn count_holes(mask: &Mask) -> usize {
        let mut m = mask.clone();
        let before = m.count();
        let (w, h) = (m.width as usize, m.height as usize);
        let mut holes = 0;
        let mut seen = vec![false; w * h];
        for start in 0..w * h {
            if m.data[start] || seen[start] {
                continue;
            }
            let mut comp = vec![start];
            seen[start] = true;
            let mut head = 0;
            let mut border = false;
            while head < comp.len() {
                let i = comp[head];
                head += 1;
                let (x, y) = (i % w, i / w);
                border |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                for (nx, ny) in [
                    (x as i64 - 1, y as i64),
                    (x as i64 + 1, y as i64),
                    (x as i64, y as i64 - 1),
                    (x as i64, y as i64 + 1),
                ] {
                    if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                        let j = ny as usize * w + nx as usize;
                        if !m.data[j] && !seen[j] {
                            seen[j] = true;
                            comp.push(j);
                        }
                    }
                }
            }
            if !border {
                holes += 1;
            }
        }
        m.data.iter_mut().for_each(|v| *v = !*v);
        assert_eq!(m.count(), w * h - before);
        holes
    }

    /// 8-connected ink components (all removed as specks: a 0x0 image makes no dots).
    fn count_components(mask: &Mask) -> usize {
        let mut m = mask.clone();
        let levels = Levels {
            ink: 0.0,
            paper: 1.0,
        };
        remove_specks(&mut m, &canvas(0, 0, 0.0), &levels, usize::MAX)
    }

    /// Ink rows of column x: (number of runs, total ink).
    fn column_profile(mask: &Mask, x: i64) -> (usize, usize) {
        let mut runs = 0;
        let mut total = 0;
        let mut prev = false;
        for y in 0..mask.height as i64 {
            let v = mask.get(x, y);
            if v {
                total += 1;
                if !prev {
                    runs += 1;
                }
            }
            prev = v;
        }
        (runs, total)
    }

    #[test]
    fn levels_black_on_white() {
        let mut img = canvas(160, 120, 1.0);
        draw_segment(&mut img, (10.0, 20.3), (150.0, 25.0), 5.0, 0.0);
        draw_segment(&mut img, (30.0, 100.0), (120.0, 40.0), 3.0, 0.0);
        draw_segment(&mut img, (80.0, 10.0), (80.5, 110.0), 8.0, 0.0);
        let l = estimate_levels(&img);
        assert!((l.paper - 1.0).abs() < 0.05, "{l:?}");
        assert!(l.ink.abs() < 0.05, "{l:?}");
    }

    #[test]
    fn levels_tinted_paper_with_grain() {
        let mut img = canvas(160, 120, 0.85);
        draw_segment(&mut img, (10.0, 20.3), (150.0, 25.0), 5.0, 0.15);
        draw_segment(&mut img, (30.0, 100.0), (120.0, 40.0), 4.0, 0.15);
        draw_segment(&mut img, (80.0, 10.0), (80.5, 110.0), 6.0, 0.15);
        add_grain(&mut img, 0.05, &mut Rng::new(1));
        let l = estimate_levels(&img);
        assert!((l.paper - 0.85).abs() < 0.05, "{l:?}");
        assert!((l.ink - 0.15).abs() < 0.05, "{l:?}");
        // And the strokes come out.
        let m = binarize(&img, &l, &BinarizeOptions::default());
        assert_eq!(count_holes(&m), 0);
        // Column 40 crosses the horizontal stroke (5 px) and the diagonal one (4 px, at 34°
        // from the horizontal: about 4.8 px tall).
        for x in 35..45 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 2, "column {x}: {runs} runs {total} px");
            assert!((8..=12).contains(&total), "column {x}: {total} px");
        }
        assert_eq!(count_components(&m), 1);
    }

    #[test]
    fn levels_grey_ink() {
        let mut img = canvas(120, 80, 1.0);
        draw_segment(&mut img, (10.0, 40.0), (110.0, 42.0), 5.0, 0.5);
        let l = estimate_levels(&img);
        assert!((l.paper - 1.0).abs() < 0.05, "{l:?}");
        assert!((l.ink - 0.5).abs() < 0.05, "{l:?}");
        let m = binarize(&img, &l, &BinarizeOptions::default());
        for x in 15..105 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1);
            assert!((4..=6).contains(&total), "column {x}: {total}");
        }
    }

    #[test]
    fn no_ink_gives_empty_mask() {
        let mut img = canvas(64, 48, 0.9);
        add_grain(&mut img, 0.05, &mut Rng::new(3));
        let l = estimate_levels(&img);
        assert!(l.ink < l.paper);
        assert!((l.paper - 0.9).abs() < 0.05, "{l:?}");
        assert_eq!(pipeline(&img).count(), 0);
        assert_eq!(pipeline(&canvas(50, 50, 1.0)).count(), 0);
    }

    #[test]
    fn clean_line_is_about_its_width() {
        for &(cy, w) in &[(30.3, 5.0), (30.0, 5.0), (30.5, 5.0), (30.8, 4.0)] {
            let mut img = canvas(160, 64, 1.0);
            draw_segment(&mut img, (10.0, cy), (150.0, cy), w, 0.0);
            let m = pipeline(&img);
            assert_eq!(count_holes(&m), 0);
            for x in 15..145 {
                let (runs, total) = column_profile(&m, x);
                assert_eq!(runs, 1, "cy {cy} column {x}");
                assert!(
                    (w as usize - 1..=w as usize + 1).contains(&total),
                    "cy {cy} column {x}: {total}"
                );
            }
            assert_eq!(count_components(&m), 1);
        }
        // A diagonal line: solid, one piece, area about length × width.
        let mut img = canvas(128, 128, 1.0);
        draw_segment(&mut img, (10.0, 15.0), (115.0, 110.0), 5.0, 0.0);
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 1);
        let len = (105.0f64 * 105.0 + 95.0 * 95.0).sqrt();
        let area = len * 5.0 + std::f64::consts::PI * 6.25;
        let ratio = m.count() as f64 / area;
        assert!((0.85..1.15).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn dry_brush_line_is_solid() {
        for seed in 0..4 {
            let mut rng = Rng::new(100 + seed);
            let mut img = canvas(160, 64, 1.0);
            let cy = 30.4;
            draw_segment(&mut img, (10.0, cy), (150.0, cy), 5.0, 0.0);
            let mut lightened = 0;
            for v in img.data.iter_mut() {
                if *v < 1.0 && rng.unit() < 0.15 {
                    *v = 1.0;
                    lightened += 1;
                }
            }
            assert!(lightened > 50);
            let m = pipeline(&img);
            assert_eq!(count_holes(&m), 0, "seed {seed}");
            assert_eq!(count_components(&m), 1, "seed {seed}");
            for x in 15..145 {
                let (runs, total) = column_profile(&m, x);
                assert_eq!(runs, 1, "seed {seed} column {x}");
                assert!((3..=7).contains(&total), "seed {seed} column {x}: {total}");
                for y in 29..=31 {
                    assert!(m.get(x, y), "seed {seed} core ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn paper_gradient_is_not_ink() {
        let (w, h) = (160u32, 120u32);
        let mut img = canvas(w, h, 1.0);
        for y in 0..h {
            for x in 0..w {
                img.data[(y * w + x) as usize] = 1.0 - 0.25 * x as f32 / (w - 1) as f32;
            }
        }
        assert_eq!(pipeline(&img).count(), 0);
        // Also in the other direction and with grain.
        let mut t = canvas(h, w, 1.0);
        for y in 0..w {
            for x in 0..h {
                t.data[(y * h + x) as usize] = 0.75 + 0.25 * y as f32 / (w - 1) as f32;
            }
        }
        add_grain(&mut t, 0.05, &mut Rng::new(9));
        assert_eq!(pipeline(&t).count(), 0);
        // A line on the gradient comes out alone, its width kept.
        let mut g = img.clone();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let c = coverage(x, y, (10.0, 60.3), (150.0, 60.3), 5.0) as f32;
                g.data[i] *= 1.0 - c;
            }
        }
        let m = pipeline(&g);
        assert_eq!(count_components(&m), 1);
        for x in 15..145 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1);
            assert!((4..=6).contains(&total), "column {x}: {total}");
        }
    }

    #[test]
    fn specks_removed_dots_kept() {
        let mut img = canvas(100, 60, 1.0);
        let set =
            |img: &mut GrayImage, x: u32, y: u32, v: f32| img.data[(y * 100 + x) as usize] = v;
        // Faint specks (darkness 0.4): 1 px and 2 px.
        set(&mut img, 10, 10, 0.6);
        set(&mut img, 30, 10, 0.6);
        set(&mut img, 31, 10, 0.6);
        set(&mut img, 50, 10, 0.6);
        set(&mut img, 50, 11, 0.6);
        // Black specks: 1 px and 2 px.
        set(&mut img, 10, 40, 0.0);
        set(&mut img, 30, 40, 0.0);
        set(&mut img, 31, 40, 0.0);
        // A 3x3 black dot and a 2x2 black dot.
        for y in 30..33 {
            for x in 70..73 {
                set(&mut img, x, y, 0.0);
            }
        }
        for y in 50..52 {
            for x in 85..87 {
                set(&mut img, x, y, 0.0);
            }
        }
        let levels = Levels {
            ink: 0.0,
            paper: 1.0,
        };
        // A permissive mask that holds the faint specks too.
        let mut mask = Mask::new(100, 60);
        for (m, &v) in mask.data.iter_mut().zip(&img.data) {
            *m = v <= 0.7;
        }
        assert_eq!(mask.count(), 5 + 3 + 9 + 4);
        let removed = remove_specks(&mut mask, &img, &levels, 16);
        assert_eq!(removed, 5);
        assert_eq!(mask.count(), 13);
        assert!(mask.get(71, 31) && mask.get(85, 50));
        // The whole pipeline with the width-scaled threshold.
        let est = estimate_levels(&img);
        let mut m = binarize(&img, &est, &BinarizeOptions::default());
        let removed = remove_specks(&mut m, &img, &est, speck_area_for_width(5.0));
        assert_eq!(removed, 2);
        assert_eq!(m.count(), 13);
    }

    #[test]
    fn speck_area_scales_with_width() {
        assert_eq!(speck_area_for_width(1.0), 2);
        assert_eq!(speck_area_for_width(4.0), 4);
        assert_eq!(speck_area_for_width(5.0), 6);
        assert_eq!(speck_area_for_width(10.0), 25);
        assert_eq!(speck_area_for_width(f64::NAN), 2);
        assert_eq!(speck_area_for_width(-3.0), 2);
        assert!(speck_area_for_width(f64::INFINITY) > 1_000_000);
    }

    #[test]
    fn edge_cases_do_not_panic() {
        let opts = BinarizeOptions::default();
        let empty = canvas(0, 0, 1.0);
        let l = estimate_levels(&empty);
        assert_eq!(binarize(&empty, &l, &opts).count(), 0);
        let thin = canvas(0, 7, 1.0);
        assert_eq!(
            binarize(&thin, &estimate_levels(&thin), &opts).data.len(),
            0
        );
        for v in [0.0f32, 0.5, 1.0, f32::NAN, f32::INFINITY, -3.0] {
            let one = canvas(1, 1, v);
            let l = estimate_levels(&one);
            let mut m = binarize(&one, &l, &opts);
            remove_specks(&mut m, &one, &l, 4);
            let all = canvas(9, 5, v);
            let l = estimate_levels(&all);
            let mut m = binarize(&all, &l, &opts);
            assert_eq!(m.data.len(), 45);
            remove_specks(&mut m, &all, &l, 4);
        }
        // All ink with given levels: all ink mask.
        let black = canvas(9, 5, 0.0);
        let m = binarize(
            &black,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &opts,
        );
        assert_eq!(m.count(), 45);
        // NaN pixels in a stroke: still found, no holes.
        let mut img = canvas(80, 40, 1.0);
        draw_segment(&mut img, (5.0, 20.0), (75.0, 20.0), 5.0, 0.0);
        img.data[20 * 80 + 40] = f32::NAN;
        img.data[3] = f32::NAN;
        let m = pipeline(&img);
        assert!(m.get(40, 20));
        assert_eq!(count_holes(&m), 0);
        // Inconsistent data, odd levels and options.
        let bad = GrayImage {
            width: 5,
            height: 5,
            data: vec![0.0; 3],
        };
        let l = estimate_levels(&bad);
        assert_eq!(binarize(&bad, &l, &opts).data.len(), 0);
        let mut m = Mask::new(5, 5);
        m.set(2, 2, true);
        assert_eq!(remove_specks(&mut m, &bad, &l, 4), 1);
        let nan_levels = Levels {
            ink: f64::NAN,
            paper: 1.0,
        };
        assert_eq!(binarize(&img, &nan_levels, &opts).count(), 0);
        let weird = BinarizeOptions {
            high: f64::NAN,
            low: 3.0,
            edge_fraction: f64::NAN,
            peak_radius: u32::MAX,
            background_block: 0,
            background_radius: u32::MAX,
            close_radius: u32::MAX,
            max_hole_area: usize::MAX,
        };
        binarize(
            &img,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &weird,
        );
        let weird = BinarizeOptions {
            high: 0.5,
            low: -1.0,
            ..weird
        };
        binarize(
            &img,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &weird,
        );
        let mut bad_mask = Mask {
            width: 3,
            height: 3,
            data: vec![true; 2],
        };
        assert_eq!(remove_specks(&mut bad_mask, &img, &l, 4), 0);
    }

    #[test]
    fn square_filter_matches_naive() {
        let mut rng = Rng::new(11);
        for &(w, h) in &[(1usize, 1usize), (1, 9), (9, 1), (7, 5), (23, 17), (40, 3)] {
            let src: Vec<f32> = (0..w * h).map(|_| rng.unit() as f32).collect();
            let bits: Vec<bool> = src.iter().map(|&v| v < 0.1).collect();
            for r in [0usize, 1, 2, 3, 5, 8, 30, usize::MAX / 4] {
                let fast = max_filter(&src, w, h, r);
                let fast_bits = dilate(&bits, w, h, r);
                for y in 0..h {
                    for x in 0..w {
                        let (mut m, mut b) = (f32::NEG_INFINITY, false);
                        for yy in y.saturating_sub(r)..=y.saturating_add(r).min(h - 1) {
                            for xx in x.saturating_sub(r)..=x.saturating_add(r).min(w - 1) {
                                m = m.max(src[yy * w + xx]);
                                b |= bits[yy * w + xx];
                            }
                        }
                        assert_eq!(fast[y * w + x], m, "{w}x{h} r {r} at ({x}, {y})");
                        assert_eq!(fast_bits[y * w + x], b, "{w}x{h} r {r} at ({x}, {y})");
                    }
                }
            }
        }
    }

    #[test]
    fn dry_brush_on_tinted_grainy_paper_is_solid() {
        let mut rng = Rng::new(77);
        let mut img = canvas(160, 64, 0.85);
        draw_segment(&mut img, (10.0, 30.4), (150.0, 30.4), 5.0, 0.15);
        for v in img.data.iter_mut() {
            if *v < 0.85 && rng.unit() < 0.15 {
                *v = 0.85;
            }
        }
        add_grain(&mut img, 0.05, &mut rng);
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 1);
        for x in 15..145 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1, "column {x}");
            assert!((3..=7).contains(&total), "column {x}: {total}");
        }
    }

    #[test]
    fn thick_strokes_and_fills_stay_solid() {
        let mut img = canvas(300, 300, 1.0);
        draw_segment(&mut img, (80.0, 80.0), (80.0, 80.0), 60.0, 0.0);
        for y in 150..290 {
            for x in 140..290 {
                img.data[y * 300 + x] = 0.05;
            }
        }
        add_grain(&mut img, 0.05, &mut Rng::new(5));
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 2);
        let fill = (150..290)
            .flat_map(|y| (140..290).map(move |x| (x, y)))
            .filter(|&(x, y)| m.get(x, y))
            .count();
        assert_eq!(fill, 140 * 150);
        let disc = std::f64::consts::PI * 900.0;
        let ratio = (m.count() - fill) as f64 / disc;
        assert!((0.97..1.03).contains(&ratio), "disc ratio {ratio}");
    }

    #[test]
    fn thin_lines_stay_connected() {
        for &width in &[1.0, 1.5, 2.0, 3.0] {
            for k in 0..8 {
                let (s, c) = (k as f64 * 0.2).sin_cos();
                let mut img = canvas(100, 100, 1.0);
                let a = (50.0 - 40.0 * c, 50.0 - 40.0 * s);
                let b = (50.0 + 40.0 * c, 50.0 + 40.0 * s);
                draw_segment(&mut img, a, b, width, 0.0);
                let l = estimate_levels(&img);
                let mut m = binarize(&img, &l, &BinarizeOptions::default());
                assert_eq!(
                    remove_specks(&mut m, &img, &l, speck_area_for_width(width)),
                    0
                );
                assert_eq!(count_components(&m), 1, "width {width} angle {k}");
                let per_length = m.count() as f64 / 80.0;
                assert!(
                    per_length > 0.9 * width && per_length < width + 1.3,
                    "width {width} angle {k}: {per_length}"
                );
            }
        }
        // A small ring keeps its counter.
        let mut img = canvas(60, 60, 1.0);
        for k in 0..64 {
            let (s0, c0) = (k as f64 / 64.0 * std::f64::consts::TAU).sin_cos();
            let (s1, c1) = ((k + 1) as f64 / 64.0 * std::f64::consts::TAU).sin_cos();
            let a = (30.0 + 5.0 * c0, 30.0 + 5.0 * s0);
            draw_segment(&mut img, a, (30.0 + 5.0 * c1, 30.0 + 5.0 * s1), 2.0, 0.0);
        }
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 1);
        assert!(!m.get(30, 30));
    }
}
