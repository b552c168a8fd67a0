//! The options of a fit: the kind of input ([`Mode`]), which decides the stages, and
//! [`FitOptions`], the stages' iteration caps, time cap, learning rates and their decay, the
//! schedule of topology edits, convergence, kept layouts and the edits' own tuning.
//!
//! Owns [`Mode`], [`FitOptions`] with its defaults ([`FitOptions::for_mode`]) and their scaling
//! to the input's size ([`FitOptions::for_input`]: the clean geometry stage's iterations from
//! a work budget, [`CLEAN_WORK`] megapixel-iterations between [`CLEAN_ITERATIONS_MIN`] and
//! [`CLEAN_ITERATIONS_MAX`]), and [`COARSE_MIN_SIDE`].
//!
//! Limits: the options are read, not checked: a zero cap runs no iteration of its stage, a zero
//! `edit_every` turns the edits off, and a `converge_window` under 2 never converges.

use super::edit;
use crate::engine::optim::LearningRates;
use std::time::Duration;

/// Kind of input, which decides the stages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Flat ink: geometry only (with a width polynomial along each stroke), solid 1×1 texture.
    Clean,
    /// Brush work: geometry, then texture, variable width and density.
    Textured,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Clean => "clean",
            Mode::Textured => "textured",
        }
    }
}

/// Images with a shorter side than this (px) are fitted at full resolution only.
pub const COARSE_MIN_SIDE: u32 = 128;

/// Options of a fit.
#[derive(Clone, Debug)]
pub struct FitOptions {
    pub mode: Mode,
    /// Iteration cap of the geometry stage at half resolution, before the full-resolution one
    /// (0: none; skipped on images smaller than [`COARSE_MIN_SIDE`]).
    pub coarse_iterations: u32,
    /// Iteration cap of the geometry stage.
    pub geometry_iterations: u32,
    /// Iteration cap of the texture stage (textured mode only).
    pub texture_iterations: u32,
    /// Wall-clock cap of the whole fit.
    pub time_limit: Option<Duration>,
    pub lr: LearningRates,
    /// The learning rates decay exponentially over a stage to this fraction at its cap.
    pub lr_final: f64,
    /// Iterations between topology edits (0: never edit).
    pub edit_every: u32,
    /// Topology edits stop this many iterations before a stage ends, so the last strokes settle.
    pub settle: u32,
    /// A stage stops when the loss fell by less than this fraction over `converge_window`.
    pub converge_tol: f64,
    pub converge_window: u32,
    /// Iterations each stroke keeps its sample layout for
    /// ([`KeptLayout`](crate::engine::render::KeptLayout); 1: a new layout every iteration).
    /// The layout is held fixed within an iteration anyway; keeping it longer saves laying it
    /// out again (a kept layout's samples follow the stroke to their arc lengths and their
    /// rows follow its width, but their counts, bands and caps stay those of the layout). On
    /// the GPU backend N > 1 runs each layout's N iterations on the device in one submission
    /// ([`Renderer::fit_chain`](crate::engine::render::Renderer::fit_chain)). A kept layout of
    /// 4 scores within the spread of a new layout every iteration (see docs/benchmarks.md);
    /// the default is 1 because on the CPU keeping the layout saves no measurable time.
    pub relayout_every: u32,
    pub edits: edit::EditOptions,
    /// Highest degree of the width polynomial in the clean geometry stage (0: one constant
    /// width per stroke, as a centerline tracer draws); at the end of the fit each stroke
    /// gets the lowest degree its fitted profile needs ([`super::width_model`]). Textured
    /// input fits degree [`super::TEXTURE_WIDTH_DEGREE`] in its texture stage.
    pub width_degree: usize,
    /// Clean input: the most a stroke's half-width may swell above its median along the
    /// stroke, as a ratio ([`super::width_model::cap_swell`]; infinite: no cap).
    pub width_swell: f64,
    /// Seeds the small jitter of fresh texture logits.
    pub seed: u64,
}

