//! Stroke initialisation (paper section 3.1): raster → clean binary mask → one-pixel skeleton →
//! skeleton graph → strokes (partition) → cubic Bézier splines with widths.
//!
//! [`initialise`] chains the stages: [`binarize`] (levels, hysteresis threshold, specks),
//! [`distance`] (Euclidean distance transform: the local half-width), [`skeleton`]
//! (Zhang-Suen), [`graph`] (pixel graph, junction clusters, spur pruning), [`partition`]
//! (junction resolution by pair affinity, chains → strokes), on clean input [`width_split`]
//! (paths cut at corners where the width steps) and [`fit`] (Bézier spline and width
//! polynomial per stroke).
//!
//! Textured input is thresholded three times and the masks united: as it is, softened by
//! [`soften`] (σ ≈ 1.15 px), and, where its strokes are wide, softened in proportion to their
//! typical width ([`box_blur`] at [`wide_soften_radius`]), so grain holes inside a 20 px
//! brush stroke do not split its skeleton into loops. Limits: one typical width per drawing,
//! so thin strokes on a drawing of mostly wide ones get the wide softening too (the union
//! with the unsoftened mask keeps them; neighbours closer than the softening may merge, which
//! the bench does not measure: only textured_011 has strokes that wide).
//!
//! Learned cues (eqs. 1-3: depth and ViT patch features) enter when [`InitOptions::learned`]
//! holds models ([`learned`]; over ONNX Runtime in `learned_onnx`, feature `onnx`): their maps
//! are computed on the input and the partition adds the silhouette-based pair affinity to the
//! geometric one. [`InitReport::cues`] names the cues that decided the junctions.
//!
//! Limits: [`initialise`] cannot fail, so when the models fail on an image it falls back to the
//! geometric cues (and says so in `cues`); [`try_initialise`] returns that error instead.

pub mod binarize;
pub mod distance;
pub mod graph;
pub mod learned;
#[cfg(feature = "onnx")]
pub mod learned_onnx;
pub mod partition;
pub mod skeleton;
pub mod spline_fit;
pub mod width_fit;
pub mod width_split;

#[cfg(test)]
pub(crate) mod test_rng {
    //! Seeded randomness for the stage tests: rand's StdRng behind the one call they use.

    /// A seeded generator of uniform numbers in [0, 1).
    pub struct Rng(rand::rngs::StdRng);

    impl Rng {
        pub fn new(seed: u64) -> Self {
            Rng(rand::SeedableRng::seed_from_u64(seed))
        }
        pub fn unit(&mut self) -> f64 {
            rand::Rng::random::<f64>(&mut self.0)
        }
    }
}

use crate::engine::render::GrayImage;
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::Point;
use std::sync::Arc;

/// A binary image: `true` where there is ink. Row-major, `width * height` entries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<bool>,
}

impl Mask {
    /// An all-background mask.
    pub fn new(width: u32, height: u32) -> Self {
        Mask {
            width,
            height,
            data: vec![false; width as usize * height as usize],
        }
    }

    /// Ink at (x, y); false outside the image.
    pub fn get(&self, x: i64, y: i64) -> bool {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return false;
        }
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Sets (x, y); ignored outside the image.
    pub fn set(&mut self, x: i64, y: i64, v: bool) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        self.data[y as usize * self.width as usize + x as usize] = v;
    }

    /// Number of ink pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&v| v).count()
    }
}

