//! Topology edits between blocks of fitting iterations (paper section 3.3, docs/design.md section 6):
//! prune strokes that draw almost nothing, add strokes where the input has ink that the drawing
//! does not cover, and drop control points whose removal leaves the centerline within a
//! tolerance.
//!
//! Owns [`EditOptions`], [`EditResult`] and [`edit`], the round that runs the edits in order
//! (their ids go to [`EditResult::touched`], so the optimiser restarts those strokes):
//!
//! * **Prune** ([`prune()`]): mean opacity below [`EditOptions::prune_opacity`], or a half-width
//!   that stays below [`EditOptions::min_half_width`] (short strokes stay: they are dots); and
//!   strokes lying under others ([`prune_redundant`]).
//! * **Join** ([`mod@join`], when [`EditOptions::join`]; geometry stage): two stroke ends that
//!   continue each other (gap within [`join::JOIN_GAP_WIDTHS`] half-widths, directions within
//!   [`join::JOIN_MAX_ANGLE_DEG`], widths within [`join::JOIN_WIDTH_RATIO`]) become one stroke,
//!   bridged by a cubic along both tangents; pairs are taken best first, each end once.
//!   Textured input breaks strokes at dry gaps and grain, which this repairs.
//! * **Simplify** ([`simplify()`]): each stroke's centerline is sampled every half pixel, its
//!   knots cut out, and refitted with the spline fitter at
//!   [`EditOptions::simplify_tolerance`]; the refit replaces the stroke when it has fewer
//!   segments. The largest deviation bounds the change of the centerline Chamfer distance by
//!   the tolerance.
//! * **Split** ([`split`]; clean input, geometry stage): where a constant-width stroke covers
//!   two parallel lines with a light gap between them (pen-plotter fonts draw the thick parts
//!   of a letter so), it is rerouted onto one line and a new stroke follows the other
//!   ([`split_doubled`]; the profiles across the stroke are read by [`profile`]).
//! * **Densify** ([`densify()`]): input ink (darkness above one half) farther than
//!   [`EditOptions::densify_dist`] from the rendered ink is cut out into a residual image,
//!   whose strokes are found by the initialisation ([`crate::engine::init::initialise`]) and
//!   added.
//!
//! Frozen strokes are never pruned, joined or refitted; a stroke with frozen control points is
//! never refitted. Limits: densify finds only strokes at least a few pixels long (the
//! initialisation's speck and spur rules apply to the residual).

pub mod densify;
pub mod join;
pub mod profile;
pub mod prune;
pub mod simplify;
pub mod split;

pub use densify::{densify, TEXTURED_DENSIFY_SCALE};
pub use join::join_ends;
pub use prune::{prune, prune_redundant, REDUNDANT_SHARE};
pub use simplify::{remove_knots, sample_centerline, simplify, KNOT_MAX_RUN, KNOT_MIN_RUN};
pub use split::split_doubled;

use crate::engine::fit::Stage;
use crate::engine::render::{GrayImage, RenderError, Renderer};
use crate::engine::stroke::{ArcLengthTable, Drawing, StrokeId};

/// Tuning of the edits.
#[derive(Clone, Debug, PartialEq)]
pub struct EditOptions {
    pub prune_opacity: f64,
    /// Densify adds no stroke shorter than this (px).
    pub min_length: f64,
    /// Strokes whose half-width stays below this (px) everywhere are pruned.
    pub min_half_width: f64,
    /// Input ink this far (px) from any rendered ink is residual.
    pub densify_dist: f64,
    /// Residual regions smaller than this many pixels are ignored.
    pub densify_min_area: usize,
    /// Largest deviation (px) a simplified centerline may have from the current one.
    pub simplify_tolerance: f64,
    /// Textured input: densify reads a softened copy of the input and needs larger regions
    /// (grain is not missing ink), and doubled lines are not split (grain lightens centres).
    pub textured: bool,
    /// Join strokes whose ends continue each other (geometry stage).
    pub join: bool,
}

/// [`EditOptions::densify_dist`] on clean input ([`crate::engine::fit::FitOptions::for_mode`]):
/// ink whose distance to the rendered ink is a diagonal pixel step (√2 px of the exact distance
/// transform) or more is residual; the default 1.5 reads only 2 px and more, and clean
/// drawings then end with fewer strokes than they have. Textured input keeps the default:
/// there a diagonal step of grain reads as missing ink and densify adds too many strokes (see
/// docs/benchmarks.md).
pub const CLEAN_DENSIFY_DIST: f64 = 1.25;

impl Default for EditOptions {
    fn default() -> Self {
        EditOptions {
            prune_opacity: 0.15,
            min_length: 3.0,
            min_half_width: 0.35,
            densify_dist: 1.5,
            densify_min_area: 12,
            simplify_tolerance: 0.35,
            textured: false,
            join: false,
        }
    }
}

/// What one round of edits did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EditResult {
    pub pruned: usize,
    pub added: usize,
    pub removed_points: usize,
    /// Strokes whose parameter layout changed (their optimiser state must restart).
    pub touched: Vec<StrokeId>,
}

impl EditResult {
    pub fn changed(&self) -> bool {
        self.pruned + self.added + self.removed_points > 0
    }
}

fn stroke_length(s: &crate::engine::stroke::Stroke) -> f64 {
    ArcLengthTable::new(s).length()
}

/// Prunes, densifies and simplifies `d` against `target`.
pub fn edit(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<EditResult, RenderError> {
    let mut r = EditResult {
        pruned: prune(d, opts) + prune_redundant(d),
        ..EditResult::default()
    };
    if opts.join && stage == Stage::Geometry {
        let before = d.strokes.len();
        let joined = join_ends(d, target);
        r.pruned += before - d.strokes.len();
        r.touched.extend(joined);
    }
    r.removed_points = simplify(d, opts, &mut r.touched);
    if stage == Stage::Geometry && !opts.textured {
        let split = split_doubled(d, target, opts);
        r.added += split.len();
        r.touched.extend(split);
    }
    let added = densify(d, target, renderer, opts, stage)?;
    r.added += added.len();
    r.touched.extend(added);
    Ok(r)
}

#[cfg(test)]
mod test_util {
    //! Strokes and drawings shared by the edits' unit tests.
    use crate::engine::stroke::{Drawing, Stroke, StrokeId};
    use kurbo::Point;

    /// A straight stroke from `a` to `b` (one segment).
    pub(super) fn line(id: StrokeId, a: (f64, f64), b: (f64, f64), full_width: f64) -> Stroke {
        let (a, b) = (Point::new(a.0, a.1), Point::new(b.0, b.1));
        Stroke::new(
            id,
            vec![a, a.lerp(b, 1.0 / 3.0), a.lerp(b, 2.0 / 3.0), b],
            full_width,
        )
    }

    /// A 120 × 40 drawing of `strokes`.
    pub(super) fn drawing(strokes: Vec<Stroke>) -> Drawing {
        let mut d = Drawing::new(120, 40);
        d.strokes = strokes;
        d
    }
}