/// Clean input's geometry-stage work budget, in megapixel-iterations ([`FitOptions::for_input`]).
pub const CLEAN_WORK: f64 = 40.0;
/// Fewest geometry iterations on clean input (the large drawings).
pub const CLEAN_ITERATIONS_MIN: u32 = 70;
/// Most geometry iterations on clean input (the small drawings).
pub const CLEAN_ITERATIONS_MAX: u32 = 150;

impl FitOptions {
    /// [`Self::for_mode`] with the geometry stage's iteration count scaled to the input's
    /// size: on clean input, [`CLEAN_WORK`] megapixel-iterations, between
    /// [`CLEAN_ITERATIONS_MIN`] and [`CLEAN_ITERATIONS_MAX`] (150 at 512 × 512, 70 from about
    /// 760 × 760 up). Small drawings are cheap per iteration and keep improving past 70
    /// (see docs/benchmarks.md); large ones keep the whole command near its time budget.
    pub fn for_input(mode: Mode, width: u32, height: u32) -> Self {
        let mut o = Self::for_mode(mode);
        if mode == Mode::Clean {
            let mpx = (width as f64 * height as f64 / 1e6).max(1e-6);
            o.geometry_iterations = (CLEAN_WORK / mpx)
                .round()
                .clamp(CLEAN_ITERATIONS_MIN as f64, CLEAN_ITERATIONS_MAX as f64)
                as u32;
        }
        o
    }

    /// Defaults for a mode.
    pub fn for_mode(mode: Mode) -> Self {
        FitOptions {
            mode,
            // The coarse stage is off by default. On textured input half resolution blurs
            // grain into the strokes and moves their centerlines. On clean input, at equal
            // cost, full-resolution iterations alone beat a coarse stage and fewer
            // full-resolution ones, because the first full-resolution iterations after the
            // coarse stage only recover from the change of scale (see docs/benchmarks.md).
            coarse_iterations: 0,
            geometry_iterations: if mode == Mode::Clean { 70 } else { 80 },
            texture_iterations: if mode == Mode::Textured { 100 } else { 0 },
            time_limit: None,
            lr: LearningRates::default(),
            lr_final: 1.0,
            edit_every: 20,
            settle: 10,
            converge_tol: 2e-3,
            converge_window: 20,
            relayout_every: 1,
            edits: edit::EditOptions {
                textured: mode == Mode::Textured,
                join: mode == Mode::Textured,
                densify_dist: if mode == Mode::Clean {
                    edit::CLEAN_DENSIFY_DIST
                } else {
                    edit::EditOptions::default().densify_dist
                },
                ..edit::EditOptions::default()
            },
            width_degree: super::CLEAN_WIDTH_DEGREE,
            width_swell: super::width_model::CLEAN_WIDTH_SWELL,
            seed: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_iterations_scale_with_the_input_size() {
        let its = |w, h| FitOptions::for_input(Mode::Clean, w, h).geometry_iterations;
        assert_eq!(its(256, 256), CLEAN_ITERATIONS_MAX);
        assert_eq!(its(512, 512), CLEAN_ITERATIONS_MAX);
        assert_eq!(its(1024, 1024), CLEAN_ITERATIONS_MIN);
        assert_eq!(its(4096, 4096), CLEAN_ITERATIONS_MIN);
        let mid = its(600, 600);
        assert!(
            mid > CLEAN_ITERATIONS_MIN && mid < CLEAN_ITERATIONS_MAX,
            "{mid}"
        );
        assert!(its(0, 0) == CLEAN_ITERATIONS_MAX);
        // Textured input keeps its stage lengths.
        let t = FitOptions::for_input(Mode::Textured, 256, 256);
        let m = FitOptions::for_mode(Mode::Textured);
        assert_eq!(
            (t.geometry_iterations, t.texture_iterations),
            (m.geometry_iterations, m.texture_iterations)
        );
    }
}