/// Options of the initialisation.
#[derive(Clone, Debug)]
pub struct InitOptions {
    pub binarize: binarize::BinarizeOptions,
    pub partition: partition::PartitionOptions,
    /// Largest distance of the skeleton to the fitted centerline, px (on textured input at
    /// least [`TEXTURED_FIT_TOLERANCE`]).
    pub fit_tolerance: f64,
    /// Spurs shorter than this many local half-widths are pruned (clean input). Lower than
    /// on textured input: a short overshoot past a corner or a junction is drawn on purpose
    /// in clean line art (clean bench PSNR 32.19 -> 32.39 dB at 1.5 instead of 2.5).
    pub spur_factor: f64,
    /// The same on textured input, where grain and dry edges grow spurs that are not strokes
    /// (1.5 here made 9 % more strokes on the textured bench).
    pub textured_spur_factor: f64,
    /// Closing radius of the binarisation on clean input (on textured input
    /// `binarize.close_radius` applies). 0: strokes that nearly touch stay apart (a closing
    /// of radius 1 bridged 1-2 px gaps between kanji strokes; clean bench PSNR 31.71 -> 32.19
    /// dB without it).
    pub clean_close_radius: u32,
    /// Highest degree of the width polynomial (0: constant widths).
    pub max_width_degree: usize,
    /// Paths shorter than this many typical half-widths are dropped, unless they stand alone.
    pub min_length_factor: f64,
    /// Models of the learned cues (depth, patch features); `None`: geometric cues alone. Their
    /// weights and neighbourhood size are in [`partition::PartitionOptions`].
    pub learned: Option<Arc<dyn learned::CueModels>>,
}

impl Default for InitOptions {
    fn default() -> Self {
        InitOptions {
            binarize: binarize::BinarizeOptions::default(),
            partition: partition::PartitionOptions::default(),
            fit_tolerance: 0.75,
            spur_factor: 1.5,
            textured_spur_factor: 2.5,
            clean_close_radius: 0,
            max_width_degree: 3,
            min_length_factor: 2.0,
            learned: None,
        }
    }
}

/// What the initialisation did, for logs and job metrics.
#[derive(Clone, Debug, PartialEq)]
pub struct InitReport {
    /// The affinity cues that decided the junctions: `"geometric"`, then `"depth"` and/or
    /// `"features"` when those models ran.
    pub cues: Vec<&'static str>,
    /// Estimated ink and paper grey levels.
    pub ink: f64,
    pub paper: f64,
    /// Typical full stroke width, px.
    pub typical_width: f64,
    pub strokes: usize,
    /// Whether the input was judged textured ([`is_textured`]).
    pub textured: bool,
}

/// Half-width and darkness around the skeleton, from the distance transform and the image.
struct ImageCues<'a> {
    dt: &'a [f32],
    img: &'a GrayImage,
    levels: binarize::Levels,
    learned: Option<&'a learned::LearnedMaps>,
}

impl partition::Cues for ImageCues<'_> {
    fn learned(&self) -> Option<&learned::LearnedMaps> {
        self.learned
    }
    fn half_width(&self, p: Point) -> f64 {
        // The transform measures centre to centre: a stroke of full width W peaks at W/2 + 0.5.
        (distance::dt_at(self.dt, self.img.width, self.img.height, p.x, p.y) as f64 - 0.5).max(0.5)
    }
    fn darkness(&self, p: Point) -> f64 {
        let (w, h) = (self.img.width as i64, self.img.height as i64);
        let x = (p.x.floor() as i64).clamp(0, w - 1);
        let y = (p.y.floor() as i64).clamp(0, h - 1);
        let v = self.img.data[(y * w + x) as usize] as f64;
        let span = self.levels.paper - self.levels.ink;
        if span.abs() < 1e-6 {
            0.0
        } else {
            ((self.levels.paper - v) / span).clamp(0.0, 1.0)
        }
    }
}

fn path_length(p: &[Point]) -> f64 {
    p.windows(2).map(|w| (w[1] - w[0]).hypot()).sum()
}

/// Share of "ink-ish" pixels (darkness above 0.2) that are mid-grey (below 0.8): about 2/W for
/// clean anti-aliased strokes of width W, far more for grain, bristle streaks and dry brush.
pub fn texture_score(img: &GrayImage, levels: &binarize::Levels) -> f64 {
    let (mut inkish, mut mid) = (0usize, 0usize);
    for &v in &img.data {
        let d = levels.darkness(v as f64);
        if d > 0.2 {
            inkish += 1;
            if d < 0.8 {
                mid += 1;
            }
        }
    }
    if inkish == 0 {
        0.0
    } else {
        mid as f64 / inkish as f64
    }
}

/// Above this [`texture_score`] the drawing may be textured (see [`is_textured`]).
pub const TEXTURED_SCORE: f64 = 0.45;

