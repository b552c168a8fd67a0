//! Stroke initialisation (paper section 3.1): raster → clean binary mask → one-pixel skeleton →
//! skeleton graph → strokes (partition) → cubic Bézier splines with widths.
//!
//! [`initialise`] chains the stages, on the image's [`analysis`] (ink/paper levels, textured
//! or clean, computed once: [`analyse`]): [`binarize`] (levels, hysteresis threshold, specks;
//! on textured input the union with softened copies), [`distance`] (Euclidean distance
//! transform: the local half-width), [`skeleton`] (Zhang-Suen), [`graph`] (pixel graph,
//! junction clusters, spur pruning), [`partition`] (junction resolution by pair affinity,
//! chains → strokes), on clean input [`width_split`] (paths cut at corners where the width
//! steps) and [`spline_fit`] (Bézier spline and width polynomial per stroke).
//!
//! Textured and clean input take different paths: textured input is thresholded with softened
//! copies too (see `binarize::ink_mask`), keeps longer spurs out, fits at a looser tolerance
//! ([`TEXTURED_FIT_TOLERANCE`]) and keeps width polynomials; clean strokes are cut where their
//! width steps and get one width each.
//!
//! Learned cues (eqs. 1-3: depth and ViT patch features) enter when [`InitOptions::learned`]
//! holds models ([`learned`]; over ONNX Runtime in `learned_onnx`, feature `onnx`): their maps
//! are computed on the input and the partition adds the silhouette-based pair affinity to the
//! geometric one. [`InitReport::cues`] names the cues that decided the junctions.
//!
//! Limits: [`initialise`] cannot fail, so when the models fail on an image it falls back to the
//! geometric cues (and says so in `cues`); [`try_initialise`] returns that error instead.

pub mod analysis;
pub mod binarize;
pub mod distance;
pub mod graph;
pub mod learned;
#[cfg(feature = "onnx")]
pub mod learned_onnx;
pub mod partition;
pub mod scale;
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

pub use analysis::{
    analyse, is_textured, paper_grain, texture_score, Analysis, PAPER_GRAIN_MIN, PAPER_MARGIN_PX,
    TEXTURED_SCORE,
};
pub use binarize::blur::{box_blur, soften, wide_soften_radius, WIDE_SOFTEN_SHARE};
pub use binarize::ink_mask::TEXTURED_SPECK_SCALE;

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
    /// in clean line art, and pruning it loses ink the fit cannot grow back (see
    /// docs/benchmarks.md).
    pub spur_factor: f64,
    /// The same on textured input, where grain and dry edges grow spurs that are not strokes:
    /// at the clean factor they survive as extra strokes.
    pub textured_spur_factor: f64,
    /// Closing radius of the binarisation on clean input (on textured input
    /// `binarize.close_radius` applies). 0: strokes that nearly touch stay apart (a closing
    /// of radius 1 bridges 1-2 px gaps, merging neighbouring strokes such as those of a kanji,
    /// and clean strokes have no grain gaps to close).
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

/// Spline-fit tolerance on textured input, px (at least; [`InitOptions::fit_tolerance`] where
/// larger). The skeleton of grainy ink wanders by about a pixel; fitted at the clean 0.75 px,
/// a stroke gets a segment per wander, and the geometry stage bends each one into the grain
/// (see docs/benchmarks.md).
pub const TEXTURED_FIT_TOLERANCE: f64 = 1.5;

/// Raster → initial strokes. Deterministic for the same image and options. When the learned
/// models of `opts` fail on this image, the geometric cues decide alone (see [`try_initialise`]).
pub fn initialise(img: &GrayImage, opts: &InitOptions) -> (Drawing, InitReport) {
    let maps = opts.learned.as_ref().and_then(|m| m.maps(img).ok());
    initialise_with(img, None, opts, maps.as_ref())
}

/// [`initialise`], but a failure of the learned models is returned, not replaced by the
/// geometric cues alone.
pub fn try_initialise(
    img: &GrayImage,
    opts: &InitOptions,
) -> Result<(Drawing, InitReport), learned::LearnedError> {
    try_initialise_analysed(img, None, opts)
}

/// [`try_initialise`] on the image's analysis when the caller has made it ([`analyse`] of this
/// very `img`: the pipeline, which reads it for the mode too); `None` analyses here.
pub(crate) fn try_initialise_analysed(
    img: &GrayImage,
    analysis: Option<&Analysis>,
    opts: &InitOptions,
) -> Result<(Drawing, InitReport), learned::LearnedError> {
    let maps = match &opts.learned {
        Some(m) if img.width > 0 && img.height > 0 => Some(m.maps(img)?),
        _ => None,
    };
    Ok(initialise_with(img, analysis, opts, maps.as_ref()))
}

/// The cue names for a report.
fn cue_names(maps: Option<&learned::LearnedMaps>) -> Vec<&'static str> {
    let mut v = vec!["geometric"];
    if let Some(m) = maps {
        v.extend(m.cue_names());
    }
    v
}

/// The stages on `img`: its `analysis` when given (else [`analyse`]d here, past the checks of an
/// empty or inconsistent image, which gives an empty drawing), the learned `maps` when the
/// models ran.
fn initialise_with(
    img: &GrayImage,
    analysis: Option<&Analysis>,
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
    let Analysis { levels, textured } = match analysis {
        Some(a) => *a,
        None => analyse(img),
    };
    let bopts = if textured {
        opts.binarize
    } else {
        binarize::BinarizeOptions {
            close_radius: opts.clean_close_radius,
            ..opts.binarize
        }
    };
    let binarize::ink_mask::InkMask { mask, typical_half } =
        binarize::ink_mask::ink_mask(img, &levels, textured, &bopts);
    let dt = distance::distance_transform(&mask);
    let skel = skeleton::thin(&mask);
    let mut g = graph::build_graph(&skel);
    let cues = ImageCues {
        dt: &dt,
        img,
        levels,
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
