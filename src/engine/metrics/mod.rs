//! Quality metrics of a vectorization against ground truth: the definitions of the project's
//! benchmark (its scorer, `score.py`; docs/benchmarks.md), in Rust.
//!
//! Owns the pure metric functions: [`centerline`] (sampling every 0.5 px, centerline Chamfer
//! distance `cd_px`, length difference, stroke count), [`raster`] (PSNR capped at 100 dB,
//! scikit-image SSIM, the DeepSketch raster Chamfer `cd_raster`, grey loading as Pillow) and
//! [`svg`] (a predicted SVG rasterized with resvg on white and its geometry classified as
//! centerline / outline). `linesplat eval` (the binary) does the file handling around them;
//! quality tests call them directly, e.g. `centerline_score(&centerlines(&fitted),
//! &centerlines(&truth))` and `psnr(&rendered, &input)`.
//!
//! Limits: each file's doc says where it departs from the Python scorer (all below 1e-4 on the
//! benchmark's images). Nothing here reads files; callers pass bytes or decoded images.

pub mod centerline;
pub mod raster;
pub mod svg;

use crate::engine::stroke::Drawing;
use kurbo::CubicBez;

pub use centerline::{
    centerline_score, chamfer_points, chamfer_strokes, sample_chain, sample_strokes, total_length,
    CenterlineScore, NearestPoints, SAMPLE_STEP,
};
pub use raster::{chamfer_raster, load_gray, mse, psnr, ssim, INK_THRESHOLD, PSNR_CAP_DB};
pub use svg::{normalize_svg_root, rasterize_svg, svg_geometry, SvgGeometry, SvgKind};

/// Why a metric could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// Two images that must have the same size do not.
    #[error("image sizes differ: {}x{} and {}x{}", a.0, a.1, b.0, b.1)]
    SizeMismatch { a: (u32, u32), b: (u32, u32) },
    /// An image is too small for the metric (SSIM needs its 7×7 window).
    #[error("image is {width}x{height}; this metric needs at least {min}x{min}")]
    TooSmall { width: u32, height: u32, min: u32 },
    /// The SVG could not be parsed or rendered.
    #[error("SVG: {0}")]
    Svg(String),
    /// The image could not be decoded.
    #[error("image: {0}")]
    Image(String),
}

/// The centerlines of a drawing: per stroke, its chain of cubic segments.
pub fn centerlines(d: &Drawing) -> Vec<Vec<CubicBez>> {
    d.strokes.iter().map(|s| s.segments().collect()).collect()
}