/// Paper farther than this (px) from any ink is where [`paper_grain`] is measured.
pub const PAPER_MARGIN_PX: f32 = 4.0;

/// Above this [`paper_grain`] the paper is not flat (scanned or brushed, not digital flat fill).
pub const PAPER_GRAIN_MIN: f64 = 5e-4;

/// Standard deviation of the grey level of the paper far from any ink (0 for flat digital
/// paper; grain, tint noise and scans give more).
pub fn paper_grain(img: &GrayImage, levels: &binarize::Levels) -> f64 {
    let mut not_ink = Mask::new(img.width, img.height);
    for (m, &v) in not_ink.data.iter_mut().zip(&img.data) {
        *m = levels.darkness(v as f64) < 0.3;
    }
    let dt = distance::distance_transform(&not_ink);
    let (mut n, mut sum, mut sum2) = (0usize, 0.0f64, 0.0f64);
    for (&d, &v) in dt.iter().zip(&img.data) {
        if d > PAPER_MARGIN_PX {
            n += 1;
            sum += v as f64;
            sum2 += (v as f64) * (v as f64);
        }
    }
    if n < 16 {
        return 0.0;
    }
    let mean = sum / n as f64;
    (sum2 / n as f64 - mean * mean).max(0.0).sqrt()
}

/// Whether a drawing is textured: many mid-grey ink pixels ([`texture_score`]) *and* paper
/// that is not flat ([`paper_grain`]). The score alone cannot tell brush grain from thin
/// anti-aliased lines, whose pixels are mostly mid-grey too; the paper rules those out.
/// Limits: brush work on perfectly flat digital paper is judged clean (override the mode).
pub fn is_textured(img: &GrayImage, levels: &binarize::Levels) -> bool {
    texture_score(img, levels) > TEXTURED_SCORE && paper_grain(img, levels) > PAPER_GRAIN_MIN
}

/// Spline-fit tolerance on textured input, px (at least; [`InitOptions::fit_tolerance`] where
/// larger). The skeleton of grainy ink wanders by about a pixel; fitted at the clean 0.75 px,
/// a stroke got a segment per wander, and the geometry stage bent each one into the grain
/// (+17 % centerline length on the textured bench; 1.5 px: +12.9 %, CD 0.857 → 0.827 px).
pub const TEXTURED_FIT_TOLERANCE: f64 = 1.5;

/// On textured input, specks up to this many times the clean speck area are removed.
pub const TEXTURED_SPECK_SCALE: usize = 4;

/// A 3×3 box filter applied twice (about a Gaussian of σ = 1.15 px), edges clamped.
pub fn soften(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut cur = img.data.clone();
    let mut tmp = vec![0.0f32; cur.len()];
    for _ in 0..2 {
        for y in 0..h {
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
                tmp[y * w + x] = (cur[y * w + x0] + cur[y * w + x] + cur[y * w + x1]) / 3.0;
            }
        }
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                cur[y * w + x] = (tmp[y0 * w + x] + tmp[y * w + x] + tmp[y1 * w + x]) / 3.0;
            }
        }
    }
    GrayImage {
        width: img.width,
        height: img.height,
        data: cur,
    }
}

/// Softening of wide textured strokes, as a share of the typical half-width: the Gaussian
/// scale of [`box_blur`] that closes their grain.
pub const WIDE_SOFTEN_SHARE: f64 = 0.4;

/// Radius of the three box passes of [`box_blur`] for strokes of typical half-width
/// `typical_half` (`σ² = r(r+1)`, σ = [`WIDE_SOFTEN_SHARE`] of it); 0 where [`soften`] is
/// already as strong.
pub fn wide_soften_radius(typical_half: f64) -> usize {
    let sigma = WIDE_SOFTEN_SHARE * typical_half;
    if sigma <= 1.5 {
        return 0;
    }
    // r(r+1) = σ²
    ((-1.0 + (1.0 + 4.0 * sigma * sigma).sqrt()) / 2.0)
        .round()
        .max(1.0) as usize
}

/// Three passes of a `(2r+1)`-wide box filter along rows and columns (about a Gaussian of
/// σ² = r(r+1)), edges clamped; running sums, so the cost does not grow with `r`.
///
/// Written by hand rather than with `image::imageops::fast_blur` (image 0.25.10, the same
/// three-box scheme): that one rounds each box radius up to an odd number, so its variance
/// misses σ² by −22 % to +33 % at the σ of 1.6-3 px used here (an impulse blurred at σ = 2
/// has variance 5.33, at σ = 1.6 2.0), and the softening would jump with the stroke width.
pub fn box_blur(img: &GrayImage, r: usize) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut cur = img.data.clone();
    let mut line: Vec<f32> = Vec::new();
    // One pass over `lines` lines of `n` samples: sample `i` of line `l` is at
    // `l * line_step + i * stride`.
    let mut pass = |v: &mut [f32], lines: usize, line_step: usize, n: usize, stride: usize| {
        let norm = 1.0 / (2 * r + 1) as f32;
        for l in 0..lines {
            line.clear();
            line.extend((0..n).map(|i| v[l * line_step + i * stride]));
            let at = |i: isize| line[i.clamp(0, n as isize - 1) as usize];
            let mut sum: f32 = (-(r as isize)..=r as isize).map(at).sum();
            for i in 0..n {
                v[l * line_step + i * stride] = sum * norm;
                sum += at(i as isize + r as isize + 1) - at(i as isize - r as isize);
            }
        }
    };
    if w > 0 && h > 0 {
        for _ in 0..3 {
            pass(&mut cur, h, w, w, 1);
            pass(&mut cur, w, 1, h, w);
        }
    }
    GrayImage {
        width: img.width,
        height: img.height,
        data: cur,
    }
}

/// Raster → initial strokes. Deterministic for the same image and options. When the learned
/// models of `opts` fail on this image, the geometric cues decide alone (see [`try_initialise`]).
pub fn initialise(img: &GrayImage, opts: &InitOptions) -> (Drawing, InitReport) {
    let maps = opts.learned.as_ref().and_then(|m| m.maps(img).ok());
    initialise_with(img, opts, maps.as_ref())
}

/// [`initialise`], but a failure of the learned models is returned, not replaced by the
/// geometric cues alone.
pub fn try_initialise(
    img: &GrayImage,
    opts: &InitOptions,
) -> Result<(Drawing, InitReport), learned::LearnedError> {
    let maps = match &opts.learned {
        Some(m) if img.width > 0 && img.height > 0 => Some(m.maps(img)?),
        _ => None,
    };
    Ok(initialise_with(img, opts, maps.as_ref()))
}

/// The cue names for a report.
fn cue_names(maps: Option<&learned::LearnedMaps>) -> Vec<&'static str> {
    let mut v = vec!["geometric"];
    if let Some(m) = maps {
        v.extend(m.cue_names());
    }
    v
}

fn initialise_with(
    img: &GrayImage,
    opts: &InitOptions,
    maps: Option<&learned::LearnedMaps>,
) -> (Drawing, InitReport) {
    let mut drawing = Drawing::new(img.width.max(1), img.height.max(1));
    if img.width == 0
        || img.height == 0
        || img.data.len() != img.width as usize * img.height as usize
    {
        return (
            drawing,
            InitReport {
                cues: vec!["geometric"],
                ink: 0.0,
                paper: 1.0,
                typical_width: 0.0,
                strokes: 0,
                textured: false,
            },
        );
    }
    let levels = binarize::estimate_levels(img);
    // Grain and dry brush break a stroke's mask into fragments; thresholding a softened copy
    // keeps it whole (a clean drawing is thresholded as it is, so thin lines keep their width).
    // The union with the mask of the original keeps thin, faint strokes that softening fades.
    let textured = is_textured(img, &levels);
    let bopts = if textured {
        opts.binarize
    } else {
        binarize::BinarizeOptions {
            close_radius: opts.clean_close_radius,
            ..opts.binarize
        }
    };
    let mut mask = binarize::binarize(img, &levels, &bopts);
    if textured {
        let soft = binarize::binarize(&soften(img), &levels, &bopts);
        for (m, s) in mask.data.iter_mut().zip(&soft.data) {
            *m |= *s;
        }
    }
    let dt0 = distance::distance_transform(&mask);
    let skel0 = skeleton::thin(&mask);
    let typical_half = {
        let mut v: Vec<f32> = skel0
            .data
            .iter()
            .zip(&dt0)
            .filter(|(s, _)| **s)
            .map(|(_, d)| *d)
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2)
            .map_or(1.0, |&d| (d as f64 - 0.5).max(0.5))
    };
    // Wide grainy strokes: grain leaves holes and channels larger than the 1.15 px softening
    // closes, and the skeleton wanders between them (many strokes for one). Threshold a copy
    // softened in proportion to the stroke width as well.
    if textured {
        let radius = wide_soften_radius(typical_half);
        if radius > 0 {
            let soft = binarize::binarize(&box_blur(img, radius), &levels, &bopts);
            for (m, s) in mask.data.iter_mut().zip(&soft.data) {
                *m |= *s;
            }
        }
    }
    // Texture leaves more and larger fragments of grain: a larger speck area there.
    let speck_scale = if textured { TEXTURED_SPECK_SCALE } else { 1 };
    binarize::remove_specks(
        &mut mask,
        img,
        &levels,
        speck_scale * binarize::speck_area_for_width(2.0 * typical_half),
    );
    let dt = distance::distance_transform(&mask);
    let skel = skeleton::thin(&mask);
    let mut g = graph::build_graph(&skel);
    let cues = ImageCues {
        dt: &dt,
        img,
        levels: binarize::Levels {
            ink: levels.ink,
            paper: levels.paper,
        },
        learned: maps,
    };
    {
        use partition::Cues;
        let spur_factor = if textured {
            opts.textured_spur_factor
        } else {
            opts.spur_factor
        };
        graph::prune_spurs(&mut g, |p| cues.half_width(p), spur_factor);
    }
    let mut paths = partition::partition(&g, &cues, &opts.partition);
    if !textured {
        // Clean strokes get one width: a path whose sides differ in width is cut at the corner
        // between them (textured strokes have a width polynomial instead).
        use partition::Cues;
        paths = paths
            .iter()
            .flat_map(|p| width_split::split_at_width_steps(p, |q| cues.half_width(q)))
            .collect();
    }
    let min_len = opts.min_length_factor * typical_half;
    // A short path is a fragment of something else when one of its ends touches another path.
    let near_other = |i: usize, q: Point| {
        paths.iter().enumerate().any(|(j, o)| {
            j != i
                && o.points
                    .iter()
                    .any(|&r| (r - q).hypot() <= typical_half.max(1.0) * 1.5)
        })
    };
    for (i, path) in paths.iter().enumerate() {
        let len = path_length(&path.points);
        if len < min_len && !path.closed {
            let (Some(&a), Some(&b)) = (path.points.first(), path.points.last()) else {
                continue;
            };
            if near_other(i, a) || near_other(i, b) {
                continue;
            }
        }
        let tol = if textured {
            opts.fit_tolerance.max(TEXTURED_FIT_TOLERANCE)
        } else {
            opts.fit_tolerance
        };
        let points = spline_fit::fit_spline(&path.points, path.closed, tol);
        if points.len() < 4 || !(points.len() - 1).is_multiple_of(3) {
            continue;
        }
        use partition::Cues;
        let hw: Vec<f64> = path.points.iter().map(|&p| cues.half_width(p)).collect();
        let t = spline_fit::polyline_arclen(&path.points);
        let width = spline_fit::fit_width(&t, &hw, opts.max_width_degree);
        let mut stroke = Stroke::new(0, points, 2.0);
        stroke.width = width;
        stroke.closed = path.closed;
        if stroke.validate().is_ok() {
            drawing.push(stroke);
        }
    }
    drawing.ink = levels.ink;
    drawing.paper = levels.paper;
    let report = InitReport {
        cues: cue_names(maps),
        ink: levels.ink,
        paper: levels.paper,
        typical_width: 2.0 * typical_half,
        strokes: drawing.strokes.len(),
        textured,
    };
    (drawing, report)
}
